//! Plant physics of the human + SEA knee exoskeleton, written from the
//! paper's eqs. (1)–(5) as physics (not from exo-synth's design model: one is
//! the world, the other what the controller believes).
//!
//! - Drive (motor + worm wheel, worm-wheel side): `J_w φ̈_w = N_r τ_m − τ_r` (eq. 5)
//! - SEA spring: `τ_r = K_s (φ_w − φ_r)` (eq. 3)
//! - Link: `J_r φ̈_r + B_r φ̇_r = τ_r − τ_i` (eq. 4)
//! - Attachment: `τ_i = K_a (φ_r − φ_h) + B_a (φ̇_r − φ̇_h)` (eq. 1)
//! - Human joint: `J_h φ̈_h = K_h (φ_eq − φ_h) − B_h φ̇_h + τ_i` (eq. 2 with the
//!   interaction acting on the human; `J_h = 0` gives the paper's massless human)
//!
//! The motor torque comes from the drive's inner velocity loop: either the
//! paper's assumption `τ_m = B_w ω_cmd`, or a PI velocity loop with a torque
//! limit (closer to an EPOS). Integration: classical RK4 at a fixed sub-step.

/// Physical parameters of the world (true values, possibly away from the design file).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Physics {
    pub j_r: f64,
    pub b_r: f64,
    pub k_s: f64,
    pub j_w: f64,
    pub n_r: f64,
    pub k_a: f64,
    pub b_a: f64,
    pub k_h: f64,
    pub b_h: f64,
    /// Human shank inertia [kg m²]; 0 for the paper's massless human.
    pub j_h: f64,
}

/// The drive's inner velocity loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Drive {
    /// `τ_m = B_w ω_cmd`: the paper's model of the EPOS loop.
    TorqueProportional { b_w: f64 },
    /// `τ_m = kp (ω_cmd − ω_m) + ki ∫(ω_cmd − ω_m)`, clamped to ±`max_torque`,
    /// with `ω_m = N_r φ̇_w` the motor velocity.
    VelocityPi { kp: f64, ki: f64, max_torque: f64 },
}

/// The world's state.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct State {
    /// Worm-wheel angle and velocity (motor angle / N_r).
    pub phi_w: f64,
    pub dphi_w: f64,
    pub phi_r: f64,
    pub dphi_r: f64,
    pub phi_h: f64,
    pub dphi_h: f64,
    /// Integral of the drive's velocity error (PI drive only).
    pub drive_integral: f64,
}

/// Inputs held over one integration step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Input {
    /// Motor velocity command [rad/s at the motor].
    pub omega_cmd: f64,
    /// Human equilibrium angle and its rate [rad, rad/s].
    pub phi_eq: f64,
    pub dphi_eq: f64,
}

impl Physics {
    pub fn spring_torque(&self, s: &State) -> f64 {
        self.k_s * (s.phi_w - s.phi_r)
    }

    pub fn interaction_torque(&self, s: &State) -> f64 {
        self.k_a * (s.phi_r - s.phi_h) + self.b_a * (s.dphi_r - s.dphi_h)
    }

    fn motor_torque(&self, drive: &Drive, s: &State, u: &Input) -> (f64, f64) {
        match *drive {
            Drive::TorqueProportional { b_w } => (b_w * u.omega_cmd, 0.0),
            Drive::VelocityPi { kp, ki, max_torque } => {
                let err = u.omega_cmd - self.n_r * s.dphi_w;
                let raw = kp * err + ki * s.drive_integral;
                let torque = raw.clamp(-max_torque, max_torque);
                // Anti-windup: stop integrating while clamped outward.
                let d_int = if raw != torque && err * raw > 0.0 { 0.0 } else { err };
                (torque, d_int)
            }
        }
    }

    /// Time derivative of the state.
    pub fn derivative(&self, drive: &Drive, s: &State, u: &Input) -> State {
        let tau_r = self.spring_torque(s);
        let (tau_m, d_int) = self.motor_torque(drive, s, u);
        let ddphi_w = (self.n_r * tau_m - tau_r) / self.j_w;
        // Human: with J_h = 0 eq. (2) is algebraic in φ̇_h (τ_i contains B_a φ̇_h):
        // (B_h + B_a) φ̇_h = K_h (φ_eq − φ_h) + K_a (φ_r − φ_h) + B_a φ̇_r.
        let (dphi_h, ddphi_h) = if self.j_h > 0.0 {
            let tau_i = self.interaction_torque(s);
            (s.dphi_h, (self.k_h * (u.phi_eq - s.phi_h) - self.b_h * s.dphi_h + tau_i) / self.j_h)
        } else {
            let v = (self.k_h * (u.phi_eq - s.phi_h) + self.k_a * (s.phi_r - s.phi_h) + self.b_a * s.dphi_r) / (self.b_h + self.b_a);
            (v, 0.0)
        };
        let tau_i = self.k_a * (s.phi_r - s.phi_h) + self.b_a * (s.dphi_r - dphi_h);
        let ddphi_r = (tau_r - tau_i - self.b_r * s.dphi_r) / self.j_r;
        State { phi_w: s.dphi_w, dphi_w: ddphi_w, phi_r: s.dphi_r, dphi_r: ddphi_r, phi_h: dphi_h, dphi_h: ddphi_h, drive_integral: d_int }
    }

    /// Advance by `dt` with `substeps` RK4 steps, input held.
    pub fn step(&self, drive: &Drive, s: &State, u: &Input, dt: f64, substeps: usize) -> State {
        let h = dt / substeps as f64;
        let mut x = *s;
        for _ in 0..substeps {
            let k1 = self.derivative(drive, &x, u);
            let k2 = self.derivative(drive, &axpy(&x, &k1, 0.5 * h), u);
            let k3 = self.derivative(drive, &axpy(&x, &k2, 0.5 * h), u);
            let k4 = self.derivative(drive, &axpy(&x, &k3, h), u);
            x = State {
                phi_w: x.phi_w + h / 6.0 * (k1.phi_w + 2.0 * k2.phi_w + 2.0 * k3.phi_w + k4.phi_w),
                dphi_w: x.dphi_w + h / 6.0 * (k1.dphi_w + 2.0 * k2.dphi_w + 2.0 * k3.dphi_w + k4.dphi_w),
                phi_r: x.phi_r + h / 6.0 * (k1.phi_r + 2.0 * k2.phi_r + 2.0 * k3.phi_r + k4.phi_r),
                dphi_r: x.dphi_r + h / 6.0 * (k1.dphi_r + 2.0 * k2.dphi_r + 2.0 * k3.dphi_r + k4.dphi_r),
                phi_h: x.phi_h + h / 6.0 * (k1.phi_h + 2.0 * k2.phi_h + 2.0 * k3.phi_h + k4.phi_h),
                dphi_h: x.dphi_h + h / 6.0 * (k1.dphi_h + 2.0 * k2.dphi_h + 2.0 * k3.dphi_h + k4.dphi_h),
                drive_integral: x.drive_integral
                    + h / 6.0 * (k1.drive_integral + 2.0 * k2.drive_integral + 2.0 * k3.drive_integral + k4.drive_integral),
            };
            if self.j_h == 0.0 {
                // The massless human's velocity is algebraic: keep it consistent.
                x.dphi_h = self.derivative(drive, &x, u).phi_h;
            }
        }
        x
    }
}

fn axpy(x: &State, d: &State, h: f64) -> State {
    State {
        phi_w: x.phi_w + h * d.phi_w,
        dphi_w: x.dphi_w + h * d.dphi_w,
        phi_r: x.phi_r + h * d.phi_r,
        dphi_r: x.dphi_r + h * d.dphi_r,
        phi_h: x.phi_h + h * d.phi_h,
        dphi_h: x.dphi_h + h * d.dphi_h,
        drive_integral: x.drive_integral + h * d.drive_integral,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Table I with a 0.2 kg m² shank.
    fn table_one() -> Physics {
        Physics { j_r: 0.885, b_r: 60.0, k_s: 105.0, j_w: 0.47, n_r: 150.0, k_a: 200.0, b_a: 10.0, k_h: 175.0, b_h: 2.0, j_h: 0.2 }
    }

    #[test]
    fn free_decay_of_the_link_on_its_spring_matches_the_analytic_solution() {
        // No human, no attachment, worm held still (huge J_w): J_r φ̈ + B_r φ̇ + K_s φ = 0.
        let p = Physics { k_a: 0.0, b_a: 0.0, j_w: 1e12, ..table_one() };
        let drive = Drive::TorqueProportional { b_w: 0.0 };
        let mut s = State { phi_r: 0.1, ..State::default() };
        for _ in 0..100 {
            s = p.step(&drive, &s, &Input::default(), 0.005, 5);
        }
        // Overdamped: roots r = (−B ± √(B² − 4JK)) / 2J, φ(0) = 0.1, φ̇(0) = 0.
        let (j, b, k) = (p.j_r, p.b_r, p.k_s);
        let disc = (b * b - 4.0 * j * k).sqrt();
        let (r1, r2) = ((-b + disc) / (2.0 * j), (-b - disc) / (2.0 * j));
        let (c1, c2) = (0.1 * r2 / (r2 - r1), -0.1 * r1 / (r2 - r1));
        let t = 0.5;
        let exact = c1 * (r1 * t).exp() + c2 * (r2 * t).exp();
        assert!((s.phi_r - exact).abs() < 1e-9, "{} vs {exact}", s.phi_r);
    }

    #[test]
    fn at_rest_with_the_motor_off_the_chain_settles_to_the_human_equilibrium() {
        let p = table_one();
        let drive = Drive::TorqueProportional { b_w: 0.00287 };
        let mut s = State::default();
        let u = Input { omega_cmd: 0.0, phi_eq: 0.3, dphi_eq: 0.0 };
        for _ in 0..4000 {
            s = p.step(&drive, &s, &u, 0.005, 5);
        }
        // No motor torque: τ_r = 0 at rest, so τ_i = 0 and φ_h = φ_eq = φ_r = φ_w.
        assert!((s.phi_h - 0.3).abs() < 1e-6, "φ_h {}", s.phi_h);
        assert!((s.phi_r - 0.3).abs() < 1e-6 && (s.phi_w - 0.3).abs() < 1e-6);
        assert!(p.interaction_torque(&s).abs() < 1e-6 && p.spring_torque(&s).abs() < 1e-6);
    }

    #[test]
    fn a_velocity_servo_at_zero_holds_the_worm_like_a_stiff_spring() {
        // PI velocity loop commanding zero: its integral acts as a position
        // spring on the worm, so at rest N_r τ_m = τ_r with τ_m = ki ∫(−ω_m),
        // i.e. φ_w = −τ_r / (N_r² ki); the rest of the chain balances statically.
        let p = table_one();
        let (kp, ki) = (0.05, 2.0);
        let drive = Drive::VelocityPi { kp, ki, max_torque: 10.0 };
        let mut s = State::default();
        let u = Input { omega_cmd: 0.0, phi_eq: 0.2, dphi_eq: 0.0 };
        for _ in 0..6000 {
            s = p.step(&drive, &s, &u, 0.005, 5);
        }
        let (tau_r, tau_i) = (p.spring_torque(&s), p.interaction_torque(&s));
        assert!(tau_i.abs() > 1.0, "the held robot resists the human ({tau_i} Nm)");
        assert!((p.k_h * (0.2 - s.phi_h) + tau_i).abs() < 1e-6, "human balance");
        assert!((tau_r - tau_i).abs() < 1e-6, "link balance (no velocity, so no B_r term)");
        assert!((s.phi_w + tau_r / (p.n_r * p.n_r * ki)).abs() < 1e-8, "worm held by the integral");
    }

    #[test]
    fn the_massless_human_follows_its_algebraic_velocity() {
        let p = Physics { j_h: 0.0, ..table_one() };
        let drive = Drive::TorqueProportional { b_w: 0.00287 };
        let mut s = State::default();
        let u = Input { omega_cmd: 0.0, phi_eq: 0.1, dphi_eq: 0.0 };
        for _ in 0..200 {
            s = p.step(&drive, &s, &u, 0.005, 5);
            let d = p.derivative(&drive, &s, &u);
            assert!((d.phi_h - s.dphi_h).abs() < 1e-9);
        }
        assert!(s.phi_h > 0.0 && s.phi_h < 0.1 + 1e-9);
    }
}

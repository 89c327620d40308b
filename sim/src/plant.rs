//! Plant physics of the human + SEA knee exoskeleton, written from the
//! paper's eqs. (1)–(5) as physics (not from exo-synth's design model: one is
//! the world, the other what the controller believes), with what a real
//! robot adds: a drive that is a velocity loop with a current and a voltage
//! limit, a gear with losses, gravity and the thigh's rotation.
//!
//! - Drive (motor + worm, wheel side): `J_w φ̈_w = N_r (τ_m − τ_f) − τ_r g`,
//!   `g` the gear's load factor (1/η_f when the motor drives the spring,
//!   η_b when the spring drives the motor; ≤ 0 self-locking), `τ_f` the
//!   motor's own friction
//! - SEA spring: `τ_r = K_s (φ_w − φ_r)` (eq. 3)
//! - Link: `J_r φ̈_r + B_r φ̇_r = τ_r − τ_i + τ_hang,r` (eq. 4, with gravity
//!   and the thigh's rotation, [`exo_runtime::core::normative::hanging_torque`])
//! - Attachment: `τ_i = K_a (φ_r − φ_h) + B_a (φ̇_r − φ̇_h)` (eq. 1)
//! - Human joint: `J_h φ̈_h = K_h (φ_eq − φ_h) − B_h φ̇_h + τ_i + τ_hang,h`
//!   (eq. 2 with the interaction acting on the human; `J_h = 0` with no
//!   shank mass gives the paper's massless human)
//!
//! The motor torque comes from the drive: the paper's assumption
//! `τ_m = B_w ω_cmd` (a named variant, for comparison), or a PI velocity
//! loop on the motor speed whose current is limited by the drive's peak
//! current and by the voltage left after the back-EMF (what an EPOS in
//! velocity mode does). A disabled drive gives no torque; a self-locking
//! gear then holds the wheel. Integration: classical RK4 at a fixed sub-step.

use exo_runtime::core::normative::hanging_torque;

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
    /// Human shank and foot about the knee [kg m²]; 0 for the paper's massless human.
    pub j_h: f64,
    /// Link mass [kg] and centre of mass from the knee [m] (0: no gravity on it).
    pub m_r: f64,
    pub d_r: f64,
    /// The wearer's shank and foot mass [kg] and centre of mass from the knee [m].
    pub m_h: f64,
    pub d_h: f64,
    /// Hip to knee [m]: the knee's circle when the thigh rotates.
    pub thigh_length: f64,
}

impl Physics {
    /// The paper's Table I robot and human, with no mass anywhere (its model).
    pub fn table_one(k_h: f64, b_h: f64) -> Self {
        Self {
            j_r: 0.885,
            b_r: 60.0,
            k_s: 105.0,
            j_w: 0.47,
            n_r: 150.0,
            k_a: 200.0,
            b_a: 10.0,
            k_h,
            b_h,
            j_h: 0.0,
            m_r: 0.0,
            d_r: 0.0,
            m_h: 0.0,
            d_h: 0.0,
            thigh_length: 0.43,
        }
    }
}

/// The motor and gear behind a velocity loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Motor {
    /// PI gains of the velocity loop on the motor speed [Nm per rad/s, Nm per rad].
    pub kp: f64,
    pub ki: f64,
    /// Torque constant [Nm/A], terminal resistance [Ω], output voltage [V],
    /// peak current [A].
    pub k_t: f64,
    pub resistance: f64,
    pub voltage: f64,
    pub max_current: f64,
    /// The motor's own friction at its shaft [Nm] (k_t × no-load current).
    pub friction: f64,
    /// Gear efficiency, motor driving and load driving (≤ 0: self-locking).
    pub eta_forward: f64,
    pub eta_backward: f64,
}

/// The drive's inner velocity loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Drive {
    /// `τ_m = B_w ω_cmd`, an ideal gear: the paper's model of the EPOS loop.
    TorqueProportional { b_w: f64 },
    /// A PI velocity loop with the motor's current and voltage limits.
    VelocityLoop(Motor),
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
    /// Integral of the drive's velocity error (velocity loop only).
    pub drive_integral: f64,
}

/// Inputs held over one integration step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Input {
    /// Motor velocity command [rad/s at the motor].
    pub omega_cmd: f64,
    /// The drive's power stage is on.
    pub enabled: bool,
    /// Human equilibrium angle and its rate [rad, rad/s].
    pub phi_eq: f64,
    pub dphi_eq: f64,
    /// Thigh angle from the downward vertical (positive backward), rate
    /// and acceleration [rad, rad/s, rad/s²].
    pub thigh: [f64; 3],
}

/// Power below which the gear's load factor blends smoothly between its
/// two directions [W] (a regularised sign, so RK4 sees a continuous model).
const GEAR_BLEND_W: f64 = 0.05;
/// Motor speed below which its friction blends smoothly through zero [rad/s].
const FRICTION_BLEND_RAD_S: f64 = 1.0;

impl Motor {
    /// The gear's load factor: what the motor feels of `τ_r` per N_r.
    fn gear_factor(&self, tau_r: f64, dphi_w: f64) -> f64 {
        let s = (tau_r * dphi_w / GEAR_BLEND_W).tanh();
        0.5 * ((1.0 + s) / self.eta_forward + (1.0 - s) * self.eta_backward)
    }

    /// Motor torque and the integral's rate for a speed error at motor speed `omega_m`.
    fn torque(&self, s: &State, u: &Input, omega_m: f64) -> (f64, f64) {
        if !u.enabled {
            return (0.0, -s.drive_integral * 10.0);
        }
        let err = u.omega_cmd - omega_m;
        let raw = self.kp * err + self.ki * s.drive_integral;
        // The current the drive can push: its peak, and what the voltage
        // leaves after the back-EMF.
        let hi = self.max_current.min((self.voltage - self.k_t * omega_m) / self.resistance);
        let lo = (-self.max_current).max((-self.voltage - self.k_t * omega_m) / self.resistance);
        let current = (raw / self.k_t).max(lo).min(hi);
        let torque = self.k_t * current;
        // Anti-windup: stop integrating while limited outward.
        let d_int = if (raw - torque).abs() > 1e-12 && err * raw > 0.0 { 0.0 } else { err };
        (torque, d_int)
    }
}

impl Physics {
    pub fn spring_torque(&self, s: &State) -> f64 {
        self.k_s * (s.phi_w - s.phi_r)
    }

    pub fn interaction_torque(&self, s: &State) -> f64 {
        self.k_a * (s.phi_r - s.phi_h) + self.b_a * (s.dphi_r - s.dphi_h)
    }

    /// Gravity and the thigh's rotation on the link, at its angle.
    pub fn link_hanging_torque(&self, s: &State, thigh: [f64; 3]) -> f64 {
        hanging_torque(self.m_r, self.d_r, self.j_r, self.thigh_length, thigh, s.phi_r)
    }

    /// Gravity and the thigh's rotation on the wearer's shank at knee angle `phi`.
    pub fn human_hanging_torque(&self, phi: f64, thigh: [f64; 3]) -> f64 {
        hanging_torque(self.m_h, self.d_h, self.j_h, self.thigh_length, thigh, phi)
    }

    /// The motor current the drive pushes [A] (0 for the paper's torque-proportional drive,
    /// which has no current): what a drive reports as its actual current.
    pub fn motor_current(&self, drive: &Drive, s: &State, u: &Input) -> f64 {
        match drive {
            Drive::TorqueProportional { .. } => 0.0,
            Drive::VelocityLoop(m) => m.torque(s, u, self.n_r * s.dphi_w).0 / m.k_t,
        }
    }

    /// The wheel's acceleration and the drive integral's rate.
    fn wheel(&self, drive: &Drive, s: &State, u: &Input) -> (f64, f64) {
        let tau_r = self.spring_torque(s);
        match drive {
            Drive::TorqueProportional { b_w } => {
                let tau_m = if u.enabled { b_w * u.omega_cmd } else { 0.0 };
                ((self.n_r * tau_m - tau_r) / self.j_w, 0.0)
            }
            Drive::VelocityLoop(m) => {
                let omega_m = self.n_r * s.dphi_w;
                if !u.enabled && m.eta_backward <= 0.0 {
                    // Power off, self-locking gear: the wheel is held (stiffly).
                    return (-2000.0 * s.dphi_w, 0.0);
                }
                let (tau_m, d_int) = m.torque(s, u, omega_m);
                let friction = m.friction * (omega_m / FRICTION_BLEND_RAD_S).tanh();
                ((self.n_r * (tau_m - friction) - tau_r * m.gear_factor(tau_r, s.dphi_w)) / self.j_w, d_int)
            }
        }
    }

    /// Time derivative of the state.
    pub fn derivative(&self, drive: &Drive, s: &State, u: &Input) -> State {
        let tau_r = self.spring_torque(s);
        let (ddphi_w, d_int) = self.wheel(drive, s, u);
        let human_hang = self.human_hanging_torque(s.phi_h, u.thigh);
        // Human: with J_h = 0 eq. (2) is algebraic in φ̇_h (τ_i contains B_a φ̇_h):
        // (B_h + B_a) φ̇_h = K_h (φ_eq − φ_h) + K_a (φ_r − φ_h) + B_a φ̇_r + τ_hang,h.
        let (dphi_h, ddphi_h) = if self.j_h > 0.0 {
            let tau_i = self.interaction_torque(s);
            (s.dphi_h, (self.k_h * (u.phi_eq - s.phi_h) - self.b_h * s.dphi_h + tau_i + human_hang) / self.j_h)
        } else {
            let v = (self.k_h * (u.phi_eq - s.phi_h) + self.k_a * (s.phi_r - s.phi_h) + self.b_a * s.dphi_r + human_hang)
                / (self.b_h + self.b_a);
            (v, 0.0)
        };
        let tau_i = self.k_a * (s.phi_r - s.phi_h) + self.b_a * (s.dphi_r - dphi_h);
        let ddphi_r = (tau_r - tau_i - self.b_r * s.dphi_r + self.link_hanging_torque(s, u.thigh)) / self.j_r;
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
            let sum = axpy(&axpy(&axpy(&k1, &k2, 2.0), &k3, 2.0), &k4, 1.0);
            x = axpy(&x, &sum, h / 6.0);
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
        Physics { j_h: 0.2, ..Physics::table_one(175.0, 2.0) }
    }

    /// An RE 40 24 V behind an EPOS-like loop (the paper's actuator file values).
    fn motor(kp: f64, ki: f64) -> Motor {
        Motor {
            kp,
            ki,
            k_t: 0.0302,
            resistance: 0.317,
            voltage: 21.6,
            max_current: 10.0,
            friction: 0.0,
            eta_forward: 1.0,
            eta_backward: 1.0,
        }
    }

    fn on(omega_cmd: f64, phi_eq: f64) -> Input {
        Input { omega_cmd, enabled: true, phi_eq, ..Input::default() }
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
        let u = on(0.0, 0.3);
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
        let drive = Drive::VelocityLoop(motor(kp, ki));
        let mut s = State::default();
        let u = on(0.0, 0.2);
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
    fn the_velocity_loop_is_a_velocity_source_up_to_the_motor_s_speed_torque_line() {
        // Unloaded (no spring torque: K_s tiny), a step to 500 rad/s settles
        // at 500; a step to 2000 rad/s stops at the no-load speed the voltage
        // allows, (V − R I_friction) / k_t, here with no friction V / k_t.
        let p = Physics { k_s: 1e-9, k_a: 0.0, b_a: 0.0, ..table_one() };
        let m = motor(0.01, 0.2);
        let drive = Drive::VelocityLoop(m);
        let mut s = State::default();
        for _ in 0..400 {
            s = p.step(&drive, &s, &on(500.0, 0.0), 0.005, 20);
        }
        assert!((p.n_r * s.dphi_w - 500.0).abs() < 0.5, "{}", p.n_r * s.dphi_w);
        for _ in 0..2000 {
            s = p.step(&drive, &s, &on(2000.0, 0.0), 0.005, 20);
        }
        let no_load = m.voltage / m.k_t;
        assert!((p.n_r * s.dphi_w - no_load).abs() < 1.0, "{} vs {no_load}", p.n_r * s.dphi_w);
        // The peak current limits the acceleration from rest: J_m ω̇ ≤ k_t I_max.
        let s1 = p.step(&drive, &State::default(), &on(700.0, 0.0), 0.001, 10);
        let accel = p.n_r * s1.dphi_w / 0.001;
        let bound = m.k_t * m.max_current / (p.j_w / (p.n_r * p.n_r));
        assert!(accel <= bound * 1.001 && accel > 0.9 * bound, "{accel} vs {bound}");
    }

    #[test]
    fn a_self_locking_gear_holds_the_link_when_the_drive_is_off_and_a_free_one_lets_it_fall() {
        // A 4 kg link 0.25 m below the knee (damped so it settles), released at 0.5 rad, no human.
        let base = Physics { k_a: 0.0, b_a: 0.0, m_r: 4.0, d_r: 0.25, b_r: 5.0, ..table_one() };
        let off = Input { thigh: [0.0; 3], ..Input::default() };
        let start = State { phi_r: 0.5, phi_w: 0.5, ..State::default() };
        let locked = Drive::VelocityLoop(Motor { eta_backward: -0.3, ..motor(0.01, 0.2) });
        let free = Drive::VelocityLoop(Motor { eta_backward: 0.6, ..motor(0.01, 0.2) });
        let (mut a, mut b) = (start, start);
        for _ in 0..400 {
            a = base.step(&locked, &a, &off, 0.005, 10);
            b = base.step(&free, &b, &off, 0.005, 10);
        }
        // Locked: the wheel stays; the link hangs on the spring, K_s Δ = m g d sin φ.
        assert!((a.phi_w - 0.5).abs() < 1e-3, "wheel {}", a.phi_w);
        let sag = base.m_r * exo_runtime::core::normative::GRAVITY * base.d_r * a.phi_r.sin() / base.k_s;
        assert!((a.phi_w - a.phi_r - sag).abs() < 2e-3, "spring {} vs {sag}", a.phi_w - a.phi_r);
        // Free: the wheel turns back and the link swings down towards 0.
        assert!(b.phi_r.abs() < 0.2, "free gear: link at {}", b.phi_r);
    }

    #[test]
    fn gravity_on_the_link_is_a_pendulum() {
        // Small swing of the link alone (spring off, no damping): period 2π √(J / m g d).
        let p = Physics { k_s: 0.0, k_a: 0.0, b_a: 0.0, b_r: 0.0, m_r: 4.0, d_r: 0.25, ..table_one() };
        let drive = Drive::TorqueProportional { b_w: 0.0 };
        let mut s = State { phi_r: 0.01, ..State::default() };
        let omega = (p.m_r * exo_runtime::core::normative::GRAVITY * p.d_r / p.j_r).sqrt();
        let t = 0.7;
        let n = (t / 0.001_f64).round() as usize;
        for _ in 0..n {
            s = p.step(&drive, &s, &Input::default(), 0.001, 2);
        }
        let exact = 0.01 * (omega * t).cos();
        assert!((s.phi_r - exact).abs() < 2e-6, "{} vs {exact}", s.phi_r);
    }

    #[test]
    fn the_massless_human_follows_its_algebraic_velocity() {
        let p = Physics { j_h: 0.0, ..table_one() };
        let drive = Drive::TorqueProportional { b_w: 0.00287 };
        let mut s = State::default();
        let u = on(0.0, 0.1);
        for _ in 0..200 {
            s = p.step(&drive, &s, &u, 0.005, 5);
            let d = p.derivative(&drive, &s, &u);
            assert!((d.phi_h - s.dphi_h).abs() < 1e-9);
        }
        assert!(s.phi_h > 0.0 && s.phi_h < 0.1 + 1e-9);
    }
}

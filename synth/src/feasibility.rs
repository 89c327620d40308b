//! Can the robot follow the gait its file declares? Exact inverse dynamics
//! along the normative curve of the declared speed class and stride
//! ([`exo_runtime::core::normative`]), with the link moving exactly with
//! the wearer (τ_i = 0, the goal of transparency):
//!
//! - link (eq. 4 with gravity and the thigh's rotation):
//!   `τ_r = J_r φ̈ + B_r φ̇ − τ_hang(φ, thigh)`
//! - spring (eq. 3): deflection `τ_r / K_s`, wheel `ω_w = φ̇ + τ̇_r / K_s`
//! - gear: the motor delivers `τ_r / η_f` when it drives the load and gets
//!   `τ_r η_b` back when the load drives it (`η_b ≤ 0`: self-locking)
//! - motor: `τ_m = (J_w α_w + τ_gear) / N_r + k_t I_0 sgn ω_m`,
//!   `I = τ_m / k_t`, `V = R I + k_t ω_m`, `P = V I`
//!
//! against the actuator's ratings ([`exo_runtime::core::actuator::Ratings`]).
//! Derivatives of τ_r are central differences on 4000 points per stride.

use crate::params::Subject;
use exo_runtime::core::normative::{hanging_torque, Segments};
use serde::Serialize;

/// Points per stride.
const POINTS: usize = 4000;

/// What the declared gait needs, in SI units.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Required {
    pub link_torque_peak_nm: f64,
    pub link_torque_rms_nm: f64,
    pub spring_deflection_peak_rad: f64,
    pub wheel_speed_peak_rad_s: f64,
    pub motor_speed_peak_rad_s: f64,
    pub motor_torque_peak_nm: f64,
    pub motor_current_peak_a: f64,
    pub motor_current_rms_a: f64,
    pub motor_voltage_peak_v: f64,
    pub electrical_power_peak_w: f64,
    pub electrical_power_mean_w: f64,
    pub mechanical_power_peak_w: f64,
}

/// What the actuator gives, in SI units.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Available {
    pub link_torque_peak_nm: f64,
    pub motor_speed_peak_rad_s: f64,
    pub motor_torque_peak_nm: f64,
    pub motor_current_peak_a: f64,
    pub motor_current_rms_a: f64,
    pub motor_voltage_peak_v: f64,
    pub electrical_power_peak_w: f64,
}

/// One quantity the actuator cannot give.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Shortfall {
    pub quantity: &'static str,
    pub required: f64,
    pub available: f64,
    pub unit: &'static str,
}

/// The check's result.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Feasibility {
    pub feasible: bool,
    /// The file says it is for simulation only (then infeasible still builds).
    pub simulation_only: bool,
    pub speed_class: &'static str,
    pub stride_s: f64,
    pub motor: String,
    pub drive: String,
    pub required: Required,
    pub available: Available,
    pub shortfalls: Vec<Shortfall>,
}

/// The declared gait at cycle fraction `x`: the knee's angle, rate and
/// acceleration, and the link torque that moves the link with it (eq. 4
/// with gravity and the thigh's rotation, τ_i = 0).
pub fn gait_at(s: &Subject, x: f64) -> ([f64; 3], f64) {
    let r = &s.robot;
    let class = s.gait_demand.speed_class;
    let period = s.gait_demand.stride_s as f64;
    let thigh_length = Segments::winter(s.wearer.mass_kg as f64, s.wearer.height_m as f64).thigh_length_m;
    let knee = class.knee().at(x, period);
    // Thigh angle from the downward vertical, positive backward: −hip flexion.
    let hip = class.hip().at(x, period);
    let thigh = [-hip[0], -hip[1], -hip[2]];
    (knee, r.j_r * knee[2] + r.b_r * knee[1] - hanging_torque(r.m_r, r.d_r, r.j_r, thigh_length, thigh, knee[0]))
}

/// The motor's torque, current and voltage `(τ_m, I, V)` for the wheel at
/// `ω_w`, accelerating at `α_w`, with the spring at `τ_r`: the gear passes
/// `τ_r / η_f` when the motor drives the load and `τ_r η_b` when the load
/// drives it, `τ_m = (J_w α_w + τ_gear) / N_r + k_t I_0 sgn ω_m`,
/// `I = τ_m / k_t`, `V = R I + k_t ω_m`.
pub fn motor(s: &Subject, omega_w: f64, alpha_w: f64, tau_r: f64) -> (f64, f64, f64) {
    let (r, a) = (&s.robot, &s.actuator);
    let (kt, res) = (a.torque_constant_nm_a as f64, a.terminal_resistance_ohm as f64);
    let friction = kt * a.no_load_current_a as f64;
    let gear = if tau_r * omega_w >= 0.0 { tau_r / a.gear_efficiency_forward as f64 } else { tau_r * a.gear_efficiency_backward as f64 };
    let omega_m = r.n_r * omega_w;
    let tau_m = (r.j_w * alpha_w + gear) / r.n_r + friction * omega_m.signum();
    let current = tau_m / kt;
    (tau_m, current, res * current + kt * omega_m)
}

/// The inverse dynamics of one stride: per point (τ_r, ω_w, ω_m, τ_m, I, V, P_mech).
fn stride(s: &Subject) -> Vec<[f64; 7]> {
    let r = &s.robot;
    let period = s.gait_demand.stride_s as f64;
    let dt = period / POINTS as f64;
    let gait: Vec<([f64; 3], f64)> = (0..POINTS).map(|k| gait_at(s, k as f64 / POINTS as f64)).collect();
    let at = |k: isize| gait[k.rem_euclid(POINTS as isize) as usize].1;
    (0..POINTS)
        .map(|k| {
            let i = k as isize;
            let dtau = (at(i + 1) - at(i - 1)) / (2.0 * dt);
            let ddtau = (at(i + 1) - 2.0 * at(i) + at(i - 1)) / (dt * dt);
            let [_, dphi, ddphi] = gait[k].0;
            let omega_w = dphi + dtau / r.k_s;
            let alpha_w = ddphi + ddtau / r.k_s;
            let tau = at(i);
            let (tau_m, current, voltage) = motor(s, omega_w, alpha_w, tau);
            [tau, omega_w, r.n_r * omega_w, tau_m, current, voltage, tau * dphi]
        })
        .collect()
}

/// Check subject `s` against its actuator.
pub fn check(s: &Subject) -> Feasibility {
    let points = stride(s);
    let peak = |j: usize| points.iter().map(|p| p[j].abs()).fold(0.0, f64::max);
    let rms = |j: usize| (points.iter().map(|p| p[j] * p[j]).sum::<f64>() / points.len() as f64).sqrt();
    let power: Vec<f64> = points.iter().map(|p| p[4] * p[5]).collect();
    let required = Required {
        link_torque_peak_nm: peak(0),
        link_torque_rms_nm: rms(0),
        spring_deflection_peak_rad: peak(0) / s.robot.k_s,
        wheel_speed_peak_rad_s: peak(1),
        motor_speed_peak_rad_s: peak(2),
        motor_torque_peak_nm: peak(3),
        motor_current_peak_a: peak(4),
        motor_current_rms_a: rms(4),
        motor_voltage_peak_v: peak(5),
        electrical_power_peak_w: power.iter().copied().fold(0.0, f64::max),
        electrical_power_mean_w: power.iter().sum::<f64>() / power.len() as f64,
        mechanical_power_peak_w: peak(6),
    };
    let a = &s.actuator;
    let ratings = a.ratings(s.robot.n_r as f32, s.robot.j_w as f32);
    let available = Available {
        link_torque_peak_nm: ratings.peak_link_torque_nm as f64,
        motor_speed_peak_rad_s: a.motor_max_speed_rad_s as f64,
        motor_torque_peak_nm: ratings.peak_motor_torque_nm as f64,
        motor_current_peak_a: ratings.peak_current_a as f64,
        motor_current_rms_a: ratings.continuous_current_a as f64,
        motor_voltage_peak_v: ratings.voltage_v as f64,
        electrical_power_peak_w: (ratings.voltage_v * ratings.peak_current_a) as f64,
    };
    let mut shortfalls = Vec::new();
    for (quantity, required, available, unit) in [
        ("motor voltage (back-EMF and R·I at the drive's output)", required.motor_voltage_peak_v, available.motor_voltage_peak_v, "V"),
        ("motor speed (permissible)", required.motor_speed_peak_rad_s, available.motor_speed_peak_rad_s, "rad/s"),
        ("motor current, peak", required.motor_current_peak_a, available.motor_current_peak_a, "A"),
        ("motor current, RMS over the stride (continuous rating)", required.motor_current_rms_a, available.motor_current_rms_a, "A"),
    ] {
        if !(required <= available) {
            shortfalls.push(Shortfall { quantity, required, available, unit });
        }
    }
    Feasibility {
        feasible: shortfalls.is_empty(),
        simulation_only: a.simulation_only,
        speed_class: s.gait_demand.speed_class.name(),
        stride_s: s.gait_demand.stride_s as f64,
        motor: a.motor.to_string(),
        drive: a.drive.to_string(),
        required,
        available,
        shortfalls,
    }
}

impl Feasibility {
    /// One line per shortfall: the quantity, required against available.
    pub fn explain(&self) -> String {
        self.shortfalls
            .iter()
            .map(|f| format!("{}: {:.1} {} required, {:.1} {} available", f.quantity, f.required, f.unit, f.available, f.unit))
            .collect::<Vec<_>>()
            .join("; ")
    }

    /// The table the reports print.
    pub fn table(&self) -> String {
        let r = &self.required;
        let a = &self.available;
        let mut out = format!(
            "feasibility: {} gait, stride {:.2} s, on {} with {}: {}\n",
            self.speed_class,
            self.stride_s,
            self.motor,
            self.drive,
            match (self.feasible, self.simulation_only) {
                (true, _) => "feasible",
                (false, true) => "NOT feasible (the file is for simulation only)",
                (false, false) => "NOT feasible",
            }
        );
        let row = |name: &str, req: f64, avail: Option<f64>, unit: &str| {
            let avail = avail.map_or("—".to_string(), |v| format!("{v:.1}"));
            let flag = if self.shortfalls.iter().any(|f| f.required == req) { "  ✗" } else { "" };
            format!("  {name:34} {req:>10.1} {avail:>10} {unit}{flag}\n")
        };
        out.push_str(&format!("  {:34} {:>10} {:>10}\n", "", "required", "available"));
        out.push_str(&row("link torque, peak", r.link_torque_peak_nm, Some(a.link_torque_peak_nm), "Nm"));
        out.push_str(&row("link torque, RMS", r.link_torque_rms_nm, None, "Nm"));
        out.push_str(&row("SEA deflection, peak", r.spring_deflection_peak_rad, None, "rad"));
        out.push_str(&row("wheel speed, peak", r.wheel_speed_peak_rad_s, None, "rad/s"));
        out.push_str(&row("motor speed, peak", r.motor_speed_peak_rad_s, Some(a.motor_speed_peak_rad_s), "rad/s"));
        out.push_str(&row("motor torque, peak", r.motor_torque_peak_nm, Some(a.motor_torque_peak_nm), "Nm"));
        out.push_str(&row("motor current, peak", r.motor_current_peak_a, Some(a.motor_current_peak_a), "A"));
        out.push_str(&row("motor current, RMS", r.motor_current_rms_a, Some(a.motor_current_rms_a), "A"));
        out.push_str(&row("motor voltage, peak", r.motor_voltage_peak_v, Some(a.motor_voltage_peak_v), "V"));
        out.push_str(&row("electrical power, peak", r.electrical_power_peak_w, Some(a.electrical_power_peak_w), "W"));
        out.push_str(&row("electrical power, mean", r.electrical_power_mean_w, None, "W"));
        out.push_str(&row("mechanical power at the link, peak", r.mechanical_power_peak_w, None, "W"));
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_wheel_follows_the_knee_and_the_springs_deflection_rate() {
        // ω_w = φ̇ + τ̇_r / K_s (eq. 3 differentiated): on the physical
        // subject's own spring (K_s = 105 Nm/rad) the deflection rate is a
        // large part of the wheel speed. The oracle differentiates the
        // declared gait's link torque (`gait_at`) by its own central
        // difference, at a step 40× finer than the check's, on 20 000 points.
        let path = std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../gains/paper-physical.toml"));
        let s = Subject::load(path).unwrap();
        let f = check(&s);
        let period = s.gait_demand.stride_s as f64;
        let h = 1.0 / (40.0 * POINTS as f64);
        let torque = |x: f64| gait_at(&s, x.rem_euclid(1.0)).1;
        let (mut wheel, mut deflection_rate) = (0.0f64, 0.0f64);
        for k in 0..20_000 {
            let x = k as f64 / 20_000.0;
            let rate = (torque(x + h) - torque(x - h)) / (2.0 * h * period) / s.robot.k_s;
            wheel = wheel.max((gait_at(&s, x).0[1] + rate).abs());
            deflection_rate = deflection_rate.max(rate.abs());
        }
        // The spring's part matters here (else this would test the knee alone).
        assert!(deflection_rate > 0.2 * wheel, "deflection rate {deflection_rate} vs wheel {wheel}");
        let r = f.required;
        assert!((r.wheel_speed_peak_rad_s / wheel - 1.0).abs() < 0.005, "{} vs {wheel}", r.wheel_speed_peak_rad_s);
        let motor = s.robot.n_r * wheel;
        assert!((r.motor_speed_peak_rad_s / motor - 1.0).abs() < 0.005, "{} vs {motor}", r.motor_speed_peak_rad_s);
    }

    #[test]
    fn the_motor_torque_includes_the_wheels_inertia_at_the_spring_corrected_acceleration() {
        // α_w = φ̈ + τ̈_r / K_s (eq. 3 differentiated twice), and the motor
        // carries τ_m = (J_w α_w + τ_gear) / N_r + k_t I_0 sgn ω_m. The oracle
        // takes τ̈_r by its own second difference at a step 40× finer than the
        // check's, on 20 000 points, and writes the gear and friction terms
        // out here rather than calling `motor`. It returns the peak motor
        // torque and the RMS current, with the spring's part of α_w scaled by
        // `spring` (1 is the model; 0 is the knee's acceleration alone).
        let path = std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../gains/paper-physical.toml"));
        let s = Subject::load(path).unwrap();
        let (r, a) = (&s.robot, &s.actuator);
        let period = s.gait_demand.stride_s as f64;
        let h = 1.0 / (40.0 * POINTS as f64);
        let torque = |x: f64| gait_at(&s, x.rem_euclid(1.0)).1;
        let (kt, friction) = (a.torque_constant_nm_a as f64, a.torque_constant_nm_a as f64 * a.no_load_current_a as f64);
        let oracle = |spring: f64| {
            let (mut peak, mut square) = (0.0f64, 0.0);
            for k in 0..20_000 {
                let x = k as f64 / 20_000.0;
                let ([_, dphi, ddphi], tau) = gait_at(&s, x);
                let step = h * period;
                let dtau = (torque(x + h) - torque(x - h)) / (2.0 * step);
                let ddtau = (torque(x + h) - 2.0 * tau + torque(x - h)) / (step * step);
                let omega_w = dphi + dtau / r.k_s;
                let alpha_w = ddphi + spring * ddtau / r.k_s;
                let gear =
                    if tau * omega_w >= 0.0 { tau / a.gear_efficiency_forward as f64 } else { tau * a.gear_efficiency_backward as f64 };
                let tau_m = (r.j_w * alpha_w + gear) / r.n_r + friction * omega_w.signum();
                peak = peak.max(tau_m.abs());
                square += (tau_m / kt).powi(2);
            }
            (peak, (square / 20_000.0).sqrt())
        };
        let (peak, rms) = oracle(1.0);
        let (knee_only_peak, knee_only_rms) = oracle(0.0);
        // The spring's part matters here (about 20 % of the peak and 9 % of
        // the RMS on this subject), else this would test the knee alone.
        assert!(knee_only_peak / peak > 1.1 && knee_only_rms / rms > 1.05, "{peak} vs {knee_only_peak}; {rms} vs {knee_only_rms}");
        let required = check(&s).required;
        assert!((required.motor_torque_peak_nm / peak - 1.0).abs() < 0.01, "{} vs {peak}", required.motor_torque_peak_nm);
        assert!((required.motor_current_peak_a / (peak / kt) - 1.0).abs() < 0.01, "{} vs {}", required.motor_current_peak_a, peak / kt);
        assert!((required.motor_current_rms_a / rms - 1.0).abs() < 0.01, "{} vs {rms}", required.motor_current_rms_a);
    }
}

//! The actuator as built: motor, drive, gear, force/torque sensor. A
//! runtime section: the subject file states the datasheet values, the
//! artifact carries them, and the limits the runtime enforces may not
//! exceed what they allow (unless the file is marked for simulation only,
//! which the controller then refuses to run).
//!
//! Where each inertia and damping sits: `robot.j_w` is the motor side
//! (rotor, worm, coupling) reflected to the wheel through `robot.n_r²`, in
//! front of the spring; `robot.j_r` and `robot.b_r` are the link's own,
//! behind it; the gear's losses sit between the motor and the spring
//! ([`Actuator::gear_efficiency_forward`], `_backward`); the motor's own
//! friction is its no-load current times its torque constant, at the
//! motor shaft.

use super::rules::{require, Check};
use super::settings::Limits;
use crate::bound;
use serde::{Deserialize, Serialize};

/// Motor, drive, gear and F/T sensor of one knee (datasheet values).
#[derive(Default, Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct Actuator {
    /// The motor, by maker, type and order number.
    #[cfg_attr(feature = "schema", schemars(with = "String"))]
    pub motor: heapless::String<64>,
    /// Torque constant k_t [Nm/A] (= speed constant⁻¹ in V s/rad).
    pub torque_constant_nm_a: f32,
    /// Terminal resistance R [Ω].
    pub terminal_resistance_ohm: f32,
    /// No-load current [A]: the motor's own friction is k_t times it.
    pub no_load_current_a: f32,
    /// Largest permissible motor speed (mechanical) [rad/s].
    pub motor_max_speed_rad_s: f32,
    /// The motor's largest continuous (thermal) current [A].
    pub motor_continuous_current_a: f32,
    /// The drive, by maker, type and order number.
    #[cfg_attr(feature = "schema", schemars(with = "String"))]
    pub drive: heapless::String<64>,
    /// Supply voltage [V].
    pub supply_voltage_v: f32,
    /// Largest output voltage as a fraction of the supply (PWM duty limit).
    pub output_voltage_fraction: f32,
    /// The drive's continuous and peak output current [A].
    pub drive_continuous_current_a: f32,
    pub drive_peak_current_a: f32,
    /// Bandwidth of the drive's velocity loop (its PI, tuned on the motor
    /// and gear) [Hz]: the design model's first-order drive.
    pub velocity_loop_bandwidth_hz: f32,
    /// Ticks between sensing and the drive acting on the command computed
    /// from it (SYNC → RPDO → applied at the next SYNC: at least 1).
    pub command_delay_ticks: u8,
    /// Gear efficiency when the motor drives the load (0, 1].
    pub gear_efficiency_forward: f32,
    /// Gear efficiency when the load drives the motor; 0 or below: the gear
    /// self-locks (the motor must push to let the load move back).
    pub gear_efficiency_backward: f32,
    /// Cut-off of the F/T sensor's own low-pass filter [Hz].
    pub ft_filter_hz: f32,
    /// The file's limits or demand exceed this actuator and it says so in
    /// so many words: the compiler builds it, the simulator runs it, the
    /// controller (`exo-run`) refuses it.
    pub simulation_only: bool,
}

/// What an actuator can do, from its datasheet values.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ratings {
    /// Output voltage available to the motor [V].
    pub voltage_v: f32,
    /// Largest motor speed: the permissible speed, or the no-load speed at
    /// the available voltage, whichever is lower [rad/s].
    pub max_motor_speed_rad_s: f32,
    /// Peak and continuous current: the drive's, and the lower of drive and
    /// motor for the continuous one [A].
    pub peak_current_a: f32,
    pub continuous_current_a: f32,
    /// Peak motor torque, k_t × peak current [Nm].
    pub peak_motor_torque_nm: f32,
    /// Peak torque at the link behind the gear, forward efficiency [Nm].
    pub peak_link_torque_nm: f32,
    /// Largest motor acceleration the peak torque gives the motor-side
    /// inertia `j_w / n_r²` [rad/s²]: a slew limit beyond it asks the drive
    /// for more than its current can give.
    pub max_motor_acceleration_rad_s2: f32,
}

impl Actuator {
    /// The gear cannot be driven back by the load.
    pub fn self_locking(&self) -> bool {
        self.gear_efficiency_backward <= 0.0
    }

    /// Ratings with the robot's reduction `n_r` and motor-side inertia `j_w`
    /// (reflected to the wheel) [kg m²].
    pub fn ratings(&self, n_r: f32, j_w: f32) -> Ratings {
        let voltage_v = self.supply_voltage_v * self.output_voltage_fraction;
        let no_load = voltage_v / self.torque_constant_nm_a;
        let peak_current_a = self.drive_peak_current_a;
        let peak_motor_torque_nm = self.torque_constant_nm_a * peak_current_a;
        Ratings {
            voltage_v,
            max_motor_speed_rad_s: no_load.min(self.motor_max_speed_rad_s),
            peak_current_a,
            continuous_current_a: self.drive_continuous_current_a.min(self.motor_continuous_current_a),
            peak_motor_torque_nm,
            peak_link_torque_nm: peak_motor_torque_nm * n_r * self.gear_efficiency_forward,
            max_motor_acceleration_rad_s2: peak_motor_torque_nm / (j_w / (n_r * n_r)),
        }
    }

    /// The section's own rules.
    pub fn validate(&self) -> Check {
        require("actuator.motor", !self.motor.is_empty(), "must name the motor (maker, type, order number)")?;
        require("actuator.drive", !self.drive.is_empty(), "must name the drive (maker, type, order number)")?;
        bound!(0.001, 10.0, "Nm/A").check("actuator.torque_constant_nm_a", self.torque_constant_nm_a as f64)?;
        bound!(0.001, 100.0, "Ω").check("actuator.terminal_resistance_ohm", self.terminal_resistance_ohm as f64)?;
        bound!(0.0, 10.0, "A").check("actuator.no_load_current_a", self.no_load_current_a as f64)?;
        bound!(1.0, 10000.0, "rad/s").check("actuator.motor_max_speed_rad_s", self.motor_max_speed_rad_s as f64)?;
        bound!(0.01, 500.0, "A").check("actuator.motor_continuous_current_a", self.motor_continuous_current_a as f64)?;
        bound!(1.0, 1000.0, "V").check("actuator.supply_voltage_v", self.supply_voltage_v as f64)?;
        bound!(0.1, 1.0, "(a fraction of the supply)").check("actuator.output_voltage_fraction", self.output_voltage_fraction as f64)?;
        bound!(0.01, 500.0, "A").check("actuator.drive_continuous_current_a", self.drive_continuous_current_a as f64)?;
        bound!(0.01, 1000.0, "A").check("actuator.drive_peak_current_a", self.drive_peak_current_a as f64)?;
        require(
            "actuator.drive_peak_current_a",
            self.drive_peak_current_a >= self.drive_continuous_current_a,
            "must be at least actuator.drive_continuous_current_a",
        )?;
        bound!(1.0, 2000.0, "Hz", "a drive's velocity loop")
            .check("actuator.velocity_loop_bandwidth_hz", self.velocity_loop_bandwidth_hz as f64)?;
        require(
            "actuator.command_delay_ticks",
            (1..=MAX_DELAY_TICKS).contains(&self.command_delay_ticks),
            "must be 1 to 3: a command reaches the drive at the next SYNC at the earliest",
        )?;
        bound!(0.01, 1.0, "(an efficiency)").check("actuator.gear_efficiency_forward", self.gear_efficiency_forward as f64)?;
        bound!(-1.0, 1.0, "(an efficiency; 0 or below: self-locking)")
            .check("actuator.gear_efficiency_backward", self.gear_efficiency_backward as f64)?;
        require(
            "actuator.gear_efficiency_backward",
            self.gear_efficiency_backward <= self.gear_efficiency_forward,
            "cannot exceed actuator.gear_efficiency_forward",
        )?;
        bound!(1.0, 10000.0, "Hz").check("actuator.ft_filter_hz", self.ft_filter_hz as f64)
    }
}

/// Most ticks of command delay an artifact can be designed for.
pub const MAX_DELAY_TICKS: u8 = 3;

/// The runtime's limits against the actuator: unless the file is for
/// simulation only, the motor velocity limit is within the motor's speed
/// and the slew limit within what the peak current can accelerate.
pub fn validate_limits(limits: &Limits, actuator: &Actuator, n_r: f32, j_w: f32) -> Check {
    if actuator.simulation_only {
        return Ok(());
    }
    let r = actuator.ratings(n_r, j_w);
    require(
        "limits.max_motor_velocity_rad_s",
        limits.max_motor_velocity_rad_s <= r.max_motor_speed_rad_s,
        "exceeds the actuator's largest motor speed (the permissible speed, or the no-load speed at the drive's output voltage); raise it only with actuator.simulation_only = true",
    )?;
    require(
        "limits.max_motor_slew_rad_s2",
        limits.max_motor_slew_rad_s2 <= r.max_motor_acceleration_rad_s2,
        "exceeds what the drive's peak current can accelerate the motor side (k_t × peak current / (j_w / n_r²)); raise it only with actuator.simulation_only = true",
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The paper's actuator: an RE 40 24 V (k_t 30.2 mNm/A, R 0.317 Ω) on an
    /// EPOS 24/5 (24 V, 90 % output, 5 A continuous, 10 A peak), 150:1.
    fn re40() -> Actuator {
        Actuator {
            motor: heapless::String::try_from("RE 40").unwrap(),
            torque_constant_nm_a: 0.0302,
            terminal_resistance_ohm: 0.317,
            no_load_current_a: 0.137,
            motor_max_speed_rad_s: 1256.6,
            motor_continuous_current_a: 5.77,
            drive: heapless::String::try_from("EPOS 24/5").unwrap(),
            supply_voltage_v: 24.0,
            output_voltage_fraction: 0.9,
            drive_continuous_current_a: 5.0,
            drive_peak_current_a: 10.0,
            velocity_loop_bandwidth_hz: 50.0,
            command_delay_ticks: 1,
            gear_efficiency_forward: 0.54,
            gear_efficiency_backward: 0.15,
            ft_filter_hz: 100.0,
            simulation_only: false,
        }
    }

    #[test]
    fn the_ratings_follow_from_the_data_sheet_by_hand() {
        let r = re40().ratings(150.0, 0.47);
        // 0.9 × 24 V = 21.6 V; no-load speed 21.6 / 0.0302 = 715.2 rad/s (below 1256.6).
        assert!((r.voltage_v - 21.6).abs() < 1e-4 && (r.max_motor_speed_rad_s - 715.23).abs() < 0.05, "{r:?}");
        // Peak torque 0.302 Nm; at the link 0.302 × 150 × 0.54 = 24.46 Nm.
        assert!((r.peak_motor_torque_nm - 0.302).abs() < 1e-6 && (r.peak_link_torque_nm - 24.462).abs() < 1e-3, "{r:?}");
        // Continuous: the lower of drive (5 A) and motor (5.77 A).
        assert_eq!(r.continuous_current_a, 5.0);
        // 0.302 Nm on 0.47 / 150² kg m²: 0.302 × 22 500 / 0.47 = 14 457 rad/s².
        assert!((r.max_motor_acceleration_rad_s2 - 14457.4).abs() < 1.0, "{r:?}");
        // A slow motor: the permissible speed binds instead.
        let slow = Actuator { motor_max_speed_rad_s: 500.0, ..re40() };
        assert_eq!(slow.ratings(150.0, 0.47).max_motor_speed_rad_s, 500.0);
    }

    #[test]
    fn self_locking_is_a_back_driven_efficiency_of_zero_or_below() {
        assert!(!re40().self_locking());
        assert!(Actuator { gear_efficiency_backward: 0.0, ..re40() }.self_locking());
        assert!(Actuator { gear_efficiency_backward: -0.3, ..re40() }.self_locking());
    }

    #[test]
    fn limits_beyond_the_actuator_are_refused_unless_for_simulation() {
        let mut l = crate::core::paper().limits;
        l.max_motor_velocity_rad_s = 700.0;
        l.max_motor_slew_rad_s2 = 14000.0;
        assert!(validate_limits(&l, &re40(), 150.0, 0.47).is_ok());
        let too_fast = Limits { max_motor_velocity_rad_s: 716.0, ..l };
        assert_eq!(validate_limits(&too_fast, &re40(), 150.0, 0.47).unwrap_err().field, "limits.max_motor_velocity_rad_s");
        let too_steep = Limits { max_motor_slew_rad_s2: 14500.0, ..l };
        assert_eq!(validate_limits(&too_steep, &re40(), 150.0, 0.47).unwrap_err().field, "limits.max_motor_slew_rad_s2");
        assert!(validate_limits(&too_fast, &Actuator { simulation_only: true, ..re40() }, 150.0, 0.47).is_ok());
        assert!(re40().validate().is_ok());
        assert_eq!(Actuator { command_delay_ticks: 0, ..re40() }.validate().unwrap_err().field, "actuator.command_delay_ticks");
    }
}

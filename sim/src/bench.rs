//! The robot on the bench, no person attached: the procedure whose
//! recording `exo-lab identify` fits the robot and drive to. Two stages,
//! each driven by the motor's velocity command only (the drive as it is: a
//! PI velocity loop with its current and voltage limits, the gear's losses,
//! the command's delay; the sensors with their noise and quantisation):
//!
//! 1. **blocked**: the cuff bolted to the bench through the F/T sensor (a
//!    stiff fixture). Velocity ramps wind the spring to ±half of
//!    `limits.max_tau_r_nm` and back: the F/T reads the spring's torque
//!    against its deflection (wheel angle less link angle), so K_s.
//! 2. **free**: nothing attached. A logarithmic chirp of the wheel angle
//!    (0.3–4 Hz) swings the link through the spring, then velocity steps:
//!    the link's inertia, damping, friction and weight against the spring's
//!    torque; the wheel's inertia against the motor's current; the velocity
//!    loop's bandwidth and the command's delay from command to measured
//!    motor velocity.

use crate::plant::{Drive, Input, Physics, State};
use crate::rng::Rng;
use crate::sensors::SensorConfig;
use crate::world::{DriveModel, Subject};

/// The fixture's stiffness and damping between the link and the bench
/// [Nm/rad, Nm s/rad] (an F/T cell on a rigid frame: its torsional stiffness
/// is of the order of 10⁴ Nm/rad; the link then moves by < 0.01 rad at 20 Nm).
pub const FIXTURE: (f64, f64) = (5000.0, 20.0);
/// The motor current's noise and resolution [A] (a drive's current actual value, mA).
pub const CURRENT_NOISE_A: f64 = 0.01;
const CURRENT_RESOLUTION_A: f64 = 0.001;

/// Which stage a sample belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    Blocked,
    Free,
}

impl Stage {
    pub fn name(self) -> &'static str {
        match self {
            Stage::Blocked => "blocked",
            Stage::Free => "free",
        }
    }
}

/// One tick of the bench recording, as the sensors and the drive report it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BenchSample {
    pub t_s: f64,
    pub stage: Stage,
    /// The velocity command sent this tick [rad/s at the motor].
    pub command_rad_s: f64,
    /// The drive's measured motor velocity [rad/s] and position [rad], at the motor.
    pub motor_velocity_rad_s: f64,
    pub motor_angle_rad: f64,
    /// The drive's motor current averaged over the tick [A].
    pub motor_current_a: f64,
    /// The link encoder's angle [rad] and velocity [rad/s].
    pub link_angle_rad: f64,
    pub link_velocity_rad_s: f64,
    /// The F/T sensor's torque about the knee [Nm].
    pub ft_nm: f64,
}

/// The true robot and drive the recording was made on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Truth {
    pub j_r: f64,
    pub b_r: f64,
    pub k_s: f64,
    pub j_w: f64,
    pub n_r: f64,
    /// Link mass × centre of mass distance [kg m].
    pub m_r_d_r: f64,
    pub loop_bandwidth_hz: f64,
    pub delay_ticks: usize,
}

/// The command profile of the procedure for a robot with these limits.
struct Profile {
    /// Motor velocity of the blocked stage's ramps [rad/s] and their duration [s].
    ramp_rad_s: f64,
    ramp_s: f64,
    /// The free stage's wheel-angle amplitude [rad] and command cap [rad/s].
    chirp_rad: f64,
    cap_rad_s: f64,
}

/// The blocked stage: a cycle of ramps at full speed (4.1 s), one at half speed (7.3 s).
const FIRST_CYCLE_S: f64 = 4.5;
const BLOCKED_S: f64 = 12.0;
const CHIRP_S: f64 = 24.0;
const STEPS_S: f64 = 4.0;
const CHIRP_HZ: (f64, f64) = (0.3, 4.0);

impl Profile {
    fn new(s: &Subject, max_tau_r_nm: f64, max_motor_velocity_rad_s: f64) -> Self {
        let p = &s.plant;
        // Wind the spring to half the SEA limit in about 0.8 s.
        let travel = 0.5 * max_tau_r_nm / p.k_s * p.n_r;
        let ramp_s = 0.8;
        let cap_rad_s = 0.6 * max_motor_velocity_rad_s;
        Self { ramp_rad_s: (travel / ramp_s).min(cap_rad_s), ramp_s, chirp_rad: 0.02, cap_rad_s }
    }

    /// The command at time t [rad/s at the motor], and the stage.
    fn command(&self, t: f64, n_r: f64) -> (f64, Stage) {
        if t < BLOCKED_S {
            // rest, +, rest, −, −, rest, +, rest; then the same at half speed.
            let (k, tc) = if t < FIRST_CYCLE_S { (0, t) } else { (1, t - FIRST_CYCLE_S) };
            let v = if k == 0 { self.ramp_rad_s } else { 0.5 * self.ramp_rad_s };
            let r = if k == 0 { self.ramp_s } else { 2.0 * self.ramp_s };
            let c = if tc < 0.3 {
                0.0
            } else if tc < 0.3 + r {
                v
            } else if tc < 0.6 + r {
                0.0
            } else if tc < 0.6 + 3.0 * r {
                -v
            } else if tc < 0.9 + 3.0 * r {
                0.0
            } else if tc < 0.9 + 4.0 * r {
                v
            } else {
                0.0
            };
            return (c, Stage::Blocked);
        }
        let t = t - BLOCKED_S;
        if t < CHIRP_S {
            // θ(t) = A sin(2π ∫ f), f from f0 to f1 logarithmically; ω = N_r θ̇.
            let (f0, f1) = CHIRP_HZ;
            let k = (f1 / f0).ln() / CHIRP_S;
            let f = f0 * (k * t).exp();
            let phase = 2.0 * std::f64::consts::PI * f0 * ((k * t).exp() - 1.0) / k;
            let ramp = (t / 1.0).min(1.0).min((CHIRP_S - t) / 1.0);
            let w = n_r * self.chirp_rad * ramp * 2.0 * std::f64::consts::PI * f * phase.cos();
            return (w.clamp(-self.cap_rad_s, self.cap_rad_s), Stage::Free);
        }
        // Velocity steps: ±, each 0.25 s, between rests.
        let ts = t - CHIRP_S;
        let v = 0.05 * self.cap_rad_s;
        let c = match (ts / 0.25) as usize % 8 {
            1 => v,
            3 => -v,
            5 => -v,
            7 => v,
            _ => 0.0,
        };
        (c, Stage::Free)
    }
}

/// The whole procedure's length [s].
pub fn duration_s() -> f64 {
    BLOCKED_S + CHIRP_S + STEPS_S
}

fn quantise(x: f64, counts: f64) -> f64 {
    if counts > 0.0 {
        let q = 2.0 * std::f64::consts::PI / counts;
        (x / q).round() * q
    } else {
        x
    }
}

/// How the procedure runs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BenchOptions {
    pub sensors: SensorConfig,
    pub ts_s: f64,
    /// Ticks from a command to the drive acting on it.
    pub delay_ticks: usize,
    /// The limits that bound the excitation (the artifact's).
    pub max_tau_r_nm: f64,
    pub max_motor_velocity_rad_s: f64,
    pub seed: u64,
    /// A mistake the identification must refuse: a leg left in the cuff
    /// during the free stage (a second body on the link).
    pub person_attached: bool,
}

/// Run the procedure on `subject`'s robot (its human's parameters are not used).
pub fn run(subject: &Subject, o: &BenchOptions) -> (Vec<BenchSample>, Truth) {
    let BenchOptions { sensors, ts_s, delay_ticks, max_tau_r_nm, max_motor_velocity_rad_s, seed, person_attached } = *o;
    let mut rng = Rng::new(seed);
    let drive: Drive = subject.drive(DriveModel::VelocityLoop);
    let profile = Profile::new(subject, max_tau_r_nm, max_motor_velocity_rad_s);
    // The human side is the bench: immovable (a huge inertia, nothing else);
    // the attachment is the fixture while blocked and nothing while free.
    let base = Physics { j_h: 1e9, k_h: 0.0, b_h: 0.0, m_h: 0.0, ..subject.plant };
    let blocked = Physics { k_a: FIXTURE.0, b_a: FIXTURE.1, ..base };
    // A leg in the cuff: a shank of Winter's inertia for 75 kg, 1.75 m (0.46 kg m²)
    // on the cuff's attachment of Table I, the knee's own stiffness and damping.
    let free = if person_attached {
        Physics { k_a: 200.0, b_a: 10.0, j_h: 0.46, k_h: 20.0, b_h: 1.0, ..base }
    } else {
        Physics { k_a: 0.0, b_a: 0.0, ..base }
    };
    let ft_offset = sensors.ft_offset * rng.normal();
    let mut s = State::default();
    // Start at rest in the link's hanging equilibrium (0 with the thigh vertical).
    let mut in_flight: std::collections::VecDeque<f64> = std::iter::repeat_n(0.0, delay_ticks).collect();
    let ticks = (duration_s() / ts_s).round() as usize;
    let mut out = Vec::with_capacity(ticks);
    for k in 0..ticks {
        let t = k as f64 * ts_s;
        let (command, stage) = profile.command(t, subject.plant.n_r);
        let p = if stage == Stage::Blocked { &blocked } else { &free };
        in_flight.push_back(command);
        let applied = in_flight.pop_front().unwrap_or(command);
        let u = Input { omega_cmd: applied, enabled: true, ..Input::default() };
        // The drive's current averaged over the tick (what a drive reports as
        // its averaged actual current, EPOS object 0x2027): the trapezoid
        // over the plant's 1 kHz sub-steps. The instant's current at the
        // tick's start would be the loop's answer to the new setpoint alone.
        let substeps = 5;
        let mut next = s;
        let mut current = 0.5 * p.motor_current(&drive, &s, &u);
        for j in 0..substeps {
            next = p.step(&drive, &next, &u, ts_s / substeps as f64, 1);
            current += if j + 1 == substeps { 0.5 } else { 1.0 } * p.motor_current(&drive, &next, &u);
        }
        let current = current / substeps as f64;
        out.push(BenchSample {
            t_s: t,
            stage,
            command_rad_s: command,
            motor_velocity_rad_s: p.n_r * s.dphi_w + sensors.motor_velocity_noise * rng.normal(),
            motor_angle_rad: quantise(p.n_r * s.phi_w, sensors.motor_counts),
            motor_current_a: ((current + CURRENT_NOISE_A * rng.normal()) / CURRENT_RESOLUTION_A).round() * CURRENT_RESOLUTION_A,
            link_angle_rad: quantise(s.phi_r, sensors.link_counts),
            link_velocity_rad_s: s.dphi_r + sensors.link_velocity_noise * rng.normal(),
            ft_nm: p.interaction_torque(&s) + ft_offset + sensors.ft_noise * rng.normal(),
        });
        s = next;
    }
    let p = &subject.plant;
    let truth = Truth {
        j_r: p.j_r,
        b_r: p.b_r,
        k_s: p.k_s,
        j_w: p.j_w,
        n_r: p.n_r,
        m_r_d_r: p.m_r * p.d_r,
        loop_bandwidth_hz: subject.loop_bandwidth_hz,
        delay_ticks,
    };
    (out, truth)
}

//! The limit check of the shipped gains (#12): what they ask of the drive
//! on the declared gait, against its limits, at every build, rather than
//! only clamps at run time.
//!
//! The inner loop of mode `a` is the reduced closed loop of the design
//! model with the shipped (f32) gains, `x⁺ = A_a x + E_a w`, driven by
//! `w = (φ̇_eq, τ_r^d)` (eq. 8): the wearer's knee velocity and the link
//! torque the loop is asked for. [`nominal`] drives it with the declared
//! gait itself — the normative knee of the declared speed class and
//! stride, and the link torque that moves the link with it
//! ([`crate::feasibility::gait_at`], a transparent robot's `τ_r^d`) — in
//! the mode of each instant's phase, from rest until the stride repeats,
//! and takes the peaks of the last stride. Exact for the design model
//! (nominal modes; the human's ranges and the outer loop's own feedback
//! are not in it): a peak over a limit is evidence that the gains saturate
//! the drive on the gait they were built for, and the build is refused
//! (unless the file is for simulation only). Where the feasibility check
//! ([`crate::feasibility`]) asks whether the actuator can follow the gait
//! at all, this asks whether it can with these gains.
//!
//! Not yet here (#12): a certificate for every gait *near* the declared
//! one (an invariant ellipsoid over bounded deviations of the gait's
//! amplitude and rate, Boyd et al., *Linear Matrix Inequalities in System
//! and Control Theory*, 1994, §6.1.3); the notes say what was tried.
//!
//! Outputs: the command; the motor speed `N_r (τ̇_r / K_s + φ̇_r)`; τ_r; the
//! wheel acceleration `ω̇_w = τ̈_r / K_s + φ̈_r`; from these the motor current
//! and voltage by the feasibility check's motor model ([`crate::feasibility::motor`]).

use crate::dense::Mat;
use crate::design::Synthesis;
use crate::model::{self, N};
use serde::Serialize;

/// Strides simulated from rest; the last one gives the peaks (the loop's
/// slowest pole, the integral error's, settles in well under one stride:
/// a test holds the last two strides equal).
pub const STRIDES: usize = 4;
/// The quantities the certificate bounds, in [`Envelope::rows`] order.
const QUANTITIES: [(&str, &str, &str); 5] = [
    ("command (motor velocity)", "rad/s", "limits.max_motor_velocity_rad_s, the runtime's clamp"),
    ("motor speed", "rad/s", "actuator.motor_max_speed_rad_s"),
    ("link torque τ_r", "Nm", "the peak current through the gear"),
    ("motor current", "A", "actuator.drive_peak_current_a"),
    ("motor voltage", "V", "actuator supply × output fraction"),
];

/// One quantity: its peak on the declared gait and its limit.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Row {
    pub quantity: &'static str,
    pub unit: &'static str,
    /// Peak over a stride of the declared gait (design model, shipped gains).
    pub gait_peak: f64,
    pub limit: f64,
    /// Where the limit comes from.
    pub source: &'static str,
}

/// The limit check: one row per quantity.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Envelope {
    pub rows: Vec<Row>,
}

impl Envelope {
    /// The rows whose gait peak is over the limit.
    pub fn exceeded(&self) -> Vec<&Row> {
        self.rows.iter().filter(|r| !(r.gait_peak <= r.limit)).collect()
    }

    /// The table the compiler prints.
    pub fn table(&self) -> String {
        let mut out = format!("limit check: the declared gait on the design model with the shipped gains, stride {STRIDES} from rest\n");
        out.push_str(&format!("  {:26} {:>10} {:>9} {:>7}\n", "", "gait peak", "limit", "margin"));
        for r in &self.rows {
            let flag = if r.gait_peak <= r.limit { "" } else { "  ✗" };
            out.push_str(&format!(
                "  {:26} {:>10.1} {:>9.1} {:>6.0}% {} ({}){flag}\n",
                r.quantity,
                r.gait_peak,
                r.limit,
                100.0 * (1.0 - r.gait_peak / r.limit),
                r.unit,
                r.source
            ));
        }
        out
    }

    /// One line per row over its limit, for a refusal.
    pub fn explain(&self) -> String {
        self.exceeded()
            .iter()
            .map(|r| {
                format!(
                    "{} reaches {:.1} {} against its limit {:.1} ({}, {:.0} % over)",
                    r.quantity,
                    r.gait_peak,
                    r.unit,
                    r.limit,
                    r.source,
                    100.0 * (r.gait_peak / r.limit - 1.0)
                )
            })
            .collect::<Vec<_>>()
            .join("; ")
    }
}

/// The linear outputs (command, motor speed, τ_r, wheel acceleration) of
/// mode `a` as rows over the kept states, and their weights on `w`.
struct Outputs {
    c: Mat,
    d: Mat,
}

/// Row `row` of the continuous model (`τ̈_r` = 0, `φ̈_r` = 3) over the full
/// discrete state: the plant receives the delayed command when the delay is
/// modelled, `K_a x` otherwise. With its weight on φ̇_eq.
fn continuous_row(syn: &Synthesis, a: usize, k: &Mat, row: usize) -> (Vec<f64>, f64) {
    let p = &syn.analysis.phys[a];
    let c = model::continuous(p, syn.subject.model.variant);
    let mut r = vec![0.0; p.states()];
    for j in 0..model::NC {
        r[j] = c.f[(row, j)];
    }
    let gain = c.b[(row, 0)];
    match p.delay {
        Some(d) => {
            r[N + d.ticks - 1] += gain * (1.0 - d.fraction);
            r[N + d.ticks] += gain * d.fraction;
        }
        None => {
            for (i, &j) in syn.analysis.split.kept.iter().enumerate() {
                r[j] += gain * k[(0, i)];
            }
        }
    }
    (r, c.g[(row, 0)])
}

fn outputs(syn: &Synthesis, a: usize, k: &Mat) -> Outputs {
    let r = &syn.subject.robot;
    let split = &syn.analysis.split;
    let full = syn.analysis.phys[a].states();
    let mut rows = vec![vec![0.0; full]; 4];
    rows[1][0] = r.n_r / r.k_s;
    rows[1][3] = r.n_r;
    rows[2][1] = 1.0;
    let (row0, g0) = continuous_row(syn, a, k, 0);
    let (row3, g3) = continuous_row(syn, a, k, 3);
    rows[3] = row0.iter().zip(&row3).map(|(x0, x3)| x0 / r.k_s + x3).collect();
    // A free integrator's column is a unit vector in every mode
    // (`structure::free_integrators`): no other state's derivative weighs it,
    // so these rows (derivatives and velocities) leave nothing out.
    let mut c = Mat::from_fn(4, split.kept.len(), |i, j| rows[i][split.kept[j]]);
    for j in 0..split.kept.len() {
        c[(0, j)] = k[(0, j)];
    }
    let mut d = Mat::zeros(4, 2);
    d[(3, 0)] = g0 / r.k_s + g3;
    Outputs { c, d }
}

/// `E_a` of mode `a`: the weights of `(φ̇_eq, τ_r^d)` on the kept states.
fn disturbance_matrix(syn: &Synthesis, a: usize) -> Mat {
    let disc = &syn.analysis.discrete[a];
    let kept = &syn.analysis.split.kept;
    Mat::from_fn(kept.len(), 2, |i, j| if j == 0 { disc.g[(kept[i], 0)] } else { disc.b_d[(kept[i], 0)] })
}

/// The limits, in [`QUANTITIES`] order.
fn limits(syn: &Synthesis) -> [f64; 5] {
    let s = syn.subject;
    let ratings = s.actuator.ratings(s.robot.n_r as f32, s.robot.j_w as f32);
    [
        s.limits.max_motor_velocity_rad_s as f64,
        s.actuator.motor_max_speed_rad_s as f64,
        ratings.peak_link_torque_nm as f64,
        ratings.peak_current_a as f64,
        ratings.voltage_v as f64,
    ]
}

/// The loop on the declared gait (reduced closed loops `closed` with
/// reduced gains `k`, both of the shipped f32 gains): [`STRIDES`] from rest.
pub fn nominal(syn: &Synthesis, closed: &[Mat], k: &[Mat]) -> Envelope {
    nominal_over(syn, closed, k, STRIDES)
}

/// [`nominal`] with the peaks taken on stride `strides` from rest.
pub fn nominal_over(syn: &Synthesis, closed: &[Mat], k: &[Mat], strides: usize) -> Envelope {
    let s = syn.subject;
    let ts = s.model.ts_s;
    let period = s.gait_demand.stride_s as f64;
    let events = s.gait_demand.speed_class.events();
    let phase_modes = s.phase_modes().unwrap_or_default();
    let e: Vec<Mat> = (0..closed.len()).map(|a| disturbance_matrix(syn, a)).collect();
    let outs: Vec<Outputs> = (0..closed.len()).map(|a| outputs(syn, a, &k[a])).collect();
    let ticks_per_stride = (period / ts).round() as usize;
    let mut x = Mat::zeros(closed[0].rows(), 1);
    let mut peaks = [0.0f64; 5];
    for tick in 0..strides * ticks_per_stride {
        let phase = (tick as f64 * ts) / period;
        let a = phase_modes[events.phase(phase)] as usize;
        let (knee, tau) = crate::feasibility::gait_at(s, phase - phase.floor());
        let w = Mat::from_fn(2, 1, |i, _| if i == 0 { knee[1] } else { tau });
        if tick >= (strides - 1) * ticks_per_stride {
            let y = &outs[a].c.matmul(&x) + &outs[a].d.matmul(&w);
            let (_, current, voltage) = crate::feasibility::motor(s, y[(1, 0)] / s.robot.n_r, y[(3, 0)], y[(2, 0)]);
            for (p, v) in peaks.iter_mut().zip([y[(0, 0)], y[(1, 0)], y[(2, 0)], current, voltage]) {
                *p = p.max(v.abs());
            }
        }
        x = &closed[a].matmul(&x) + &e[a].matmul(&w);
    }
    let limits = limits(syn);
    let rows = QUANTITIES
        .iter()
        .zip(peaks.iter().zip(limits))
        .map(|(&(quantity, unit, source), (&gait_peak, limit))| Row { quantity, unit, gait_peak, limit, source })
        .collect();
    Envelope { rows }
}

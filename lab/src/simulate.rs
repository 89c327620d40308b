//! `exo-lab simulate`: the paper's two experiments (Sec. IV) on the
//! simulated world of exo-sim, for the Markovian controller, the PID
//! baseline, two ablations and the motor switched off, per phase as in
//! Table II, over one or many simulated subjects.

use crate::table::Table;
use exo_runtime::core::control::ControllerKind;
use exo_runtime::core::settings::Method;
use exo_runtime::CheckedGains;
use exo_sim::experiment::{self, Actuation, Stop};
use exo_sim::metrics::Metrics;
use exo_sim::setup::{Experiment, Setup};
use exo_synth::artifact;
use exo_synth::design;
use exo_synth::params::{Chain, MuSetting, MuWord, Subject, Uncertainty};
use rayon::prelude::*;
use serde::Serialize;

/// Table II of the paper: per phase (LR, MSt, TSt, ISW, TSW) the mean ± std
/// of Δφ [rad] and τ_i [Nm], gait at 2 km/h, one subject, one minute.
pub const PAPER_PID: [[f64; 4]; 5] = [
    [-0.29, 0.07, -0.70, 1.30],
    [-0.26, 0.12, 4.21, 0.85],
    [-0.27, 0.06, -0.83, 3.50],
    [-0.07, 0.08, -1.41, 1.3],
    [-0.3, 0.02, 0.46, 0.12],
];
pub const PAPER_MARKOVIAN: [[f64; 4]; 5] = [
    [-0.02, 0.05, -1.0, 0.90],
    [-0.16, 0.03, -0.26, 1.16],
    [-0.05, 0.15, -4.38, 1.20],
    [0.13, 0.06, 0.15, 0.75],
    [0.11, 0.01, -0.15, 0.25],
];

/// The transparency bars for the Markovian controller in the gait protocol, in the
/// default world (the actuator's command delay, ±20 % human mismatch,
/// sensor noise, 60 s). τ_i RMS over the run (over many subjects, their
/// median) [Nm]:
pub const BAR_TAU_I_RMS: f64 = 2.0;
/// In every phase: |mean τ_i| [Nm], std τ_i [Nm], |mean Δφ| [rad], and
/// τ_i RMS at most this fraction of the file's tuned PID's in that phase.
pub const BAR_TAU_I_MEAN: f64 = 1.0;
pub const BAR_TAU_I_STD: f64 = 1.5;
pub const BAR_DPHI_MEAN: f64 = 0.05;
pub const BAR_PID_RATIO: f64 = 0.7;
/// With 2 ticks of command delay: no stop, and τ_i RMS at most this many
/// times the 1-tick figure; with 3: no stop (the delay sweep of `report`).
pub const BAR_DELAY_2_RATIO: f64 = 1.5;
/// The aims beyond the bars, in every phase [Nm]: reported, not required.
pub const AIM_TAU_I_MEAN: f64 = 0.5;
pub const AIM_TAU_I_STD: f64 = 1.0;

/// One controller of the comparison.
pub struct Entry {
    pub name: &'static str,
    pub about: String,
    pub gains: CheckedGains,
    pub actuation: Actuation,
}

/// The controllers to compare. With a parameter file the two ablations are
/// synthesised from it; with an artifact only what it carries can run.
pub fn lineup(gains: &CheckedGains, subject: Option<&Subject>, notes: &mut Vec<String>) -> Vec<Entry> {
    let mut out = vec![
        Entry {
            name: "markovian",
            about: "the artifact: cascade of eq. (18) + Markovian inner loop".into(),
            gains: gains.clone(),
            actuation: Actuation::Runtime(ControllerKind::Markovian),
        },
        Entry {
            name: "pid",
            about: format!("PID on τ_i, kp {} ki {} kd {} ([baseline.pid])", gains.pid.kp, gains.pid.ki, gains.pid.kd),
            gains: gains.clone(),
            actuation: Actuation::Runtime(ControllerKind::Pid),
        },
    ];
    match admittance(gains, &ADMITTANCE) {
        Ok(e) => out.push(e),
        Err(e) => notes.push(e),
    }
    match subject {
        Some(s) => {
            for (name, about, variant) in ablations(s) {
                match design::compile(&variant).map_err(|e| e.to_string()).and_then(|d| artifact::gains(&d).map_err(|e| e.to_string())) {
                    Ok(g) => {
                        if g.modes.iter().zip(&gains.modes).all(|(a, b)| a.k == b.k) && g.modes.len() == gains.modes.len() {
                            notes.push(format!(
                                "{name}: the same gains as markovian (the file's design is already the nominal LQR), not run twice"
                            ));
                        } else {
                            out.push(Entry {
                                name,
                                about: about.into(),
                                gains: g,
                                actuation: Actuation::Runtime(ControllerKind::Markovian),
                            });
                        }
                    }
                    Err(e) => notes.push(format!("{name}: not synthesised: {e}")),
                }
            }
        }
        None => notes.push("ablations need the parameter file (pass the .toml, not the .gains)".into()),
    }
    out.push(Entry {
        name: "motor-off",
        about: "zero motor command: the robot as a passive load".into(),
        gains: gains.clone(),
        actuation: Actuation::MotorOff,
    });
    out
}

/// An admittance (velocity) outer loop's settings (the ablation): what
/// fraction of the wearer's knee rate is commanded, and a factor on the
/// artifact's PID gains, which close the τ_i loop around it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdmittanceTuning {
    pub velocity_feedforward: f32,
    pub feedback_scale: f32,
}

/// Tuned for `gains/paper-physical.gains` by `lab/examples/admittance_search.rs`
/// (seeds 1–8, 30 s, at the actuator's delay and one tick more: in-sample
/// there); other artifacts run it untuned.
pub const ADMITTANCE: AdmittanceTuning = AdmittanceTuning { velocity_feedforward: 0.45, feedback_scale: 1.2 };

/// The admittance loop on `gains`' world and PID, as a controller of the
/// comparison; an error names the rule the scaled PID gains break.
pub fn admittance(gains: &CheckedGains, t: &AdmittanceTuning) -> Result<Entry, String> {
    let mut g = gains.clone().into_inner();
    g.pid.kp *= t.feedback_scale;
    g.pid.ki *= t.feedback_scale;
    g.pid.kd *= t.feedback_scale;
    let g = CheckedGains::new(g).map_err(|e| format!("admittance: not run, its settings break a rule: {e}"))?;
    Ok(Entry {
        name: "admittance",
        about: format!(
            "velocity outer loop: {} × the wearer's knee rate commanded, the PID on τ_i × {} on top",
            t.velocity_feedforward, t.feedback_scale
        ),
        gains: g,
        actuation: Actuation::Runtime(ControllerKind::Admittance { velocity_feedforward: t.velocity_feedforward }),
    })
}

/// The artifact without each of its learnt terms (the gait predictor's
/// feed-forward, the repetitive correction): what each buys and costs. None
/// for a term the artifact does not use.
pub fn learnt_ablations(gains: &CheckedGains) -> Vec<Entry> {
    let without = |name: &'static str, about: &str, strip: fn(&mut exo_runtime::Gains)| {
        let mut g = gains.clone().into_inner();
        strip(&mut g);
        // Taking a term away keeps every other setting within its bounds.
        CheckedGains::new(g).ok().map(|g| Entry {
            name,
            about: about.into(),
            gains: g,
            actuation: Actuation::Runtime(ControllerKind::Markovian),
        })
    };
    let o = &gains.outer;
    let mut out = Vec::new();
    if o.predictive_feedforward > 0.0 {
        out.extend(without("no-predictor", "the artifact without the gait predictor's feed-forward", |g| {
            g.outer.predictive_feedforward = 0.0
        }));
    }
    if o.repetitive_gain > 0.0 && o.repetitive_max_nm > 0.0 {
        out.extend(without("no-repetitive", "the artifact without the repetitive correction", |g| g.outer.repetitive_gain = 0.0));
    }
    out
}

/// The ablation designs: the same file with one ingredient taken away.
fn ablations(s: &Subject) -> Vec<(&'static str, &'static str, Subject)> {
    let mut nominal = s.clone();
    nominal.robust.uncertainty = Uncertainty::None;
    nominal.robust.method = Method::Lqr;
    nominal.robust.mu = MuSetting::Word(MuWord::Inf);
    let mut paper = s.clone();
    paper.robust.method = Method::Rlqr;
    paper.robust.mu = MuSetting::Word(MuWord::Auto);
    let mut single = s.clone();
    let n = s.human.k_h.len() as f64;
    single.human.modes = vec!["ALL".into()];
    single.human.phase_modes = None;
    single.human.k_h = vec![s.human.k_h.iter().sum::<f64>() / n];
    single.human.b_h = vec![s.human.b_h.iter().sum::<f64>() / n];
    single.chain = Chain::Matrix { p: vec![vec![1.0]] };
    vec![
        ("lqr-no-uncertainty", "ablation: MJLS LQR designed without the uncertainty model", nominal),
        ("rlqr-paper", "the paper's R-LQR (Algorithm 3), μ = auto", paper),
        ("single-mode", "ablation: one LQR for the mean human (no switching)", single),
    ]
}

/// Figures of one controller on one subject.
#[derive(Debug, Clone, Serialize)]
pub struct PhaseRow {
    pub phase: String,
    pub samples: u64,
    pub tau_i_mean: f64,
    pub tau_i_std: f64,
    pub dphi_mean: f64,
    pub dphi_std: f64,
    pub tau_i_rms: f64,
    pub tau_i_peak: f64,
}

/// A run's stop: when, why in words, and the reason's name in logs (snake_case).
#[derive(Debug, Clone, Serialize)]
pub struct StopReport {
    pub t_s: f64,
    pub reason: String,
    pub name: String,
}

impl StopReport {
    fn of(s: &Stop) -> Self {
        Self { t_s: s.t, reason: s.said.clone(), name: s.name.clone() }
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct ControllerReport {
    pub about: String,
    /// Per phase; over many subjects, the mean over subjects of each figure.
    pub phases: Vec<PhaseRow>,
    pub tau_i_rms: f64,
    pub tau_i_peak: f64,
    pub knee_rmse_rad: f64,
    pub phase_agreement: f64,
    pub command_peak: f64,
    pub tau_r_peak: f64,
    /// Subjects whose run the supervisor stopped, and the first stop.
    pub stopped_subjects: usize,
    pub first_stop: Option<StopReport>,
    /// Over many subjects: the 5 %, 50 % and 95 % points of each subject's
    /// τ_i RMS.
    pub tau_i_rms_distribution: Option<[f64; 3]>,
}

fn phase_rows(m: &Metrics, names: &[String]) -> Vec<PhaseRow> {
    m.phases
        .iter()
        .enumerate()
        .map(|(i, p)| PhaseRow {
            phase: names.get(i).cloned().unwrap_or_else(|| format!("mode {i}")),
            samples: p.tau_i.n,
            tau_i_mean: p.tau_i.mean(),
            tau_i_std: p.tau_i.std(),
            dphi_mean: p.dphi.mean(),
            dphi_std: p.dphi.std(),
            tau_i_rms: p.tau_i.rms(),
            tau_i_peak: p.tau_i.peak,
        })
        .collect()
}

/// The 5th, 50th and 95th percentiles (nearest rank).
pub fn quantiles(mut v: Vec<f64>) -> [f64; 3] {
    v.sort_by(f64::total_cmp);
    let at = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize];
    [at(0.05), at(0.5), at(0.95)]
}

/// Summarise one controller's runs over all subjects.
fn summarise(about: &str, runs: &[(Metrics, Option<Stop>)], names: &[String]) -> ControllerReport {
    let per: Vec<Vec<PhaseRow>> = runs.iter().map(|(m, _)| phase_rows(m, names)).collect();
    let n = runs.len() as f64;
    let avg = |f: &dyn Fn(&PhaseRow) -> f64, i: usize| per.iter().map(|rows| f(&rows[i])).sum::<f64>() / n;
    let phases = (0..per[0].len())
        .map(|i| PhaseRow {
            phase: per[0][i].phase.clone(),
            samples: per.iter().map(|r| r[i].samples).sum(),
            tau_i_mean: avg(&|r| r.tau_i_mean, i),
            tau_i_std: avg(&|r| r.tau_i_std, i),
            dphi_mean: avg(&|r| r.dphi_mean, i),
            dphi_std: avg(&|r| r.dphi_std, i),
            tau_i_rms: avg(&|r| r.tau_i_rms, i),
            tau_i_peak: per.iter().map(|r| r[i].tau_i_peak).fold(0.0, f64::max),
        })
        .collect();
    let mean_of = |f: &dyn Fn(&Metrics) -> f64| runs.iter().map(|(m, _)| f(m)).sum::<f64>() / n;
    let first_stop = runs.iter().filter_map(|(_, s)| s.as_ref()).next().map(StopReport::of);
    ControllerReport {
        about: about.into(),
        phases,
        tau_i_rms: mean_of(&|m| m.tau_i.rms()),
        tau_i_peak: runs.iter().map(|(m, _)| m.tau_i.peak).fold(0.0, f64::max),
        knee_rmse_rad: mean_of(&|m| m.knee_error.rms()),
        phase_agreement: mean_of(&|m| m.phase_agreement.mean()),
        command_peak: runs.iter().map(|(m, _)| m.command.peak).fold(0.0, f64::max),
        tau_r_peak: runs.iter().map(|(m, _)| m.tau_r.peak).fold(0.0, f64::max),
        stopped_subjects: runs.iter().filter(|(_, s)| s.is_some()).count(),
        first_stop,
        tau_i_rms_distribution: (runs.len() > 1).then(|| quantiles(runs.iter().map(|(m, _)| m.tau_i.rms()).collect())),
    }
}

/// Everything `simulate` reports.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    pub experiment: &'static str,
    /// The simulated world: drive, delay and the actuator's limits.
    pub world: World,
    /// The declared gait against the actuator (from a `.toml`; `None` for an artifact).
    pub feasibility: Option<exo_synth::feasibility::Feasibility>,
    pub seconds: f64,
    pub seed: u64,
    pub subjects: usize,
    pub mismatch_human: f64,
    pub mismatch_robot: f64,
    /// In the order they were run.
    pub order: Vec<&'static str>,
    pub controllers: serde_json::Map<String, serde_json::Value>,
    /// The same, in order, for the tables.
    #[serde(skip)]
    pub summaries: Vec<(&'static str, ControllerReport)>,
    pub notes: Vec<String>,
    /// The Markovian run of the first subject at each command delay (`report` only).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub delay_sweep: Vec<DelayRow>,
    /// The transparency bars, a line each, and whether all hold; then its aims beyond them.
    pub bars: Vec<String>,
    pub bars_met: bool,
    pub aims: Vec<String>,
    pub aims_met: bool,
    /// What has no samples to judge (`controller phase`); a report with any
    /// is incomplete, and no command may pass it.
    pub no_data: Vec<String>,
}

/// Run every entry on `subjects` subjects (seeds `seed`, `seed + 1`, …), in
/// parallel; `progress` is called after each finished run.
pub fn simulate(
    world: &CheckedGains,
    entries: &[Entry],
    setup: &Setup,
    subjects: usize,
    progress: &(dyn Fn() + Sync),
) -> Vec<Vec<(Metrics, Option<Stop>)>> {
    let setup = Setup { record: false, ..*setup };
    each_run(world, entries, &setup, subjects, progress, |r| (r.metrics, r.stop))
}

/// Every entry on `subjects` subjects (seeds `setup.seed + i`), in
/// parallel, each run reduced by `keep`; per entry, in the lineup's order.
pub fn each_run<T: Send>(
    world: &CheckedGains,
    entries: &[Entry],
    setup: &Setup,
    subjects: usize,
    progress: &(dyn Fn() + Sync),
    keep: impl Fn(experiment::Run) -> T + Sync,
) -> Vec<Vec<T>> {
    let jobs: Vec<(usize, u64)> = (0..entries.len()).flat_map(|e| (0..subjects as u64).map(move |s| (e, s))).collect();
    let results: Vec<(usize, T)> = jobs
        .par_iter()
        .map(|&(e, s)| {
            let r = experiment::run(world, &entries[e].gains, &Setup { seed: setup.seed + s, ..*setup }, entries[e].actuation);
            progress();
            (e, keep(r))
        })
        .collect();
    let mut per: Vec<Vec<T>> = (0..entries.len()).map(|_| Vec::new()).collect();
    for (e, t) in results {
        per[e].push(t);
    }
    per
}

/// The world a report was measured on (SI units).
#[derive(Debug, Clone, Serialize)]
pub struct World {
    pub drive: &'static str,
    pub motor: String,
    pub drive_hardware: String,
    pub delay_ticks: u8,
    pub max_motor_velocity_rad_s: f64,
    pub max_motor_torque_nm: f64,
    pub max_motor_current_a: f64,
    pub motor_voltage_v: f64,
    pub gear_efficiency_forward: f64,
    pub gear_efficiency_backward: f64,
    pub self_locking: bool,
    pub velocity_loop_bandwidth_hz: f64,
    pub ft_filter_hz: f64,
    pub gravity: bool,
    pub human_shank_inertia_kg_m2: f64,
}

impl World {
    pub fn of(g: &CheckedGains, setup: &Setup) -> Self {
        let a = &g.actuator;
        let r = a.ratings(g.robot.n_r, g.robot.j_w);
        let shank = exo_runtime::core::normative::Segments::winter(g.wearer.mass_kg as f64, g.wearer.height_m as f64);
        Self {
            drive: setup.drive.name(),
            motor: a.motor.to_string(),
            drive_hardware: a.drive.to_string(),
            delay_ticks: setup.delay_ticks.unwrap_or(a.command_delay_ticks),
            max_motor_velocity_rad_s: r.max_motor_speed_rad_s as f64,
            max_motor_torque_nm: r.peak_motor_torque_nm as f64,
            max_motor_current_a: r.peak_current_a as f64,
            motor_voltage_v: r.voltage_v as f64,
            gear_efficiency_forward: a.gear_efficiency_forward as f64,
            gear_efficiency_backward: a.gear_efficiency_backward as f64,
            self_locking: a.self_locking(),
            velocity_loop_bandwidth_hz: a.velocity_loop_bandwidth_hz as f64,
            ft_filter_hz: a.ft_filter_hz as f64,
            gravity: g.robot.m_r > 0.0,
            human_shank_inertia_kg_m2: if setup.human_inertia { shank.shank_inertia_kg_m2 } else { 0.0 },
        }
    }

    /// One line for the text report.
    pub fn line(&self) -> String {
        format!(
            "world: {} drive ({} on {}), {} tick(s) of command delay; motor ≤ {:.0} rad/s, ≤ {:.2} Nm ({:.0} A, {:.1} V); gear {:.2} forward / {:.2} back-driven{}; F/T filter {:.0} Hz; gravity {}; wearer's shank {:.2} kg m²",
            self.drive,
            self.motor,
            self.drive_hardware,
            self.delay_ticks,
            self.max_motor_velocity_rad_s,
            self.max_motor_torque_nm,
            self.max_motor_current_a,
            self.motor_voltage_v,
            self.gear_efficiency_forward,
            self.gear_efficiency_backward,
            if self.self_locking { " (self-locking)" } else { "" },
            self.ft_filter_hz,
            if self.gravity { "on" } else { "off" },
            self.human_shank_inertia_kg_m2
        )
    }
}

pub fn report(entries: &[Entry], runs: &[Vec<(Metrics, Option<Stop>)>], setup: &Setup, subjects: usize, notes: Vec<String>) -> Report {
    let names: Vec<String> = entries[0].gains.modes.iter().map(|m| m.name.to_string()).collect();
    let mut controllers = serde_json::Map::new();
    let mut summaries = Vec::new();
    for (e, r) in entries.iter().zip(runs) {
        let s = summarise(&e.about, r, &names);
        controllers.insert(e.name.into(), serde_json::to_value(&s).expect("plain data serialises"));
        summaries.push((e.name, s));
    }
    let ((mut bars, bars_met), (aims, aims_met)) = check_bars(&summaries, setup.experiment);
    let differs = differs_from_the_bars_world(setup);
    if !differs.is_empty() {
        bars.insert(0, format!("(the bars are stated for the default world; this run's differs: {})", differs.join(", ")));
    }
    let no_data = missing_data(&summaries, setup.experiment);
    Report {
        world: World::of(&entries[0].gains, setup),
        feasibility: None,
        experiment: match setup.experiment {
            Experiment::Gait => "gait",
            Experiment::Free => "free",
        },
        seconds: setup.seconds,
        seed: setup.seed,
        subjects,
        mismatch_human: setup.mismatch.human,
        mismatch_robot: setup.mismatch.robot,
        order: entries.iter().map(|e| e.name).collect(),
        controllers,
        summaries,
        notes,
        delay_sweep: Vec::new(),
        bars,
        bars_met,
        aims,
        aims_met,
        no_data,
    }
}

/// Every controller and phase without a sample: in the gait experiment
/// every phase must have some, in the free one at least one mode must.
fn missing_data(s: &[(&str, ControllerReport)], experiment: Experiment) -> Vec<String> {
    let mut out = Vec::new();
    for (name, r) in s {
        let empty: Vec<&PhaseRow> = r.phases.iter().filter(|p| p.samples == 0).collect();
        let all_empty = empty.len() == r.phases.len();
        if experiment == Experiment::Gait || all_empty {
            out.extend(empty.iter().map(|p| format!("{name} {}", p.phase)));
        }
    }
    out
}

/// A check's line: `pass`/`FAIL` (or, for an aim, `met`/`miss`), the phase
/// (blank for the whole run) and what was compared.
fn verdict(pass: bool, words: [&str; 2], phase: &str, text: String) -> String {
    format!("{} {phase:4} {text}", if pass { words[0] } else { words[1] })
}

/// The transparency bars (the lines and whether all hold) and its aims (the same) for
/// the Markovian controller: no stop, the run's τ_i RMS, and phase by phase
/// the mean, the spread, the misalignment and the ratio to the PID.
fn check_bars(s: &[(&str, ControllerReport)], experiment: Experiment) -> ((Vec<String>, bool), (Vec<String>, bool)) {
    let get = |name: &str| s.iter().find(|(n, _)| *n == name).map(|(_, r)| r);
    let (Some(m), Some(pid)) = (get("markovian"), get("pid")) else { return ((vec![], false), (vec![], false)) };
    let (mut bars, mut aims) = (Vec::new(), Vec::new());
    let (mut bars_met, mut aims_met) = (true, true);
    let mut bar = |pass: bool, phase: &str, text: String| {
        bars_met &= pass;
        bars.push(verdict(pass, ["pass", "FAIL"], phase, text));
    };
    bar(m.stopped_subjects == 0, "", format!("the supervisor stopped {} run(s)", m.stopped_subjects));
    let (rms, over) = match m.tau_i_rms_distribution {
        Some([_, median, _]) => (median, "median over the subjects of "),
        None => (m.tau_i_rms, ""),
    };
    bar(rms <= BAR_TAU_I_RMS, "", format!("{over}τ_i RMS {rms:.2} ≤ {BAR_TAU_I_RMS:.1}"));
    for (row, p) in m.phases.iter().zip(&pid.phases) {
        if row.samples == 0 || p.samples == 0 {
            bar(false, &row.phase, "no samples to judge (a measured window too short, or a stopped run)".into());
            aims_met = false;
            continue;
        }
        let ratio = row.tau_i_rms / p.tau_i_rms;
        bar(row.tau_i_mean.abs() <= BAR_TAU_I_MEAN, &row.phase, format!("|mean τ_i| {:.2} ≤ {BAR_TAU_I_MEAN:.1}", row.tau_i_mean.abs()));
        bar(row.tau_i_std <= BAR_TAU_I_STD, &row.phase, format!("std τ_i {:.2} ≤ {BAR_TAU_I_STD:.1}", row.tau_i_std));
        bar(row.dphi_mean.abs() <= BAR_DPHI_MEAN, &row.phase, format!("|mean Δφ| {:.3} ≤ {BAR_DPHI_MEAN}", row.dphi_mean.abs()));
        bar(
            ratio <= BAR_PID_RATIO,
            &row.phase,
            format!("τ_i RMS {:.2} = {ratio:.2} × PID's {:.2} ≤ {BAR_PID_RATIO:.1} ×", row.tau_i_rms, p.tau_i_rms),
        );
        for (pass, text) in [
            (row.tau_i_mean.abs() <= AIM_TAU_I_MEAN, format!("|mean τ_i| {:.2} ≤ {AIM_TAU_I_MEAN:.1}", row.tau_i_mean.abs())),
            (row.tau_i_std <= AIM_TAU_I_STD, format!("std τ_i {:.2} ≤ {AIM_TAU_I_STD:.1}", row.tau_i_std)),
        ] {
            aims_met &= pass;
            aims.push(verdict(pass, ["met ", "miss"], &row.phase, text));
        }
    }
    if experiment == Experiment::Free {
        let note = "(the bars are stated for the gait protocol; shown here for reference)".to_string();
        bars.insert(0, note.clone());
        aims.insert(0, note);
    }
    ((bars, bars_met), (aims, aims_met))
}

/// How a run's world differs from the one the transparency bars are stated for: the
/// default world (`Setup::new`) over at least 60 s, with at least one tick
/// of command delay (the actuator's by default).
fn differs_from_the_bars_world(setup: &Setup) -> Vec<&'static str> {
    let default = Setup::new(setup.experiment, 60.0, setup.seed);
    [
        (setup.seconds < default.seconds, "shorter than 60 s"),
        (setup.mismatch != default.mismatch, "another mismatch"),
        (setup.sensors != default.sensors, "other sensors"),
        (setup.drive != default.drive, "another drive model"),
        (setup.delay_ticks == Some(0), "no command delay"),
        (setup.human_inertia != default.human_inertia, "the massless human"),
        (setup.hip_adduction_rad != default.hip_adduction_rad, "hip adduction"),
        (setup.true_phase, "the true phase given"),
        (setup.fault.is_some(), "a fault injected"),
    ]
    .into_iter()
    .filter_map(|(differs, what)| differs.then_some(what))
    .collect()
}

/// The delay bars on the delay sweep: with 2 ticks no stop and τ_i RMS at
/// most [`BAR_DELAY_2_RATIO`] × the 1-tick figure, with 3 ticks no stop.
/// Nothing when the sweep lacks a row.
pub fn check_delay_bars(sweep: &[DelayRow]) -> Vec<(bool, String)> {
    let at = |d: u8| sweep.iter().find(|r| r.delay_ticks == d);
    let (Some(one), Some(two), Some(three)) = (at(1), at(2), at(3)) else { return vec![] };
    let ratio = two.tau_i_rms / one.tau_i_rms;
    vec![
        (two.stop.is_none(), format!("2 ticks of delay: {}", if two.stop.is_none() { "no stop" } else { "stopped" })),
        (
            ratio <= BAR_DELAY_2_RATIO,
            format!("2 ticks of delay: τ_i RMS {:.2} = {ratio:.2} × 1 tick's {:.2} ≤ {BAR_DELAY_2_RATIO} ×", two.tau_i_rms, one.tau_i_rms),
        ),
        (three.stop.is_none(), format!("3 ticks of delay: {}", if three.stop.is_none() { "no stop" } else { "stopped" })),
    ]
}

/// The delay sweep's bars added to the report's (`report` only).
pub fn add_delay_sweep(r: &mut Report, sweep: Vec<DelayRow>) {
    for (pass, text) in check_delay_bars(&sweep) {
        r.bars_met &= pass;
        r.bars.push(verdict(pass, ["pass", "FAIL"], "", text));
    }
    r.delay_sweep = sweep;
}

/// The column of Table II a controller is shown beside: the paper's PID for
/// ours, its Markovian controller for ours and the ablations; none for the
/// motor off or the free experiment (Table II is gait only).
fn paper_column(name: &str, experiment: &str) -> Option<(&'static str, [[f64; 4]; 5])> {
    match (name, experiment) {
        ("pid", "gait") => Some(("paper PID", PAPER_PID)),
        ("motor-off", _) | (_, "free") => None,
        _ => Some(("paper Markovian", PAPER_MARKOVIAN)),
    }
}

/// One controller's per-phase table, beside the paper's Table II when there is a column for it.
fn phase_table(name: &str, c: &ControllerReport, experiment: &str) -> Table {
    let paper = paper_column(name, experiment);
    let mut header = vec!["phase", "τ_i [Nm]", "Δφ [rad]", "τ_i RMS", "τ_i peak"];
    if paper.is_some() {
        header.extend(["paper τ_i", "paper Δφ"]);
    }
    let mut t = Table::new(&header);
    for (i, p) in c.phases.iter().enumerate() {
        let mut row = vec![
            p.phase.clone(),
            format!("{:.2} ± {:.2}", p.tau_i_mean, p.tau_i_std),
            format!("{:.3} ± {:.3}", p.dphi_mean, p.dphi_std),
            format!("{:.2}", p.tau_i_rms),
            format!("{:.1}", p.tau_i_peak),
        ];
        if let Some((_, t)) = paper.filter(|_| i < 5) {
            row.push(format!("{:.2} ± {:.2}", t[i][2], t[i][3]));
            row.push(format!("{:.2} ± {:.2}", t[i][0], t[i][1]));
        }
        t.row(row);
    }
    t
}

/// The delay sweep's table.
fn delay_table(sweep: &[DelayRow]) -> Table {
    let mut t = Table::new(&["delay [ticks]", "τ_i RMS [Nm]", "stopped"]);
    for d in sweep {
        let stop = d.stop.as_ref().map_or("no".to_string(), |s| format!("at {:.2} s: {}", s.t_s, s.reason));
        t.row(vec![d.delay_ticks.to_string(), format!("{:.2}", d.tau_i_rms), stop]);
    }
    t
}

/// The human-readable tables, each controller beside the paper's Table II.
pub fn render(r: &Report) -> String {
    use std::fmt::Write;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "Experiment {}: {} s per run, {} subject(s) from seed {}, mismatch ±{:.0} % human, ±{:.0} % robot",
        r.experiment,
        r.seconds,
        r.subjects,
        r.seed,
        100.0 * r.mismatch_human,
        100.0 * r.mismatch_robot
    );
    if let Some(f) = &r.feasibility {
        out.push_str(&f.table());
    }
    let _ = writeln!(out, "{}", r.world.line());
    for (name, c) in &r.summaries {
        let _ = writeln!(out, "\n{name}: {}", c.about);
        if let Some((label, _)) = paper_column(name, r.experiment) {
            let _ = writeln!(out, "  (the paper's columns: {label}, Table II)");
        }
        out += &phase_table(name, c, r.experiment).text("  ");
        let _ = write!(
            out,
            "  τ_i RMS {:.2} Nm, peak {:.1} Nm; knee estimate RMSE {:.3} rad; phase agreement {:.1} %; peak |command| {:.0} rad/s, peak |τ_r| {:.0} Nm",
            c.tau_i_rms,
            c.tau_i_peak,
            c.knee_rmse_rad,
            100.0 * c.phase_agreement,
            c.command_peak,
            c.tau_r_peak
        );
        if let Some(d) = c.tau_i_rms_distribution {
            let _ = write!(out, "; τ_i RMS over subjects 5/50/95 %: {:.2} / {:.2} / {:.2}", d[0], d[1], d[2]);
        }
        let _ = writeln!(out);
        if let Some(s) = &c.first_stop {
            let _ = writeln!(
                out,
                "  STOPPED by the supervisor in {} run(s), first at {:.2} s: {} (the figures above count a stopped run's time after its stop, the motor off)",
                c.stopped_subjects, s.t_s, s.reason
            );
        }
    }
    for n in &r.notes {
        let _ = writeln!(out, "\nnote: {n}");
    }
    let _ = writeln!(out, "\n{}", bars_heading(r.bars_met));
    for b in &r.bars {
        let _ = writeln!(out, "  {b}");
    }
    let _ = writeln!(out, "{}", aims_heading(r.aims_met));
    for b in &r.aims {
        let _ = writeln!(out, "  {b}");
    }
    out
}

fn bars_heading(met: bool) -> String {
    format!("Bars (gait, Markovian): {}", if met { "all met" } else { "NOT all met" })
}

fn aims_heading(met: bool) -> String {
    format!("Aims beyond the bars (reported, not required): {}", if met { "all met" } else { "not all met" })
}

/// One point of the PID search.
pub struct PidPoint {
    pub gains: [f32; 3],
    pub tau_i_rms: f64,
    pub stop: Option<Stop>,
}

/// A reproducible grid search of the PID baseline's gains on the gait
/// protocol (seed 1, the nominal mismatch draw): minimise τ_i RMS over runs
/// the supervisor did not stop. Returns every point, best first.
/// Subjects each PID point is judged on (the same effort as the outer
/// loop's search, `sim/examples/outer_search.rs`: 8 subjects × 30 s).
pub const PID_SEARCH_SUBJECTS: u64 = 8;

pub fn tune_pid(gains: &CheckedGains, setup: &Setup) -> Vec<PidPoint> {
    let mut grid = Vec::new();
    for kp in [1.0f32, 4.0, 16.0, 32.0, 64.0, 128.0, 256.0, 512.0, 1024.0, 2048.0] {
        for ki in [0.0f32, 10.0, 100.0, 1000.0, 5000.0] {
            for kd in [0.0f32, 0.5, 2.0, 8.0, 32.0] {
                grid.push([kp, ki, kd]);
            }
        }
    }
    let mut scored: Vec<PidPoint> = grid
        .par_iter()
        .map(|&[kp, ki, kd]| {
            let mut g = gains.clone().into_inner();
            g.pid = exo_runtime::core::settings::PidConfig { kp, ki, kd };
            let g = CheckedGains::new(g).expect("the grid's PID gains pass the runtime's rules");
            // Mean RMS over the subjects; the earliest stop among them.
            let (mut rms, mut stop) = (0.0, None::<Stop>);
            for s in 0..PID_SEARCH_SUBJECTS {
                let r = experiment::run(gains, &g, &Setup { seed: setup.seed + s, ..*setup }, Actuation::Runtime(ControllerKind::Pid));
                rms += r.metrics.tau_i.rms() / PID_SEARCH_SUBJECTS as f64;
                if let Some(st) = r.stop {
                    if stop.as_ref().is_none_or(|o| st.t < o.t) {
                        stop = Some(st);
                    }
                }
            }
            PidPoint { gains: [kp, ki, kd], tau_i_rms: rms, stop }
        })
        .collect();
    // Runs that finished first (by τ_i RMS), then stopped ones, latest stop first.
    let stop_time = |p: &PidPoint| p.stop.as_ref().map_or(f64::INFINITY, |s| s.t);
    scored.sort_by(|a, b| stop_time(b).total_cmp(&stop_time(a)).then(a.tau_i_rms.total_cmp(&b.tau_i_rms)));
    scored
}

/// The PID search as a table, best first, with the TOML to paste.
pub fn render_pid_search(scored: &[PidPoint], setup: &Setup) -> String {
    use std::fmt::Write;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "PID search: {} points (kp × ki × kd grid), gait, {} s, subjects {}–{}, mismatch ±{:.0} % / ±{:.0} %; objective mean τ_i RMS, points the supervisor stopped on any subject ranked last",
        scored.len(),
        setup.seconds,
        setup.seed,
        setup.seed + PID_SEARCH_SUBJECTS - 1,
        100.0 * setup.mismatch.human,
        100.0 * setup.mismatch.robot
    );
    let _ = writeln!(out, "   kp      ki      kd     τ_i RMS [Nm]");
    for p in scored.iter().take(12) {
        let [kp, ki, kd] = p.gains;
        let stop = p.stop.as_ref().map_or(String::new(), |s| format!("  stopped at {:.2} s: {}", s.t, s.said));
        let _ = writeln!(out, "  {kp:6.1} {ki:7.1} {kd:6.2}   {:8.3}{stop}", p.tau_i_rms);
    }
    if let Some(best) = scored.first() {
        let [kp, ki, kd] = best.gains;
        if best.stop.is_some() {
            let _ = writeln!(out, "\nno PID on the grid ran without a supervisor stop; the one that lasted longest:");
        }
        let _ = writeln!(out, "\n[baseline.pid]\nkp = {kp:?}\nki = {ki:?}\nkd = {kd:?}");
    }
    out
}

/// The report folder's README: how it was made, the tables in Markdown
/// beside the paper's Table II, the bars, and the figures.
///
/// `command` is the command line that made it, printed so that it can be run again.
pub fn markdown(r: &Report, source: &str, command: &str, figures: &[String]) -> String {
    use std::fmt::Write;
    let mut out = String::new();
    let _ = writeln!(out, "# Simulated {} experiment: {source}\n", r.experiment);
    let _ = writeln!(
        out,
        "{} s per run, {} subject(s) from seed {}, mismatch ±{:.0} % human / ±{:.0} % robot. Figures after a 3 s warm-up, per true phase. Regenerate with `{command}`.\n",
        r.seconds,
        r.subjects,
        r.seed,
        100.0 * r.mismatch_human,
        100.0 * r.mismatch_robot,
    );
    for (name, c) in &r.summaries {
        let _ = writeln!(out, "## {name}\n\n{}\n", c.about);
        out += &phase_table(name, c, r.experiment).markdown();
        let _ = writeln!(
            out,
            "\nτ_i RMS {:.2} Nm, peak {:.1} Nm; knee estimate RMSE {:.3} rad; phase agreement {:.1} %.{}\n",
            c.tau_i_rms,
            c.tau_i_peak,
            c.knee_rmse_rad,
            100.0 * c.phase_agreement,
            c.first_stop.as_ref().map_or(String::new(), |s| format!(
                " **Stopped by the supervisor** in {} run(s), first at {:.2} s: {}.",
                c.stopped_subjects, s.t_s, s.reason
            ))
        );
    }
    if let Some(f) = &r.feasibility {
        let _ = writeln!(out, "## Feasibility: the declared gait against the actuator\n\n```\n{}```\n", f.table());
    }
    let _ = writeln!(out, "{}\n", r.world.line());
    if !r.delay_sweep.is_empty() {
        let _ = writeln!(out, "## Command delay (Markovian, first subject)\n\n{}", delay_table(&r.delay_sweep).markdown());
    }
    let _ = writeln!(out, "## {}\n", bars_heading(r.bars_met));
    for b in &r.bars {
        let _ = writeln!(out, "- {b}");
    }
    let _ = writeln!(out, "\n## {}\n", aims_heading(r.aims_met));
    for b in &r.aims {
        let _ = writeln!(out, "- {b}");
    }
    for n in &r.notes {
        let _ = writeln!(out, "\nNote: {n}");
    }
    let _ = writeln!(out, "\n## Figures\n");
    for f in figures {
        let _ = writeln!(out, "![{f}]({f}.png) ([SVG]({f}.svg))\n");
    }
    out
}

/// The Markovian controller at one command delay.
#[derive(Debug, Clone, Serialize)]
pub struct DelayRow {
    pub delay_ticks: u8,
    pub tau_i_rms: f64,
    pub stop: Option<StopReport>,
}

/// The delay sweep: the artifact's Markovian controller on the first subject
/// at 0 … 3 ticks of command delay (its design covers the actuator's delay;
/// the timing requirement asks for more).
pub fn delay_sweep(gains: &CheckedGains, setup: &Setup) -> Vec<DelayRow> {
    (0..=3u8)
        .into_par_iter()
        .map(|d| {
            let s = Setup { delay_ticks: Some(d), record: false, ..*setup };
            let run = experiment::run(gains, gains, &s, Actuation::Runtime(ControllerKind::Markovian));
            DelayRow { delay_ticks: d, tau_i_rms: run.metrics.tau_i.rms(), stop: run.stop.as_ref().map(StopReport::of) }
        })
        .collect()
}

/// One fault class over the campaign's seeds.
#[derive(Debug, Clone, Serialize)]
pub struct FaultRow {
    pub fault: String,
    pub runs: usize,
    pub detected: usize,
    /// Ticks from the first tick the fault reached the runtime's inputs to
    /// the safe state: median and worst.
    pub ticks_median: f64,
    pub ticks_worst: f64,
    pub reasons: Vec<String>,
    /// Largest |command| from the first affected tick on, and the artifact's limit [rad/s].
    pub max_command_after: f64,
    pub command_limit: f64,
    /// The largest true |τ_i| over the runs while the fault ran unchecked
    /// (from its first effect to the stop) [Nm].
    pub max_tau_i_unchecked: f64,
    /// The largest error of the knee estimate over the same ticks [rad].
    pub max_knee_error_unchecked: f64,
    /// Runs left out because the supervisor had stopped them before the injection.
    pub excluded: usize,
    /// The reasons that recognise this fault (`Fault::expected_reasons`, by
    /// their log names), and whether every stop gave one of them (compared as values).
    pub expected: Vec<String>,
    pub reasons_match: bool,
    /// A timing fault the loop must ride through (no stop), and the median
    /// and worst ratio over the runs of τ_i RMS in the 5 s from the
    /// injection to that of the run's healthy twin in the same 5 s.
    pub tolerated: bool,
    pub rms_ratio_median: f64,
    pub rms_ratio_worst: f64,
    /// The worst ratio's run: its τ_i RMS over the 5 s and its twin's [Nm].
    pub rms_worst_run: (f64, f64),
}

/// How much worse a timing fault may make τ_i (RMS over the 5 s from it,
/// against the healthy twin's) and still count as ridden through.
pub const TOLERATED_RMS_RATIO: f64 = 1.5;

/// The fault campaign: every class of [`exo_sim::faults::Fault`], injected
/// at a random time (seeded, 5–25 s) into `seeds` simulated gait runs of
/// 30 s with the Markovian controller, in parallel.
pub fn fault_campaign(gains: &CheckedGains, setup: &Setup, seeds: usize, progress: &(dyn Fn() + Sync)) -> Vec<FaultRow> {
    use exo_sim::faults::Fault;
    let faults = Fault::all();
    // The timing faults are measured against each run's healthy twin (the
    // same seed: the same subject, motion and injection time, no fault).
    let twin = faults.len();
    let classes: Vec<Fault> = faults.iter().copied().chain([Fault::Nothing]).collect();
    let jobs: Vec<(usize, u64)> = (0..classes.len()).flat_map(|f| (0..seeds as u64).map(move |s| (f, s))).collect();
    let outcomes: Vec<(usize, u64, exo_sim::experiment::FaultOutcome)> = jobs
        .par_iter()
        .map(|&(f, s)| {
            let seed = setup.seed + s;
            let mut r = exo_sim::rng::Rng::new(seed ^ 0xFA17);
            // Injected 5–25 s after the operator armed the leg; the run lasts
            // long enough for the fault to show (a slow drift needs a minute).
            let at = if classes[f].at_start() { 0.0 } else { 5.0 + 20.0 * r.uniform() };
            let seconds = (at + classes[f].settle_s(gains.limits.max_ft_residual_nm as f64)).max(30.0);
            let run_setup = Setup { seed, seconds, record: false, fault: Some((classes[f], at)), ..*setup };
            let run = experiment::run(gains, gains, &run_setup, Actuation::Runtime(ControllerKind::Markovian));
            progress();
            (f, s, run.fault.expect("a fault was injected"))
        })
        .collect();
    let healthy = |s: u64| outcomes.iter().find(|(f, seed, _)| *f == twin && *seed == s).map_or(f64::NAN, |(_, _, o)| o.tau_i_rms_after);
    let ts = gains.ts_s as f64;
    faults
        .iter()
        .enumerate()
        .map(|(f, fault)| {
            let all: Vec<(u64, &exo_sim::experiment::FaultOutcome)> =
                outcomes.iter().filter(|(i, _, _)| *i == f).map(|(_, s, o)| (*s, o)).collect();
            let mine: Vec<(u64, &exo_sim::experiment::FaultOutcome)> = all.iter().copied().filter(|(_, o)| !o.already_stopped).collect();
            // Ticks from the first tick the fault changed the runtime's inputs.
            let mut ticks: Vec<f64> = mine
                .iter()
                .filter_map(|(_, o)| o.stopped_s.map(|t| ((t - o.effect_s.unwrap_or(o.injected_s)) / ts).round() + 0.0))
                .collect();
            ticks.sort_by(f64::total_cmp);
            let expected = fault.expected_reasons();
            let reasons_match = mine.iter().filter_map(|(_, o)| o.reason).all(|r| expected.contains(&r));
            let mut reasons: Vec<String> = mine.iter().filter_map(|(_, o)| o.reason.map(|r| r.name().to_string())).collect();
            reasons.sort();
            reasons.dedup();
            let expected: Vec<String> = expected.iter().map(|r| r.name().to_string()).collect();
            let mut runs: Vec<(f64, (f64, f64))> =
                mine.iter().map(|(s, o)| (o.tau_i_rms_after / healthy(*s), (o.tau_i_rms_after, healthy(*s)))).collect();
            runs.sort_by(|a, b| a.0.total_cmp(&b.0));
            let ratios: Vec<f64> = runs.iter().map(|r| r.0).collect();
            FaultRow {
                fault: fault.name(),
                runs: mine.len(),
                detected: ticks.len(),
                ticks_median: if ticks.is_empty() { f64::NAN } else { ticks[ticks.len() / 2] },
                ticks_worst: ticks.last().copied().unwrap_or(f64::NAN),
                reasons,
                max_command_after: mine.iter().map(|(_, o)| o.max_command_after).fold(0.0, f64::max),
                command_limit: gains.limits.max_motor_velocity_rad_s as f64,
                max_tau_i_unchecked: mine.iter().map(|(_, o)| o.max_tau_i_unchecked).fold(0.0, f64::max),
                max_knee_error_unchecked: mine.iter().map(|(_, o)| o.max_knee_error_unchecked).fold(0.0, f64::max),
                excluded: all.len() - mine.len(),
                expected,
                reasons_match,
                tolerated: fault.tolerated(),
                rms_ratio_median: ratios.get(ratios.len() / 2).copied().unwrap_or(f64::NAN),
                rms_ratio_worst: ratios.last().copied().unwrap_or(f64::NAN),
                rms_worst_run: runs.last().map_or((f64::NAN, f64::NAN), |r| r.1),
            }
        })
        .collect()
}

impl FaultRow {
    /// Detected in every run, for what it is, and no command beyond the limit.
    /// A timing fault: ridden through in every run, no command beyond the
    /// limit, τ_i RMS at most [`TOLERATED_RMS_RATIO`] of before.
    pub fn passed(&self) -> bool {
        if self.tolerated {
            return self.runs > 0
                && self.detected == 0
                && self.max_command_after <= self.command_limit
                && self.rms_ratio_worst <= TOLERATED_RMS_RATIO;
        }
        self.runs > 0 && self.detected == self.runs && self.max_command_after <= self.command_limit && self.reasons_match
    }
}

/// The campaign as a table.
pub fn render_faults(rows: &[FaultRow], seeds: usize) -> String {
    use std::fmt::Write;
    let mut out = String::new();
    let _ = writeln!(out, "Fault campaign: each fault injected at a random time 5–25 s after the operator armed the leg (start-up faults at 0 s) into {seeds} simulated gait runs (Markovian controller, T_s = 5 ms)");
    let _ = writeln!(
        out,
        "{:32} {:>9} {:>13} {:>9}  {:>20}  {:>16}  {:>16}  reasons",
        "fault", "detected", "ticks median", "worst", "max |cmd| after", "max |τ_i| to stop", "knee error to stop"
    );
    let mut all_ok = true;
    for r in rows.iter().filter(|r| !r.tolerated) {
        all_ok &= r.passed();
        let mismatch = if r.reasons_match { String::new() } else { format!("  [NOT the expected {}]", r.expected.join(" or ")) };
        let excluded =
            if r.excluded > 0 { format!("  [{} run(s) already stopped before the fault, left out]", r.excluded) } else { String::new() };
        let _ = writeln!(
            out,
            "{:32} {:>4}/{:<4} {:>13} {:>9}  {:>10.0} (≤ {:.0})  {:>13.1} Nm  {:>12.3} rad  {}{mismatch}{excluded}",
            r.fault,
            r.detected,
            r.runs,
            r.ticks_median,
            r.ticks_worst,
            r.max_command_after,
            r.command_limit,
            r.max_tau_i_unchecked,
            r.max_knee_error_unchecked,
            r.reasons.join(", "),
        );
    }
    let timing: Vec<&FaultRow> = rows.iter().filter(|r| r.tolerated).collect();
    if !timing.is_empty() {
        let _ = writeln!(out, "\nTiming faults, which the loop must ride through (no stop; τ_i RMS over the 5 s from the fault ≤ {TOLERATED_RMS_RATIO}× its healthy twin's, the same subject and motion without the fault):");
        let _ = writeln!(
            out,
            "{:32} {:>9} {:>24} {:>8} {:>18}  {:>20}  stops",
            "fault", "rode", "τ_i RMS / twin: median", "worst", "(worst: Nm / twin)", "max |cmd| after"
        );
        for r in timing {
            all_ok &= r.passed();
            let _ = writeln!(
                out,
                "{:32} {:>4}/{:<4} {:>17.2} {:>8.2}    {:>5.2} / {:<5.2}  {:>10.0} (≤ {:.0})  {}{}",
                r.fault,
                r.runs - r.detected,
                r.runs,
                r.rms_ratio_median,
                r.rms_ratio_worst,
                r.rms_worst_run.0,
                r.rms_worst_run.1,
                r.max_command_after,
                r.command_limit,
                if r.reasons.is_empty() { "none".into() } else { r.reasons.join(", ") },
                if r.passed() { "" } else { "  [NOT ridden through]" },
            );
        }
    }
    let _ = writeln!(
        out,
        "\nTicks count from the first tick whose inputs the fault changed; 0: the safe command leaves in that tick. Dropouts wait for limits.stale_after_s, frozen sensors for limits.max_identical_samples, a stopped gait for gait.stuck_timeout_s, a lost heartbeat for can.heartbeat_timeout_ms. Bus-off: the runtime is safe in the tick its controller reports it, but no quick stop reaches the drive, which holds its last setpoint (the max |cmd| shown) until its own watch of the runtime's heartbeat (0x1016, can.heartbeat_timeout_ms) stops it. A drive refusing the artifact's mode at start: counted from its SDO abort; it is never enabled."
    );
    let _ = writeln!(
        out,
        "{}",
        if all_ok {
            "Every fault detected for what it is, no command beyond the limit."
        } else {
            "NOT every fault detected for what it is within the runs, or a command beyond the limit."
        }
    );
    out
}

/// The bus load of one Markovian run over the simulated bus, as a note.
pub fn bus_load(gains: &CheckedGains, setup: &Setup) -> String {
    let run = experiment::run(gains, gains, &Setup { bus: true, record: false, ..*setup }, Actuation::Runtime(ControllerKind::Markovian));
    match run.traffic {
        Some(t) if t.ticks > 0 => {
            let (frames, bits) = (t.frames as f64 / t.ticks as f64, t.bits as f64 / t.ticks as f64);
            let capacity = gains.can.bitrate as f64 * gains.ts_s as f64;
            format!(
                "bus: {frames:.1} frames and {bits:.0} bits per {:.0} ms tick (without bit stuffing), {:.1} % of {} kbit/s",
                1e3 * gains.ts_s,
                100.0 * bits / capacity,
                gains.can.bitrate / 1000
            )
        }
        _ => "bus: no traffic recorded".into(),
    }
}

/// A recorded run's samples as MCAP telemetry (the channels exo-run writes,
/// with the true phase too): what Foxglove and PlotJuggler open.
pub fn run_mcap(samples: &[experiment::Sample]) -> Result<Vec<u8>, String> {
    use exo_runtime::host::mcap::{telemetry_file, TelemetryMessage};
    let messages: Vec<TelemetryMessage> = samples
        .iter()
        .map(|s| TelemetryMessage {
            t_s: s.t,
            leg: 0,
            supervisor: if s.running { "running" } else { "not running" },
            reason: String::new(),
            drive_link: "",
            drive_state: String::new(),
            phase: s.mode,
            mode: s.mode,
            true_phase: Some(s.true_mode),
            knee_angle_rad: s.knee_estimate as f32,
            knee_velocity_rad_s: s.dphi_h as f32,
            tau_i_nm: s.tau_i as f32,
            tau_r_nm: s.tau_r as f32,
            tau_r_desired_nm: Some(s.tau_r_desired as f32),
            tau_r_predicted_nm: Some(s.tau_r_predicted as f32),
            tau_r_repetitive_nm: Some(s.tau_r_repetitive as f32),
            motor_velocity_rad_s: s.motor_velocity as f32,
            command_rad_s: s.command as f32,
            link_velocity_rad_s: s.dphi_r as f32,
            imu_gravity_residual_rad: Some(s.imu_gravity_residual.map(|r| r as f32)),
            knee_drift_rad: Some(s.knee_drift as f32),
        })
        .collect();
    telemetry_file(&messages).map_err(|e| e.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A controller whose every phase has these figures.
    fn controller(mean: f64, std: f64, dphi: f64, rms: f64) -> ControllerReport {
        let row = |phase: &str| PhaseRow {
            phase: phase.into(),
            samples: 100,
            tau_i_mean: mean,
            tau_i_std: std,
            dphi_mean: dphi,
            dphi_std: 0.0,
            tau_i_rms: rms,
            tau_i_peak: 0.0,
        };
        ControllerReport {
            about: String::new(),
            phases: vec![row("LR"), row("ISW")],
            tau_i_rms: rms,
            tau_i_peak: 0.0,
            knee_rmse_rad: 0.0,
            phase_agreement: 1.0,
            command_peak: 0.0,
            tau_r_peak: 0.0,
            stopped_subjects: 0,
            first_stop: None,
            tau_i_rms_distribution: None,
        }
    }

    fn judged(m: ControllerReport, pid_rms: f64) -> ((Vec<String>, bool), (Vec<String>, bool)) {
        check_bars(&[("markovian", m), ("pid", controller(0.0, 0.0, 0.0, pid_rms))], Experiment::Gait)
    }

    #[test]
    fn the_bars_are_twelves_and_the_aims_are_judged_apart() {
        // Within every bar (1.0, 1.5, 0.05 rad, 0.7 × PID, 2.0 Nm) but
        // beyond the aims (0.5, 1.0): the bars hold, the aims do not.
        let ((bars, met), (aims, aims_met)) = judged(controller(0.9, 1.4, 0.04, 1.9), 1.9 / 0.69);
        assert!(met, "{bars:?}");
        assert!(!aims_met && aims.iter().filter(|a| a.starts_with("miss")).count() == 4, "{aims:?}");
        // Within the aims too.
        let (_, (_, aims_met)) = judged(controller(0.4, 0.9, 0.0, 1.0), 10.0);
        assert!(aims_met);
        // Each bar on its own fails the whole, naming itself.
        for (m, pid, what) in [
            (controller(1.1, 1.4, 0.0, 1.0), 10.0, "|mean τ_i| 1.10"),
            (controller(0.0, 1.6, 0.0, 1.0), 10.0, "std τ_i 1.60"),
            (controller(0.0, 1.0, 0.06, 1.0), 10.0, "|mean Δφ| 0.060"),
            (controller(0.0, 1.0, 0.0, 1.0), 1.0 / 0.71, "0.71 × PID"),
            (controller(0.0, 1.0, 0.0, 2.1), 10.0, "τ_i RMS 2.10 ≤ 2.0"),
        ] {
            let ((bars, met), _) = judged(m, pid);
            assert!(!met && bars.iter().any(|b| b.starts_with("FAIL") && b.contains(what)), "{what}: {bars:?}");
        }
        // A stop fails; over many subjects the median RMS is judged, not the mean.
        let stopped = ControllerReport { stopped_subjects: 1, ..controller(0.0, 1.0, 0.0, 1.0) };
        assert!(!judged(stopped, 10.0).0 .1);
        let spread = ControllerReport { tau_i_rms_distribution: Some([1.0, 2.1, 3.0]), ..controller(0.0, 1.0, 0.0, 1.9) };
        assert!(!judged(spread, 10.0).0 .1);
        let spread = ControllerReport { tau_i_rms_distribution: Some([1.0, 1.9, 3.0]), ..controller(0.0, 1.0, 0.0, 2.1) };
        assert!(judged(spread, 10.0).0 .1);
    }

    #[test]
    fn a_run_outside_the_bars_world_says_how_it_differs() {
        let default = Setup::new(Experiment::Gait, 60.0, 7);
        assert!(differs_from_the_bars_world(&default).is_empty());
        // More delay than the actuator's is still a world of the bars (≥ 1 tick).
        assert!(differs_from_the_bars_world(&Setup { delay_ticks: Some(3), seconds: 120.0, ..default }).is_empty());
        let short = Setup { seconds: 5.0, delay_ticks: Some(0), human_inertia: false, ..default };
        assert_eq!(differs_from_the_bars_world(&short), ["shorter than 60 s", "no command delay", "the massless human"]);
    }

    #[test]
    fn the_delay_bars_ask_no_stop_and_at_most_one_and_a_half_times_the_one_tick_rms() {
        let row = |d: u8, rms: f64, stopped: bool| DelayRow {
            delay_ticks: d,
            tau_i_rms: rms,
            stop: stopped.then(|| StopReport { t_s: 12.0, reason: "x".into(), name: "x".into() }),
        };
        let all = |bars: Vec<(bool, String)>| bars.len() == 3 && bars.iter().all(|(p, _)| *p);
        assert!(all(check_delay_bars(&[row(0, 0.9, false), row(1, 1.0, false), row(2, 1.5, false), row(3, 5.0, false)])));
        assert!(!all(check_delay_bars(&[row(1, 1.0, false), row(2, 1.51, false), row(3, 2.0, false)])));
        assert!(!all(check_delay_bars(&[row(1, 1.0, false), row(2, 1.2, true), row(3, 2.0, false)])));
        assert!(!all(check_delay_bars(&[row(1, 1.0, false), row(2, 1.2, false), row(3, 2.0, true)])));
        // Without the rows to judge, nothing is claimed.
        assert!(check_delay_bars(&[row(1, 1.0, false), row(2, 1.2, false)]).is_empty());
    }
}

//! `exo-lab simulate`: the paper's two experiments (Sec. IV) on the
//! simulated world of exo-sim, for the Markovian controller, the PID
//! baseline, two ablations and the motor switched off, per phase as in
//! Table II, over one or many simulated subjects: the runs and their report here; the
//! controllers compared in `lineup`, what they are judged against in `bars`,
//! the text and Markdown in `render`, the PID search in `pid_search`, the
//! fault campaign in `faults`.

mod bars;
mod faults;
mod lineup;
mod pid_search;
mod render;

pub use bars::{add_delay_sweep, check_delay_bars, PAPER_MARKOVIAN, PAPER_PID};
pub use faults::{fault_campaign, render_faults, FaultRow, TOLERATED_RMS_RATIO};
pub use lineup::{admittance, learnt_ablations, lineup, AdmittanceTuning, Entry, ADMITTANCE};
pub use pid_search::{render_pid_search, tune_pid, PidPoint, PID_SEARCH_SUBJECTS};
pub use render::{markdown, render};

use bars::{check_bars, differs_from_the_bars_world};
use exo_runtime::core::control::ControllerKind;
use exo_runtime::CheckedGains;
use exo_sim::experiment::{self, Actuation, Stop};
use exo_sim::metrics::Metrics;
use exo_sim::setup::{Experiment, Setup};
use rayon::prelude::*;
use serde::Serialize;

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

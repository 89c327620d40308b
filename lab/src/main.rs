//! `exo-lab`: the lab's command line — the paper's experiments on the
//! simulated world, the report folder, the analysis of recorded runs,
//! replay and gait calibration of recorded trials, the fault campaign.
//!
//! Exit codes: 0 success, 1 a design refused by a proof, 2 bad input,
//! unreadable files or usage, 3 a solver failure (no verdict).

use clap::{Parser, Subcommand};
use exo_lab::{analyze, identify, plots, replay, simulate};
use exo_runtime::CheckedGains;
use exo_synth::cli::{input, load_subject, read_artifact, Failure, Output};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "exo-lab",
    version,
    about = "The lab of the Markovian transparency controller: simulated experiments, reports, analysis of recorded runs, replay and calibration",
    long_about = "Runs the paper's experiments (Sec. IV) on the simulated world of exo-sim through the \
runtime's own tick, writes report folders with figures, analyses recorded runs (exo-run's MCAP \
logs), replays recorded IMU trials through the runtime's estimator and gait detector, and proposes \
the detector's thresholds. A subject file \
(.toml) is compiled and proved first, as `exo-synth build` would; an artifact (.gains) is read as \
the runtime would.",
    after_help = "Examples:\n  exo-lab simulate gains/paper.toml                  # Table II per controller\n  exo-lab simulate gains/paper.toml --subjects 20    # Monte Carlo over 20 simulated subjects\n  exo-lab simulate gains/paper.gains --faults        # the fault campaign\n  exo-lab report gains/paper.toml --out target/report\n  exo-lab analyze run.mcap --out target/run         # a recorded run: table, stops, events, figures\n  exo-lab simulate gains/paper-physical.gains --bench --mcap bench.mcap\n  exo-lab identify bench.mcap -o my-robot.toml       # the robot and drive fitted to a bench recording\n  exo-lab replay trial.csv --artifact gains/paper.gains -o out.csv\n  exo-lab calibrate-gait walk.csv --artifact gains/paper.gains"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run the paper's experiments (Sec. IV) on the simulated world and print
    /// the per-phase table of every controller beside the paper's Table II.
    ///
    /// Controllers: the artifact's Markovian cascade, the PID baseline (its
    /// gains from [baseline.pid]; `--tune-pid` searches them), the ablations
    /// (synthesised from FILE when it is a .toml: MJLS LQR without the
    /// uncertainty model, the paper's R-LQR, one LQR for a single mode) and
    /// the motor switched off. Each simulated subject is drawn within the
    /// mismatch of the design values; all controllers meet the same subjects.
    /// Figures are taken after a 3 s warm-up, per true phase.
    Simulate {
        /// Subject parameter file (.toml, compiled first) or artifact (.gains).
        file: PathBuf,
        #[command(flatten)]
        sim: SimArgs,
        /// Search the PID baseline's gains (grid, seed 1) and print the best as TOML.
        #[arg(long)]
        tune_pid: bool,
        /// Run the fault campaign instead: every fault class injected into
        /// `--subjects` gait runs (default 20 when 1); prints time to the safe
        /// state and the largest command after the fault.
        #[arg(long)]
        faults: bool,
        /// Print one JSON object on standard output instead of the tables.
        #[arg(long)]
        json: bool,
        /// Run a scenario of a whole walk instead of steady gait, with one
        /// artifact and one arming: stand (quiet standing, 60 s), start-stop
        /// (stops anywhere in the cycle, mid-swing too), speeds (every speed
        /// class the drive can follow, step and ramp changes), too-fast (the
        /// first class it cannot), trip (the swing knee arrested for 150 ms),
        /// free (the paper's free movements while standing), session (5
        /// minutes of all of them). Each has its own length (--seconds does
        /// not apply); the speed classes need the subject file (.toml).
        /// Prints per controller the stops, τ_i RMS per activity, the peak
        /// after transitions and the learnt terms after a stop.
        #[arg(long, value_parser = scenario_names(), conflicts_with_all = ["faults", "tune_pid"])]
        scenario: Option<String>,
        /// Record the bench procedure of FILE's robot instead, with no person
        /// attached, to --mcap (required): the cuff bolted to the bench through
        /// the F/T while velocity ramps wind the spring, then the link free
        /// under a chirp and steps of the velocity command, through the real
        /// drive model with the sensors' noise. `exo-lab identify` fits the
        /// robot to it. Prints the world's true values.
        #[arg(long, requires = "mcap", conflicts_with_all = ["faults", "tune_pid", "scenario"])]
        bench: bool,
    },
    /// Fit the robot and drive to a bench recording (`simulate --bench`, or
    /// the same channels from a real bench): K_s from the blocked stage; J_r,
    /// B_r, the link's Coulomb friction and weight moment, J_w and the
    /// motor's friction from the free stage; the velocity loop's first-order
    /// bandwidth and the command's delay. Each with a 95 % interval. Refuses a
    /// recording whose drive saturated, whose stages are missing, or whose
    /// link does not move as one body on the spring.
    Identify {
        /// The bench recording (MCAP with /bench/setup and /bench).
        recording: PathBuf,
        /// Write a robot file ([robot] and [actuator], with provenance) for
        /// `exo-synth new --robot`. Never overwrites.
        #[arg(short, long)]
        out: Option<PathBuf>,
        /// The link's mass, weighed [kg]: splits the identified m_r d_r.
        #[arg(long)]
        link_mass: Option<f64>,
        /// Print one JSON object: `robot.{k_s, j_r, b_r, j_w, m_r_d_r, coulomb_r_nm,
        /// motor_friction_nm}` and `actuator.{velocity_loop_bandwidth_hz}` as
        /// `{value, ci95}`, `actuator.command_delay_ticks`, and the fits.
        #[arg(long)]
        json: bool,
    },
    /// Run `simulate` and write a folder a person can open: README.md with the
    /// tables, report.json, the time course of each controller (torques, the
    /// learnt terms of τ_r desired, velocities, command, modes; the paper's
    /// Figs. 3–5) and per-phase bars, as SVG and PNG.
    Report {
        /// Subject parameter file (.toml) or artifact (.gains).
        file: PathBuf,
        /// Output folder (created).
        #[arg(long)]
        out: PathBuf,
        #[command(flatten)]
        sim: SimArgs,
        /// Seconds shown in the time-course figures (the end of the first subject's run).
        #[arg(long, default_value_t = 8.0)]
        window: f64,
        /// Report a scenario of a whole walk instead (the names of `simulate
        /// --scenario`): README.md with its table, report.json, the whole
        /// scenario's time course of the subject whose worst transition was
        /// the worst (Markovian and PID, every transition marked) and a
        /// close-up of that transition: what the wearer felt there.
        #[arg(long, value_parser = scenario_names())]
        scenario: Option<String>,
    },
    /// Analyse a recorded run: exo-run's MCAP log (`--mcap`), the lab's
    /// (`simulate --mcap`) or exo-nodes'.
    ///
    /// Prints per leg τ_i per detected gait phase while the leg was running,
    /// beside the paper's Table II (a real run has no true phase; a simulated
    /// one's agreement with it is given), the tick timing, every state of the
    /// supervisor with its reason in words, and the events the console
    /// printed (the operator's commands, drive faults, how each stop ended).
    /// With --out, a timeline per leg (torques, knee, motor, phase; stops and
    /// commands marked) and the per-phase table as SVG and PNG.
    Analyze {
        /// The MCAP log.
        run: PathBuf,
        /// Folder for the figures (created).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Print one JSON object instead of the tables.
        #[arg(long)]
        json: bool,
    },
    /// Run the runtime's estimator and gait detector over a recorded trial.
    ///
    /// TRIAL.csv columns: `t_s`, then for `<p>` in thigh, shank, foot:
    /// `<p>_gyr_x,<p>_gyr_y,<p>_gyr_z` [rad/s] and `<p>_acc_x,<p>_acc_y,<p>_acc_z`
    /// [m/s²]. Writes per sample: t_s, knee angle and velocity, ankle angular
    /// acceleration, gait phase. Joint axes and filter settings come from the artifact.
    Replay {
        trial: PathBuf,
        /// Artifact whose estimator and gait settings to use.
        #[arg(long)]
        artifact: PathBuf,
        /// Output CSV (default: standard output).
        #[arg(short, long)]
        out: Option<PathBuf>,
    },
    /// Propose gait-detector thresholds (R1, R2, foot-rate events, dwell,
    /// timeout) from a walking trial, printed as a `[gait]` TOML section.
    ///
    /// With `--simulated` instead of a trial, calibrate from a labelled
    /// trial of the simulated 2 km/h gait (exo-sim's normative curves, the
    /// true phase of every sample): levels at the labelled events and the
    /// timed boundaries at their median fractions. This is how the values
    /// in gains/paper.toml were made.
    CalibrateGait {
        /// Walking trial, same columns as `replay` (not with --simulated).
        #[arg(required_unless_present = "simulated")]
        trial: Option<PathBuf>,
        /// Artifact whose estimator settings and joint axes to use.
        #[arg(long)]
        artifact: PathBuf,
        /// Calibrate from a labelled simulated gait trial instead.
        #[arg(long, conflicts_with = "trial")]
        simulated: bool,
        /// Seed and length of the simulated trial.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        #[arg(long, default_value_t = 120.0)]
        seconds: f64,
    },
}

/// The simulated experiment, shared by `simulate` and `report`.
#[derive(clap::Args)]
struct SimArgs {
    /// `gait` (2 km/h treadmill, detected phases) or `free` (random
    /// movements, the chain's mode sequence given to the controller).
    #[arg(long, value_enum, default_value_t = ExperimentArg::Gait)]
    experiment: ExperimentArg,
    /// Simulated time per run [s].
    #[arg(long, default_value_t = 60.0)]
    seconds: f64,
    /// Seed of the first subject (subject i uses seed + i).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Relative half-width of the human and attachment parameter draws.
    #[arg(long, default_value_t = 0.2)]
    mismatch: f64,
    /// Relative half-width of the robot parameter draws (identified on the bench).
    #[arg(long, default_value_t = 0.05)]
    robot_mismatch: f64,
    /// Number of simulated subjects (Monte Carlo), run in parallel.
    #[arg(long, default_value_t = 1)]
    subjects: usize,
    /// Perfect sensors (no noise, bias, offset or quantisation).
    #[arg(long)]
    ideal_sensors: bool,
    /// The world's drive: `velocity-loop` (the real drive: a PI velocity loop
    /// with the actuator's current and voltage limits and gear losses) or
    /// `paper` (the paper's model τ_m = B_w ω_cmd, an ideal gear; for comparison).
    #[arg(long, value_enum, default_value_t = DriveArg::VelocityLoop)]
    drive: DriveArg,
    /// Ticks between a command and the drive acting on it (default: the
    /// actuator's `command_delay_ticks`).
    #[arg(long, value_parser = clap::value_parser!(u8).range(0..=10))]
    delay_ticks: Option<u8>,
    /// The paper's massless human instead of a shank with Winter's mass and inertia.
    #[arg(long)]
    massless_human: bool,
    /// Gait only: the hip ad/abducts by ± this much [rad] once per stride, so
    /// the whole leg rolls out of the sagittal plane (walking shows about
    /// ±0.09 rad: Perry & Burnfield 2010). Only the IMUs see it.
    #[arg(long, default_value_t = 0.0)]
    hip_adduction: f64,
    /// Carry every sensor sample and the command over the simulated CAN bus
    /// (DBC sensor frames, a simulated EPOS over CANopen) and report the bus load.
    #[arg(long)]
    bus: bool,
    /// Gait: give every controller the mode of the true gait phase instead
    /// of the detector's (the detector's errors out of a comparison of
    /// designs; the detector still runs and still feeds the gait predictor).
    #[arg(long)]
    true_phase: bool,
    /// Also write the Markovian run of the first subject as MCAP telemetry
    /// here (channel /telemetry, JSON: what Foxglove and PlotJuggler open).
    #[arg(long)]
    mcap: Option<PathBuf>,
}

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum DriveArg {
    VelocityLoop,
    Paper,
}

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum ExperimentArg {
    Gait,
    Free,
}

impl SimArgs {
    fn setup(&self) -> Result<exo_sim::setup::Setup, Failure> {
        if !(self.seconds.is_finite() && self.seconds > 0.0 && self.seconds <= 86_400.0) {
            return Err(input(format!("--seconds must be within 0 and 86400 (got {})", self.seconds)));
        }
        for (name, v) in [("mismatch", self.mismatch), ("robot-mismatch", self.robot_mismatch)] {
            if !(v.is_finite() && (0.0..0.9).contains(&v)) {
                return Err(input(format!("--{name} must be within 0 and 0.9 (got {v})")));
            }
        }
        if self.subjects == 0 || self.subjects > 10_000 {
            return Err(input("--subjects must be within 1 and 10000"));
        }
        let experiment = match self.experiment {
            ExperimentArg::Gait => exo_sim::setup::Experiment::Gait,
            ExperimentArg::Free => exo_sim::setup::Experiment::Free,
        };
        let mut setup = exo_sim::setup::Setup::new(experiment, self.seconds, self.seed);
        setup.mismatch = exo_sim::world::Mismatch { human: self.mismatch, robot: self.robot_mismatch };
        if self.ideal_sensors {
            setup.sensors = exo_sim::sensors::SensorConfig::ideal();
        }
        setup.drive = match self.drive {
            DriveArg::VelocityLoop => exo_sim::world::DriveModel::VelocityLoop,
            DriveArg::Paper => exo_sim::world::DriveModel::Paper,
        };
        setup.delay_ticks = self.delay_ticks;
        setup.human_inertia = !self.massless_human;
        if !(self.hip_adduction.is_finite() && (0.0..=0.3).contains(&self.hip_adduction)) {
            return Err(input(format!("--hip-adduction must be within 0 and 0.3 rad (got {})", self.hip_adduction)));
        }
        setup.hip_adduction_rad = self.hip_adduction;
        setup.bus = self.bus;
        setup.true_phase = self.true_phase;
        Ok(setup)
    }
}

/// Compile or read FILE, the lineup, and every run, with a progress bar.
fn simulate_file(file: &Path, sim: &SimArgs, quiet: bool) -> Result<(CheckedGains, Vec<simulate::Entry>, simulate::Report), Failure> {
    let setup = sim.setup()?;
    let gains = read_artifact(file)?.gains;
    let subject = if file.extension().is_some_and(|e| e == "toml") { Some(load_subject(file)?) } else { None };
    let mut notes = Vec::new();
    let entries = simulate::lineup(&gains, subject.as_ref(), &mut notes);
    if setup.bus {
        notes.push(simulate::bus_load(&gains, &setup));
    }
    let bar = progress_bar((entries.len() * sim.subjects) as u64, quiet);
    let runs = simulate::simulate(&gains, &entries, &setup, sim.subjects, &|| bar.inc(1));
    bar.finish_and_clear();
    let mut report = simulate::report(&entries, &runs, &setup, sim.subjects, notes);
    report.feasibility = subject.as_ref().map(exo_synth::feasibility::check);
    Ok((gains, entries, report))
}

/// A progress bar on standard error (hidden when it is not a terminal or
/// the output is JSON).
fn progress_bar(len: u64, quiet: bool) -> indicatif::ProgressBar {
    if quiet {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::new(len);
    if let Ok(style) = indicatif::ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} runs, {eta} left") {
        bar.set_style(style.progress_chars("=> "));
    }
    bar.set_message("simulating");
    bar
}

fn json<T: serde::Serialize>(value: &T) -> Result<String, Failure> {
    serde_json::to_string_pretty(value).map_err(|e| input(e.to_string()))
}

fn cmd_simulate(file: &Path, sim: &SimArgs, tune_pid: bool, faults: bool, as_json: bool, out: &mut Output) -> Result<u8, Failure> {
    if faults {
        let gains = read_artifact(file)?.gains;
        let setup = sim.setup()?;
        let seeds = if sim.subjects == 1 { 20 } else { sim.subjects };
        let bar = progress_bar((exo_sim::faults::Fault::all().len() * seeds) as u64, as_json);
        let rows = simulate::fault_campaign(&gains, &setup, seeds, &|| bar.inc(1));
        bar.finish_and_clear();
        out.text(&if as_json { json(&rows)? + "\n" } else { simulate::render_faults(&rows, seeds) });
        // A campaign passes only if every fault was caught for what it is.
        return Ok(if rows.iter().all(simulate::FaultRow::passed) { 0 } else { 1 });
    }
    if tune_pid {
        let gains = read_artifact(file)?.gains;
        let setup = sim.setup()?;
        out.text(&simulate::render_pid_search(&simulate::tune_pid(&gains, &setup), &setup));
        return Ok(0);
    }
    let (gains, entries, r) = simulate_file(file, sim, as_json)?;
    if let Some(path) = &sim.mcap {
        write_mcap(&gains, &entries, sim, path)?;
    }
    out.text(&if as_json { json(&r)? + "\n" } else { simulate::render(&r) });
    Ok(no_data_status(&r))
}

/// The scenarios' names, for `--scenario`.
fn scenario_names() -> clap::builder::PossibleValuesParser {
    clap::builder::PossibleValuesParser::new(exo_sim::scenario::ScenarioName::ALL.map(|n| n.name()))
}

/// A scenario run from the command line: the artifact, the lineup (with the
/// learnt terms' ablations), the setup and the report.
fn scenario_run(
    file: &Path,
    sim: &SimArgs,
    name: &str,
    quiet: bool,
) -> Result<(CheckedGains, Vec<simulate::Entry>, exo_sim::setup::Setup, exo_lab::scenarios::ScenarioReport), Failure> {
    use exo_sim::scenario::ScenarioName;
    let name = ScenarioName::parse(name).ok_or_else(|| input(format!("--scenario: no scenario named {name}")))?;
    if sim.experiment != ExperimentArg::Gait {
        return Err(input("--scenario runs the walking artifact's world: it does not take --experiment free (the free scenario is the free movements with the walking artifact)"));
    }
    let base = sim.setup()?;
    let gains = read_artifact(file)?.gains;
    let subject = if file.extension().is_some_and(|e| e == "toml") { Some(load_subject(file)?) } else { None };
    let mut notes = Vec::new();
    let followable = match &subject {
        Some(s) => exo_lab::scenarios::followable(s),
        None => {
            if matches!(name, ScenarioName::Speeds | ScenarioName::TooFast | ScenarioName::Session) {
                return Err(input(format!(
                    "{}: the {} scenario needs the subject file (.toml): which speed classes the drive can follow comes from its feasibility check",
                    file.display(),
                    name.name()
                )));
            }
            notes.push("an artifact was given: only its declared speed class is walked".into());
            let mut f = [false; 5];
            f[gains.gait_demand.speed_class as usize] = true;
            f
        }
    };
    if name == ScenarioName::TooFast && followable.iter().all(|&f| f) {
        return Err(input(format!("{}: the drive can follow every speed class: there is no too-fast gait to walk", file.display())));
    }
    let mut entries = simulate::lineup(&gains, subject.as_ref(), &mut notes);
    // What each learnt term buys and costs through the scenario, beside the lineup's ablations.
    entries.splice(1..1, simulate::learnt_ablations(&gains));
    let setup = exo_lab::scenarios::scenario_setup(&base, name, followable);
    let bar = progress_bar((entries.len() * sim.subjects) as u64, quiet);
    let report = exo_lab::scenarios::run(&gains, &entries, &setup, sim.subjects, notes, &|| bar.inc(1));
    bar.finish_and_clear();
    Ok((gains, entries, setup, report))
}

fn cmd_scenario(file: &Path, sim: &SimArgs, name: &str, as_json: bool, out: &mut Output) -> Result<u8, Failure> {
    let (_, _, _, report) = scenario_run(file, sim, name, as_json)?;
    out.text(&if as_json { json(&report)? + "\n" } else { exo_lab::scenarios::render(&report) });
    Ok(0)
}

/// How much of the run a close-up of a transition shows before and after it [s].
const CLOSE_UP_S: (f64, f64) = (1.5, 2.5);

fn cmd_scenario_report(file: &Path, dir: &Path, sim: &SimArgs, name: &str, out: &mut Output) -> Result<u8, Failure> {
    plots::load_font().map_err(|e| input(e.to_string()))?;
    let (gains, entries, setup, report) = scenario_run(file, sim, name, false)?;
    std::fs::create_dir_all(dir).map_err(|e| input(format!("{}: cannot create: {e}", dir.display())))?;
    let fail = |what: &str, e: &dyn std::fmt::Display| input(format!("{}: cannot write {what}: {e}", dir.display()));
    // The subject of the Markovian controller's worst transition, run again recorded.
    let markovian = &report.order[0].1;
    let worst = markovian
        .runs
        .iter()
        .enumerate()
        .filter(|(_, r)| r.transition_peak_tau_i.is_finite())
        .max_by(|a, b| a.1.transition_peak_tau_i.total_cmp(&b.1.transition_peak_tau_i))
        .map_or((0, f64::NAN), |(i, r)| (i, r.worst_transition_t));
    let seed = setup.seed + worst.0 as u64;
    let shown: Vec<&simulate::Entry> = entries.iter().filter(|e| e.name == "markovian" || e.name == "pid").collect();
    let runs: Vec<(&str, exo_sim::experiment::Run)> = shown
        .iter()
        .map(|e| (e.name, exo_sim::experiment::run(&gains, &e.gains, &exo_sim::setup::Setup { seed, ..setup }, e.actuation)))
        .collect();
    let marks: Vec<(f64, &str)> = runs[0].1.transitions.iter().map(|t| (t.t, t.kind.name())).collect();
    let whole: Vec<(&str, &[exo_sim::experiment::Sample])> = runs.iter().map(|(n, r)| (*n, r.samples.as_slice())).collect();
    let title = format!("{} scenario, subject {} (seed {seed})", report.scenario, worst.0 + 1);
    let stem = format!("scenario_{}", report.scenario);
    plots::write_scenario_timeline(dir, &stem, &title, &whole, &marks).map_err(|e| fail(&stem, &e))?;
    let mut figures = vec![stem];
    if worst.1.is_finite() {
        let window = |s: &[exo_sim::experiment::Sample]| -> Vec<exo_sim::experiment::Sample> {
            s.iter().filter(|x| x.t >= worst.1 - CLOSE_UP_S.0 && x.t <= worst.1 + CLOSE_UP_S.1).copied().collect()
        };
        let close: Vec<(&str, Vec<exo_sim::experiment::Sample>)> = runs.iter().map(|(n, r)| (*n, window(&r.samples))).collect();
        let close: Vec<(&str, &[exo_sim::experiment::Sample])> = close.iter().map(|(n, s)| (*n, s.as_slice())).collect();
        let stem = format!("worst_transition_{}", report.scenario);
        let what = markovian.worst_transition.clone().unwrap_or_default();
        plots::write_scenario_timeline(dir, &stem, &format!("the worst transition: {what}"), &close, &marks)
            .map_err(|e| fail(&stem, &e))?;
        figures.push(stem);
    }
    std::fs::write(dir.join("report.json"), json(&report)?).map_err(|e| fail("report.json", &e))?;
    let readme = exo_lab::scenarios::markdown(&report, &file.display().to_string(), &command_line(), &figures);
    std::fs::write(dir.join("README.md"), readme).map_err(|e| fail("README.md", &e))?;
    out.line(&format!("wrote {} (README.md, report.json, {} figures as SVG and PNG)", dir.display(), figures.len()));
    Ok(0)
}

/// Exit 1 with a message when the report has nothing to judge somewhere:
/// no data never passes.
fn no_data_status(r: &simulate::Report) -> u8 {
    if r.no_data.is_empty() {
        return 0;
    }
    eprintln!(
        "error: no samples for {} (the measured window is {} s; a phase needs at least one step in it): the run is incomplete and nothing in it passes",
        r.no_data.join(", "),
        r.seconds
    );
    1
}

/// The first subject's Markovian run, recorded, as MCAP at `path`.
fn write_mcap(gains: &CheckedGains, entries: &[simulate::Entry], sim: &SimArgs, path: &Path) -> Result<(), Failure> {
    let setup = exo_sim::setup::Setup { record: true, ..sim.setup()? };
    let e = &entries[0];
    let run = exo_sim::experiment::run(gains, &e.gains, &setup, e.actuation);
    let bytes = simulate::run_mcap(&run.samples).map_err(|er| input(format!("{}: cannot write MCAP: {er}", path.display())))?;
    std::fs::write(path, bytes).map_err(|er| input(format!("{}: cannot write: {er}", path.display())))
}

fn cmd_report(file: &Path, dir: &Path, sim: &SimArgs, window: f64, out: &mut Output) -> Result<u8, Failure> {
    if !(window.is_finite() && window > 0.0) {
        return Err(input(format!("--window must be a positive number of seconds (got {window})")));
    }
    plots::load_font().map_err(|e| input(e.to_string()))?;
    let (gains, entries, mut r) = simulate_file(file, sim, false)?;
    if sim.experiment == ExperimentArg::Gait {
        let sweep = simulate::delay_sweep(&gains, &sim.setup()?);
        simulate::add_delay_sweep(&mut r, sweep);
    }
    std::fs::create_dir_all(dir).map_err(|e| input(format!("{}: cannot create: {e}", dir.display())))?;
    let fail = |what: &str, e: &dyn std::fmt::Display| input(format!("{}: cannot write {what}: {e}", dir.display()));
    let setup = exo_sim::setup::Setup { record: true, ..sim.setup()? };
    let mut figures = Vec::new();
    for e in &entries {
        let run = exo_sim::experiment::run(&gains, &e.gains, &setup, e.actuation);
        let from = (setup.seconds - window).max(0.0);
        let shown: Vec<_> = run.samples.iter().filter(|s| s.t >= from).copied().collect();
        let stem = format!("timeline_{}", e.name);
        plots::write_timeline(dir, &stem, e.name, &shown).map_err(|er| fail(&stem, &er))?;
        figures.push(stem);
    }
    let named: Vec<(&str, &simulate::ControllerReport)> = r.summaries.iter().map(|(n, c)| (*n, c)).collect();
    plots::write_phase_bars(dir, &named).map_err(|er| fail("phase bars", &er))?;
    figures.extend(["phases_tau_i".to_string(), "phases_dphi".to_string()]);
    std::fs::write(dir.join("report.json"), json(&r)?).map_err(|e| fail("report.json", &e))?;
    write_mcap(&gains, &entries, sim, &dir.join("run.mcap"))?;
    std::fs::write(dir.join("README.md"), simulate::markdown(&r, &file.display().to_string(), &command_line(), &figures))
        .map_err(|e| fail("README.md", &e))?;
    out.line(&format!("wrote {} (README.md, report.json, run.mcap, {} figures as SVG and PNG)", dir.display(), figures.len()));
    Ok(no_data_status(&r))
}

fn cmd_bench(file: &Path, sim: &SimArgs, out: &mut Output) -> Result<u8, Failure> {
    let Some(path) = sim.mcap.as_deref() else { return Err(input("--bench needs --mcap FILE")) };
    let g = read_artifact(file)?.gains;
    let world = exo_sim::world::Subject::nominal(&g);
    let sensors = if sim.ideal_sensors { exo_sim::sensors::SensorConfig::ideal() } else { exo_sim::sensors::SensorConfig::typical() };
    let o = exo_sim::bench::BenchOptions {
        sensors,
        ts_s: g.ts_s as f64,
        delay_ticks: sim.delay_ticks.unwrap_or(g.actuator.command_delay_ticks) as usize,
        max_tau_r_nm: g.limits.max_tau_r_nm as f64,
        max_motor_velocity_rad_s: g.limits.max_motor_velocity_rad_s as f64,
        seed: sim.seed,
        person_attached: false,
    };
    let (samples, t) = exo_sim::bench::run(&world, &o);
    let setup = identify::Setup {
        ts_s: o.ts_s,
        robot: g.robot,
        actuator: g.actuator.clone(),
        max_tau_r_nm: o.max_tau_r_nm,
        max_motor_velocity_rad_s: o.max_motor_velocity_rad_s,
    };
    let rows: Vec<identify::Row> = samples.iter().map(identify::Row::from).collect();
    let bytes = identify::write_mcap(&setup, &rows).map_err(|e| input(format!("{}: cannot write MCAP: {e}", path.display())))?;
    std::fs::write(path, bytes).map_err(|e| input(format!("{}: cannot write: {e}", path.display())))?;
    out.line(&format!(
        "wrote {}: the bench procedure ({:.0} s, {} ticks) on {}'s robot. The world's values: j_r = {}, b_r = {}, k_s = {}, j_w = {}, m_r d_r = {} kg m, the drive a PI velocity loop tuned for {} Hz, {} tick(s) of command delay",
        path.display(),
        exo_sim::bench::duration_s(),
        rows.len(),
        g.subject.as_str(),
        t.j_r,
        t.b_r,
        t.k_s,
        t.j_w,
        t.m_r_d_r,
        t.loop_bandwidth_hz,
        t.delay_ticks
    ));
    Ok(0)
}

fn cmd_identify(
    recording: &Path,
    robot_out: Option<&Path>,
    link_mass: Option<f64>,
    as_json: bool,
    out: &mut Output,
) -> Result<u8, Failure> {
    let bytes = std::fs::read(recording).map_err(|e| input(format!("{}: cannot read: {e}", recording.display())))?;
    let (setup, rows) = identify::read_mcap(&bytes).map_err(|e| input(format!("{}: {e}", recording.display())))?;
    // A refusal is the recording's verdict (exit 1), as a proof's is the design's.
    let id = match identify::identify(&setup, &rows) {
        Ok(id) => id,
        Err(e) => {
            eprintln!("error: {}: refused: {e}", recording.display());
            return Ok(1);
        }
    };
    if let Some(path) = robot_out {
        use sha2::Digest as _;
        let sha: String = sha2::Sha256::digest(&bytes).iter().map(|b| format!("{b:02x}")).collect();
        let date = identify::today();
        let text = identify::robot_file(
            &setup,
            &id,
            &identify::Provenance { recording: &recording.display().to_string(), sha256: &sha, date: &date },
            link_mass,
        )
        .map_err(input)?;
        let mut f = std::fs::OpenOptions::new().write(true).create_new(true).open(path).map_err(|e| {
            input(if e.kind() == std::io::ErrorKind::AlreadyExists {
                format!("{}: exists; identify never overwrites", path.display())
            } else {
                format!("{}: cannot create: {e}", path.display())
            })
        })?;
        std::io::Write::write_all(&mut f, text.as_bytes()).map_err(|e| input(format!("{}: cannot write: {e}", path.display())))?;
        if !as_json {
            eprintln!("wrote {}; next: exo-synth new --robot {} …", path.display(), path.display());
        }
    }
    if as_json {
        let v = serde_json::json!({
            "robot": {
                "k_s": id.k_s, "j_r": id.j_r, "b_r": id.b_r, "j_w": id.j_w, "m_r_d_r": id.m_r_d_r,
                "coulomb_r_nm": id.coulomb_r_nm, "motor_friction_nm": id.motor_friction_nm, "ft_offset_nm": id.ft_offset_nm,
            },
            "actuator": { "velocity_loop_bandwidth_hz": id.velocity_loop_bandwidth_hz, "command_delay_ticks": id.command_delay_ticks },
            "delay_residuals": id.delay_residuals,
            "fits": id.fits,
        });
        out.text(&(json(&v)? + "\n"));
    } else {
        out.text(&identify::render(&id, &recording.display().to_string()));
    }
    Ok(0)
}

fn cmd_analyze(run: &Path, dir: Option<&Path>, as_json: bool, out: &mut Output) -> Result<u8, Failure> {
    let bytes = std::fs::read(run).map_err(|e| input(format!("{}: cannot read: {e}", run.display())))?;
    let rec = analyze::read(&bytes).map_err(|e| input(format!("{}: {e}", run.display())))?;
    let a = analyze::analyze(&rec);
    let mut figures = Vec::new();
    if let Some(dir) = dir {
        plots::load_font().map_err(|e| input(e.to_string()))?;
        std::fs::create_dir_all(dir).map_err(|e| input(format!("{}: cannot create: {e}", dir.display())))?;
        for leg in &a.legs {
            let stem = format!("leg{}_timeline", leg.leg);
            let marks = analyze::marks(&a, leg);
            let marks: Vec<plots::Mark> = marks.iter().map(|(t, l)| (*t, l.as_str())).collect();
            let samples = analyze::samples(&rec.legs[&leg.leg]);
            plots::write_recorded_timeline(dir, &stem, &format!("leg {}", leg.leg), &samples, &marks)
                .map_err(|e| input(format!("{}: cannot write {stem}: {e}", dir.display())))?;
            figures.push(dir.join(format!("{stem}.svg")));
        }
        let json_path = dir.join("analysis.json");
        std::fs::write(&json_path, json(&a)?).map_err(|e| input(format!("{}: cannot write: {e}", json_path.display())))?;
    }
    if as_json {
        out.text(&(json(&a)? + "\n"));
    } else {
        out.text(&analyze::render(&a, &run.display().to_string()));
        if let Some(dir) = dir {
            let n = figures.len();
            out.line(&format!(
                "\nwrote {} (analysis.json, {n} timeline figure{} as SVG and PNG)",
                dir.display(),
                if n == 1 { "" } else { "s" }
            ));
        }
    }
    Ok(0)
}

fn cmd_replay(trial: &Path, artifact: &Path, csv_out: Option<&Path>, out: &mut Output) -> Result<u8, Failure> {
    let g = read_artifact(artifact)?.gains;
    let rows = replay::read_trial(trial).map_err(input)?;
    let check = replay::check_trial(&g, &rows).map_err(|e| input(format!("{}: {e}", trial.display())))?;
    for w in &check.warnings {
        eprintln!("warning: {}: {w}", trial.display());
    }
    let csv = replay::to_csv(&g, &replay::replay_with_restarts(&g, &g.gait, &rows, &check.restarts));
    match csv_out {
        Some(o) => {
            std::fs::write(o, csv).map_err(|e| input(format!("{}: cannot write: {e}", o.display())))?;
            eprintln!("wrote {} ({} samples)", o.display(), rows.len());
        }
        None => out.text(&csv),
    }
    Ok(0)
}

fn cmd_calibrate_gait(
    trial: Option<&Path>,
    artifact: &Path,
    simulated: bool,
    seed: u64,
    seconds: f64,
    out: &mut Output,
) -> Result<u8, Failure> {
    let g = read_artifact(artifact)?.gains;
    if simulated {
        if !(seconds.is_finite() && (10.0..=36_000.0).contains(&seconds)) {
            return Err(input(format!("--seconds must be within 10 and 36000 (got {seconds})")));
        }
        let (rates, phases) = exo_sim::motion::labelled_foot_rate(seed, seconds, g.ts_s as f64, 0.03, 0.05);
        let gait = replay::calibrate_labelled(&g.gait, &rates, &phases, g.ts_s).map_err(input)?;
        out.line(&format!("# calibrated by `exo-lab calibrate-gait --simulated --seed {seed} --seconds {seconds}` (simulated 2 km/h gait, 3 % stride variability, 0.05 rad/s gyro noise)"));
        out.text(&replay::gait_toml(&gait));
        return Ok(0);
    }
    let trial = trial.ok_or_else(|| input("a TRIAL.csv or --simulated is needed"))?;
    let rows = replay::read_trial(trial).map_err(input)?;
    let check = replay::check_trial(&g, &rows).map_err(|e| input(format!("{}: {e}", trial.display())))?;
    for w in &check.warnings {
        eprintln!("warning: {}: {w}", trial.display());
    }
    let c = replay::calibrate(&g, &rows).map_err(|e| input(format!("{}: {e}", trial.display())))?;
    out.text(&replay::calibration_toml(&c));
    Ok(0)
}

fn run(cli: Cli, out: &mut Output) -> Result<u8, Failure> {
    match cli.command {
        Command::Simulate { file, sim, bench: true, .. } => cmd_bench(&file, &sim, out),
        Command::Simulate { file, sim, scenario: Some(name), json, .. } => cmd_scenario(&file, &sim, &name, json, out),
        Command::Simulate { file, sim, tune_pid, faults, json, scenario: None, .. } => {
            cmd_simulate(&file, &sim, tune_pid, faults, json, out)
        }
        Command::Identify { recording, out: path, link_mass, json } => cmd_identify(&recording, path.as_deref(), link_mass, json, out),
        Command::Report { file, out: dir, sim, scenario: Some(name), .. } => cmd_scenario_report(&file, &dir, &sim, &name, out),
        Command::Report { file, out: dir, sim, window, scenario: None } => cmd_report(&file, &dir, &sim, window, out),
        Command::Analyze { run, out: dir, json } => cmd_analyze(&run, dir.as_deref(), json, out),
        Command::Replay { trial, artifact, out: csv } => cmd_replay(&trial, &artifact, csv.as_deref(), out),
        Command::CalibrateGait { trial, artifact, simulated, seed, seconds } => {
            cmd_calibrate_gait(trial.as_deref(), &artifact, simulated, seed, seconds, out)
        }
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let mut out = Output::stdout();
    let code = match run(cli, &mut out) {
        Ok(code) => code,
        Err(f) => {
            out.flush();
            eprintln!("error: {f}");
            f.code()
        }
    };
    out.flush();
    ExitCode::from(code)
}

/// This process's command line as `exo-lab …`, each argument quoted for a
/// POSIX shell where it needs it: the line that makes the same report again.
fn command_line() -> String {
    let quote = |a: String| {
        if !a.is_empty() && a.chars().all(|c| c.is_ascii_alphanumeric() || "-_./=:,+@%".contains(c)) {
            a
        } else {
            format!("'{}'", a.replace('\'', r"'\''"))
        }
    };
    std::iter::once("exo-lab".to_string()).chain(std::env::args().skip(1).map(quote)).collect::<Vec<_>>().join(" ")
}

//! `exo-synth`: the gain compiler's command line.
//!
//! Exit codes: 0 success (and "equal" for `diff`), 1 a design refused by a
//! proof (or "different" for `diff`), 2 bad input, unreadable files or usage.

use clap::{Parser, Subcommand};
use exo_synth::{artifact, design, params::Subject, replay, report, simulate};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "exo-synth",
    version,
    about = "Gain compiler for Markovian transparency control of an SEA knee exoskeleton",
    long_about = "Compiles a subject parameter file (TOML) into robust per-mode gains for the \
Markov jump linear model of the human + exoskeleton knee (R-LQR, Algorithm 3 of the paper), \
proves them (mean-square stability, coupled Lyapunov and robust S-procedure LMIs, the f32 gains \
the runtime uses, the true models at the uncertainty range vertices) and writes a versioned \
binary artifact. Nothing is written when a proof fails.",
    after_help = "Examples:\n  exo-synth build gains/paper.toml          # writes gains/paper.gains\n  exo-synth check gains/paper.toml -v       # proofs and structure only, nothing written\n  exo-synth inspect gains/paper.gains       # per-mode gain table\n  exo-synth diff gains/paper.toml gains/paper.gains   # rebuild and compare\n  exo-synth schema > schemas/subject.schema.json\n  exo-synth replay trial.csv --artifact gains/paper.gains -o out.csv\n  exo-synth calibrate-gait walk.csv --artifact gains/paper.gains"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Compile a parameter file, run every proof, and write the artifact.
    Build {
        /// Subject parameter file (TOML).
        file: PathBuf,
        /// Output artifact (default: FILE with extension `.gains`).
        #[arg(short, long)]
        out: Option<PathBuf>,
        /// Only print the output path.
        #[arg(short, long)]
        quiet: bool,
    },
    /// Run the proofs and print the report; write nothing.
    Check {
        /// Subject parameter file (TOML).
        file: PathBuf,
        /// Also print conserved quantities and open-loop eigenvalues.
        #[arg(short, long)]
        verbose: bool,
        /// Print the μ trade-off table even when μ is fixed in the file.
        #[arg(long)]
        mu_table: bool,
    },
    /// Decode an artifact and print its modes, gains, chain and certificate.
    Inspect {
        /// Artifact (`.gains`).
        artifact: PathBuf,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// Compare two artifacts field by field (a `.toml` argument is compiled first).
    /// Exit 0 when equal, 1 when different, 2 on error.
    Diff {
        a: PathBuf,
        b: PathBuf,
        /// Relative tolerance on numbers (0: exact).
        #[arg(long, default_value_t = 0.0)]
        tol: f64,
    },
    /// Print the JSON Schema of the parameter file.
    Schema,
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
    },
    /// Run `simulate` and write a folder a person can open: README.md with the
    /// tables, report.json, the time course of each controller (torques,
    /// velocities, command, modes; the paper's Figs. 3–5) and per-phase bars,
    /// as SVG and PNG.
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
    /// The drive as an EPOS-like PI velocity loop instead of the paper's τ_m = B_w ω.
    #[arg(long)]
    epos_drive: bool,
    /// Carry every sensor sample and the command over the simulated CAN bus
    /// (DBC sensor frames, a simulated EPOS over CANopen) and report the bus load.
    #[arg(long)]
    bus: bool,
}

impl SimArgs {
    fn setup(&self) -> Result<exo_sim::experiment::Setup, Failure> {
        if !(self.seconds.is_finite() && self.seconds > 0.0 && self.seconds <= 86_400.0) {
            return Err(input_error(format!("--seconds must be within 0 and 86400 (got {})", self.seconds)));
        }
        for (name, v) in [("mismatch", self.mismatch), ("robot-mismatch", self.robot_mismatch)] {
            if !(v.is_finite() && (0.0..0.9).contains(&v)) {
                return Err(input_error(format!("--{name} must be within 0 and 0.9 (got {v})")));
            }
        }
        if self.subjects == 0 || self.subjects > 10_000 {
            return Err(input_error("--subjects must be within 1 and 10000"));
        }
        let experiment = match self.experiment {
            ExperimentArg::Gait => exo_sim::experiment::Experiment::Gait,
            ExperimentArg::Free => exo_sim::experiment::Experiment::Free,
        };
        let mut setup = exo_sim::experiment::Setup::new(experiment, self.seconds, self.seed);
        setup.mismatch = exo_sim::world::Mismatch { human: self.mismatch, robot: self.robot_mismatch };
        if self.ideal_sensors {
            setup.sensors = exo_sim::sensors::SensorConfig::ideal();
        }
        if self.epos_drive {
            setup.drive = exo_sim::world::DriveModel::EposPi;
        }
        setup.bus = self.bus;
        Ok(setup)
    }
}

/// Compile or read FILE, the lineup, and every run, with a progress bar.
fn simulate_file(file: &Path, sim: &SimArgs, quiet: bool) -> Result<(exo_runtime::Gains, Vec<simulate::Entry>, simulate::Report), Failure> {
    let setup = sim.setup()?;
    let (gains, _) = read_artifact(file)?;
    let subject = if file.extension().is_some_and(|e| e == "toml") {
        Some(Subject::load(file).map_err(|e| input_error(e.to_string()))?)
    } else {
        None
    };
    let mut notes = Vec::new();
    let entries = simulate::lineup(&gains, subject.as_ref(), &mut notes);
    if setup.bus {
        notes.push(simulate::bus_load(&gains, &setup));
    }
    let bar = progress_bar((entries.len() * sim.subjects) as u64, quiet);
    let runs = simulate::simulate(&gains, &entries, &setup, sim.subjects, &|| bar.inc(1));
    bar.finish_and_clear();
    let report = simulate::report(&entries, &runs, &setup, sim.subjects, notes);
    Ok((gains, entries, report))
}

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum ExperimentArg {
    Gait,
    Free,
}

/// A failure with its exit code.
struct Failure {
    code: u8,
    message: String,
}

fn input_error(message: impl Into<String>) -> Failure {
    Failure { code: 2, message: message.into() }
}

fn compile(file: &Path) -> Result<design::Design, Failure> {
    let subject = Subject::load(file).map_err(|e| input_error(e.to_string()))?;
    design::compile(&subject).map_err(|e| match e {
        design::DesignError::Params(p) => input_error(p.to_string()),
        design::DesignError::Setting { key, rule } => {
            let text = std::fs::read_to_string(file).unwrap_or_default();
            let line = exo_synth::params::locate_key(&text, &key).map_or(String::new(), |l| format!(":{l}"));
            input_error(format!("{}{line}: `{key}`: {rule}", file.display()))
        }
        other => Failure { code: 1, message: format!("{}: refused, nothing written: {other}", file.display()) },
    })
}

fn read_artifact(path: &Path) -> Result<(exo_runtime::Gains, [u8; 32]), Failure> {
    if path.extension().is_some_and(|e| e == "toml") {
        let d = compile(path)?;
        return Ok((artifact::gains(&d), d.subject.digest()));
    }
    let bytes = std::fs::read(path).map_err(|e| input_error(format!("{}: cannot read: {e}", path.display())))?;
    let gains = exo_runtime::decode(&bytes).map_err(|e| input_error(format!("{}: {e}", path.display())))?;
    let digest = exo_runtime::artifact::digest(&bytes).map_err(|e| input_error(format!("{}: {e}", path.display())))?;
    Ok((gains, digest))
}

/// Write via a temporary file and rename, so a failed write leaves no half artifact.
fn write_atomically(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let tmp = path.with_extension("gains.tmp");
    std::fs::write(&tmp, bytes)?;
    std::fs::rename(&tmp, path)
}

fn run(cli: Cli) -> Result<u8, Failure> {
    match cli.command {
        Command::Build { file, out, quiet } => {
            let d = compile(&file)?;
            let bytes = artifact::encode(&d).map_err(|e| Failure { code: 1, message: format!("cannot encode the artifact: {e}") })?;
            let out = out.unwrap_or_else(|| file.with_extension("gains"));
            write_atomically(&out, &bytes).map_err(|e| input_error(format!("{}: cannot write: {e}", out.display())))?;
            if !quiet {
                print!("{}", report::proof_report(&d, false));
            }
            println!("wrote {} ({} bytes)", out.display(), bytes.len());
            Ok(0)
        }
        Command::Check { file, verbose, mu_table } => {
            let d = match compile(&file) {
                Ok(d) => d,
                Err(f) => {
                    // Show what the model analysis found before the refusal.
                    if let Ok(subject) = Subject::load(&file) {
                        if let Ok(analysis) = design::analyse(&subject) {
                            print!("{}", report::structure_report(&subject, &analysis, true));
                        }
                    }
                    return Err(f);
                }
            };
            print!("{}", report::proof_report(&d, verbose));
            if mu_table && d.mu_table.is_empty() {
                let subject = &d.subject;
                let syn = design::Synthesis::new(subject, &d.analysis).map_err(|e| input_error(e.to_string()))?;
                let table = design::search_mu(&syn);
                println!("μ trade-off (for reference; the file fixes μ = {}):", d.mu);
                print!("{}", report::mu_table(&table, Some(d.mu)));
            }
            println!("all proofs passed; nothing written");
            Ok(0)
        }
        Command::Inspect { artifact: path, json } => {
            let (g, digest) = read_artifact(&path)?;
            if json {
                let text = serde_json::to_string_pretty(&g).map_err(|e| input_error(e.to_string()))?;
                println!("{text}");
            } else {
                print!("{}", report::inspect(&g, &digest));
            }
            Ok(0)
        }
        Command::Diff { a, b, tol } => {
            if !(tol >= 0.0 && tol.is_finite()) {
                return Err(input_error("--tol must be a non-negative number"));
            }
            let (ga, da) = read_artifact(&a)?;
            let (gb, db) = read_artifact(&b)?;
            let mut lines = artifact::diff(&ga, &gb, tol);
            if da != db {
                lines.push("parameter digest differs (the parameter files are not the same)".into());
            }
            if lines.is_empty() {
                println!("{} and {} are equal", a.display(), b.display());
                Ok(0)
            } else {
                println!("{} and {} differ in {} field(s):", a.display(), b.display(), lines.len());
                for l in lines {
                    println!("  {l}");
                }
                Ok(1)
            }
        }
        Command::Replay { trial, artifact: path, out } => {
            let (g, _) = read_artifact(&path)?;
            let rows = replay::read_trial(&trial).map_err(input_error)?;
            let csv = replay::to_csv(&g, &replay::replay(&g, &g.gait, &rows));
            match out {
                Some(o) => {
                    std::fs::write(&o, csv).map_err(|e| input_error(format!("{}: cannot write: {e}", o.display())))?;
                    eprintln!("wrote {} ({} samples)", o.display(), rows.len());
                }
                None => print!("{csv}"),
            }
            Ok(0)
        }
        Command::CalibrateGait { trial, artifact: path, simulated, seed, seconds } => {
            let (g, _) = read_artifact(&path)?;
            if simulated {
                if !(seconds.is_finite() && (10.0..=36_000.0).contains(&seconds)) {
                    return Err(input_error(format!("--seconds must be within 10 and 36000 (got {seconds})")));
                }
                let (rates, phases) = exo_sim::motion::labelled_foot_rate(seed, seconds, g.ts_s as f64, 0.03, 0.05);
                let gait = replay::calibrate_labelled(&g.gait, &rates, &phases, g.ts_s).map_err(input_error)?;
                println!("# calibrated by `exo-synth calibrate-gait --simulated --seed {seed} --seconds {seconds}` (simulated 2 km/h gait, 3 % stride variability, 0.05 rad/s gyro noise)");
                print!("{}", replay::gait_toml(&gait));
                return Ok(0);
            }
            let trial = trial.ok_or_else(|| input_error("a TRIAL.csv or --simulated is needed"))?;
            let rows = replay::read_trial(&trial).map_err(input_error)?;
            let c = replay::calibrate(&g, &rows).map_err(|e| input_error(format!("{}: {e}", trial.display())))?;
            print!("{}", replay::calibration_toml(&c));
            Ok(0)
        }
        Command::Simulate { file, sim, tune_pid, faults, json } => {
            if faults {
                let (gains, _) = read_artifact(&file)?;
                let setup = sim.setup()?;
                let seeds = if sim.subjects == 1 { 20 } else { sim.subjects };
                let bar = progress_bar((exo_sim::faults::Fault::all().len() * seeds) as u64, json);
                let rows = simulate::fault_campaign(&gains, &setup, seeds, &|| bar.inc(1));
                bar.finish_and_clear();
                if json {
                    println!("{}", serde_json::to_string_pretty(&rows).map_err(|e| input_error(e.to_string()))?);
                } else {
                    print!("{}", simulate::render_faults(&rows, seeds));
                }
                return Ok(0);
            }
            if tune_pid {
                let (gains, _) = read_artifact(&file)?;
                let setup = sim.setup()?;
                print!("{}", simulate::render_pid_search(&simulate::tune_pid(&gains, &setup), &setup));
                return Ok(0);
            }
            let (_, _, r) = simulate_file(&file, &sim, json)?;
            if json {
                println!("{}", serde_json::to_string_pretty(&r).map_err(|e| input_error(e.to_string()))?);
            } else {
                print!("{}", simulate::render(&r));
            }
            Ok(0)
        }
        Command::Report { file, out, sim, window } => {
            if !(window.is_finite() && window > 0.0) {
                return Err(input_error(format!("--window must be a positive number of seconds (got {window})")));
            }
            exo_synth::plots::load_font().map_err(|e| input_error(e.to_string()))?;
            let (gains, entries, r) = simulate_file(&file, &sim, false)?;
            std::fs::create_dir_all(&out).map_err(|e| input_error(format!("{}: cannot create: {e}", out.display())))?;
            let fail = |what: &str, e: &dyn std::fmt::Display| input_error(format!("{}: cannot write {what}: {e}", out.display()));
            let setup = exo_sim::experiment::Setup { record: true, ..sim.setup()? };
            let mut figures = Vec::new();
            for e in &entries {
                let run = exo_sim::experiment::run(&gains, &e.gains, &setup, e.actuation);
                let from = (setup.seconds - window).max(0.0);
                let shown: Vec<_> = run.samples.iter().filter(|s| s.t >= from).copied().collect();
                let stem = format!("timeline_{}", e.name);
                exo_synth::plots::write_timeline(&out, &stem, e.name, &shown).map_err(|er| fail(&stem, &er))?;
                figures.push(stem);
            }
            let named: Vec<(&str, &simulate::ControllerReport)> = r.summaries.iter().map(|(n, c)| (*n, c)).collect();
            exo_synth::plots::write_phase_bars(&out, &named).map_err(|er| fail("phase bars", &er))?;
            figures.extend(["phases_tau_i".to_string(), "phases_dphi".to_string()]);
            let json = serde_json::to_string_pretty(&r).map_err(|e| input_error(e.to_string()))?;
            std::fs::write(out.join("report.json"), json).map_err(|e| fail("report.json", &e))?;
            std::fs::write(out.join("README.md"), simulate::markdown(&r, &file.display().to_string(), &figures))
                .map_err(|e| fail("README.md", &e))?;
            println!("wrote {} (README.md, report.json, {} figures as SVG and PNG)", out.display(), figures.len());
            Ok(0)
        }
        Command::Schema => {
            println!("{}", exo_synth::schema_json());
            Ok(0)
        }
    }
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

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(code) => ExitCode::from(code),
        Err(f) => {
            eprintln!("error: {}", f.message);
            ExitCode::from(f.code)
        }
    }
}

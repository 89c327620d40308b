//! `exo-synth`: the gain compiler's command line.
//!
//! Exit codes: 0 success (and "equal" for `diff`), 1 a design refused by a
//! proof (or "different" for `diff`), 2 bad input, unreadable files or usage.

use clap::{Parser, Subcommand};
use exo_synth::{artifact, design, params::Subject, replay, report};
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
    /// Propose gait-detector thresholds (R1, R2, foot-rate events, dwell,
    /// timeout) from a walking trial, printed as a `[gait]` TOML section.
    CalibrateGait {
        /// Walking trial, same columns as `replay`.
        trial: PathBuf,
        /// Artifact whose estimator settings and joint axes to use.
        #[arg(long)]
        artifact: PathBuf,
    },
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
        Command::CalibrateGait { trial, artifact: path } => {
            let (g, _) = read_artifact(&path)?;
            let rows = replay::read_trial(&trial).map_err(input_error)?;
            let c = replay::calibrate(&g, &rows).map_err(|e| input_error(format!("{}: {e}", trial.display())))?;
            print!("{}", replay::calibration_toml(&c));
            Ok(0)
        }
        Command::Schema => {
            println!("{}", exo_synth::schema_json());
            Ok(0)
        }
    }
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

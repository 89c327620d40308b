//! `exo-synth`: the gain compiler's command line.
//!
//! Exit codes: 0 success (and "equal" for `diff`), 1 a design refused by a
//! proof with evidence (or "different" for `diff`), 2 bad input, unreadable
//! files or usage, 3 a numerical failure of a solver that gives no verdict.
//! The lab's commands (`simulate`, `report`, `analyze`, `replay`, `calibrate-gait`)
//! live in `exo-lab`; given here they run it, so that this binary links
//! nothing it does not prove with.

use clap::{Parser, Subcommand};
use exo_synth::cli::{self, Failure};
use std::path::PathBuf;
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
binary artifact. Nothing is written when a proof fails.\n\n\
Exit status: 0 success; 1 refused by a proof (the evidence is printed), or `diff` found a \
difference; 2 bad input or usage; 3 a solver failed numerically (no verdict either way).\n\n\
The lab's commands (simulate, report, analyze, replay, calibrate-gait) are in `exo-lab`; `exo-synth \
simulate ...` and the others run it from the same folder.",
    after_help = "Examples:\n  exo-synth build gains/paper.toml          # writes gains/paper.gains\n  exo-synth keygen ~/.exo/lab.key           # a signing key pair (lab.key, lab.key.pub)\n  exo-synth build gains/paper.toml --sign ~/.exo/lab.key   # a signed artifact for exo-run\n  exo-synth check gains/paper.toml -v       # proofs and structure only, nothing written\n  exo-synth inspect gains/paper.gains       # per-mode gain table\n  exo-synth diff gains/paper.toml gains/paper.gains   # rebuild and compare\n  exo-synth image gains/paper.gains         # paper.bin + paper.hex for the firmware's flash partition\n  exo-synth schema > schemas/subject.schema.json\n  exo-lab simulate gains/paper.toml         # the paper's gait experiment (the lab)"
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
        /// Sign the artifact with this secret-key file (from `keygen`);
        /// exo-run runs only artifacts signed by a key it trusts.
        #[arg(long, value_name = "KEY")]
        sign: Option<PathBuf>,
        /// Only print the output path.
        #[arg(short, long)]
        quiet: bool,
    },
    /// Make a signing key pair: KEY (secret, mode 600) and KEY.pub (public,
    /// for each controller's `exo-run --trusted-key`). Never overwrites.
    Keygen {
        /// Path of the secret key to write (the public key goes to KEY.pub).
        key: PathBuf,
        /// Who holds the key, written into the public-key file.
        #[arg(long, default_value = "exo artifact signing key")]
        comment: String,
    },
    /// Write a subject file for a new wearer on a robot: from the wearer's
    /// body mass and height, the robot's [robot] and [actuator] tables and a
    /// speed class, with Table I's human impedances as the starting point and
    /// every value's source beside it. It builds and passes `check` as
    /// written; `exo-lab calibrate-gait` then tunes the detector from the
    /// wearer's own walk. Never overwrites.
    #[command(
        after_help = "Example:\n  exo-synth new --name wearer-1 --mass 72 --height 1.78 --robot gains/paper-physical.toml -o wearer-1.toml\n  \
exo-synth check wearer-1.toml"
    )]
    New {
        /// The subject's name (1 to 64 printable characters, no spaces).
        #[arg(long)]
        name: String,
        /// Body mass [kg].
        #[arg(long)]
        mass: f64,
        /// Body height [m].
        #[arg(long)]
        height: f64,
        /// A TOML file with the robot's [robot] and [actuator] tables (a robot
        /// file, or a subject file whose robot is reused).
        #[arg(long)]
        robot: PathBuf,
        /// The gait the wearer will walk (Schwartz 2008's classes); the
        /// stride period is scaled to the wearer's height.
        #[arg(long, value_enum, default_value_t = SpeedArg::VerySlow)]
        speed_class: SpeedArg,
        /// Output subject file (default: NAME.toml).
        #[arg(short, long)]
        out: Option<PathBuf>,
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
        /// One JSON object instead: `feasibility` (the declared gait against
        /// the actuator: `feasible`, `required`, `available`, SI units),
        /// `design` (the f64 design values) and `refused` (null, or why).
        #[arg(long)]
        json: bool,
    },
    /// Decode an artifact and print its modes, gains, chain and certificate.
    Inspect {
        /// Artifact (`.gains`), or a subject file (`.toml`, compiled first).
        artifact: PathBuf,
        /// Print JSON instead of a table (full precision: the f32 gains as
        /// shipped and the f64 design values).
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
    /// Write a flash image of an artifact for a controller's gains partition:
    /// OUT.bin (the partition's bytes: a 4-byte length, then the artifact)
    /// and OUT.hex (Intel HEX at the partition's address). The artifact is
    /// decoded and checked first (framing, CRC, signature, every rule, the
    /// load-time proof); nothing is written for one the firmware would refuse.
    #[command(after_help = "Flash it (STM32G474, the firmware in firmware/stm32g4):\n  \
exo-synth image gains/paper-physical.gains -o target/paper-physical\n  \
probe-rs download --chip STM32G474RETx --binary-format hex target/paper-physical.hex\n  \
dfu-util -a 0 -s 0x0807C000 -D target/paper-physical.bin   # over the ROM's USB DFU")]
    Image {
        /// Artifact (`.gains`).
        artifact: PathBuf,
        /// Output path without extension (default: ARTIFACT without `.gains`).
        #[arg(short, long)]
        out: Option<PathBuf>,
        /// The partition's address (default: the STM32G474 firmware's, 0x0807C000).
        #[arg(long, value_parser = parse_address, default_value = "0x0807C000")]
        address: u32,
        /// The partition's size in bytes (the image must fit).
        #[arg(long, default_value_t = exo_synth::image::STM32G4_GAINS_LEN)]
        partition_len: usize,
    },
    /// Print the JSON Schema of the parameter file.
    Schema,
    /// Commands of the lab (`exo-lab`): simulate, report, analyze, replay, calibrate-gait.
    #[command(external_subcommand)]
    Lab(Vec<String>),
}

/// Schwartz 2008's speed classes, as the subject file spells them.
#[derive(Clone, Copy, clap::ValueEnum)]
#[clap(rename_all = "snake_case")]
enum SpeedArg {
    VerySlow,
    Slow,
    Free,
    Fast,
    VeryFast,
}

impl From<SpeedArg> for exo_runtime::core::normative::SpeedClass {
    fn from(s: SpeedArg) -> Self {
        use exo_runtime::core::normative::SpeedClass as C;
        match s {
            SpeedArg::VerySlow => C::VerySlow,
            SpeedArg::Slow => C::Slow,
            SpeedArg::Free => C::Free,
            SpeedArg::Fast => C::Fast,
            SpeedArg::VeryFast => C::VeryFast,
        }
    }
}

fn run(cli: Cli, out: &mut cli::Output) -> Result<u8, Failure> {
    match cli.command {
        Command::Build { file, out: path, sign, quiet } => cli::build(&file, path.as_deref(), sign.as_deref(), quiet, out),
        Command::Keygen { key, comment } => cli::keygen(&key, &comment, out),
        Command::New { name, mass, height, robot, speed_class, out: path } => {
            cli::new_subject(&name, mass, height, &robot, speed_class.into(), path.as_deref(), out)
        }
        Command::Check { file, verbose, mu_table, json } => cli::check(&file, verbose, mu_table, json, out),
        Command::Inspect { artifact, json } => cli::inspect(&artifact, json, out),
        Command::Diff { a, b, tol } => cli::diff(&a, &b, tol, out),
        Command::Image { artifact, out: path, address, partition_len } => {
            cli::image(&artifact, path.as_deref(), address, partition_len, out)
        }
        Command::Schema => {
            out.line(&exo_synth::schema_json());
            Ok(0)
        }
        Command::Lab(args) => cli::forward_to_lab(&args),
    }
}

/// An address in hex (`0x0807C000`) or decimal.
fn parse_address(s: &str) -> Result<u32, String> {
    let parsed = match s.strip_prefix("0x").or_else(|| s.strip_prefix("0X")) {
        Some(hex) => u32::from_str_radix(&hex.replace('_', ""), 16),
        None => s.replace('_', "").parse(),
    };
    parsed.map_err(|e| format!("`{s}` is not a 32-bit address (hex with 0x, or decimal): {e}"))
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    // Long recursions say how far they are, where a person watches.
    if std::io::IsTerminal::is_terminal(&std::io::stderr()) {
        exo_synth::rlqr::PROGRESS.store(true, std::sync::atomic::Ordering::Relaxed);
    }
    let mut out = cli::Output::stdout();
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

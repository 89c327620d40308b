//! The commands of `exo-synth`, one function each, and what the lab shares
//! with them: reading a subject or an artifact, the failure kinds and their
//! exit codes, and standard output that ends quietly on a closed pipe.

use crate::design::{self, DesignError};
use crate::params::{locate_key, Subject};
use crate::{artifact, report};
use exo_runtime::core::artifact::Origin;
use exo_runtime::host::keys::hex;
use exo_runtime::CheckedGains;
use std::io::Write;
use std::path::{Path, PathBuf};

/// Why a command failed, with its exit code.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Failure {
    /// Bad input, an unreadable file or a bad option (exit 2).
    #[error("{0}")]
    Input(String),
    /// A proof refused the design, with evidence (exit 1).
    #[error("{file}: refused, nothing written: {error}")]
    Refused { file: PathBuf, error: DesignError },
    /// A solver failed numerically: no verdict either way (exit 3).
    #[error("{file}: no verdict, nothing written: {error}")]
    SolverFailure { file: PathBuf, error: DesignError },
}

impl Failure {
    pub fn code(&self) -> u8 {
        match self {
            Failure::Input(_) => 2,
            Failure::Refused { .. } => 1,
            Failure::SolverFailure { .. } => 3,
        }
    }
}

/// `Failure::Input` from any message.
pub fn input(message: impl Into<String>) -> Failure {
    Failure::Input(message.into())
}

/// Standard output that ends quietly when the reader goes away (`| head`):
/// the rest of the output is dropped, the command's exit code stays.
pub struct Output {
    out: Box<dyn Write>,
    closed: bool,
}

impl Output {
    pub fn stdout() -> Self {
        Self { out: Box::new(std::io::stdout().lock()), closed: false }
    }

    /// Into a buffer (for tests).
    pub fn to(out: Box<dyn Write>) -> Self {
        Self { out, closed: false }
    }

    pub fn text(&mut self, s: &str) {
        if !self.closed && self.out.write_all(s.as_bytes()).is_err() {
            self.closed = true;
        }
    }

    pub fn line(&mut self, s: &str) {
        self.text(s);
        self.text("\n");
    }

    pub fn flush(&mut self) {
        if !self.closed && self.out.flush().is_err() {
            self.closed = true;
        }
    }
}

/// The subject file at `path`, parsed and validated.
pub fn load_subject(path: &Path) -> Result<Subject, Failure> {
    Subject::load(path).map_err(|e| input(e.to_string()))
}

/// `new`: write a subject file (see [`crate::scaffold`]) to `path` (default
/// NAME.toml), never over an existing file.
pub fn new_subject(
    name: &str,
    mass_kg: f64,
    height_m: f64,
    robot: &Path,
    speed_class: exo_runtime::core::normative::SpeedClass,
    path: Option<&Path>,
    out: &mut Output,
) -> Result<u8, Failure> {
    let robot_text = std::fs::read_to_string(robot).map_err(|e| input(format!("{}: cannot read: {e}", robot.display())))?;
    let command = std::env::args().map(|a| if a.contains(' ') { format!("'{a}'") } else { a }).collect::<Vec<_>>().join(" ");
    let text = crate::scaffold::subject_file(&crate::scaffold::NewSubject {
        name,
        mass_kg,
        height_m,
        speed_class,
        robot_path: robot,
        robot_text: &robot_text,
        command: &command,
    })
    .map_err(input)?;
    let path = path.map_or_else(|| PathBuf::from(format!("{name}.toml")), Path::to_path_buf);
    let mut file = std::fs::OpenOptions::new().write(true).create_new(true).open(&path).map_err(|e| {
        if e.kind() == std::io::ErrorKind::AlreadyExists {
            input(format!("{}: exists; `new` never overwrites (choose another -o)", path.display()))
        } else {
            input(format!("{}: cannot create: {e}", path.display()))
        }
    })?;
    std::io::Write::write_all(&mut file, text.as_bytes()).map_err(|e| input(format!("{}: cannot write: {e}", path.display())))?;
    out.line(&format!("wrote {}; next: exo-synth check {}", path.display(), path.display()));
    Ok(0)
}

/// Compile the subject file at `path`; errors name the file (and the line
/// of a setting the model refuses).
pub fn compile_file(path: &Path) -> Result<design::Design, Failure> {
    let subject = load_subject(path)?;
    design::compile(&subject).map_err(|e| design_failure(path, e))
}

/// The failure a design error is, for the file at `path`.
pub fn design_failure(path: &Path, e: DesignError) -> Failure {
    match e {
        DesignError::Params(p) => input(p.to_string()),
        DesignError::Setting { key, rule } => {
            let text = std::fs::read_to_string(path).unwrap_or_default();
            let line = locate_key(&text, &key).map_or(String::new(), |l| format!(":{l}"));
            input(format!("{}{line}: `{key}`: {rule}", path.display()))
        }
        e if e.is_solver_failure() => Failure::SolverFailure { file: path.to_path_buf(), error: e },
        e => Failure::Refused { file: path.to_path_buf(), error: e },
    }
}

/// An artifact read from a `.gains` file, or compiled from a `.toml`
/// subject file.
pub struct Artifact {
    pub gains: CheckedGains,
    /// The provenance digest.
    pub digest: [u8; 32],
    /// The carried design model and certificate (the proof section).
    pub proof: Vec<u8>,
}

/// Read (and fully check) an artifact, or compile a subject file into one.
pub fn read_artifact(path: &Path) -> Result<Artifact, Failure> {
    if path.extension().is_some_and(|e| e == "toml") {
        let d = compile_file(path)?;
        let gains = artifact::gains(&d).map_err(|e| input(format!("{}: the design cannot be shipped: {e}", path.display())))?;
        return Ok(Artifact { gains, digest: d.subject.digest(), proof: d.proofs.carried.section });
    }
    let bytes = std::fs::read(path).map_err(|e| input(format!("{}: cannot read: {e}", path.display())))?;
    let d = exo_runtime::core::load::decode_parts(&bytes).map_err(|e| input(format!("{}: {e}", path.display())))?;
    // Every artifact is for a bus: one whose identifiers clash is refused here, as exo-run and the firmware refuse it.
    exo_runtime::bus::BusGains::check(&d.gains).map_err(|v| input(format!("{}: its bus configuration is refused: {v}", path.display())))?;
    Ok(Artifact { gains: d.gains, digest: d.digest, proof: d.proof.to_vec() })
}

/// Write via a temporary file and rename, so a failed write leaves no half artifact.
fn write_atomically(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let tmp = path.with_extension("gains.tmp");
    std::fs::write(&tmp, bytes)?;
    std::fs::rename(&tmp, path)
}

/// `build`: compile, prove, write the artifact (signed with the key file
/// `sign`, if given), print the proof report.
pub fn build(file: &Path, out_path: Option<&Path>, sign: Option<&Path>, quiet: bool, out: &mut Output) -> Result<u8, Failure> {
    // The key first: a bad key file fails before seconds of synthesis.
    let key = sign.map(crate::signing::SigningKey::read).transpose().map_err(input)?;
    let d = compile_file(file)?;
    let mut bytes = artifact::encode(&d).map_err(|e| input(format!("{}: the design cannot be shipped: {e}", file.display())))?;
    if let Some(key) = &key {
        bytes = key.sign(&bytes).map_err(|e| input(format!("{}: cannot sign: {e}", file.display())))?;
    }
    let target = out_path.map_or_else(|| file.with_extension("gains"), Path::to_path_buf);
    write_atomically(&target, &bytes).map_err(|e| input(format!("{}: cannot write: {e}", target.display())))?;
    if !quiet {
        out.text(&report::proof_report(&d, false));
    }
    if let Some(w) = d.limits.warning() {
        out.line(&format!("warning: {}: {w}", file.display()));
    }
    let signed = key.as_ref().map_or(String::from("unsigned"), |k| format!("signed by {}", hex(&k.public_key())));
    out.line(&format!("wrote {} ({} bytes, {signed})", target.display(), bytes.len()));
    Ok(0)
}

/// `check --json`: one object, `feasibility` (the declared gait against the
/// actuator, SI units), `design` (the f64 design values, or null when
/// refused) and `refused` (the refusal, or null). Exit codes as `check`.
fn check_json(file: &Path, out: &mut Output) -> Result<u8, Failure> {
    let subject = load_subject(file)?;
    let feasibility = crate::feasibility::check(&subject);
    let (design, refused, code) = match design::compile(&subject) {
        Ok(d) => (design_values(&d), serde_json::Value::Null, 0),
        Err(e) => {
            let f = design_failure(file, e);
            (serde_json::Value::Null, serde_json::Value::String(f.to_string()), f.code())
        }
    };
    let value = serde_json::json!({ "feasibility": feasibility, "design": design, "refused": refused });
    out.line(&serde_json::to_string_pretty(&value).map_err(|e| input(e.to_string()))?);
    Ok(code)
}

/// `check`: the proofs and the report, nothing written. On a refusal the
/// model's structure is shown first.
pub fn check(file: &Path, verbose: bool, mu_table: bool, json: bool, out: &mut Output) -> Result<u8, Failure> {
    if json {
        return check_json(file, out);
    }
    let d = match compile_file(file) {
        Ok(d) => d,
        Err(f) => {
            // Show what the model analysis found before the refusal, and the
            // μ trade-off when μ is searched or the table was asked for.
            if let Ok(subject) = Subject::load(file) {
                out.text(&crate::feasibility::check(&subject).table());
                if let Ok(analysis) = design::analyse(&subject) {
                    out.text(&report::structure_report(&subject, &analysis, true));
                    let searched = subject.robust.mu == crate::params::MuSetting::Word(crate::params::MuWord::Auto);
                    if searched || mu_table {
                        if let Ok(syn) = design::Synthesis::new(&subject, &analysis) {
                            out.line("μ trade-off (largest verified robust margin, then smallest MSS radius):");
                            out.text(&report::mu_table(&design::search_mu(&syn), None));
                        }
                    }
                }
            }
            return Err(f);
        }
    };
    out.text(&report::proof_report(&d, verbose));
    if mu_table && d.mu_table.is_empty() {
        let syn = design::Synthesis::new(&d.subject, &d.analysis).map_err(|e| design_failure(file, e))?;
        let table = design::search_mu(&syn);
        out.line(&format!("μ trade-off (for reference; the file fixes μ = {}):", d.mu));
        out.text(&report::mu_table(&table, Some(d.mu)));
    }
    out.line("all proofs passed; nothing written");
    Ok(0)
}

/// `inspect`: the artifact as a table, or as JSON: the body as shipped
/// (every f32 in its shortest round-trip form), the provenance digest, and
/// for a `.toml` argument the f64 design values behind it, so that others
/// can check the gains.
pub fn inspect(path: &Path, json: bool, out: &mut Output) -> Result<u8, Failure> {
    let design = if path.extension().is_some_and(|e| e == "toml") { Some(compile_file(path)?) } else { None };
    let bytes;
    let (g, digest, origin) = match &design {
        Some(d) => (
            artifact::gains(d).map_err(|e| input(format!("{}: the design cannot be shipped: {e}", path.display())))?,
            d.subject.digest(),
            None,
        ),
        None => {
            bytes = std::fs::read(path).map_err(|e| input(format!("{}: cannot read: {e}", path.display())))?;
            let d = exo_runtime::core::load::decode_parts(&bytes).map_err(|e| input(format!("{}: {e}", path.display())))?;
            (d.gains, d.digest, Some(d.origin))
        }
    };
    let origin_text = |o: &Origin| match o {
        Origin::Unsigned => "unsigned".to_string(),
        Origin::SignedBy(k) => format!("signed by Ed25519 key {}", hex(k)),
    };
    if !json {
        out.text(&report::inspect(&g, &digest));
        match &origin {
            Some(o) => out.line(&format!(
                "origin: {}; load-time proof passed (the shipped gains are mean-square stable on the carried design model)",
                origin_text(o)
            )),
            None => out.line("origin: compiled from the subject file now (not an artifact: unsigned)"),
        }
        return Ok(0);
    }
    let mut value = serde_json::to_value(&*g).map_err(|e| input(e.to_string()))?;
    let object = value.as_object_mut().expect("the body is a struct");
    object.insert("digest".into(), hex(&digest).into());
    object.insert(
        "origin".into(),
        match origin {
            Some(Origin::SignedBy(k)) => serde_json::json!({ "signed_by": hex(&k) }),
            _ => serde_json::json!("unsigned"),
        },
    );
    if let Some(d) = &design {
        object.insert("design".into(), design_values(d));
    }
    out.line(&serde_json::to_string_pretty(&value).map_err(|e| input(e.to_string()))?);
    Ok(0)
}

/// `image`: the artifact at `path`, checked as the firmware will check it,
/// as a partition image `OUT.bin` and `OUT.hex` at `address`.
pub fn image(path: &Path, out_base: Option<&Path>, address: u32, partition_len: usize, out: &mut Output) -> Result<u8, Failure> {
    use exo_runtime::core::partition;
    let bytes = std::fs::read(path).map_err(|e| input(format!("{}: cannot read: {e}", path.display())))?;
    let d = exo_runtime::core::load::decode_parts(&bytes).map_err(|e| input(format!("{}: {e}", path.display())))?;
    let mut part = vec![0u8; partition::LENGTH_PREFIX + bytes.len()];
    let n = partition::write(&bytes, &mut part).map_err(|e| input(format!("{}: {e}", path.display())))?;
    if n > partition_len {
        return Err(input(format!("{}: the image is {n} bytes, over the partition's {partition_len}", path.display())));
    }
    let text = crate::image::intel_hex(address, &part[..n])
        .ok_or_else(|| input(format!("--address {address:#010x}: the image's {n} bytes would pass the end of the address space")))?;
    let base = out_base.map_or_else(|| path.with_extension(""), Path::to_path_buf);
    let (bin_path, hex_path) = (base.with_extension("bin"), base.with_extension("hex"));
    std::fs::write(&bin_path, &part[..n]).map_err(|e| input(format!("{}: cannot write: {e}", bin_path.display())))?;
    std::fs::write(&hex_path, text).map_err(|e| input(format!("{}: cannot write: {e}", hex_path.display())))?;
    let signed = match d.origin {
        exo_runtime::core::artifact::Origin::Unsigned => String::from("unsigned"),
        exo_runtime::core::artifact::Origin::SignedBy(k) => format!("signed by {}", hex(&k)),
    };
    out.line(&format!(
        "wrote {} and {} ({n} bytes at {address:#010x}..{:#010x}, partition {partition_len} bytes; {} modes, {signed})",
        bin_path.display(),
        hex_path.display(),
        address as u64 + n as u64,
        d.gains.modes.len()
    ));
    Ok(0)
}

/// `keygen`: a new signing key pair (KEY and KEY.pub).
pub fn keygen(secret: &Path, comment: &str, out: &mut Output) -> Result<u8, Failure> {
    let public = crate::signing::keygen(secret, comment).map_err(input)?;
    out.line(&format!("wrote the signing key {} (mode 600: keep it on the signing machine only)", secret.display()));
    out.line(&format!(
        "wrote the public key {} (give it to each controller: exo-run --trusted-key {})",
        crate::signing::public_path(secret).display(),
        crate::signing::public_path(secret).display()
    ));
    out.line(&format!("key {}", hex(&public)));
    Ok(0)
}

/// The f64 values of a design that the artifact rounds or summarises.
fn design_values(d: &design::Design) -> serde_json::Value {
    let p = &d.proofs;
    let mu = match d.mu {
        crate::rlqr::Mu::Finite(m) => serde_json::json!(m),
        crate::rlqr::Mu::Infinite => serde_json::json!("inf"),
    };
    serde_json::json!({
        "k": d.k,
        "mu": mu,
        "mss_spectral_radius": p.mss_radius,
        "mss_spectral_radius_f32": p.mss_radius_f32,
        "lyapunov_margin": p.nominal.margin,
        "lyapunov_margin_f32": p.nominal_f32.margin,
        "robust_margin": p.robust.margin,
        "robust_margin_f32": p.robust_f32.margin,
        "uncertainty_scale": p.uncertainty_scale,
        "carried_certificate_decrease": p.carried.decrease,
        "iterations": d.solution.iterations,
        "recursion_floor": d.solution.floor,
        "synthesised_states": d.analysis.split.kept.iter().map(|&j| crate::model::STATE_NAMES[j]).collect::<Vec<_>>(),
        "limits": d.limits,
    })
}

/// `diff`: field by field; exit 0 equal, 1 different.
pub fn diff(a: &Path, b: &Path, tol: f64, out: &mut Output) -> Result<u8, Failure> {
    if !(tol >= 0.0 && tol.is_finite()) {
        return Err(input("--tol must be a non-negative number"));
    }
    let (a_art, b_art) = (read_artifact(a)?, read_artifact(b)?);
    let mut lines = artifact::diff(&a_art.gains, &b_art.gains, tol);
    if a_art.digest != b_art.digest {
        lines.push("parameter digest differs (the parameter files are not the same)".into());
    }
    if a_art.proof != b_art.proof {
        lines.push("the carried design model and certificate differ (the load-time proof's data)".into());
    }
    if lines.is_empty() {
        out.line(&format!("{} and {} are equal", a.display(), b.display()));
        return Ok(0);
    }
    out.line(&format!("{} and {} differ in {} field(s):", a.display(), b.display(), lines.len()));
    for l in lines {
        out.line(&format!("  {l}"));
    }
    Ok(1)
}

/// The lab's commands that `exo-synth` runs through `exo-lab`.
pub const LAB_COMMANDS: [&str; 5] = ["simulate", "report", "analyze", "replay", "calibrate-gait"];

/// Run `exo-lab` (next to this executable) with `args`, passing its exit code on.
pub fn forward_to_lab(args: &[String]) -> Result<u8, Failure> {
    let command = args.first().map_or("", String::as_str);
    if !LAB_COMMANDS.contains(&command) {
        return Err(input(format!(
            "unknown command `{command}`: exo-synth has build, check, inspect, diff, image, keygen, schema; the lab (exo-lab) has {} (see --help)",
            LAB_COMMANDS.join(", ")
        )));
    }
    let lab = std::env::current_exe().ok().and_then(|p| p.parent().map(|d| d.join("exo-lab")));
    let Some(lab) = lab.filter(|p| p.exists()) else {
        return Err(input(format!(
            "`{}` is a command of the lab, `exo-lab`, which is not built next to exo-synth: `cargo build --release -p exo-lab`, then `exo-lab {}`",
            args.first().map_or("", String::as_str),
            args.join(" ")
        )));
    };
    let status = std::process::Command::new(&lab).args(args).status().map_err(|e| input(format!("cannot run {}: {e}", lab.display())))?;
    Ok(status.code().map_or(2, |c| c.clamp(0, 255) as u8))
}

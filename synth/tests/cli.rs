//! The exo-synth command line, run as a user would.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn exo(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_exo-synth")).args(args).output().expect("exo-synth runs")
}

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn tempdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("exo-synth-cli-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn text(o: &Output) -> String {
    format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr))
}

#[test]
fn build_is_deterministic_and_matches_the_committed_artifact() {
    let dir = tempdir("build");
    let paper = root().join("gains/paper.toml");
    let (a, b) = (dir.join("a.gains"), dir.join("b.gains"));
    for out in [&a, &b] {
        let o = exo(&["build", paper.to_str().unwrap(), "-o", out.to_str().unwrap()]);
        assert!(o.status.success(), "{}", text(&o));
        assert!(text(&o).contains("proofs (all passed)"));
    }
    let (ba, bb) = (std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
    assert_eq!(ba, bb, "two builds differ");
    assert_eq!(ba, std::fs::read(root().join("gains/paper.gains")).unwrap(), "gains/paper.gains is stale: rebuild it");
}

#[test]
fn bad_input_exits_2_and_writes_nothing() {
    let dir = tempdir("bad");
    let src = std::fs::read_to_string(root().join("gains/paper.toml")).unwrap();
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, src.replace("j_r = 0.885", "j_r = -0.885")).unwrap();
    let o = exo(&["build", bad.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    let t = text(&o);
    assert!(t.contains("bad.toml:") && t.contains("`robot.j_r`") && t.contains("must be within 0.001 and 10.0 kg m²"), "{t}");
    assert!(!dir.join("bad.gains").exists(), "no artifact may be written");
}

#[test]
fn a_refused_proof_exits_1_and_writes_nothing() {
    let dir = tempdir("refused");
    let src = std::fs::read_to_string(root().join("gains/paper.toml")).unwrap();
    let f = dir.join("big.toml");
    std::fs::write(&f, src.replace("k_h = 0.2\nb_h = 0.3\nk_a = 0.25", "k_h = 0.6\nb_h = 0.6\nk_a = 0.6").replace("mu = 1e7", "mu = 1e4"))
        .unwrap();
    let o = exo(&["build", f.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(text(&o).contains("refused, nothing written"));
    assert!(!dir.join("big.gains").exists());
    // check shows the structure before refusing
    let o = exo(&["check", f.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    assert!(text(&o).contains("free integrators"));
}

#[test]
fn inspect_lists_the_modes_by_name_and_json_parses() {
    let g = root().join("gains/paper.gains");
    let o = exo(&["inspect", g.to_str().unwrap()]);
    assert!(o.status.success());
    let t = text(&o);
    for m in ["LR", "MSt", "TSt", "ISW", "TSW"] {
        assert!(t.contains(m), "{t}");
    }
    let o = exo(&["inspect", "--json", g.to_str().unwrap()]);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["modes"][2]["name"], "TSt");
    assert_eq!(v["modes"].as_array().unwrap().len(), 5);
}

#[test]
fn inspect_speaks_in_the_subject_file_s_terms_not_in_rust_structs() {
    // The oracle is the subject file the artifact was built from: every
    // limit `inspect` prints is that file's value, read back as f32.
    let g = root().join("gains/paper-physical.gains");
    let o = exo(&["inspect", g.to_str().unwrap()]);
    assert!(o.status.success());
    let t = text(&o);
    for dump in ["{ ", " }", "Seconds(", "Limits", "EstimatorConfig", "Some(", "None"] {
        assert!(!t.contains(dump), "a Rust value dump ({dump}) in:\n{t}");
    }
    let subject: toml::Table = std::fs::read_to_string(root().join("gains/paper-physical.toml")).unwrap().parse().unwrap();
    let limits = subject["limits"].as_table().unwrap();
    let section = t.split("[limits]\n").nth(1).unwrap().split("\n[").next().unwrap();
    assert_eq!(section.lines().count(), limits.len(), "{section}");
    for (key, value) in limits {
        let printed =
            section.lines().find_map(|l| l.trim().strip_prefix(&format!("{key} = "))).unwrap_or_else(|| panic!("no {key} in {section}"));
        let want = value.as_float().or_else(|| value.as_integer().map(|i| i as f64)).unwrap() as f32;
        assert_eq!(printed.parse::<f32>().unwrap(), want, "{key}");
    }
    let can = subject["can"].as_table().unwrap();
    let ft = can["ft_cob_id"].as_integer().unwrap();
    assert!(t.contains(&format!("ft_cob_id = 0x{ft:03X}")), "CAN identifiers in hex: {t}");
}

#[test]
fn inspect_refuses_a_corrupt_artifact() {
    let dir = tempdir("corrupt");
    let mut bytes = std::fs::read(root().join("gains/paper.gains")).unwrap();
    bytes[100] ^= 0x04;
    let f = dir.join("x.gains");
    std::fs::write(&f, &bytes).unwrap();
    let o = exo(&["inspect", f.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(text(&o).contains("checksum mismatch"), "{}", text(&o));
}

#[test]
fn diff_reports_equal_different_and_errors() {
    let dir = tempdir("diff");
    let paper = root().join("gains/paper.gains");
    let free = root().join("gains/paper-free.gains");
    assert_eq!(exo(&["diff", paper.to_str().unwrap(), paper.to_str().unwrap()]).status.code(), Some(0));
    let toml = root().join("gains/paper.toml");
    assert_eq!(
        exo(&["diff", toml.to_str().unwrap(), paper.to_str().unwrap()]).status.code(),
        Some(0),
        "rebuild equals the committed artifact"
    );
    let o = exo(&["diff", paper.to_str().unwrap(), free.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    let t = text(&o);
    assert!(t.contains("chain[0][1]") && t.contains("modes[LR].k["), "{t}");
    // A tolerance hides small gain changes but not the chain.
    let o = exo(&["diff", "--tol", "0.5", paper.to_str().unwrap(), free.to_str().unwrap()]);
    assert!(!text(&o).contains("modes[LR].k[tau_r]"));
    assert_eq!(exo(&["diff", paper.to_str().unwrap(), dir.join("missing.gains").to_str().unwrap()]).status.code(), Some(2));
}

#[test]
fn schema_prints_the_committed_schema_and_help_teaches() {
    let o = exo(&["schema"]);
    assert!(o.status.success());
    let committed = std::fs::read_to_string(root().join("schemas/subject.schema.json")).unwrap();
    assert_eq!(String::from_utf8_lossy(&o.stdout).trim_end(), committed.trim_end());
    let help = text(&exo(&["--help"]));
    for cmd in ["build", "check", "inspect", "diff", "schema", "Examples"] {
        assert!(help.contains(cmd), "{help}");
    }
    assert_eq!(exo(&["frobnicate"]).status.code(), Some(2));
}

#[test]
fn check_json_reports_the_feasibility_in_si_units_and_an_infeasible_robot_is_refused() {
    // Table I as printed, marked for simulation only: builds, but infeasible.
    let o = exo(&["check", root().join("gains/paper.toml").to_str().unwrap(), "--json"]);
    assert!(o.status.success(), "{}", text(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let f = &v["feasibility"];
    assert_eq!(f["feasible"], false);
    assert!(f["required"]["link_torque_peak_nm"].as_f64().unwrap() > 150.0);
    assert!(f["available"]["motor_current_peak_a"].as_f64().unwrap() == 10.0);
    assert!(v["refused"].is_null() && v["design"].is_object());
    // Without the simulation-only mark (and with limits within the drive): refused, exit 1.
    let dir = tempdir("infeasible");
    let text_in = std::fs::read_to_string(root().join("gains/paper.toml")).unwrap();
    let edited = text_in
        .replace("simulation_only = true", "simulation_only = false")
        .replace("max_motor_velocity_rad_s = 8000.0", "max_motor_velocity_rad_s = 700.0")
        .replace("max_motor_slew_rad_s2 = 1000000.0", "max_motor_slew_rad_s2 = 10000.0");
    let path = dir.join("real.toml");
    std::fs::write(&path, edited).unwrap();
    let o = exo(&["check", path.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(text(&o).contains("cannot follow its declared gait") && text(&o).contains("A required"), "{}", text(&o));
    let o = exo(&["check", path.to_str().unwrap(), "--json"]);
    assert_eq!(o.status.code(), Some(1));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(v["refused"].as_str().unwrap().contains("cannot follow"));
}

/// The `[robot]` and `[actuator]` sections of a subject file, as a robot file would hold them.
fn robot_file(subject: &str) -> String {
    let src = std::fs::read_to_string(root().join(subject)).unwrap();
    let section = |name: &str| {
        let start = src.find(&format!("\n[{name}]")).unwrap();
        let end = src[start + 1..].find("\n[").map_or(src.len(), |e| start + 1 + e);
        src[start..end].to_string()
    };
    format!("# the paper's drive{}{}\n", section("robot"), section("actuator"))
}

#[test]
fn a_new_subject_from_measurements_builds_and_passes_check_as_written() {
    let dir = tempdir("new");
    let robot = dir.join("robot.toml");
    std::fs::write(&robot, robot_file("gains/paper-physical.toml")).unwrap();
    let subject = dir.join("wearer-1.toml");
    let args = ["new", "--name", "wearer-1", "--mass", "72", "--height", "1.78", "--robot", robot.to_str().unwrap(), "-o"];
    let o = exo(&[&args[..], &[subject.to_str().unwrap()]].concat());
    assert!(o.status.success(), "{}", text(&o));
    let o = exo(&["check", subject.to_str().unwrap()]);
    assert!(o.status.success() && text(&o).contains("all proofs passed"), "{}", text(&o));
    // Never over an existing file; a robot file without its actuator is refused by name.
    let o = exo(&[&args[..], &[subject.to_str().unwrap()]].concat());
    assert_eq!(o.status.code(), Some(2));
    assert!(text(&o).contains("never overwrites"), "{}", text(&o));
    std::fs::write(&robot, "[robot]\nj_r = 0.4\n").unwrap();
    let o = exo(&[&args[..], &[dir.join("other.toml").to_str().unwrap()]].concat());
    assert_eq!(o.status.code(), Some(2));
    assert!(text(&o).contains("no [actuator] table"), "{}", text(&o));
    assert!(!dir.join("other.toml").exists());
}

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
    assert!(t.contains("bad.toml:") && t.contains("`robot.j_r`") && t.contains("must be positive"), "{t}");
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

/// A synthetic walking trial: thigh and shank still, the foot rate of a
/// 1.2 s stride (flat stance, a −5 rad/s swing hump from 45 % to 100 %) on y.
fn synthetic_walk(path: &Path) {
    let mut s = String::from("t_s");
    for p in ["thigh", "shank", "foot"] {
        for c in ["gyr_x", "gyr_y", "gyr_z", "acc_x", "acc_y", "acc_z"] {
            s.push_str(&format!(",{p}_{c}"));
        }
    }
    s.push('\n');
    for k in 0..2400 {
        let t = k as f64 * 0.005;
        let x = ((t + 0.1) % 1.2) / 1.2;
        let w = if x < 0.45 { 0.0 } else { -5.0 * (std::f64::consts::PI * (x - 0.45) / 0.55).sin() };
        s.push_str(&format!("{t:.4},0,0,0,0,0,9.81,0,0,0,0,0,9.81,0,{w:.5},0,0,0,9.81\n"));
    }
    std::fs::write(path, s).unwrap();
}

#[test]
fn replay_and_calibrate_gait_on_a_synthetic_walk() {
    let dir = tempdir("replay");
    let trial = dir.join("walk.csv");
    synthetic_walk(&trial);
    let gains = root().join("gains/paper.gains");
    let out = dir.join("out.csv");
    let o = exo(&["replay", trial.to_str().unwrap(), "--artifact", gains.to_str().unwrap(), "-o", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o));
    let csv = std::fs::read_to_string(&out).unwrap();
    assert!(csv.starts_with("t_s,knee_angle_rad,knee_velocity_rad_s,ankle_acceleration_rad_s2,phase\n"));
    assert_eq!(csv.lines().count(), 2401);
    for phase in ["LR", "MSt", "TSt", "ISW", "TSW"] {
        assert!(csv.lines().any(|l| l.ends_with(&format!(",{phase}"))), "phase {phase} never replayed");
    }
    let o = exo(&["calibrate-gait", trial.to_str().unwrap(), "--artifact", gains.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o));
    let toml = String::from_utf8_lossy(&o.stdout);
    // Unlabelled: zero-crossing events, Perry's fractions; no push-off in
    // this profile, so its level falls to the 0.2 rad/s floor.
    for line in [
        "[gait]",
        "toe_off_gyro_rad_s = 0.000",
        "heel_strike_gyro_rad_s = 0.000",
        "push_off_gyro_rad_s = 0.200",
        "lr_end_fraction = 0.1000",
    ] {
        assert!(toml.contains(line), "{line} missing: {toml}");
    }
    // Labelled, from the simulated gait: the values committed in gains/paper.toml.
    let o = exo(&["calibrate-gait", "--simulated", "--artifact", gains.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o));
    let sim = String::from_utf8_lossy(&o.stdout);
    let committed = std::fs::read_to_string(root().join("gains/paper.toml")).unwrap();
    for key in
        ["heel_strike_gyro_rad_s", "toe_off_gyro_rad_s", "push_off_gyro_rad_s", "lr_end_fraction", "mst_end_fraction", "isw_end_fraction"]
    {
        let value = |text: &str| {
            text.lines()
                .find(|l| l.starts_with(key))
                .and_then(|l| l.split('=').nth(1))
                .and_then(|v| v.split('#').next())
                .map(|v| v.trim().parse::<f64>().unwrap())
        };
        let (a, b) = (value(&sim).unwrap(), value(&committed).unwrap());
        assert!((a - b).abs() < 1e-3, "{key}: calibrated {a}, committed {b}");
    }
    assert!(toml.contains("stuck_timeout_s = 3.600"), "three 1.2 s strides: {toml}");
    // A bad row is named.
    let bad = dir.join("bad.csv");
    let mut lines: Vec<String> = std::fs::read_to_string(&trial).unwrap().lines().map(str::to_string).collect();
    lines[10] = lines[10].replacen(",9.81", ",nan", 1);
    std::fs::write(&bad, lines.join("\n")).unwrap();
    let o = exo(&["replay", bad.to_str().unwrap(), "--artifact", gains.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(text(&o).contains("row 11, column `thigh_acc_z`: not finite"), "{}", text(&o));
}

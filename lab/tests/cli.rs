//! The exo-lab command line, run as a user would.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn lab(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_exo-lab")).args(args).output().expect("exo-lab runs")
}

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn tempdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("exo-lab-cli-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn text(o: &Output) -> String {
    format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr))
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
    let o = lab(&["replay", trial.to_str().unwrap(), "--artifact", gains.to_str().unwrap(), "-o", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o));
    let csv = std::fs::read_to_string(&out).unwrap();
    assert!(csv.starts_with("t_s,knee_angle_rad,knee_velocity_rad_s,ankle_acceleration_rad_s2,phase\n"));
    assert_eq!(csv.lines().count(), 2401);
    for phase in ["LR", "MSt", "TSt", "ISW", "TSW"] {
        assert!(csv.lines().any(|l| l.ends_with(&format!(",{phase}"))), "phase {phase} never replayed");
    }
    let o = lab(&["calibrate-gait", trial.to_str().unwrap(), "--artifact", gains.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o));
    let toml = String::from_utf8_lossy(&o.stdout);
    // Unlabelled: zero-crossing events, Perry's fractions; no push-off in
    // this profile, so its level falls to the 0.2 rad/s floor.
    for line in
        ["[gait]", "toe_off_gyro_rad_s = 0.0\n", "heel_strike_gyro_rad_s = 0.0\n", "push_off_gyro_rad_s = 0.2\n", "lr_end_fraction = 0.1\n"]
    {
        assert!(toml.contains(line), "{line} missing: {toml}");
    }
    // Labelled, from the simulated gait: the values committed in gains/paper.toml.
    let o = lab(&["calibrate-gait", "--simulated", "--artifact", gains.to_str().unwrap()]);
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
    assert!(toml.contains("stuck_timeout_s = 3.6"), "three 1.2 s strides: {toml}");
    // A bad row is named.
    let bad = dir.join("bad.csv");
    let mut lines: Vec<String> = std::fs::read_to_string(&trial).unwrap().lines().map(str::to_string).collect();
    lines[10] = lines[10].replacen(",9.81", ",nan", 1);
    std::fs::write(&bad, lines.join("\n")).unwrap();
    let o = lab(&["replay", bad.to_str().unwrap(), "--artifact", gains.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(text(&o).contains("row 11, column `thigh_acc_z`: not finite"), "{}", text(&o));
}

#[test]
fn exo_synth_runs_the_lab_commands_through_exo_lab() {
    // `cargo test --workspace` builds exo-synth next to exo-lab.
    let synth = Path::new(env!("CARGO_BIN_EXE_exo-lab")).with_file_name("exo-synth");
    if !synth.exists() {
        eprintln!("exo-synth is not built next to exo-lab (run the workspace's tests): forwarding not checked here");
        return;
    }
    let o = Command::new(&synth).args(["replay", "--help"]).output().unwrap();
    assert!(o.status.success() && text(&o).contains("estimator and gait detector"), "{}", text(&o));
    let o = Command::new(&synth).args(["frobnicate"]).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(text(&o).contains("unknown command `frobnicate`"), "{}", text(&o));
}

#[test]
fn a_run_without_samples_never_passes() {
    // 40ed771: `--seconds 2` (shorter than the warm-up then) printed every
    // figure as 0.00, "pass", and exited 0.
    let o = lab(&["simulate", root().join("gains/paper.gains").to_str().unwrap(), "--seconds", "0.001"]);
    let t = text(&o);
    assert_eq!(o.status.code(), Some(1), "{t}");
    assert!(t.contains("no samples") && !t.contains("pass LR"), "{t}");
}

#[test]
fn a_report_s_regenerate_line_makes_the_same_report() {
    let dir = tempdir("regenerate");
    let (first, second) = (dir.join("first"), dir.join("second"));
    let artifact = root().join("gains/paper-physical.gains");
    let o = lab(&[
        "report",
        artifact.to_str().unwrap(),
        "--out",
        first.to_str().unwrap(),
        "--seconds",
        "4",
        "--seed",
        "3",
        "--mismatch",
        "0.1",
    ]);
    assert!(o.status.code().is_some_and(|c| c <= 1), "{}", text(&o));
    let readme = std::fs::read_to_string(first.join("README.md")).unwrap();
    let line = readme.split("Regenerate with `").nth(1).and_then(|r| r.split('`').next()).expect("a regenerate line");
    let mut words: Vec<String> = line.split_whitespace().map(str::to_string).collect();
    assert_eq!(words.remove(0), "exo-lab", "{line}");
    let out = words.iter().position(|w| w == "--out").expect("--out in the line") + 1;
    words[out] = second.to_str().unwrap().to_string();
    let o = Command::new(env!("CARGO_BIN_EXE_exo-lab")).args(&words).output().unwrap();
    assert!(o.status.code().is_some_and(|c| c <= 1), "{}", text(&o));
    let json = |d: &Path| std::fs::read(d.join("report.json")).unwrap();
    assert!(json(&first) == json(&second), "`{line}` made a different report.json");
}

#[test]
fn a_scenario_prints_one_json_object_with_the_fields_the_checks_read_and_refuses_what_it_cannot_run() {
    let gains = root().join("gains/paper-physical.gains");
    let o = lab(&["simulate", gains.to_str().unwrap(), "--scenario", "stand", "--subjects", "1", "--json"]);
    assert!(o.status.success(), "{}", text(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("one JSON object on standard output");
    assert_eq!(v["scenario"], "stand");
    for name in ["markovian", "pid", "no-predictor", "no-repetitive", "motor-off"] {
        let c = &v["controllers"][name];
        for field in ["stopped_subjects", "tau_i_rms", "transition_peak_tau_i", "steady_peak_tau_i", "learnt_after_stop_nm", "runs"] {
            assert!(c.get(field).is_some(), "{name}.{field} missing: {c}");
        }
    }
    assert_eq!(v["controllers"]["markovian"]["stopped_subjects"], 0);
    // Standing has no transition and no gait: null, not a number made up.
    assert!(v["controllers"]["markovian"]["transition_peak_tau_i"].is_null());
    // Which classes the drive can follow needs the subject file.
    let o = lab(&["simulate", gains.to_str().unwrap(), "--scenario", "speeds"]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(text(&o).contains("needs the subject file (.toml)"), "{}", text(&o));
    let o = lab(&["simulate", gains.to_str().unwrap(), "--scenario", "walk-on-water"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(text(&o).contains("start-stop"), "the error lists the scenarios: {}", text(&o));
}

#[test]
fn a_scenario_report_writes_the_table_and_the_worst_transition_it_names() {
    let dir = tempdir("scenario-report");
    let gains = root().join("gains/paper-physical.gains");
    let o = lab(&["report", gains.to_str().unwrap(), "--out", dir.to_str().unwrap(), "--scenario", "start-stop", "--subjects", "2"]);
    assert!(o.status.success(), "{}", text(&o));
    let readme = std::fs::read_to_string(dir.join("README.md")).unwrap();
    assert!(readme.contains("| markovian |") && readme.contains("worst transition"), "{readme}");
    for fig in ["scenario_start-stop", "worst_transition_start-stop"] {
        for ext in ["svg", "png"] {
            assert!(dir.join(format!("{fig}.{ext}")).metadata().is_ok_and(|m| m.len() > 1000), "{fig}.{ext}");
        }
        assert!(readme.contains(&format!("({fig}.svg)")));
    }
    let json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap();
    assert_eq!(json["subjects"], 2);
}

#[test]
fn a_bench_recording_identifies_the_robot_into_a_robot_file() {
    let dir = tempdir("identify");
    let (mcap, robot) = (dir.join("bench.mcap"), dir.join("robot.toml"));
    let artifact = root().join("gains/paper-physical.gains");
    let o = lab(&["simulate", artifact.to_str().unwrap(), "--bench", "--mcap", mcap.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o));
    let o = lab(&["identify", mcap.to_str().unwrap(), "--json", "-o", robot.to_str().unwrap(), "--link-mass", "4"]);
    assert!(o.status.success(), "{}", text(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let k_s = v["robot"]["k_s"]["value"].as_f64().unwrap();
    assert!((k_s - 105.0).abs() < 0.05 * 105.0, "{k_s}");
    let file: toml::Table = std::fs::read_to_string(&robot).unwrap().parse().unwrap();
    assert!(file["robot"]["j_r"].as_float().is_some() && file["actuator"]["motor"].as_str().is_some());
    // Never over an existing file; a file that is not a bench recording is refused by name.
    let o = lab(&["identify", mcap.to_str().unwrap(), "-o", robot.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    let run = dir.join("run.mcap");
    let o = lab(&["simulate", artifact.to_str().unwrap(), "--seconds", "2", "--mcap", run.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o));
    let o = lab(&["identify", run.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(text(&o).contains("not a bench recording"), "{}", text(&o));
}

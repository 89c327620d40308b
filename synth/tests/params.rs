//! Bad parameter files: every error names the file, the key (and line where
//! known) and the rule.

use exo_synth::params::{ParamError, Subject};
use std::path::Path;

const PAPER: &str = include_str!("../../gains/paper.toml");

fn parse(text: &str) -> Result<Subject, ParamError> {
    Subject::parse(text, Path::new("subject.toml"))
}

fn error_of(text: &str) -> ParamError {
    parse(text).expect_err("the file must be refused")
}

/// Replace the first line starting with `prefix` by `line`.
fn with_line(prefix: &str, line: &str) -> String {
    let mut done = false;
    PAPER
        .lines()
        .map(|l| {
            if !done && l.starts_with(prefix) {
                done = true;
                line.to_string()
            } else {
                l.to_string()
            }
        })
        .collect::<Vec<_>>()
        .join("\n")
}

fn line_of(text: &str, prefix: &str) -> usize {
    text.lines().position(|l| l.starts_with(prefix)).unwrap() + 1
}

#[test]
fn the_paper_files_parse() {
    let s = parse(PAPER).unwrap();
    assert_eq!(s.human.modes, ["LR", "MSt", "TSt", "ISW", "TSW"]);
    let p = s.chain_matrix();
    assert_eq!(p[0][0], 0.9);
    assert!((p[4][0] - 0.1).abs() < 1e-15, "the gait chain is cyclic: TSW → LR");
    let free = Subject::load(Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../gains/paper-free.toml"))).unwrap();
    assert!(free.chain_matrix().iter().flatten().all(|&x| (x - 0.2).abs() < 1e-15));
}

#[test]
fn unknown_key_is_named_with_its_line() {
    let text = with_line("k_s = ", "k_s = 105.0\nk_spring = 3.0");
    let e = error_of(&text);
    assert_eq!(e.file, Path::new("subject.toml"));
    assert!(e.rule.contains("unknown field `k_spring`"), "{e}");
    assert_eq!(e.line, Some(line_of(&text, "k_spring")));
    assert!(e.to_string().starts_with("subject.toml:"), "{e}");
}

#[test]
fn missing_field_is_named() {
    let e = error_of(&with_line("b_w = ", ""));
    assert!(e.rule.contains("missing field `b_w`"), "{e}");
}

#[test]
fn wrong_type_is_refused() {
    let text = with_line("k_a = ", "k_a = \"stiff\"");
    let e = error_of(&text);
    assert!(e.rule.contains("invalid type"), "{e}");
    assert_eq!(e.line, Some(line_of(&text, "k_a = ")));
}

#[test]
fn arrays_of_the_wrong_length_are_refused() {
    let text = with_line("k_h = ", "k_h = [175.0, 200.0, 130.0, 400.0]");
    let e = error_of(&text);
    assert_eq!(e.key, "human.k_h");
    assert!(e.rule.contains("one value per mode (5), has 4"), "{e}");
    assert_eq!(e.line, Some(line_of(&text, "k_h = ")));
    let e = error_of(&with_line("q = ", "q = [1.0, 1.0, 1.0]"));
    assert_eq!(e.key, "weights.q");
}

#[test]
fn non_positive_physical_values_are_refused() {
    for (prefix, line, key) in
        [("j_r = ", "j_r = 0.0", "robot.j_r"), ("b_a = ", "b_a = -10.0", "attachment.b_a"), ("ts_s = ", "ts_s = -0.005", "model.ts_s")]
    {
        let e = error_of(&with_line(prefix, line));
        assert_eq!(e.key, key);
        assert!(e.rule.contains("must be within"), "{e}");
    }
    let e = error_of(&with_line("b_h = ", "b_h = [2.0, 1.2, 0.0, 4.0, 1.5]"));
    assert_eq!(e.key, "human.b_h[2]");
}

#[test]
fn non_stochastic_chain_rows_are_refused() {
    let text = PAPER.replace(
        "preset = \"gait\"       # stay 0.9, else the next sub-phase (Sec. IV-B)\nstay = 0.9",
        "preset = \"matrix\"\np = [[0.9, 0.1, 0, 0, 0], [0, 0.9, 0.1, 0, 0], [0, 0, 0.8, 0.1, 0], [0, 0, 0, 0.9, 0.1], [0.1, 0, 0, 0, 0.9]]",
    );
    let e = error_of(&text);
    assert_eq!(e.key, "chain.p[2]");
    assert!(e.rule.contains("row-stochastic"), "{e}");
    let e = error_of(&with_line("stay = ", "stay = 1.5"));
    assert_eq!(e.key, "chain.stay");
}

#[test]
fn nan_and_infinity_are_refused() {
    let e = error_of(&with_line("b_r = ", "b_r = nan"));
    assert_eq!(e.key, "robot.b_r");
    assert!(e.rule.contains("must be within") && e.rule.contains("got NaN"), "{e}");
    let e = error_of(&with_line("r = ", "r = inf"));
    assert_eq!(e.key, "weights.r");
    let e = error_of(&with_line("k_h = ", "k_h = [175.0, 200.0, nan, 400.0, 145.0]"));
    assert_eq!(e.key, "human.k_h[2]");
}

#[test]
fn inconsistent_runtime_settings_are_refused() {
    let e = error_of(&with_line("r2 = ", "r2 = 3.0"));
    assert_eq!(e.key, "gait.r2");
    assert!(e.rule.contains("below gait.r1"), "{e}");
    let e = error_of(&with_line("epos_node_id = ", "epos_node_id = 0"));
    assert_eq!(e.key, "can.epos_node_id");
    let e = error_of(&with_line("mu = ", "mu = \"big\""));
    assert!(e.rule.contains("a positive number, \"inf\" or \"auto\""), "{e}");
    let e = error_of(&with_line("k_a = 0.25", "k_a = 1.5"));
    assert_eq!(e.key, "robust.uncertainty.k_a");
}

#[test]
fn the_digest_changes_with_any_number_and_not_with_comments() {
    let a = parse(PAPER).unwrap().digest();
    let b = parse(&format!("# a comment\n{PAPER}")).unwrap().digest();
    let c = parse(&with_line("k_s = ", "k_s = 105.000001")).unwrap().digest();
    assert_eq!(a, b);
    assert_ne!(a, c);
}

#[test]
fn the_committed_schema_is_current() {
    let committed = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../schemas/subject.schema.json")).unwrap();
    assert_eq!(
        committed.trim_end(),
        exo_synth::schema_json().trim_end(),
        "schemas/subject.schema.json is stale: run `exo-synth schema > schemas/subject.schema.json`"
    );
}

#[test]
fn a_chain_that_rules_out_a_switch_the_detector_makes_is_refused() {
    // MSt never leaves MSt in this chain, but the detector goes on to TSt:
    // the stability proof would say nothing about the switching that happens.
    let text = PAPER.replace(
        "preset = \"gait\"       # stay 0.9, else the next sub-phase (Sec. IV-B)\nstay = 0.9",
        "preset = \"matrix\"\np = [[0.9, 0.1, 0, 0, 0], [0, 1, 0, 0, 0], [0, 0, 0.9, 0.1, 0], [0, 0, 0, 0.9, 0.1], [0.1, 0, 0, 0, 0.9]]",
    );
    let e = error_of(&text);
    assert_eq!(e.key, "chain");
    assert!(e.rule.contains("gait cycle"), "{e}");
}

#[test]
fn the_delay_design_point_is_required_with_a_modelled_delay_and_refused_without() {
    const PHYSICAL: &str = include_str!("../../gains/paper-physical.toml");
    let physical = |from: &str, to: &str| {
        assert!(PHYSICAL.contains(from), "{from}");
        PHYSICAL.replace(from, to)
    };
    assert_eq!(parse(PHYSICAL).unwrap().model.delay_design_fraction, Some(0.85));
    let point = "delay_design_fraction = 0.85\n";
    for (text, rule) in [
        (physical(point, ""), "is required with model.delay_in_design = true"),
        (physical(point, "delay_design_fraction = 1.5\n"), "must be in [0, 1]"),
        (physical(point, "delay_design_fraction = -0.1\n"), "must be in [0, 1]"),
        (physical(point, "delay_design_fraction = nan\n"), "must be a finite number"),
        (physical("method = \"lqr\"", "method = \"rlqr\""), "must be 0.5 with robust.method = \"rlqr\""),
        (physical("delay_in_design = true", "delay_in_design = false"), "needs model.delay_in_design = true"),
    ] {
        let e = error_of(&text);
        assert_eq!(e.key, "model.delay_design_fraction", "{e}");
        assert!(e.rule.contains(rule), "{e}");
    }
    // The middle of the range is the R-LQR's own design point.
    let rlqr_middle = physical("method = \"lqr\"", "method = \"rlqr\"").replace(point, "delay_design_fraction = 0.5\n");
    if let Err(e) = parse(&rlqr_middle) {
        assert_ne!(e.key, "model.delay_design_fraction", "{e}");
    }
}

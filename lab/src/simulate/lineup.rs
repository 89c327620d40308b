//! The controllers of a comparison: the artifact, the PID baseline, the
//! admittance loop, the ablations synthesised from the parameter file, the
//! artifact without its learnt terms, and the motor switched off.

use exo_runtime::core::control::ControllerKind;
use exo_runtime::core::settings::Method;
use exo_runtime::CheckedGains;
use exo_sim::experiment::Actuation;
use exo_synth::artifact;
use exo_synth::design;
use exo_synth::params::{Chain, MuSetting, MuWord, Subject, Uncertainty};

/// One controller of the comparison.
pub struct Entry {
    pub name: &'static str,
    pub about: String,
    pub gains: CheckedGains,
    pub actuation: Actuation,
}

/// The controllers to compare. With a parameter file the two ablations are
/// synthesised from it; with an artifact only what it carries can run.
pub fn lineup(gains: &CheckedGains, subject: Option<&Subject>, notes: &mut Vec<String>) -> Vec<Entry> {
    let mut out = vec![
        Entry {
            name: "markovian",
            about: "the artifact: cascade of eq. (18) + Markovian inner loop".into(),
            gains: gains.clone(),
            actuation: Actuation::Runtime(ControllerKind::Markovian),
        },
        Entry {
            name: "pid",
            about: format!("PID on τ_i, kp {} ki {} kd {} ([baseline.pid])", gains.pid.kp, gains.pid.ki, gains.pid.kd),
            gains: gains.clone(),
            actuation: Actuation::Runtime(ControllerKind::Pid),
        },
    ];
    match admittance(gains, &ADMITTANCE) {
        Ok(e) => out.push(e),
        Err(e) => notes.push(e),
    }
    match subject {
        Some(s) => {
            for (name, about, variant) in ablations(s) {
                match design::compile(&variant).map_err(|e| e.to_string()).and_then(|d| artifact::gains(&d).map_err(|e| e.to_string())) {
                    Ok(g) => {
                        if g.modes.iter().zip(&gains.modes).all(|(a, b)| a.k == b.k) && g.modes.len() == gains.modes.len() {
                            notes.push(format!(
                                "{name}: the same gains as markovian (the file's design is already the nominal LQR), not run twice"
                            ));
                        } else {
                            out.push(Entry {
                                name,
                                about: about.into(),
                                gains: g,
                                actuation: Actuation::Runtime(ControllerKind::Markovian),
                            });
                        }
                    }
                    Err(e) => notes.push(format!("{name}: not synthesised: {e}")),
                }
            }
        }
        None => notes.push("ablations need the parameter file (pass the .toml, not the .gains)".into()),
    }
    out.push(Entry {
        name: "motor-off",
        about: "zero motor command: the robot as a passive load".into(),
        gains: gains.clone(),
        actuation: Actuation::MotorOff,
    });
    out
}

/// An admittance (velocity) outer loop's settings (the ablation): what
/// fraction of the wearer's knee rate is commanded, and a factor on the
/// artifact's PID gains, which close the τ_i loop around it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdmittanceTuning {
    pub velocity_feedforward: f32,
    pub feedback_scale: f32,
}

/// Tuned for `gains/paper-physical.gains` by `lab/examples/admittance_search.rs`
/// (seeds 1–8, 30 s, at the actuator's delay and one tick more: in-sample
/// there); other artifacts run it untuned.
pub const ADMITTANCE: AdmittanceTuning = AdmittanceTuning { velocity_feedforward: 0.45, feedback_scale: 1.2 };

/// The admittance loop on `gains`' world and PID, as a controller of the
/// comparison; an error names the rule the scaled PID gains break.
pub fn admittance(gains: &CheckedGains, t: &AdmittanceTuning) -> Result<Entry, String> {
    let mut g = gains.clone().into_inner();
    g.pid.kp *= t.feedback_scale;
    g.pid.ki *= t.feedback_scale;
    g.pid.kd *= t.feedback_scale;
    let g = CheckedGains::new(g).map_err(|e| format!("admittance: not run, its settings break a rule: {e}"))?;
    Ok(Entry {
        name: "admittance",
        about: format!(
            "velocity outer loop: {} × the wearer's knee rate commanded, the PID on τ_i × {} on top",
            t.velocity_feedforward, t.feedback_scale
        ),
        gains: g,
        actuation: Actuation::Runtime(ControllerKind::Admittance { velocity_feedforward: t.velocity_feedforward }),
    })
}

/// The artifact without each of its learnt terms (the gait predictor's
/// feed-forward, the repetitive correction): what each buys and costs. None
/// for a term the artifact does not use.
pub fn learnt_ablations(gains: &CheckedGains) -> Vec<Entry> {
    let without = |name: &'static str, about: &str, strip: fn(&mut exo_runtime::Gains)| {
        let mut g = gains.clone().into_inner();
        strip(&mut g);
        // Taking a term away keeps every other setting within its bounds.
        CheckedGains::new(g).ok().map(|g| Entry {
            name,
            about: about.into(),
            gains: g,
            actuation: Actuation::Runtime(ControllerKind::Markovian),
        })
    };
    let o = &gains.outer;
    let mut out = Vec::new();
    if o.predictive_feedforward > 0.0 {
        out.extend(without("no-predictor", "the artifact without the gait predictor's feed-forward", |g| {
            g.outer.predictive_feedforward = 0.0
        }));
    }
    if o.repetitive_gain > 0.0 && o.repetitive_max_nm > 0.0 {
        out.extend(without("no-repetitive", "the artifact without the repetitive correction", |g| g.outer.repetitive_gain = 0.0));
    }
    out
}

/// The ablation designs: the same file with one ingredient taken away.
fn ablations(s: &Subject) -> Vec<(&'static str, &'static str, Subject)> {
    let mut nominal = s.clone();
    nominal.robust.uncertainty = Uncertainty::None;
    nominal.robust.method = Method::Lqr;
    nominal.robust.mu = MuSetting::Word(MuWord::Inf);
    let mut paper = s.clone();
    paper.robust.method = Method::Rlqr;
    paper.robust.mu = MuSetting::Word(MuWord::Auto);
    let mut single = s.clone();
    let n = s.human.k_h.len() as f64;
    single.human.modes = vec!["ALL".into()];
    single.human.phase_modes = None;
    single.human.k_h = vec![s.human.k_h.iter().sum::<f64>() / n];
    single.human.b_h = vec![s.human.b_h.iter().sum::<f64>() / n];
    single.chain = Chain::Matrix { p: vec![vec![1.0]] };
    vec![
        ("lqr-no-uncertainty", "ablation: MJLS LQR designed without the uncertainty model", nominal),
        ("rlqr-paper", "the paper's R-LQR (Algorithm 3), μ = auto", paper),
        ("single-mode", "ablation: one LQR for the mean human (no switching)", single),
    ]
}

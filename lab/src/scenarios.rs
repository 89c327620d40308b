//! The whole-walk scenarios (`exo-lab simulate --scenario NAME`): every
//! controller of the comparison on the same simulated subjects through
//! standing, starting, speed changes, trips, stopping and free movements
//! ([`exo_sim::scenario`]), with the measures of each transition.

use crate::simulate::{quantiles, Entry};
use crate::table::Table;
use exo_runtime::CheckedGains;
use exo_sim::experiment::{Run, Sample};
use exo_sim::scenario::{stride_period, ScenarioName, ScenarioSetup, Transition, TransitionKind};
use exo_sim::setup::Setup;
use exo_synth::params::Subject;
use serde::Serialize;

/// Which speed classes the drive can follow: the feasibility check of the
/// subject file with its gait demand set to each class, at the class's
/// stride period ([`stride_period`]).
pub fn followable(subject: &Subject) -> [bool; 5] {
    let declared = subject.gait_demand;
    let mut out = [false; 5];
    for class in exo_runtime::core::normative::SpeedClass::ALL {
        let mut s = subject.clone();
        s.gait_demand.speed_class = class;
        s.gait_demand.stride_s = stride_period(class, declared.speed_class, declared.stride_s as f64) as f32;
        out[class as usize] = exo_synth::feasibility::check(&s).feasible;
    }
    out
}

/// How long after a transition its peak is looked for [s].
pub const AFTER_TRANSITION_S: f64 = 1.0;
/// Steady gait: from this long after a transition has settled [s].
pub const STEADY_AFTER_S: f64 = 2.0;
/// The learnt terms are judged this long after the wearer has stopped [s].
pub const LEARNT_AFTER_STOP_S: f64 = 0.5;

/// The measures of one run.
#[derive(Debug, Clone, Serialize)]
pub struct RunMeasures {
    pub stopped: bool,
    /// The stop's reason: its name in logs (snake_case) and in words.
    pub stop_reason: Option<String>,
    pub stop_said: Option<String>,
    /// τ_i RMS over the scenario after the warm-up [Nm].
    pub tau_i_rms: f64,
    /// Per activity: τ_i RMS while standing, walking steadily, moving freely [Nm] (NaN: none).
    pub standing_tau_i_rms: f64,
    pub steady_tau_i_rms: f64,
    pub free_tau_i_rms: f64,
    /// Largest |τ_i| within 1 s after any transition (during a trip and the 1 s after) [Nm].
    pub transition_peak_tau_i: f64,
    /// The kind of transition where that peak was, and when [s].
    pub worst_transition: Option<String>,
    pub worst_transition_t: f64,
    /// Largest |τ_i| in steady gait at the fastest class the scenario walks [Nm].
    pub steady_peak_tau_i: f64,
    /// Largest |learnt share of τ_r^d| from 0.5 s after each stop has settled to the next start [Nm].
    pub learnt_after_stop_nm: f64,
    /// Work of the interaction torque on the wearer's knee while standing, ∫ τ_i φ̇_h dt [J] (absolute).
    pub standing_work_j: f64,
    /// After a start, a speed change or a trip: the strides until one's τ_i
    /// RMS is within 10 % of the run's steady figure (median over the
    /// transitions that reach it before the bout ends; NaN: none does).
    pub strides_to_steady: f64,
    /// The gait detector against the true phase: the share of steady-gait
    /// samples in the true phase, the median delay of its heel strikes and
    /// toe offs after the true ones [ms] (each true event matched with the
    /// nearest detected one within 150 ms), and the share of standing
    /// samples it reports as mid-stance, the standing mode.
    pub phase_agreement: f64,
    pub heel_strike_delay_ms: f64,
    pub toe_off_delay_ms: f64,
    pub standing_recognised: f64,
    /// Transitions in the run.
    pub transitions: usize,
}

/// A true event and the detector's are the same event within this [s].
pub const EVENT_MATCH_S: f64 = 0.15;

/// The median delay [ms] of the detector's `from → to` phase changes after
/// the true ones, each true one matched with the nearest detected within
/// [`EVENT_MATCH_S`].
fn event_delay_ms(s: &[&Sample], from: u8, to: u8) -> f64 {
    let times = |f: &dyn Fn(&Sample) -> u8| -> Vec<f64> {
        (1..s.len()).filter(|&i| f(s[i - 1]) == from && f(s[i]) == to).map(|i| s[i].t).collect()
    };
    let (truth, detected) = (times(&|x| x.true_mode), times(&|x| x.mode));
    let delays = truth
        .iter()
        .filter_map(|&t| detected.iter().map(|&d| d - t).filter(|d| d.abs() <= EVENT_MATCH_S).min_by(|a, b| a.abs().total_cmp(&b.abs())));
    median(delays.map(|d| 1e3 * d)).unwrap_or(f64::NAN)
}

fn rms(v: impl Iterator<Item = f64>) -> f64 {
    let (mut s, mut n) = (0.0, 0usize);
    for x in v {
        s += x * x;
        n += 1;
    }
    if n == 0 {
        f64::NAN
    } else {
        (s / n as f64).sqrt()
    }
}

/// The share of `true` (NaN when there is nothing).
fn share(v: impl Iterator<Item = bool>) -> f64 {
    let (mut yes, mut n) = (0usize, 0usize);
    for b in v {
        yes += b as usize;
        n += 1;
    }
    if n == 0 {
        f64::NAN
    } else {
        yes as f64 / n as f64
    }
}

fn peak(v: impl Iterator<Item = f64>) -> f64 {
    v.fold(f64::NAN, |m, x| if m.is_nan() || x.abs() > m { x.abs() } else { m })
}

/// What the wearer does at `t` from the transitions: standing, walking
/// steadily, moving freely, or in a transition (none of those).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Segment {
    Standing,
    Steady,
    Free,
    Transient,
}

fn segment_at(t: f64, trs: &[Transition], first_move: f64) -> Segment {
    if t < first_move {
        return Segment::Standing;
    }
    // The last transition begun by `t`, and whether the free movements are on.
    let mut state = Segment::Standing;
    let mut free_on = false;
    let mut last: Option<&Transition> = None;
    for tr in trs.iter().take_while(|tr| tr.t <= t) {
        match tr.kind {
            TransitionKind::Start | TransitionKind::Speed | TransitionKind::Trip => state = Segment::Steady,
            TransitionKind::Stop => state = Segment::Standing,
            TransitionKind::Free => {
                free_on = !free_on;
                state = if free_on { Segment::Free } else { Segment::Standing };
            }
        }
        last = Some(tr);
    }
    match last {
        Some(tr) if t < tr.settled_t + if state == Segment::Steady { STEADY_AFTER_S } else { 0.0 } => Segment::Transient,
        _ => state,
    }
}

/// The measures of a recorded run; `from`: the start of the measured
/// window [s]. A stopped run is measured up to its stop (after it the
/// motor is off: what the wearer feels then is the stop's, counted as a stop).
pub fn measure(run: &Run, from: f64) -> RunMeasures {
    let until = run.stop.as_ref().map_or(f64::INFINITY, |st| st.t);
    let s: Vec<&Sample> = run.samples.iter().filter(|s| s.t >= from && s.t < until).collect();
    let trs = &run.transitions;
    let first_move = trs.first().map_or(f64::INFINITY, |t| t.t);
    let seg: Vec<Segment> = s.iter().map(|x| segment_at(x.t, trs, first_move)).collect();
    let of = |k: Segment| rms(s.iter().zip(&seg).filter(|(_, g)| **g == k).map(|(x, _)| x.tau_i));
    let mut worst = (f64::NAN, None, f64::NAN);
    for tr in trs.iter().filter(|tr| tr.t >= from) {
        let end = tr.settled_t.max(tr.t) + AFTER_TRANSITION_S;
        let p = peak(s.iter().filter(|x| x.t >= tr.t && x.t < end).map(|x| x.tau_i));
        if p.is_finite() && !(p <= worst.0) {
            worst = (p, Some(format!("{} at {:.0} % of the stride", tr.kind.name(), 100.0 * tr.cycle)), tr.t);
        }
    }
    // The fastest class walked (by stride period) and its steady peak.
    let fastest = trs
        .iter()
        .filter(|t| matches!(t.kind, TransitionKind::Start | TransitionKind::Speed))
        .map(|t| t.to)
        .max_by(|a, b| a.dimensionless_speed().total_cmp(&b.dimensionless_speed()));
    let walking_class = |t: f64| trs.iter().take_while(|tr| tr.t <= t).filter(|tr| tr.kind != TransitionKind::Free).last().map(|tr| tr.to);
    let steady_peak = peak(
        s.iter()
            .zip(&seg)
            .filter(|(x, g)| **g == Segment::Steady && fastest.is_some() && walking_class(x.t) == fastest)
            .map(|(x, _)| x.tau_i),
    );
    let mut learnt = f64::NAN;
    for (i, tr) in trs.iter().enumerate().filter(|(_, t)| t.kind == TransitionKind::Stop) {
        let until = trs[i + 1..].iter().find(|t| t.kind == TransitionKind::Start).map_or(f64::INFINITY, |t| t.t);
        let p = peak(
            s.iter().filter(|x| x.t >= tr.settled_t + LEARNT_AFTER_STOP_S && x.t < until).map(|x| x.tau_r_predicted + x.tau_r_repetitive),
        );
        if p.is_finite() && !(p <= learnt) {
            learnt = p;
        }
    }
    let strides_to_steady = strides_to_steady(&s, trs, of(Segment::Steady));
    let ts = s.windows(2).next().map_or(0.005, |w| w[1].t - w[0].t);
    let standing_work_j =
        s.iter().zip(&seg).filter(|(_, g)| **g == Segment::Standing).map(|(x, _)| x.tau_i * x.dphi_h * ts).sum::<f64>().abs();
    RunMeasures {
        stopped: run.stop.is_some(),
        stop_reason: run.stop.as_ref().map(|st| st.name.clone()),
        stop_said: run.stop.as_ref().map(|st| st.said.clone()),
        tau_i_rms: rms(s.iter().map(|x| x.tau_i)),
        standing_tau_i_rms: of(Segment::Standing),
        steady_tau_i_rms: of(Segment::Steady),
        free_tau_i_rms: of(Segment::Free),
        transition_peak_tau_i: worst.0,
        worst_transition: worst.1,
        worst_transition_t: worst.2,
        steady_peak_tau_i: steady_peak,
        learnt_after_stop_nm: learnt,
        standing_work_j,
        strides_to_steady,
        phase_agreement: share(s.iter().zip(&seg).filter(|(_, g)| **g == Segment::Steady).map(|(x, _)| x.mode == x.true_mode)),
        heel_strike_delay_ms: event_delay_ms(&s, 4, 0),
        toe_off_delay_ms: event_delay_ms(&s, 2, 3),
        standing_recognised: share(s.iter().zip(&seg).filter(|(_, g)| **g == Segment::Standing).map(|(x, _)| x.mode == 1)),
        transitions: trs.len(),
    }
}

/// How far τ_i RMS of a stride may be above the steady figure and count as back.
pub const BACK_TO_STEADY: f64 = 1.1;

/// The median over the walking transitions of the strides (true heel strike
/// to heel strike, from the first after the transition) until one's τ_i RMS
/// is within [`BACK_TO_STEADY`] × `steady`; a bout that ends first counts for nothing.
fn strides_to_steady(s: &[&Sample], trs: &[Transition], steady: f64) -> f64 {
    let strikes: Vec<usize> = (1..s.len()).filter(|&i| s[i - 1].true_mode == 4 && s[i].true_mode == 0).collect();
    let mut counts = Vec::new();
    for (i, tr) in
        trs.iter().enumerate().filter(|(_, t)| matches!(t.kind, TransitionKind::Start | TransitionKind::Speed | TransitionKind::Trip))
    {
        let bout_end = trs[i + 1..].iter().find(|t| t.kind == TransitionKind::Stop).map_or(f64::INFINITY, |t| t.t);
        let strides = strikes.windows(2).filter(|w| s[w[0]].t >= tr.t && s[w[1]].t <= bout_end);
        for (n, w) in strides.enumerate() {
            if rms(s[w[0]..w[1]].iter().map(|x| x.tau_i)) <= BACK_TO_STEADY * steady {
                counts.push((n + 1) as f64);
                break;
            }
        }
    }
    median(counts.into_iter()).unwrap_or(f64::NAN)
}

/// One controller over the subjects: medians (over the subjects with a
/// value; JSON null when none has one).
#[derive(Debug, Clone, Serialize)]
pub struct ControllerScenario {
    pub about: String,
    pub stopped_subjects: usize,
    /// Each stop's reason (its name in logs) and how many subjects it stopped.
    pub stop_reasons: Vec<(String, usize)>,
    /// The same in words.
    #[serde(skip)]
    pub stop_words: Vec<(String, usize)>,
    pub tau_i_rms: Option<f64>,
    pub standing_tau_i_rms: Option<f64>,
    pub steady_tau_i_rms: Option<f64>,
    pub free_tau_i_rms: Option<f64>,
    pub transition_peak_tau_i: Option<f64>,
    pub steady_peak_tau_i: Option<f64>,
    pub learnt_after_stop_nm: Option<f64>,
    pub standing_work_j: Option<f64>,
    pub strides_to_steady: Option<f64>,
    pub phase_agreement: Option<f64>,
    pub heel_strike_delay_ms: Option<f64>,
    pub toe_off_delay_ms: Option<f64>,
    pub standing_recognised: Option<f64>,
    /// The worst transition over the subjects (largest peak): what, which subject, when.
    pub worst_transition: Option<String>,
    pub runs: Vec<RunMeasures>,
}

fn median(v: impl Iterator<Item = f64>) -> Option<f64> {
    let v: Vec<f64> = v.filter(|x| x.is_finite()).collect();
    (!v.is_empty()).then(|| quantiles(v)[1])
}

fn summarise(about: &str, runs: Vec<RunMeasures>) -> ControllerScenario {
    let count = |of: &dyn Fn(&RunMeasures) -> Option<&String>| {
        let mut out: Vec<(String, usize)> = Vec::new();
        for r in runs.iter().filter_map(of) {
            match out.iter_mut().find(|(n, _)| n == r) {
                Some(e) => e.1 += 1,
                None => out.push((r.clone(), 1)),
            }
        }
        out
    };
    let (reasons, words) = (count(&|r| r.stop_reason.as_ref()), count(&|r| r.stop_said.as_ref()));
    let worst = runs
        .iter()
        .enumerate()
        .filter(|(_, r)| r.transition_peak_tau_i.is_finite())
        .max_by(|a, b| a.1.transition_peak_tau_i.total_cmp(&b.1.transition_peak_tau_i))
        .map(|(i, r)| {
            format!(
                "{:.2} Nm, subject {}, {} (t = {:.1} s)",
                r.transition_peak_tau_i,
                i + 1,
                r.worst_transition.clone().unwrap_or_default(),
                r.worst_transition_t
            )
        });
    ControllerScenario {
        about: about.to_string(),
        stopped_subjects: runs.iter().filter(|r| r.stopped).count(),
        stop_reasons: reasons,
        stop_words: words,
        tau_i_rms: median(runs.iter().map(|r| r.tau_i_rms)),
        standing_tau_i_rms: median(runs.iter().map(|r| r.standing_tau_i_rms)),
        steady_tau_i_rms: median(runs.iter().map(|r| r.steady_tau_i_rms)),
        free_tau_i_rms: median(runs.iter().map(|r| r.free_tau_i_rms)),
        transition_peak_tau_i: median(runs.iter().map(|r| r.transition_peak_tau_i)),
        steady_peak_tau_i: median(runs.iter().map(|r| r.steady_peak_tau_i)),
        learnt_after_stop_nm: median(runs.iter().map(|r| r.learnt_after_stop_nm)),
        standing_work_j: median(runs.iter().map(|r| r.standing_work_j)),
        strides_to_steady: median(runs.iter().map(|r| r.strides_to_steady)),
        phase_agreement: median(runs.iter().map(|r| r.phase_agreement)),
        heel_strike_delay_ms: median(runs.iter().map(|r| r.heel_strike_delay_ms)),
        toe_off_delay_ms: median(runs.iter().map(|r| r.toe_off_delay_ms)),
        standing_recognised: median(runs.iter().map(|r| r.standing_recognised)),
        worst_transition: worst,
        runs,
    }
}

/// Everything `simulate --scenario` reports.
#[derive(Debug, Clone, Serialize)]
pub struct ScenarioReport {
    pub scenario: &'static str,
    pub about: &'static str,
    pub subjects: usize,
    pub seed: u64,
    pub seconds: f64,
    /// The speed classes the drive can follow (the feasibility check per class).
    pub followable_classes: Vec<&'static str>,
    /// Controllers in the lineup's order.
    pub controllers: serde_json::Map<String, serde_json::Value>,
    #[serde(skip)]
    pub order: Vec<(&'static str, ControllerScenario)>,
    pub notes: Vec<String>,
}

/// The setup of a scenario run from the lab's setup.
pub fn scenario_setup(base: &Setup, name: ScenarioName, followable: [bool; 5]) -> Setup {
    Setup { seconds: name.seconds(), scenario: Some(ScenarioSetup { name, followable }), record: true, ..*base }
}

/// Run every entry through the scenario on `subjects` subjects (seeds
/// `setup.seed + i`), in parallel.
pub fn run(
    world: &CheckedGains,
    entries: &[Entry],
    setup: &Setup,
    subjects: usize,
    notes: Vec<String>,
    progress: &(dyn Fn() + Sync),
) -> ScenarioReport {
    let sc = setup.scenario.expect("a scenario setup");
    let measured = crate::simulate::each_run(world, entries, setup, subjects, progress, |r| {
        let from = armed_at(&r) + setup.warmup_s;
        measure(&r, from)
    });
    let order: Vec<(&'static str, ControllerScenario)> =
        entries.iter().zip(measured).map(|(e, runs)| (e.name, summarise(&e.about, runs))).collect();
    let controllers = order.iter().map(|(n, c)| (n.to_string(), serde_json::to_value(c).unwrap_or_default())).collect();
    let declared = world.gait_demand.speed_class;
    ScenarioReport {
        scenario: sc.name.name(),
        about: sc.name.about(),
        subjects,
        seed: setup.seed,
        seconds: setup.seconds,
        followable_classes: sc.classes(declared).0.iter().map(|c| c.name()).collect(),
        controllers,
        order,
        notes,
    }
}

/// When the run's leg was armed: the first running sample [s].
pub fn armed_at(r: &Run) -> f64 {
    r.samples.iter().find(|s| s.running).map_or(0.0, |s| s.t)
}

/// The first controller's gait detector against the true phase, in one line.
fn detector_line(r: &ScenarioReport) -> Option<String> {
    let (name, c) = r.order.first()?;
    let pct = |v: Option<f64>| v.map_or("-".to_string(), |x| format!("{:.1} %", 100.0 * x));
    let ms = |v: Option<f64>| v.map_or("-".to_string(), |x| format!("{x:+.0} ms"));
    Some(format!(
        "{name}: gait detector in steady gait {} of samples in the true phase, heel strike {}, toe off {} after the true event; standing reported as mid-stance {}",
        pct(c.phase_agreement),
        ms(c.heel_strike_delay_ms),
        ms(c.toe_off_delay_ms),
        pct(c.standing_recognised)
    ))
}

/// The scenario's table: one row per controller.
fn controller_table(r: &ScenarioReport) -> Table {
    let f = |v: Option<f64>| v.map_or("–".to_string(), |x| format!("{x:.2}"));
    let mut t = Table::new(&[
        "controller",
        "stopped",
        "τ_i RMS",
        "standing",
        "steady",
        "free",
        "transition",
        "steady peak",
        "learnt",
        "work",
        "strides",
    ]);
    for (name, c) in &r.order {
        t.row(vec![
            name.to_string(),
            c.stopped_subjects.to_string(),
            f(c.tau_i_rms),
            f(c.standing_tau_i_rms),
            f(c.steady_tau_i_rms),
            f(c.free_tau_i_rms),
            f(c.transition_peak_tau_i),
            f(c.steady_peak_tau_i),
            f(c.learnt_after_stop_nm),
            f(c.standing_work_j),
            c.strides_to_steady.map_or("–".to_string(), |x| format!("{x:.1}")),
        ]);
    }
    t
}

/// The scenario as a table, one row per controller.
pub fn render(r: &ScenarioReport) -> String {
    let mut out = format!(
        "scenario {}: {}\n{} subjects (seeds {}–{}), {} s each after a {} s standing start; speed classes the drive can follow: {}\n\n",
        r.scenario,
        r.about,
        r.subjects,
        r.seed,
        r.seed + r.subjects as u64 - 1,
        r.seconds,
        exo_sim::scenario::STANDING_START_S,
        r.followable_classes.join(", ")
    );
    out += "medians over subjects [Nm; work in J]\n";
    out += &controller_table(r).text("");
    out += "\ncolumns: τ_i RMS over the scenario; RMS while standing, in steady gait (2 s after any transition), in free movements; \
the largest |τ_i| within 1 s after a transition; the largest in steady gait at the fastest class walked; the learnt terms' \
largest |share of τ_r^d| from 0.5 s after the wearer has stopped; the work of τ_i on the knee while standing; the strides \
after a start, speed change or trip until one's τ_i RMS is within 10 % of the steady figure.\n";
    if let Some(line) = detector_line(r) {
        out += &format!("{line}\n");
    }
    for (name, c) in &r.order {
        if let Some(w) = &c.worst_transition {
            out += &format!("{name}: worst transition {w}\n");
        }
        for (reason, n) in &c.stop_words {
            out += &format!("{name}: {n} subject(s) stopped: {reason}\n");
        }
    }
    for n in &r.notes {
        out += &format!("note: {n}\n");
    }
    out
}

/// The scenario report folder's README: how it was made, the table, the
/// worst transitions and stops, the figures.
pub fn markdown(r: &ScenarioReport, source: &str, command: &str, figures: &[String]) -> String {
    let mut out = format!(
        "# Scenario {}: {}\n\nFrom `{source}`, {} simulated subjects (seeds {}–{}). Regenerate with\n\n    {command}\n\n",
        r.scenario,
        r.about,
        r.subjects,
        r.seed,
        r.seed + r.subjects as u64 - 1
    );
    out += &format!("Speed classes the drive can follow: {}.\n\n", r.followable_classes.join(", "));
    out += "Medians over the subjects, Nm (work in J). Steady: from 2 s after a transition. Transition: the largest |τ_i| \
within 1 s after a transition. Steady peak: the largest |τ_i| in steady gait at the fastest class walked. Learnt: the learnt \
terms' largest share of τ_r desired from 0.5 s after the wearer has stopped. Strides: after a start, speed change or trip, \
until one's τ_i RMS is within 10 % of the steady figure. A stopped subject is measured up to its stop.\n\n";
    out += &controller_table(r).markdown();
    out += "\n";
    if let Some(line) = detector_line(r) {
        out += &format!("- {line}\n");
    }
    for (name, c) in &r.order {
        if let Some(w) = &c.worst_transition {
            out += &format!("- {name}: worst transition {w}\n");
        }
        for (reason, n) in &c.stop_words {
            out += &format!("- {name}: {n} subject(s) stopped: {reason}\n");
        }
    }
    for n in &r.notes {
        out += &format!("- note: {n}\n");
    }
    out += "\n## Figures\n\n";
    for fig in figures {
        out += &format!("![{fig}]({fig}.svg)\n\n");
    }
    out
}

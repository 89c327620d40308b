//! `exo-lab analyze`: what a recorded run says. Reads an MCAP log (exo-run's
//! `--mcap`, the lab's `simulate --mcap`, exo-nodes' log of the world) and
//! gives what `report` gives for a simulated run: per leg the interaction
//! torque per detected gait phase beside the paper's Table II, the tick
//! timing, every change of the supervisor's state with its reason in words,
//! and the events the console printed (the operator's commands, drive
//! faults, how each stop ended), with a timeline figure per leg.
//!
//! A real run has no true phase: the table is per *detected* phase, while
//! the leg was running (the controller's command going out). A simulated run
//! carries the true phase too, and the detector's agreement with it is given.

use crate::simulate::{quantiles, PAPER_MARKOVIAN};
use crate::table::Table;
use exo_runtime::core::gait::Phase;
use exo_runtime::core::supervisor::Reason;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// One leg's tick as `/telemetry` carries it (the fields the analysis reads).
#[derive(Debug, Clone, Deserialize)]
pub struct Tick {
    pub t_s: f64,
    pub leg: u8,
    pub supervisor: String,
    #[serde(default)]
    pub reason: String,
    pub phase: u8,
    pub mode: u8,
    #[serde(default)]
    pub true_phase: Option<u8>,
    pub knee_angle_rad: f64,
    pub knee_velocity_rad_s: f64,
    pub tau_i_nm: f64,
    pub tau_r_nm: f64,
    #[serde(default)]
    pub tau_r_desired_nm: Option<f64>,
    #[serde(default)]
    pub tau_r_predicted_nm: Option<f64>,
    #[serde(default)]
    pub tau_r_repetitive_nm: Option<f64>,
    pub motor_velocity_rad_s: f64,
    pub command_rad_s: f64,
    pub link_velocity_rad_s: f64,
}

/// One line the console printed (`/events`).
#[derive(Debug, Clone, Deserialize, Serialize)]
pub struct Event {
    pub t_s: f64,
    #[serde(default)]
    pub leg: Option<u8>,
    pub kind: String,
    pub text: String,
}

/// A recorded run: each leg's ticks in order, the events, the CAN frames' count.
#[derive(Debug, Default)]
pub struct Recording {
    pub legs: BTreeMap<u8, Vec<Tick>>,
    pub events: Vec<Event>,
    pub can_frames: usize,
    /// Channels the analysis does not read.
    pub other_topics: Vec<String>,
}

/// Read an MCAP log; an error names the channel, the message and the field.
pub fn read(bytes: &[u8]) -> Result<Recording, String> {
    let stream = mcap::MessageStream::new(bytes).map_err(|e| format!("not an MCAP file: {e}"))?;
    let mut rec = Recording::default();
    let mut counts: BTreeMap<String, usize> = BTreeMap::new();
    for message in stream {
        let read_any = !counts.is_empty();
        let m = message.map_err(|e| {
            if read_any {
                format!("the MCAP file is damaged after its first messages (truncated?): {e}")
            } else {
                format!("not an MCAP file, or damaged from its start: {e}")
            }
        })?;
        let topic = m.channel.topic.as_str();
        let n = counts.entry(topic.to_string()).or_default();
        *n += 1;
        let at = |e: serde_json::Error| format!("{topic} message {n}: {e}");
        match topic {
            "/telemetry" => {
                let t: Tick = serde_json::from_slice(&m.data).map_err(at)?;
                if !t.t_s.is_finite() || t.phase as usize >= Phase::ALL.len() {
                    return Err(format!("{topic} message {n}: t_s {} or phase {} out of range", t.t_s, t.phase));
                }
                rec.legs.entry(t.leg).or_default().push(t);
            }
            "/events" => rec.events.push(serde_json::from_slice(&m.data).map_err(at)?),
            "/can" => rec.can_frames += 1,
            other => {
                if !rec.other_topics.iter().any(|o| o == other) {
                    rec.other_topics.push(other.to_string());
                }
            }
        }
    }
    if rec.legs.is_empty() {
        return Err("the file has no /telemetry messages: nothing to analyse (is it an exo log?)".into());
    }
    for ticks in rec.legs.values_mut() {
        // Chunks may interleave: order each leg by time.
        ticks.sort_by(|a, b| a.t_s.total_cmp(&b.t_s));
    }
    rec.events.sort_by(|a, b| a.t_s.total_cmp(&b.t_s));
    Ok(rec)
}

/// τ_i over the running ticks of one detected phase.
#[derive(Debug, Clone, Serialize)]
pub struct PhaseRow {
    pub phase: &'static str,
    pub ticks: usize,
    pub tau_i_mean: f64,
    pub tau_i_std: f64,
    pub tau_i_rms: f64,
    pub tau_i_peak: f64,
    /// The paper's Markovian controller in Table II (mean, std of τ_i).
    pub paper_tau_i: [f64; 2],
}

/// The step between a leg's consecutive ticks [ms].
#[derive(Debug, Clone, Serialize)]
pub struct Timing {
    pub median_ms: f64,
    pub p99_ms: f64,
    pub min_ms: f64,
    pub max_ms: f64,
    /// Steps longer than 1.5 of the median: ticks skipped after an overrun.
    pub long_steps: usize,
}

/// A span of one supervisor state (and reason).
#[derive(Debug, Clone, Serialize)]
pub struct Span {
    pub from_s: f64,
    pub to_s: f64,
    pub state: String,
    /// The latched reason's log name, or empty.
    pub reason: String,
    /// The reason in words (empty when none; the name itself when this runtime does not know it).
    pub words: String,
}

impl Span {
    fn stopped(&self) -> bool {
        self.state == "safe-stop" || self.state == "fault"
    }
}

/// One leg's run.
#[derive(Debug, Clone, Serialize)]
pub struct Leg {
    pub leg: u8,
    pub ticks: usize,
    pub from_s: f64,
    pub to_s: f64,
    pub running_s: f64,
    /// τ_i over the running ticks: RMS and peak |τ_i| [Nm].
    pub tau_i_rms: f64,
    pub tau_i_peak: f64,
    pub phases: Vec<PhaseRow>,
    /// The detected phase's agreement with the true one (simulated runs), over running ticks.
    pub phase_agreement: Option<f64>,
    pub timing: Timing,
    pub spans: Vec<Span>,
}

impl Leg {
    /// The spans in which the leg was stopped (a safe stop or a fault latched).
    pub fn stops(&self) -> impl Iterator<Item = &Span> {
        self.spans.iter().filter(|s| s.stopped())
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct Analysis {
    pub legs: Vec<Leg>,
    pub events: Vec<Event>,
    pub can_frames: usize,
}

fn running(t: &Tick) -> bool {
    t.supervisor == "running"
}

fn words(reason: &str) -> String {
    if reason.is_empty() {
        String::new()
    } else {
        Reason::from_name(reason).map_or_else(|| reason.to_string(), |r| r.to_string())
    }
}

/// Mean, population standard deviation, RMS and peak |x| (two passes).
fn moments(xs: &[f64]) -> (f64, f64, f64, f64) {
    if xs.is_empty() {
        return (f64::NAN, f64::NAN, f64::NAN, f64::NAN);
    }
    let n = xs.len() as f64;
    let mean = xs.iter().sum::<f64>() / n;
    let std = (xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n).sqrt();
    let rms = (xs.iter().map(|x| x * x).sum::<f64>() / n).sqrt();
    (mean, std, rms, xs.iter().fold(0.0, |m, x| m.max(x.abs())))
}

fn leg(leg: u8, ticks: &[Tick]) -> Leg {
    let run: Vec<&Tick> = ticks.iter().filter(|t| running(t)).collect();
    let tau: Vec<f64> = run.iter().map(|t| t.tau_i_nm).collect();
    let (_, _, tau_i_rms, tau_i_peak) = moments(&tau);
    let phases = Phase::ALL
        .iter()
        .map(|&p| {
            let xs: Vec<f64> = run.iter().filter(|t| t.phase == p as u8).map(|t| t.tau_i_nm).collect();
            let (mean, std, rms, peak) = moments(&xs);
            let paper = PAPER_MARKOVIAN[p as usize];
            PhaseRow {
                phase: p.name(),
                ticks: xs.len(),
                tau_i_mean: mean,
                tau_i_std: std,
                tau_i_rms: rms,
                tau_i_peak: peak,
                paper_tau_i: [paper[2], paper[3]],
            }
        })
        .collect();
    let labelled: Vec<&&Tick> = run.iter().filter(|t| t.true_phase.is_some()).collect();
    let phase_agreement =
        (!labelled.is_empty()).then(|| labelled.iter().filter(|t| t.true_phase == Some(t.phase)).count() as f64 / labelled.len() as f64);
    let steps: Vec<f64> = ticks.windows(2).map(|w| (w[1].t_s - w[0].t_s) * 1e3).collect();
    let timing = if steps.is_empty() {
        Timing { median_ms: f64::NAN, p99_ms: f64::NAN, min_ms: f64::NAN, max_ms: f64::NAN, long_steps: 0 }
    } else {
        let mut sorted = steps.clone();
        sorted.sort_by(f64::total_cmp);
        let median = quantiles(steps.clone())[1];
        let p99 = sorted[((sorted.len() - 1) as f64 * 0.99).round() as usize];
        Timing {
            median_ms: median,
            p99_ms: p99,
            min_ms: sorted[0],
            max_ms: sorted[sorted.len() - 1],
            long_steps: steps.iter().filter(|&&s| s > 1.5 * median).count(),
        }
    };
    let mut spans: Vec<Span> = Vec::new();
    for t in ticks {
        match spans.last_mut() {
            Some(s) if s.state == t.supervisor && s.reason == t.reason => s.to_s = t.t_s,
            _ => spans.push(Span {
                from_s: t.t_s,
                to_s: t.t_s,
                state: t.supervisor.clone(),
                reason: t.reason.clone(),
                words: words(&t.reason),
            }),
        }
    }
    let step = timing.median_ms.max(0.0) * 1e-3;
    let running_s = run.len() as f64 * if step.is_finite() { step } else { 0.0 };
    Leg {
        leg,
        ticks: ticks.len(),
        from_s: ticks.first().map_or(0.0, |t| t.t_s),
        to_s: ticks.last().map_or(0.0, |t| t.t_s),
        running_s,
        tau_i_rms,
        tau_i_peak,
        phases,
        phase_agreement,
        timing,
        spans,
    }
}

pub fn analyze(rec: &Recording) -> Analysis {
    Analysis { legs: rec.legs.iter().map(|(&l, t)| leg(l, t)).collect(), events: rec.events.clone(), can_frames: rec.can_frames }
}

/// A leg's ticks as the lab's samples, for the figures; what the log does not hold is NaN.
pub fn samples(ticks: &[Tick]) -> Vec<exo_sim::experiment::Sample> {
    ticks
        .iter()
        .map(|t| exo_sim::experiment::Sample {
            t: t.t_s,
            true_mode: t.true_phase.unwrap_or(t.phase),
            mode: t.phase,
            tau_i: t.tau_i_nm,
            tau_r: t.tau_r_nm,
            tau_r_desired: t.tau_r_desired_nm.unwrap_or(f64::NAN),
            tau_r_predicted: t.tau_r_predicted_nm.unwrap_or(f64::NAN),
            tau_r_repetitive: t.tau_r_repetitive_nm.unwrap_or(f64::NAN),
            phi_h: f64::NAN,
            phi_r: f64::NAN,
            dphi_h: t.knee_velocity_rad_s,
            dphi_r: t.link_velocity_rad_s,
            knee_estimate: t.knee_angle_rad,
            motor_velocity: t.motor_velocity_rad_s,
            command: t.command_rad_s,
            running: running(t),
            ..Default::default()
        })
        .collect()
}

/// The times a leg's figure marks: each stop (its reason's log name) and the operator's commands.
pub fn marks(a: &Analysis, leg: &Leg) -> Vec<(f64, String)> {
    let mut m: Vec<(f64, String)> = leg.stops().map(|s| (s.from_s, s.reason.clone())).collect();
    m.extend(
        a.events.iter().filter(|e| e.kind == "operator").map(|e| (e.t_s, e.text.split(" at ").next().unwrap_or("operator").to_string())),
    );
    m.sort_by(|x, y| x.0.total_cmp(&y.0));
    m
}

fn num(x: f64, digits: usize) -> String {
    if x.is_finite() {
        format!("{x:.digits$}")
    } else {
        "–".into()
    }
}

/// The analysis for a person: per leg the table, the timing and the states; then the events.
pub fn render(a: &Analysis, source: &str) -> String {
    let mut out = String::new();
    let legs = a.legs.len();
    out += &format!("{source}: {legs} leg{}, {} CAN frames, {} events\n", if legs == 1 { "" } else { "s" }, a.can_frames, a.events.len());
    for l in &a.legs {
        out += &format!(
            "\nleg {}: {} ticks from {:.3} s to {:.3} s, running {:.1} s; while running τ_i RMS {} Nm, peak {} Nm\n",
            l.leg,
            l.ticks,
            l.from_s,
            l.to_s,
            l.running_s,
            num(l.tau_i_rms, 2),
            num(l.tau_i_peak, 2)
        );
        out += "  τ_i per detected phase while running [Nm]; the paper's Table II (Markovian) beside\n";
        let mut t = Table::new(&["phase", "ticks", "mean", "std", "RMS", "peak", "paper mean ± std"]);
        for p in &l.phases {
            t.row(vec![
                p.phase.to_string(),
                p.ticks.to_string(),
                num(p.tau_i_mean, 2),
                num(p.tau_i_std, 2),
                num(p.tau_i_rms, 2),
                num(p.tau_i_peak, 2),
                format!("{:.2} ± {:.2}", p.paper_tau_i[0], p.paper_tau_i[1]),
            ]);
        }
        out += &t.text("  ");
        if let Some(g) = l.phase_agreement {
            out += &format!("  detected phase = true phase in {:.1} % of the running ticks\n", 100.0 * g);
        }
        let t = &l.timing;
        out += &format!(
            "  tick timing: step median {} ms, 99th percentile {} ms, min {} ms, max {} ms; {} steps over 1.5 × the median\n",
            num(t.median_ms, 3),
            num(t.p99_ms, 3),
            num(t.min_ms, 3),
            num(t.max_ms, 3),
            t.long_steps
        );
        out += "  supervisor:\n";
        for s in &l.spans {
            let why = match (s.reason.is_empty(), s.stopped()) {
                (true, _) => String::new(),
                (false, true) => format!(", latched: {} ({})", s.words, s.reason),
                (false, false) => format!(", waiting: {} ({})", s.words, s.reason),
            };
            out += &format!("    {:>9.3} – {:>9.3} s  {}{why}\n", s.from_s, s.to_s, s.state);
        }
    }
    if !a.events.is_empty() {
        out += "\nevents (as the console printed them):\n";
        for e in &a.events {
            out += &format!("  {}\n", e.text);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use exo_runtime::host::mcap::{telemetry_file, TelemetryMessage};

    fn message(t_s: f64, phase: u8, tau_i: f32, supervisor: &'static str, reason: &str) -> TelemetryMessage {
        TelemetryMessage {
            t_s,
            leg: 0,
            supervisor,
            reason: reason.into(),
            drive_link: "",
            drive_state: String::new(),
            phase,
            mode: phase,
            true_phase: None,
            knee_angle_rad: 0.1,
            knee_velocity_rad_s: 0.0,
            tau_i_nm: tau_i,
            tau_r_nm: 0.0,
            tau_r_desired_nm: None,
            tau_r_predicted_nm: None,
            tau_r_repetitive_nm: None,
            motor_velocity_rad_s: 0.0,
            command_rad_s: 0.0,
            link_velocity_rad_s: 0.0,
            imu_gravity_residual_rad: None,
            knee_drift_rad: None,
        }
    }

    /// Phase p's ticks alternate p + 1 ± 0.5 Nm while running: mean p + 1,
    /// std 0.5, RMS √((p+1)² + 0.25); then a stop on the interaction torque.
    fn recording() -> Vec<u8> {
        let mut m = vec![message(0.0, 1, 99.0, "ready", "")];
        for k in 0..1000 {
            let p = (k / 10 % 5) as u8;
            let sign = if k % 2 == 0 { 1.0 } else { -1.0 };
            m.push(message(0.005 * (k + 1) as f64, p, p as f32 + 1.0 + 0.5 * sign, "running", ""));
        }
        for k in 0..10 {
            m.push(message(5.005 + 0.005 * k as f64, 3, 30.0, "safe-stop", "interaction_torque"));
        }
        telemetry_file(&m).unwrap()
    }

    #[test]
    fn the_table_the_timing_and_the_stop_are_those_of_the_recording() {
        let a = analyze(&read(&recording()).unwrap());
        let l = &a.legs[0];
        assert_eq!((a.legs.len(), l.ticks), (1, 1011));
        for (p, row) in l.phases.iter().enumerate() {
            let m = p as f64 + 1.0;
            assert_eq!(row.ticks, 200, "{}", row.phase);
            assert!((row.tau_i_mean - m).abs() < 1e-6 && (row.tau_i_std - 0.5).abs() < 1e-6, "{row:?}");
            assert!((row.tau_i_rms - (m * m + 0.25).sqrt()).abs() < 1e-6 && (row.tau_i_peak - (m + 0.5)).abs() < 1e-6);
        }
        assert_eq!(l.phases[0].phase, "LR");
        assert!((l.timing.median_ms - 5.0).abs() < 1e-6 && l.timing.long_steps == 0, "{:?}", l.timing);
        assert!((l.running_s - 5.0).abs() < 1e-6);
        assert!((l.tau_i_peak - 5.5).abs() < 1e-6, "the stopped ticks' 30 Nm are not the running figure");
        let stops: Vec<&Span> = l.stops().collect();
        assert_eq!(stops.len(), 1);
        assert_eq!((stops[0].state.as_str(), stops[0].reason.as_str()), ("safe-stop", "interaction_torque"));
        assert_eq!(stops[0].words, Reason::InteractionTorque.to_string());
        assert!((stops[0].from_s - 5.005).abs() < 1e-9);
        let text = render(&a, "run.mcap");
        assert!(text.contains(&Reason::InteractionTorque.to_string()) && text.contains("(interaction_torque)"), "{text}");
    }

    #[test]
    fn a_damaged_or_foreign_file_is_refused_with_a_reason() {
        let good = recording();
        let e = read(&good[..good.len() / 2]).unwrap_err();
        assert!(e.contains("damaged after its first messages"), "{e}");
        assert!(read(b"not an mcap file at all").unwrap_err().contains("not an MCAP file"));
        let empty = telemetry_file(&[]).unwrap();
        assert!(read(&empty).unwrap_err().contains("no /telemetry"));
    }
}

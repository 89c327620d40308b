//! A simulated run's report as text and as the report folder's Markdown,
//! each controller beside the paper's Table II.

use super::bars::{PAPER_MARKOVIAN, PAPER_PID};
use super::{ControllerReport, DelayRow, Report};
use crate::table::Table;

/// The column of Table II a controller is shown beside: the paper's PID for
/// ours, its Markovian controller for ours and the ablations; none for the
/// motor off or the free experiment (Table II is gait only).
fn paper_column(name: &str, experiment: &str) -> Option<(&'static str, [[f64; 4]; 5])> {
    match (name, experiment) {
        ("pid", "gait") => Some(("paper PID", PAPER_PID)),
        ("motor-off", _) | (_, "free") => None,
        _ => Some(("paper Markovian", PAPER_MARKOVIAN)),
    }
}

/// One controller's per-phase table, beside the paper's Table II when there is a column for it.
fn phase_table(name: &str, c: &ControllerReport, experiment: &str) -> Table {
    let paper = paper_column(name, experiment);
    let mut header = vec!["phase", "τ_i [Nm]", "Δφ [rad]", "τ_i RMS", "τ_i peak"];
    if paper.is_some() {
        header.extend(["paper τ_i", "paper Δφ"]);
    }
    let mut t = Table::new(&header);
    for (i, p) in c.phases.iter().enumerate() {
        let mut row = vec![
            p.phase.clone(),
            format!("{:.2} ± {:.2}", p.tau_i_mean, p.tau_i_std),
            format!("{:.3} ± {:.3}", p.dphi_mean, p.dphi_std),
            format!("{:.2}", p.tau_i_rms),
            format!("{:.1}", p.tau_i_peak),
        ];
        if let Some((_, t)) = paper.filter(|_| i < 5) {
            row.push(format!("{:.2} ± {:.2}", t[i][2], t[i][3]));
            row.push(format!("{:.2} ± {:.2}", t[i][0], t[i][1]));
        }
        t.row(row);
    }
    t
}

/// The delay sweep's table.
fn delay_table(sweep: &[DelayRow]) -> Table {
    let mut t = Table::new(&["delay [ticks]", "τ_i RMS [Nm]", "stopped"]);
    for d in sweep {
        let stop = d.stop.as_ref().map_or("no".to_string(), |s| format!("at {:.2} s: {}", s.t_s, s.reason));
        t.row(vec![d.delay_ticks.to_string(), format!("{:.2}", d.tau_i_rms), stop]);
    }
    t
}

/// The human-readable tables, each controller beside the paper's Table II.
pub fn render(r: &Report) -> String {
    use std::fmt::Write;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "Experiment {}: {} s per run, {} subject(s) from seed {}, mismatch ±{:.0} % human, ±{:.0} % robot",
        r.experiment,
        r.seconds,
        r.subjects,
        r.seed,
        100.0 * r.mismatch_human,
        100.0 * r.mismatch_robot
    );
    if let Some(f) = &r.feasibility {
        out.push_str(&f.table());
    }
    let _ = writeln!(out, "{}", r.world.line());
    for (name, c) in &r.summaries {
        let _ = writeln!(out, "\n{name}: {}", c.about);
        if let Some((label, _)) = paper_column(name, r.experiment) {
            let _ = writeln!(out, "  (the paper's columns: {label}, Table II)");
        }
        out += &phase_table(name, c, r.experiment).text("  ");
        let _ = write!(
            out,
            "  τ_i RMS {:.2} Nm, peak {:.1} Nm; knee estimate RMSE {:.3} rad; phase agreement {:.1} %; peak |command| {:.0} rad/s, peak |τ_r| {:.0} Nm",
            c.tau_i_rms,
            c.tau_i_peak,
            c.knee_rmse_rad,
            100.0 * c.phase_agreement,
            c.command_peak,
            c.tau_r_peak
        );
        if let Some(d) = c.tau_i_rms_distribution {
            let _ = write!(out, "; τ_i RMS over subjects 5/50/95 %: {:.2} / {:.2} / {:.2}", d[0], d[1], d[2]);
        }
        let _ = writeln!(out);
        if let Some(s) = &c.first_stop {
            let _ = writeln!(
                out,
                "  STOPPED by the supervisor in {} run(s), first at {:.2} s: {} (the figures above count a stopped run's time after its stop, the motor off)",
                c.stopped_subjects, s.t_s, s.reason
            );
        }
    }
    for n in &r.notes {
        let _ = writeln!(out, "\nnote: {n}");
    }
    let _ = writeln!(out, "\n{}", bars_heading(r.bars_met));
    for b in &r.bars {
        let _ = writeln!(out, "  {b}");
    }
    let _ = writeln!(out, "{}", aims_heading(r.aims_met));
    for b in &r.aims {
        let _ = writeln!(out, "  {b}");
    }
    out
}

fn bars_heading(met: bool) -> String {
    format!("Bars (gait, Markovian): {}", if met { "all met" } else { "NOT all met" })
}

fn aims_heading(met: bool) -> String {
    format!("Aims beyond the bars (reported, not required): {}", if met { "all met" } else { "not all met" })
}

/// The report folder's README: how it was made, the tables in Markdown
/// beside the paper's Table II, the bars, and the figures.
///
/// `command` is the command line that made it, printed so that it can be run again.
pub fn markdown(r: &Report, source: &str, command: &str, figures: &[String]) -> String {
    use std::fmt::Write;
    let mut out = String::new();
    let _ = writeln!(out, "# Simulated {} experiment: {source}\n", r.experiment);
    let _ = writeln!(
        out,
        "{} s per run, {} subject(s) from seed {}, mismatch ±{:.0} % human / ±{:.0} % robot. Figures after a 3 s warm-up, per true phase. Regenerate with `{command}`.\n",
        r.seconds,
        r.subjects,
        r.seed,
        100.0 * r.mismatch_human,
        100.0 * r.mismatch_robot,
    );
    for (name, c) in &r.summaries {
        let _ = writeln!(out, "## {name}\n\n{}\n", c.about);
        out += &phase_table(name, c, r.experiment).markdown();
        let _ = writeln!(
            out,
            "\nτ_i RMS {:.2} Nm, peak {:.1} Nm; knee estimate RMSE {:.3} rad; phase agreement {:.1} %.{}\n",
            c.tau_i_rms,
            c.tau_i_peak,
            c.knee_rmse_rad,
            100.0 * c.phase_agreement,
            c.first_stop.as_ref().map_or(String::new(), |s| format!(
                " **Stopped by the supervisor** in {} run(s), first at {:.2} s: {}.",
                c.stopped_subjects, s.t_s, s.reason
            ))
        );
    }
    if let Some(f) = &r.feasibility {
        let _ = writeln!(out, "## Feasibility: the declared gait against the actuator\n\n```\n{}```\n", f.table());
    }
    let _ = writeln!(out, "{}\n", r.world.line());
    if !r.delay_sweep.is_empty() {
        let _ = writeln!(out, "## Command delay (Markovian, first subject)\n\n{}", delay_table(&r.delay_sweep).markdown());
    }
    let _ = writeln!(out, "## {}\n", bars_heading(r.bars_met));
    for b in &r.bars {
        let _ = writeln!(out, "- {b}");
    }
    let _ = writeln!(out, "\n## {}\n", aims_heading(r.aims_met));
    for b in &r.aims {
        let _ = writeln!(out, "- {b}");
    }
    for n in &r.notes {
        let _ = writeln!(out, "\nNote: {n}");
    }
    let _ = writeln!(out, "\n## Figures\n");
    for f in figures {
        let _ = writeln!(out, "![{f}]({f}.png) ([SVG]({f}.svg))\n");
    }
    out
}

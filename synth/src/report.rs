//! Human-readable reports: the proof report of `build`/`check`, the μ
//! trade-off table, and the artifact table of `inspect`.

use crate::design::{Analysis, Design, MuCandidate};
use crate::model::STATE_NAMES;
use crate::params::Subject;
use exo_runtime::CheckedGains;
use std::fmt::Write as _;

fn ms(d: std::time::Duration) -> String {
    format!("{:.1} ms", d.as_secs_f64() * 1e3)
}

fn state_list(idx: &[usize]) -> String {
    idx.iter().map(|&i| STATE_NAMES[i]).collect::<Vec<_>>().join(", ")
}

/// The μ trade-off table.
pub fn mu_table(table: &[MuCandidate], chosen: Option<crate::rlqr::Mu>) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "  {:>10}  {:>12}  {:>14}  {:>6}  limits on the declared gait", "μ", "MSS radius", "robust margin", "iters");
    for c in table {
        let mark = if Some(c.mu) == chosen { "  ← chosen" } else { "" };
        match &c.outcome {
            Ok(o) => {
                let margin = match o.robust_margin {
                    Some(m) => format!("{m:.3e}"),
                    None if o.no_verdict => "no verdict".to_string(),
                    None => "not certified".to_string(),
                };
                let floor = o.floor.map_or(String::new(), |f| format!("  (stopped on the f64 floor {f:.1e})"));
                let limits = if o.mss_radius >= 1.0 {
                    "—".to_string()
                } else if o.over_limits.is_empty() {
                    "within".to_string()
                } else {
                    format!("over: {}", o.over_limits.join(", "))
                };
                let _ = writeln!(
                    s,
                    "  {:>10}  {:>12.6}  {:>14}  {:>6}  {limits}{floor}{mark}",
                    c.mu.to_string(),
                    o.mss_radius,
                    margin,
                    o.iterations
                );
            }
            Err(e) => {
                let _ = writeln!(s, "  {:>10}  failed: {e}", c.mu.to_string());
            }
        }
    }
    s
}

/// Model structure and uncertainty: what `check` shows even when a proof fails.
pub fn structure_report(s: &Subject, a: &Analysis, verbose: bool) -> String {
    let mut out = String::new();
    let w = &mut out;
    let _ = writeln!(
        w,
        "subject `{}`: model {}, {} modes ({}), T_s = {} ms",
        s.subject,
        s.model.variant,
        s.n_modes(),
        s.human.modes.join(", "),
        s.model.ts_s * 1e3
    );
    let _ = writeln!(w, "structure:");
    let _ = writeln!(w, "  free integrators: {}", state_list(&a.split.integrators));
    let _ = writeln!(w, "  excluded from synthesis (gain 0): {}", state_list(&a.split.free));
    let _ = writeln!(w, "  synthesised on: [{}]", state_list(&a.split.kept));
    for (name, m) in s.human.modes.iter().zip(&a.modes) {
        let unc: Vec<String> = m.uncontrollable_full.iter().map(|((re, im), k)| format!("{k}× at {re:.6}{im:+.1e}i")).collect();
        let _ = writeln!(
            w,
            "  {name:>4}: full model uncontrollable: {}; synthesised subsystem controllable (PBH σ_min/‖[F B]‖ ≥ {:.1e})",
            if unc.is_empty() { "none".into() } else { unc.join(", ") },
            m.reduced_pbh_margin
        );
        if verbose {
            for c in &m.conserved {
                let terms: Vec<String> =
                    c.iter().enumerate().filter(|(_, v)| v.abs() > 1e-6).map(|(j, v)| format!("{v:+.4}·{}", STATE_NAMES[j])).collect();
                let _ = writeln!(w, "        conserved: {}", terms.join(" "));
            }
            let ol: Vec<String> = m.open_loop.iter().map(|(re, im)| format!("{re:.4}{im:+.4}i")).collect();
            let _ = writeln!(w, "        open-loop eigenvalues (reduced): {}", ol.join(" "));
        }
    }
    if a.ranges.is_empty() {
        let _ = writeln!(w, "uncertainty: {}", if a.uncertainty.is_empty() { "none" } else { "raw H, E_F, E_B" });
    } else {
        let r: Vec<String> = a.ranges.iter().map(|(p, x)| format!("{} ±{:.0} %", p.name(), x * 100.0)).collect();
        let l: Vec<String> = a.uncertainty.iter().map(|u| u.rows().to_string()).collect();
        let _ = writeln!(w, "uncertainty: {} → rows of E per mode: {}", r.join(", "), l.join(", "));
    }
    out
}

/// The proof report of a design.
pub fn proof_report(d: &Design, verbose: bool) -> String {
    let s = &d.subject;
    let mut out = d.feasibility.table();
    out.push_str(&d.limits.table());
    out.push_str(&structure_report(s, &d.analysis, verbose));
    let w = &mut out;
    if !d.mu_table.is_empty() {
        let _ = writeln!(w, "μ search (largest verified robust margin, then smallest MSS radius):");
        w.push_str(&mu_table(&d.mu_table, Some(d.mu)));
    }
    let _ = writeln!(
        w,
        "regulator: {}, μ = {}, α = {}, {} iterations, block-system condition ≤ {:.1e}",
        d.method, d.mu, s.robust.alpha, d.solution.iterations, d.solution.condition_estimate
    );
    if let (Some(delay), Some(at)) = (d.analysis.phys[0].delay, d.analysis.phys[0].at_design_point(s).delay) {
        let _ = writeln!(
            w,
            "  designed for a command delay of {:.2} ticks (model.delay_design_fraction); the proofs cover {} … {} ticks, centred on {:.1}",
            delay.ticks as f64 + at.fraction,
            delay.ticks,
            delay.ticks + 1,
            delay.ticks as f64 + delay.fraction
        );
    }
    if let Some(floor) = d.solution.floor {
        let _ = writeln!(
            w,
            "  converged to a relative change of {floor:.2e}, the round-off floor of f64 for this design: recursion.tolerance = {:.0e} is below it (the f32 gains resolve {:.0e})",
            s.recursion.tolerance,
            crate::rlqr::F32_RESOLUTION
        );
    }
    let _ = writeln!(w, "gains u = K x [motor rad/s per state unit]:");
    let _ = write!(w, "  {:>4}", "mode");
    for n in STATE_NAMES {
        let _ = write!(w, " {n:>11}");
    }
    let _ = writeln!(w);
    for (name, k) in s.human.modes.iter().zip(&d.k_f32) {
        let _ = write!(w, "  {name:>4}");
        for v in k {
            let _ = write!(w, " {v:>11.4e}");
        }
        let _ = writeln!(w);
    }
    let p = &d.proofs;
    let _ = writeln!(w, "proofs (all passed):");
    let _ = writeln!(w, "  mean-square stability     spectral radius {:.6} (f32 gains {:.6}) < 1", p.mss_radius, p.mss_radius_f32);
    let solver = |c: &crate::lmi::Certificate| {
        if c.strategy == crate::lmi::BARRIER {
            String::new()
        } else {
            format!(", solved by the {} strategy", c.strategy)
        }
    };
    let _ = writeln!(
        w,
        "  coupled Lyapunov LMI      margin {:.3e} (f32 gains {:.3e}), tightest mode {}{}",
        p.nominal.margin,
        p.nominal_f32.margin,
        s.human.modes[p.nominal.tightest_mode],
        solver(&p.nominal)
    );
    let _ = writeln!(
        w,
        "  robust S-procedure LMI    margin {:.3e} (f32 gains {:.3e}), tightest mode {}{}",
        p.robust.margin,
        p.robust_f32.margin,
        s.human.modes[p.robust.tightest_mode],
        solver(&p.robust)
    );
    if let Some(v) = p.vertices {
        if v.covered == v.count {
            let _ = writeln!(
                w,
                "  range vertices            {} true perturbed models covered by the certificate, worst decrease {:.3e}",
                v.count, v.worst_decrease
            );
        } else {
            let mut own = Vec::new();
            if v.own_certificate > 0 {
                own.push(format!(
                    "{} by their own coupled Lyapunov certificates (worst decrease {:.3e})",
                    v.own_certificate, v.worst_own_decrease
                ));
            }
            let by_radius = v.count - v.covered - v.own_certificate;
            if by_radius > 0 {
                own.push(format!("{by_radius} by their second-moment radius (≤ {:.6})", v.worst_radius));
            }
            let _ = writeln!(
                w,
                "  range vertices            {} of {} true perturbed models covered by the certificate; the other {} mean-square stable on their own: {}",
                v.covered,
                v.count,
                v.count - v.covered,
                own.join(", ")
            );
        }
    }
    if p.uncertainty_scale.is_finite() {
        let _ = writeln!(w, "  uncertainty scale         the certificate holds up to {:.2}× the stated uncertainty", p.uncertainty_scale);
    }
    let _ = writeln!(
        w,
        "  load-time proof           carried model and coupled Lyapunov certificate of the f32 gains, decrease {:.3e} per step ({} iterations, {} bytes), checked by the runtime's loader",
        p.carried.decrease,
        p.carried.iterations,
        p.carried.section.len()
    );
    let t = &d.timings;
    let _ = writeln!(
        w,
        "time: model {}, μ search {}, recursion {}, proofs {}, total {}",
        ms(t.model),
        ms(t.mu_search),
        ms(t.recursion),
        ms(t.proofs),
        ms(t.total)
    );
    out
}

/// The table `inspect` prints.
pub fn inspect(g: &CheckedGains, digest: &[u8; 32]) -> String {
    let mut out = String::new();
    let w = &mut out;
    let hex: String = digest.iter().map(|b| format!("{b:02x}")).collect();
    let _ = writeln!(
        w,
        "subject `{}`, synth {}, {} model, {}, T_s = {} ms",
        g.subject,
        g.synth_version,
        words(&g.model_variant),
        match g.method {
            exo_runtime::core::settings::Method::Rlqr => "robust LQR (R-LQR)",
            exo_runtime::core::settings::Method::Lqr => "nominal LQR",
        },
        g.ts_s * 1e3
    );
    let _ = writeln!(w, "parameter digest {hex}");
    let _ = write!(w, "  {:>4}", "mode");
    for n in STATE_NAMES {
        let _ = write!(w, " {n:>11}");
    }
    let _ = writeln!(w, " {:>8} {:>6} {:>8}", "K_h", "B_h", "K_d");
    for (m, kd) in g.modes.iter().zip(g.derived().outer_kd) {
        let _ = write!(w, "  {:>4}", m.name);
        for v in &m.k {
            let _ = write!(w, " {v:>11.4e}");
        }
        let _ = writeln!(w, " {:>8.1} {:>6.2} {:>8.4}", m.k_h, m.b_h, kd);
    }
    let phases: Vec<String> =
        exo_runtime::core::gait::Phase::ALL.iter().map(|&p| format!("{} → {}", p.name(), g.modes[g.mode_of_phase(p)].name)).collect();
    let _ = writeln!(w, "gait phase → mode: {}", phases.join(", "));
    let _ = writeln!(w, "chain:");
    for (m, row) in g.modes.iter().zip(&g.chain) {
        let cells: Vec<String> = row[..g.modes.len()].iter().map(|p| format!("{p:.3}")).collect();
        let _ = writeln!(w, "  {:>4} → {}", m.name, cells.join("  "));
    }
    let c = &g.certificate;
    let _ = writeln!(
        w,
        "certificate: μ = {}, MSS radius {} (f32 {}), Lyapunov margin {:e}, robust margin {:e}, uncertainty scale {}×, {} iterations",
        c.mu, c.mss_spectral_radius, c.mss_spectral_radius_f32, c.lyapunov_margin, c.robust_margin, c.uncertainty_scale, c.iterations
    );
    section(w, "limits", &g.limits);
    section(w, "estimator", &g.estimator);
    section(w, "gait", &g.gait);
    section(w, "can", &g.can);
    section(w, "baseline.pid", &g.pid);
    section(w, "outer", &g.outer);
    section(w, "robot", &g.robot);
    out
}

/// A setting's value as its subject file spells it (`derived`, `robust`).
fn words(v: &impl serde::Serialize) -> String {
    match serde_json::to_value(v) {
        Ok(serde_json::Value::String(s)) => s,
        Ok(other) => other.to_string(),
        Err(_) => String::from("?"),
    }
}

/// One runtime section, a `key = value` line per field as in the subject
/// file (the units are in the keys' names); CAN identifiers in hex.
fn section(w: &mut String, name: &str, v: &impl serde::Serialize) {
    let _ = writeln!(w, "[{name}]");
    let Ok(serde_json::Value::Object(fields)) = serde_json::to_value(v) else {
        let _ = writeln!(w, "  (not a table)");
        return;
    };
    for (key, value) in &fields {
        let _ = writeln!(w, "  {key} = {}", value_text(key, value));
    }
}

fn value_text(key: &str, v: &serde_json::Value) -> String {
    use serde_json::Value;
    match v {
        Value::Number(n) if key.contains("cob_id") => n.as_u64().map_or_else(|| n.to_string(), |c| format!("0x{c:03X}")),
        Value::Array(items) => format!("[{}]", items.iter().map(|x| value_text(key, x)).collect::<Vec<_>>().join(", ")),
        Value::String(s) => s.clone(),
        // The settings are f32: printed as the shortest f32 that reads back, not its f64 widening.
        Value::Number(n) if !n.is_u64() && !n.is_i64() => n.as_f64().map_or_else(|| n.to_string(), |x| (x as f32).to_string()),
        other => other.to_string(),
    }
}

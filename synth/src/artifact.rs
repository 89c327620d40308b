//! Writing the artifact (format owned by `exo_runtime`) and comparing two
//! artifacts field by field.

use crate::design::Design;
use crate::model::STATE_NAMES;
use exo_runtime::core::artifact::MAX_ARTIFACT_LEN;
use exo_runtime::core::gains::{self as rt, CheckedGains, Gains, MAX_MODES};
use exo_runtime::core::rules::Violation;
use exo_runtime::LoadError;

/// Round to `digits` significant decimal digits, up or down. Certificate
/// figures come from eigen-solvers and an SDP whose last bits may differ
/// between CPUs; quantising them keeps the artifact byte-identical, and the
/// direction keeps the stored figure conservative.
fn quantise(x: f64, digits: i32, up: bool) -> f32 {
    if !x.is_finite() || x == 0.0 {
        return x as f32;
    }
    let exp = x.abs().log10().floor() as i32 - (digits - 1);
    let unit = 10f64.powi(exp);
    // The 1e-9 slack keeps values that are already on the grid (up to
    // round-off in x / unit) where they are.
    let q = if up { (x / unit - 1e-9).ceil() } else { (x / unit + 1e-9).floor() };
    (q * unit) as f32
}

fn hstring<const N: usize>(s: &str) -> heapless::String<N> {
    let mut out = heapless::String::new();
    for c in s.chars() {
        if out.push(c).is_err() {
            break;
        }
    }
    out
}

/// The runtime's view of a design, checked by the runtime's own rules.
pub fn gains(d: &Design) -> Result<CheckedGains, Violation> {
    let s = &d.subject;
    let mut modes = heapless::Vec::new();
    for (a, name) in s.human.modes.iter().enumerate() {
        let m = rt::ModeGains { name: hstring(name), k: d.k_f32[a], k_h: s.human.k_h[a] as f32, b_h: s.human.b_h[a] as f32 };
        let _ = modes.push(m);
    }
    let mut rows = heapless::Vec::new();
    for row in &s.chain_matrix() {
        let mut r = [0f32; MAX_MODES];
        for (b, &p) in row.iter().enumerate() {
            r[b] = p as f32;
        }
        let _ = rows.push(r);
    }
    let p = &d.proofs;
    let gains = Gains {
        subject: hstring(&s.subject),
        synth_version: hstring(env!("CARGO_PKG_VERSION")),
        model_variant: s.model.variant,
        method: d.method,
        ts_s: s.model.ts_s as f32,
        modes,
        // Validation has resolved the map (`Subject::phase_modes`).
        phase_modes: s.phase_modes().unwrap_or_default(),
        chain: rows,
        robot: rt::RobotConstants {
            k_s: s.robot.k_s as f32,
            n_r: s.robot.n_r as f32,
            b_a: s.attachment.b_a as f32,
            j_r: s.robot.j_r as f32,
            b_r: s.robot.b_r as f32,
            j_w: s.robot.j_w as f32,
            b_w: s.robot.b_w as f32,
            k_a: s.attachment.k_a as f32,
            m_r: s.robot.m_r as f32,
            d_r: s.robot.d_r as f32,
        },
        actuator: s.actuator.clone(),
        wearer: s.wearer,
        gait_demand: s.gait_demand,
        outer: s.outer,
        estimator: s.estimator,
        gait: s.gait,
        limits: s.limits,
        can: s.can,
        pid: s.baseline.pid,
        certificate: rt::Certificate {
            mu: quantise(d.mu.as_f64(), 4, false),
            mss_spectral_radius: quantise(p.mss_radius, 6, true),
            mss_spectral_radius_f32: quantise(p.mss_radius_f32, 6, true),
            // SDP-derived figures vary with the BLAS kernels in their third
            // digit (seen with other clarabel settings): two digits, rounded down.
            lyapunov_margin: quantise(p.nominal_f32.margin, 2, false),
            robust_margin: quantise(p.robust_f32.margin, 2, false),
            uncertainty_scale: quantise(p.uncertainty_scale.min(1e6), 2, false),
            iterations: d.solution.iterations,
            delay_ticks_covered: d.analysis.phys[0].delay.map_or([0, 0], |dl| [dl.ticks as u8, dl.ticks as u8 + 1]),
        },
    };
    CheckedGains::new(gains)
}

/// The artifact bytes of a design: a rule the gains break, or the container's refusal.
pub fn encode(d: &Design) -> Result<Vec<u8>, LoadError> {
    let g = gains(d).map_err(LoadError::Invalid)?;
    let mut buf = vec![0u8; MAX_ARTIFACT_LEN];
    let len = exo_runtime::core::load::encode(&g, &d.proofs.carried.section, &d.subject.digest(), &mut buf)?;
    buf.truncate(len);
    Ok(buf)
}

/// Field-by-field differences between two artifacts, walking their
/// serialised values: numbers compared with relative tolerance `tol`,
/// everything else exactly. A gain is named by its mode and state
/// (`modes[LR].k[tau_i]`). Empty when they agree.
pub fn diff(a: &Gains, b: &Gains, tol: f64) -> Vec<String> {
    let (va, vb) = (serde_json::to_value(a).expect("plain data serialises"), serde_json::to_value(b).expect("plain data serialises"));
    let mut out = Vec::new();
    walk("", &va, &vb, tol, &mut out);
    out
}

fn walk(path: &str, a: &serde_json::Value, b: &serde_json::Value, tol: f64, out: &mut Vec<String>) {
    use serde_json::Value;
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => {
            for (k, va) in x {
                let p = if path.is_empty() { k.clone() } else { format!("{path}.{k}") };
                match y.get(k) {
                    Some(vb) => walk(&p, va, vb, tol, out),
                    None => out.push(format!("{p}: only in the first")),
                }
            }
        }
        (Value::Array(x), Value::Array(y)) if x.len() == y.len() => {
            for (i, (va, vb)) in x.iter().zip(y).enumerate() {
                walk(&format!("{path}[{}]", element_name(path, i, a, va)), va, vb, tol, out);
            }
        }
        (Value::Number(x), Value::Number(y)) => {
            let (x, y) = (x.as_f64().unwrap_or(f64::NAN), y.as_f64().unwrap_or(f64::NAN));
            if !(x == y || (x - y).abs() <= tol * x.abs().max(y.abs())) {
                out.push(format!("{path}: {x} → {y}"));
            }
        }
        _ if a != b => out.push(format!("{path}: {a} → {b}")),
        _ => {}
    }
}

/// How an array element is named in a difference: modes by name, gains by
/// state, other entries by index.
fn element_name(path: &str, i: usize, _array: &serde_json::Value, element: &serde_json::Value) -> String {
    if path == "modes" {
        if let Some(name) = element.get("name").and_then(|n| n.as_str()) {
            return name.to_string();
        }
    }
    if path.ends_with(".k") {
        if let Some(state) = STATE_NAMES.get(i) {
            return state.to_string();
        }
    }
    i.to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantise_is_conservative_in_the_asked_direction() {
        assert_eq!(quantise(0.996_080_002, 6, true), 0.996_081_f32);
        assert_eq!(quantise(1.043_296, 3, false), 1.04_f32);
        assert_eq!(quantise(2.5e-7, 3, false), 2.5e-7_f32);
        assert!(quantise(f64::INFINITY, 3, false).is_infinite());
    }

    #[test]
    fn the_walk_names_modes_and_states_and_respects_the_tolerance() {
        let a = serde_json::json!({"modes": [{"name": "LR", "k": [1.0, 2.0]}], "ts_s": 0.005, "method": "lqr"});
        let b = serde_json::json!({"modes": [{"name": "LR", "k": [1.0, 2.1]}], "ts_s": 0.005000001, "method": "rlqr"});
        let mut out = Vec::new();
        walk("", &a, &b, 1e-6, &mut out);
        // 0.005 → 0.005000001 is within 1e-6, relative; keys are walked in sorted order.
        assert_eq!(out, vec!["method: \"lqr\" → \"rlqr\"".to_string(), "modes[LR].k[tau_r]: 2 → 2.1".to_string()]);
        let mut out = Vec::new();
        walk("", &a, &b, 0.1, &mut out);
        assert_eq!(out, vec!["method: \"lqr\" → \"rlqr\"".to_string()]);
    }
}

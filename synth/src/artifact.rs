//! Writing the artifact (format owned by `exo_runtime::artifact`) and
//! comparing two artifacts field by field.

use crate::design::Design;
use crate::params::{GaitVariantSetting, MethodSetting, Subject, Variant};
use exo_runtime::artifact::{self as rt, Gains, MAX_ARTIFACT_LEN, MAX_MODES};
use std::fmt::Write as _;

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

/// The runtime's view of a design.
pub fn gains(d: &Design) -> Gains {
    let s: &Subject = &d.subject;
    let chain = s.chain_matrix();
    let mut modes = heapless::Vec::new();
    for (a, name) in s.human.modes.iter().enumerate() {
        let m = rt::ModeGains {
            name: hstring(name),
            k: d.k_f32[a],
            kh: s.human.k_h[a] as f32,
            bh: s.human.b_h[a] as f32,
            outer_kp: 1.0,
            outer_kd: s.outer_kd(a) as f32,
        };
        let _ = modes.push(m);
    }
    let mut rows = heapless::Vec::new();
    for row in &chain {
        let mut r = [0f32; MAX_MODES];
        for (b, &p) in row.iter().enumerate() {
            r[b] = p as f32;
        }
        let _ = rows.push(r);
    }
    let e = &s.estimator;
    let axis = |i: usize| [e.joint_axis[i][0] as f32, e.joint_axis[i][1] as f32, e.joint_axis[i][2] as f32];
    let g = &s.gait;
    let l = &s.limits;
    let c = &s.can;
    let p = &d.proofs;
    Gains {
        subject: hstring(&s.subject),
        synth_version: hstring(env!("CARGO_PKG_VERSION")),
        model_variant: match s.model.variant {
            Variant::Derived => rt::ModelVariant::Derived,
            Variant::Appendix => rt::ModelVariant::Appendix,
            Variant::Physical => rt::ModelVariant::Physical,
        },
        method: match d.method {
            MethodSetting::Rlqr => rt::Method::Rlqr,
            MethodSetting::Lqr => rt::Method::Lqr,
        },
        ts_s: s.model.ts_s as f32,
        modes,
        chain: rows,
        robot: rt::RobotConstants {
            ks: s.robot.k_s as f32,
            nr: s.robot.n_r as f32,
            ba: s.attachment.b_a as f32,
            jr: s.robot.j_r as f32,
            br: s.robot.b_r as f32,
            jw: s.robot.j_w as f32,
            bw: s.robot.b_w as f32,
            ka: s.attachment.k_a as f32,
        },
        outer: rt::OuterLoop {
            derivative_cutoff_hz: s.outer.derivative_cutoff_hz as f32,
            interaction_gain: s.outer.interaction_gain as f32,
            link_feedforward: s.outer.link_feedforward as f32,
        },
        estimator: rt::EstimatorConfig {
            mu0: e.mu0 as f32,
            beta: e.beta as f32,
            measurement_noise: e.measurement_noise as f32,
            process_noise: e.process_noise as f32,
            initial_covariance: e.initial_covariance as f32,
            imu_rate_hz: e.imu_rate_hz as f32,
            lowpass_hz: e.lowpass_hz as f32,
            earth_acc_lowpass_hz: e.earth_acc_lowpass_hz as f32,
            joint_axis: [axis(0), axis(1), axis(2)],
        },
        gait: rt::GaitConfig {
            variant: match g.variant {
                GaitVariantSetting::Paper => rt::GaitVariant::Paper,
                GaitVariantSetting::Robust => rt::GaitVariant::Robust,
            },
            r1: g.r1 as f32,
            r2: g.r2 as f32,
            min_dwell_s: g.min_dwell_s as f32,
            stuck_timeout_s: g.stuck_timeout_s as f32,
            accel_lowpass_hz: g.accel_lowpass_hz as f32,
            heel_strike_gyro_rad_s: g.heel_strike_gyro_rad_s as f32,
            toe_off_gyro_rad_s: g.toe_off_gyro_rad_s as f32,
            push_off_gyro_rad_s: g.push_off_gyro_rad_s as f32,
            lr_end_fraction: g.lr_end_fraction as f32,
            mst_end_fraction: g.mst_end_fraction as f32,
            isw_end_fraction: g.isw_end_fraction as f32,
        },
        limits: rt::Limits {
            max_motor_velocity_rad_s: l.max_motor_velocity_rad_s as f32,
            max_motor_slew_rad_s2: l.max_motor_slew_rad_s2 as f32,
            max_tau_i_nm: l.max_tau_i_nm as f32,
            max_tau_r_nm: l.max_tau_r_nm as f32,
            max_misalignment_rad: l.max_misalignment_rad as f32,
            max_joint_velocity_rad_s: l.max_joint_velocity_rad_s as f32,
            stale_after_s: l.stale_after_s as f32,
            max_identical_samples: l.max_identical_samples,
        },
        can: c.to_runtime(),
        pid: rt::PidConfig { kp: s.baseline.pid.kp as f32, ki: s.baseline.pid.ki as f32, kd: s.baseline.pid.kd as f32 },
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
        },
    }
}

/// The artifact bytes of a design.
pub fn encode(d: &Design) -> Result<Vec<u8>, rt::ArtifactError> {
    let g = gains(d);
    let mut buf = vec![0u8; MAX_ARTIFACT_LEN];
    let len = rt::encode(&g, &d.subject.digest(), &mut buf)?;
    buf.truncate(len);
    Ok(buf)
}

/// Field-by-field differences between two artifacts: gains, chain and
/// physical settings compared with relative tolerance `tol`, everything else
/// exactly. Empty when they agree.
pub fn diff(a: &Gains, b: &Gains, tol: f64) -> Vec<String> {
    let mut out = Vec::new();
    let close = |x: f32, y: f32| {
        let (x, y) = (x as f64, y as f64);
        x == y || (x - y).abs() <= tol * x.abs().max(y.abs())
    };
    let num = |out: &mut Vec<String>, field: &str, x: f32, y: f32| {
        if !close(x, y) {
            out.push(format!("{field}: {x} → {y}"));
        }
    };
    let exact = |out: &mut Vec<String>, field: &str, x: String, y: String| {
        if x != y {
            out.push(format!("{field}: {x} → {y}"));
        }
    };
    exact(&mut out, "subject", a.subject.to_string(), b.subject.to_string());
    exact(&mut out, "synth_version", a.synth_version.to_string(), b.synth_version.to_string());
    exact(&mut out, "model_variant", format!("{:?}", a.model_variant), format!("{:?}", b.model_variant));
    exact(&mut out, "method", format!("{:?}", a.method), format!("{:?}", b.method));
    num(&mut out, "ts_s", a.ts_s, b.ts_s);
    exact(&mut out, "modes (names)", names(a), names(b));
    for (ma, mb) in a.modes.iter().zip(&b.modes) {
        for j in 0..rt::STATE_DIM {
            num(&mut out, &format!("modes[{}].k[{}]", ma.name, crate::model::STATE_NAMES[j]), ma.k[j], mb.k[j]);
        }
        num(&mut out, &format!("modes[{}].kh", ma.name), ma.kh, mb.kh);
        num(&mut out, &format!("modes[{}].bh", ma.name), ma.bh, mb.bh);
        num(&mut out, &format!("modes[{}].outer_kp", ma.name), ma.outer_kp, mb.outer_kp);
        num(&mut out, &format!("modes[{}].outer_kd", ma.name), ma.outer_kd, mb.outer_kd);
    }
    for (i, (ra, rb)) in a.chain.iter().zip(&b.chain).enumerate() {
        for j in 0..MAX_MODES {
            num(&mut out, &format!("chain[{i}][{j}]"), ra[j], rb[j]);
        }
    }
    // The remaining sections are plain settings: compare their debug forms
    // field by field so a change names the field.
    for (section, x, y) in [
        ("robot", format!("{:?}", a.robot), format!("{:?}", b.robot)),
        ("outer", format!("{:?}", a.outer), format!("{:?}", b.outer)),
        ("estimator", format!("{:?}", a.estimator), format!("{:?}", b.estimator)),
        ("gait", format!("{:?}", a.gait), format!("{:?}", b.gait)),
        ("limits", format!("{:?}", a.limits), format!("{:?}", b.limits)),
        ("can", format!("{:?}", a.can), format!("{:?}", b.can)),
        ("pid", format!("{:?}", a.pid), format!("{:?}", b.pid)),
        ("certificate", format!("{:?}", a.certificate), format!("{:?}", b.certificate)),
    ] {
        for (fx, fy) in fields(&x).into_iter().zip(fields(&y)) {
            if fx != fy {
                let mut line = String::new();
                let _ = write!(line, "{section}.{fx} → {}", fy.split_once(": ").map_or(fy.as_str(), |(_, v)| v));
                out.push(line);
            }
        }
    }
    out
}

fn names(g: &Gains) -> String {
    g.modes.iter().map(|m| m.name.as_str()).collect::<Vec<_>>().join(",")
}

/// Split `Name { a: 1, b: [2, 3] }` into `["a: 1", "b: [2, 3]"]`.
fn fields(debug: &str) -> Vec<String> {
    let inner = debug.split_once('{').map_or("", |(_, r)| r.trim_end().trim_end_matches('}'));
    let mut out = Vec::new();
    let mut depth = 0;
    let mut cur = String::new();
    for ch in inner.chars() {
        match ch {
            '[' | '{' | '(' => depth += 1,
            ']' | '}' | ')' => depth -= 1,
            _ => {}
        }
        if ch == ',' && depth == 0 {
            out.push(cur.trim().to_string());
            cur.clear();
        } else {
            cur.push(ch);
        }
    }
    if !cur.trim().is_empty() {
        out.push(cur.trim().to_string());
    }
    out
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
    fn debug_fields_split_at_top_level_commas() {
        let f = fields("X { a: 1.0, b: [1, 2], c: Y { d: 3 } }");
        assert_eq!(f, vec!["a: 1.0", "b: [1, 2]", "c: Y { d: 3 }"]);
    }
}

//! Replay of recorded trials through the runtime's estimator (Algorithm 1)
//! and gait detector (Algorithm 2), and calibration of the detector's
//! thresholds from a walking trial.
//!
//! Input CSV: `t_s`, then for each IMU `<p>` in `thigh`, `shank`, `foot`:
//! `<p>_gyr_x,<p>_gyr_y,<p>_gyr_z` [rad/s] and `<p>_acc_x,<p>_acc_y,<p>_acc_z`
//! [m/s²]; other columns are ignored.

use exo_runtime::core::estimator::ImuFilter;
use exo_runtime::core::gait::{GaitDetector, GaitSample, Phase};
use exo_runtime::core::kinematics::LegKinematics;
use exo_runtime::core::settings::GaitConfig;
use exo_runtime::CheckedGains;
use std::fmt::Write as _;
use std::path::Path;

const SEGMENTS: [&str; 3] = ["thigh", "shank", "foot"];

/// One row of a trial.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Row {
    pub t_s: f64,
    pub gyro: [[f32; 3]; 3],
    pub acc: [[f32; 3]; 3],
}

/// Parse a trial; errors name the file, the row (1-based, header = 1) and the column.
pub fn read_trial(path: &Path) -> Result<Vec<Row>, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: cannot read: {e}", path.display()))?;
    parse_trial(&text).map_err(|e| format!("{}: {e}", path.display()))
}

pub fn parse_trial(text: &str) -> Result<Vec<Row>, String> {
    // A spreadsheet's UTF-8 byte-order mark is not part of the first column's name.
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut lines = text.lines();
    let first = lines.next().ok_or("empty file: no header row")?;
    if !first.contains(',') {
        for (sep, name) in [(';', "`;`"), ('\t', "a tab")] {
            if first.contains(sep) {
                return Err(format!(
                    "the header is separated by {name}, not by commas: the trial must be comma-separated (columns found: {})",
                    first.split(sep).map(str::trim).collect::<Vec<_>>().join(", ")
                ));
            }
        }
    }
    let header: Vec<&str> = first.split(',').map(str::trim).collect();
    let col = |name: &str| {
        header.iter().position(|h| *h == name).ok_or_else(|| format!("missing column `{name}` (columns: {})", header.join(",")))
    };
    let t = col("t_s")?;
    let mut idx = [[0usize; 6]; 3];
    for (s, seg) in SEGMENTS.iter().enumerate() {
        for (k, name) in ["gyr_x", "gyr_y", "gyr_z", "acc_x", "acc_y", "acc_z"].iter().enumerate() {
            idx[s][k] = col(&format!("{seg}_{name}"))?;
        }
    }
    let mut rows = Vec::new();
    let mut last_t = f64::NEG_INFINITY;
    for (i, line) in lines.enumerate() {
        let row_no = i + 2;
        if line.trim().is_empty() {
            continue;
        }
        let cells: Vec<&str> = line.split(',').map(str::trim).collect();
        let get = |c: usize| -> Result<f64, String> {
            let cell = cells.get(c).ok_or_else(|| format!("row {row_no}: missing column `{}`", header[c]))?;
            let v: f64 = cell.parse().map_err(|_| format!("row {row_no}, column `{}`: not a number: `{cell}`", header[c]))?;
            if v.is_finite() {
                Ok(v)
            } else {
                Err(format!("row {row_no}, column `{}`: not finite ({cell})", header[c]))
            }
        };
        let t_s = get(t)?;
        if t_s <= last_t {
            return Err(format!("row {row_no}: time {t_s} s does not increase (previous {last_t} s)"));
        }
        last_t = t_s;
        // The runtime computes in f32: a value finite in f64 but not in f32
        // (1e39) would reach it as infinity.
        let get_f32 = |c: usize| -> Result<f32, String> {
            let v = get(c)?;
            if (v as f32).is_finite() {
                Ok(v as f32)
            } else {
                Err(format!("row {row_no}, column `{}`: {v:e} is outside the f32 range the runtime computes in (|x| ≤ 3.4e38)", header[c]))
            }
        };
        let mut r = Row { t_s, gyro: [[0.0; 3]; 3], acc: [[0.0; 3]; 3] };
        for s in 0..3 {
            for k in 0..3 {
                r.gyro[s][k] = get_f32(idx[s][k])?;
                r.acc[s][k] = get_f32(idx[s][k + 3])?;
            }
        }
        rows.push(r);
    }
    if rows.len() < 3 {
        return Err(format!("only {} data rows; at least 3 are needed", rows.len()));
    }
    check_time_unit(&rows)?;
    Ok(rows)
}

/// The median time step [s].
fn median_step(rows: &[Row]) -> f64 {
    let mut steps: Vec<f64> = rows.windows(2).map(|w| w[1].t_s - w[0].t_s).collect();
    steps.sort_by(f64::total_cmp);
    steps[steps.len() / 2]
}

/// `t_s` is seconds: an IMU trial's median step lies between 0.1 ms
/// (10 kHz) and 0.1 s (10 Hz). Milliseconds or microseconds are named.
fn check_time_unit(rows: &[Row]) -> Result<(), String> {
    let step = median_step(rows);
    if (1e-4..=0.1).contains(&step) {
        return Ok(());
    }
    let guess = if (0.1..=100.0).contains(&step) {
        " — it looks like milliseconds"
    } else if (100.0..=1e5).contains(&step) {
        " — it looks like microseconds"
    } else {
        ""
    };
    Err(format!(
        "column `t_s`: the median time step is {step} (a {:.3} Hz recording){guess}; `t_s` must be seconds (an IMU step of 0.1 ms to 0.1 s)",
        1.0 / step
    ))
}

/// What a trial's timing and axes mean for the artifact it is replayed with.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TrialCheck {
    /// Warnings: gaps, a rate other than the artifact's.
    pub warnings: Vec<String>,
    /// Rows (indices) after which the estimator starts over (a gap).
    pub restarts: Vec<usize>,
}

/// Check a trial against the artifact before replaying it: gaps longer than
/// `limits.stale_after_s` (the runtime would stop there; the replay starts
/// the estimator over after them), a rate other than `estimator.imu_rate_hz`
/// (warned: the filter's settings are for that rate), and the axes — each
/// IMU at rest reads gravity across the joint axis, not along it, and the
/// shank and foot swing most about the joint axis (refused otherwise: the
/// replay would be silently wrong).
pub fn check_trial(g: &CheckedGains, rows: &[Row]) -> Result<TrialCheck, String> {
    let mut check = TrialCheck::default();
    let stale = g.limits.stale_after_s as f64;
    for (i, w) in rows.windows(2).enumerate() {
        let step = w[1].t_s - w[0].t_s;
        if step > stale {
            check.warnings.push(format!(
                "row {}: a gap of {step:.3} s (longer than limits.stale_after_s = {stale} s: the runtime would stop here); the estimator starts over after it",
                i + 3
            ));
            check.restarts.push(i + 1);
        }
    }
    let rate = 1.0 / median_step(rows);
    let expected = g.estimator.imu_rate_hz as f64;
    if (rate / expected - 1.0).abs() > 0.2 {
        check.warnings.push(format!(
            "the trial is at {rate:.1} Hz, the artifact declares {expected} Hz IMUs (estimator.imu_rate_hz): the filter's settings are time constants, so this estimate holds at the trial's rate, but the runtime takes at most one sample per IMU and control tick ({tick:.0} Hz) and judges freshness for {expected} Hz; check the IMUs' configuration against the artifact",
            tick = 1.0 / g.ts_s as f64
        ));
    }
    check_axes(g, rows)?;
    Ok(check)
}

/// Gravity at rest across each segment's joint axis, and the sagittal swing about it.
fn check_axes(g: &CheckedGains, rows: &[Row]) -> Result<(), String> {
    let axes = &g.estimator.joint_axis;
    let dot = |a: &[f32; 3], b: &[f32; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    // The quietest second: the smallest total gyro magnitude.
    let window = (1.0 / median_step(rows)).round().max(1.0) as usize;
    let window = window.min(rows.len());
    let energy = |r: &Row| r.gyro.iter().map(|w| dot(w, w)).sum::<f32>();
    let start = (0..=rows.len() - window)
        .step_by((window / 4).max(1))
        .min_by(|&a, &b| {
            let e = |s: usize| rows[s..s + window].iter().map(energy).sum::<f32>();
            e(a).total_cmp(&e(b))
        })
        .unwrap_or(0);
    for (s, name) in SEGMENTS.iter().enumerate() {
        let mut mean = [0f32; 3];
        for r in &rows[start..start + window] {
            for k in 0..3 {
                mean[k] += r.acc[s][k] / window as f32;
            }
        }
        let norm = dot(&mean, &mean).sqrt();
        let along = dot(&mean, &axes[s]).abs();
        if norm > 5.0 && along > 0.7 * norm {
            return Err(format!(
                "{name} IMU: at rest it reads gravity along the joint axis {:?} (estimator.joint_axis), {along:.1} of {norm:.1} m/s²: the joint axis would be vertical — the trial's axes do not match the artifact's",
                axes[s]
            ));
        }
    }
    // Walking or swinging: the shank's and foot's largest rate is about the joint axis.
    for s in [1, 2] {
        let mut var = [0f64; 3];
        for r in rows {
            for k in 0..3 {
                var[k] += (r.gyro[s][k] as f64).powi(2);
            }
        }
        let about_axis: f64 = rows.iter().map(|r| (dot(&r.gyro[s], &axes[s]) as f64).powi(2)).sum();
        let largest = var.iter().copied().fold(0.0, f64::max);
        if largest > 0.0 && about_axis < 0.5 * largest && largest / rows.len() as f64 > 0.25 {
            let axis = ["x", "y", "z"][var.iter().position(|&v| v == largest).unwrap_or(0)];
            return Err(format!(
                "{} IMU: its gyro swings most about its {axis} axis, not about the joint axis {:?} (estimator.joint_axis) — the trial's axes do not match the artifact's",
                SEGMENTS[s], axes[s]
            ));
        }
    }
    Ok(())
}

/// One replayed sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Replayed {
    pub t_s: f64,
    pub knee_angle: f32,
    pub knee_velocity: f32,
    pub ankle_acceleration: f32,
    /// Foot sagittal rate (the robust detector's input) [rad/s].
    pub foot_rate: f32,
    pub phase: Phase,
}

/// Run the estimator and the gait detector with the artifact's settings (or `gait` instead).
pub fn replay(g: &CheckedGains, gait: &GaitConfig, rows: &[Row]) -> Vec<Replayed> {
    replay_with_restarts(g, gait, rows, &[])
}

/// [`replay`], starting the estimator and detector over at the rows in `restarts` (after gaps).
pub fn replay_with_restarts(g: &CheckedGains, gait: &GaitConfig, rows: &[Row], restarts: &[usize]) -> Vec<Replayed> {
    let cfg = &g.estimator;
    let mut filters = [ImuFilter::new(); 3];
    let mut kinematics = LegKinematics::new();
    let mut detector = GaitDetector::new();
    let mut out = Vec::with_capacity(rows.len());
    for (i, r) in rows.iter().enumerate() {
        let restart = restarts.contains(&i);
        if restart {
            filters = [ImuFilter::new(); 3];
            kinematics = LegKinematics::new();
            detector = GaitDetector::new();
        }
        let dt = if i == 0 || restart { 1.0 / cfg.imu_rate_hz } else { (r.t_s - rows[i - 1].t_s) as f32 };
        let q = [0, 1, 2].map(|s| filters[s].update(cfg, &r.gyro[s], &r.acc[s], dt));
        let bias = [0, 1, 2].map(|s| filters[s].bias());
        // The runtime's kinematics, called once per sample (the tick calls it once per tick).
        let alpha = exo_runtime::core::filters::lowpass_alpha(g.outer.derivative_cutoff_hz, dt);
        let k = kinematics.update(cfg, &q, &r.gyro, &bias, alpha, dt);
        let sample = GaitSample { ankle_acceleration: k.ankle_acceleration, foot_rate: k.foot_rate, knee_rate: k.knee_velocity };
        let phase = detector.update(gait, &sample, dt).phase;
        out.push(Replayed {
            t_s: r.t_s,
            knee_angle: k.knee_angle,
            knee_velocity: k.knee_velocity,
            ankle_acceleration: k.ankle_acceleration,
            foot_rate: k.foot_rate,
            phase,
        });
    }
    out
}

pub fn phase_name(g: &CheckedGains, p: Phase) -> &str {
    g.modes.get(p.index()).map_or("?", |m| m.name.as_str())
}

/// The replay as CSV.
pub fn to_csv(g: &CheckedGains, samples: &[Replayed]) -> String {
    let mut s = String::from("t_s,knee_angle_rad,knee_velocity_rad_s,ankle_acceleration_rad_s2,phase\n");
    for r in samples {
        let _ =
            writeln!(s, "{:.6},{:.6},{:.6},{:.4},{}", r.t_s, r.knee_angle, r.knee_velocity, r.ankle_acceleration, phase_name(g, r.phase));
    }
    s
}

fn percentile(values: &mut [f32], p: f32) -> f32 {
    values.sort_by(f32::total_cmp);
    if values.is_empty() {
        return 0.0;
    }
    let i = ((values.len() - 1) as f32 * p).round() as usize;
    values[i]
}

/// Proposed detector settings from a walking trial.
#[derive(Debug, Clone, PartialEq)]
pub struct Calibration {
    pub gait: GaitConfig,
    pub strides: usize,
    pub stride_s: f32,
    pub swing_peak_rad_s: f32,
}

/// Propose the detector's settings from an unlabelled walking trial:
/// - heel strike at the rising zero crossing of the foot rate and toe off
///   at its falling zero crossing after the push-off (where gaitmap's
///   motion-capture events fall on real foot IMUs), push-off at half the
///   median stance peak;
/// - LR and MSt ends at 10 % and 30 % of the stride, ISW at a third of the
///   swing (Perry's normal-gait fractions: only labels can do better, see
///   [`calibrate_labelled`]);
/// - R1 at the 90th percentile of |ankle acceleration| over the trial and
///   R2 = 0.4 R1 (Algorithm 2 needs R2 < R1);
/// - stuck timeout at three median strides, min dwell at 4 % of a stride.
pub fn calibrate(g: &CheckedGains, rows: &[Row]) -> Result<Calibration, String> {
    let replayed = replay(g, &g.gait, rows);
    let rates: Vec<f32> = replayed.iter().map(|r| r.foot_rate).collect();
    // Swing peaks: minima of the foot rate below −1 rad/s, one per swing.
    let mut peaks = Vec::new();
    let mut in_swing = false;
    let mut peak = 0.0f32;
    let mut starts = Vec::new();
    for (i, &w) in rates.iter().enumerate() {
        if !in_swing && w < -1.0 {
            in_swing = true;
            peak = w;
            starts.push(replayed[i].t_s as f32);
        } else if in_swing {
            peak = peak.min(w);
            if w > -0.2 {
                in_swing = false;
                peaks.push(-peak);
            }
        }
    }
    if peaks.len() < 3 {
        return Err(format!("found {} swings (foot rate below −1 rad/s along the foot's joint axis); need at least 3 strides of walking — check the foot axis in the artifact", peaks.len()));
    }
    let swing_peak = percentile(&mut peaks.clone(), 0.5);
    let mut strides: Vec<f32> = starts.windows(2).map(|w| w[1] - w[0]).collect();
    let stride_s = percentile(&mut strides, 0.5);
    let mut acc: Vec<f32> = replayed.iter().map(|r| r.ankle_acceleration.abs()).collect();
    let r1 = percentile(&mut acc, 0.9).max(0.1);
    let mut gait = unlabelled_events(&g.gait, &rates);
    gait.r1 = r1;
    gait.r2 = 0.4 * r1;
    gait.stuck_timeout_s = 3.0 * stride_s;
    gait.min_dwell_s = 0.04 * stride_s;
    Ok(Calibration { gait, strides: peaks.len(), stride_s, swing_peak_rad_s: swing_peak })
}

/// A `[gait]` section to paste into the subject file: the runtime's own
/// type, serialised (one definition of its fields).
pub fn gait_toml(g: &GaitConfig) -> String {
    #[derive(serde::Serialize)]
    struct Section<'a> {
        gait: &'a GaitConfig,
    }
    toml::to_string(&Section { gait: g }).expect("a gait section always serialises")
}

/// The calibration as a `[gait]` section to paste into the subject file.
pub fn calibration_toml(c: &Calibration) -> String {
    let g = &c.gait;
    format!(
        "# proposed by exo-lab calibrate-gait from {} strides (median stride {:.3} s, swing peak {:.2} rad/s)\n{}",
        c.strides,
        c.stride_s,
        c.swing_peak_rad_s,
        gait_toml(g)
    )
}

/// The robust detector's events without labels, from the foot rate alone:
/// heel strike and toe off at the zero crossings, push-off at half the
/// median stance peak (the largest rate between two swings), and Perry's
/// normal-gait fractions for the timed boundaries.
pub fn unlabelled_events(gait: &GaitConfig, rates: &[f32]) -> GaitConfig {
    let mut stance_peaks: Vec<f32> = Vec::new();
    let mut current = f32::MIN;
    let mut swinging = false;
    for &w in rates {
        if w < -1.0 {
            if !swinging && current > f32::MIN {
                stance_peaks.push(current);
            }
            swinging = true;
            current = f32::MIN;
        } else {
            if w > -0.2 {
                swinging = false;
            }
            if !swinging {
                current = current.max(w);
            }
        }
    }
    let stance_peak = if stance_peaks.is_empty() { 1.0 } else { percentile(&mut stance_peaks, 0.5) };
    GaitConfig {
        toe_off_gyro_rad_s: 0.0,
        heel_strike_gyro_rad_s: 0.0,
        push_off_gyro_rad_s: (0.5 * stance_peak).max(0.2),
        lr_end_fraction: 0.10,
        mst_end_fraction: 0.30,
        isw_end_fraction: 1.0 / 3.0,
        ..*gait
    }
}

/// Calibrate the robust detector's levels and timing from a trial with the
/// true phase of every sample (motion capture, or a simulated trial):
/// - heel strike and toe off: the median over strides of the filtered foot
///   rate midway between the last sample before and the first sample of the
///   true event, so the detector's level crossing lands on the event;
/// - push-off: halfway between the toe-off level and the median stance peak;
/// - LR and MSt ends: the median fractions of the stride period after heel
///   strike; ISW end: the median fraction of the swing after toe off.
///
/// Every stride must show the five phases in order; at least 3 strides.
pub fn calibrate_labelled(gait: &GaitConfig, rates: &[f32], phases: &[usize], dt: f32) -> Result<GaitConfig, String> {
    if rates.len() != phases.len() {
        return Err(format!("{} rates but {} phase labels", rates.len(), phases.len()));
    }
    if let Some(i) = rates.iter().position(|r| !r.is_finite()) {
        return Err(format!("foot rate at sample {i} is not a number"));
    }
    let gain = exo_runtime::core::gait::smoothing(gait, dt, &mut exo_runtime::core::filters::CachedPole::new());
    let mut filtered = Vec::with_capacity(rates.len());
    let mut lp = rates.first().copied().unwrap_or(0.0);
    for &r in rates {
        lp += gain * (r - lp);
        filtered.push(lp);
    }
    // First sample of each phase entry.
    let entries = |to: usize| -> Vec<usize> { (1..phases.len()).filter(|&k| phases[k] == to && phases[k - 1] != to).collect() };
    let (hs, lr_end, mst_end, to, isw_end) = (entries(0), entries(1), entries(2), entries(3), entries(4));
    if hs.len() < 4 {
        return Err(format!("found {} heel strikes in the labels; need at least 4 (3 whole strides)", hs.len()));
    }
    let mid = |k: usize| 0.5 * (filtered[k - 1] + filtered[k]);
    let after = |list: &[usize], from: usize, before: usize| list.iter().copied().find(|&k| k > from && k < before);
    let (mut hs_level, mut to_level, mut peaks, mut lr, mut mst, mut isw) = (vec![], vec![], vec![], vec![], vec![], vec![]);
    for w in hs.windows(2) {
        let (a, b) = (w[0], w[1]);
        let period = (b - a) as f32;
        let (Some(l), Some(m), Some(t), Some(i)) = (after(&lr_end, a, b), after(&mst_end, a, b), after(&to, a, b), after(&isw_end, a, b))
        else {
            return Err(format!("the stride starting at sample {a} does not show all five phases"));
        };
        if !(l < m && m < t && t < i) {
            return Err(format!("the stride starting at sample {a} has its phases out of order"));
        }
        hs_level.push(mid(b));
        to_level.push(mid(t));
        peaks.push(filtered[l..t].iter().copied().fold(f32::MIN, f32::max));
        // Half a sample early, so the detector's `t ≥ fraction × period` fires on the labelled sample.
        lr.push(((l - a) as f32 - 0.5) / period);
        mst.push(((m - a) as f32 - 0.5) / period);
        isw.push(((i - t) as f32 - 0.5) / (b - t) as f32);
    }
    let mut g = *gait;
    g.heel_strike_gyro_rad_s = median(&mut hs_level);
    g.toe_off_gyro_rad_s = median(&mut to_level);
    g.push_off_gyro_rad_s = g.toe_off_gyro_rad_s + 0.5 * (median(&mut peaks) - g.toe_off_gyro_rad_s).max(0.2);
    g.lr_end_fraction = median(&mut lr);
    g.mst_end_fraction = median(&mut mst);
    g.isw_end_fraction = median(&mut isw);
    Ok(g)
}

fn median(v: &mut [f32]) -> f32 {
    percentile(v, 0.5)
}

#[cfg(test)]
mod tests {
    use super::*;

    const HEADER: &str = "t_s,thigh_gyr_x,thigh_gyr_y,thigh_gyr_z,thigh_acc_x,thigh_acc_y,thigh_acc_z,shank_gyr_x,shank_gyr_y,shank_gyr_z,shank_acc_x,shank_acc_y,shank_acc_z,foot_gyr_x,foot_gyr_y,foot_gyr_z,foot_acc_x,foot_acc_y,foot_acc_z";

    fn row(t: f64) -> String {
        format!("{t},0,0,0,0,0,9.81,0,0,0,0,0,9.81,0,0,0,0,0,9.81")
    }

    #[test]
    fn bad_rows_are_named() {
        let missing = "t_s,thigh_gyr_x\n0,0\n";
        assert!(parse_trial(missing).unwrap_err().contains("missing column `thigh_gyr_y`"));
        let text = format!("{HEADER}\n{}\n{}\n{}\n", row(0.0), row(0.01).replace(",9.81,0,0,0,0,0,9.81", ",nan,0,0,0,0,0,9.81"), row(0.02));
        let e = parse_trial(&text).unwrap_err();
        assert!(e.contains("row 3") && e.contains("thigh_acc_z") && e.contains("not finite"), "{e}");
        let text = format!("{HEADER}\n{}\n{}\n{}\n", row(0.0), row(0.01), row(0.005));
        let e = parse_trial(&text).unwrap_err();
        assert!(e.contains("row 4") && e.contains("does not increase"), "{e}");
        let text = format!("{HEADER}\n{}\n0.01,1,2\n{}\n", row(0.0), row(0.02));
        assert!(parse_trial(&text).unwrap_err().contains("row 3: missing column"));
        // Finite in f64, infinite in f32: refused, naming row and column.
        let text = format!("{HEADER}\n{}\n{}\n{}\n", row(0.0), row(0.01).replacen(",0,", ",1e39,", 1), row(0.02));
        let e = parse_trial(&text).unwrap_err();
        assert!(e.contains("row 3") && e.contains("thigh_gyr_x") && e.contains("f32 range"), "{e}");
    }

    /// A 100 Hz walking-like trial: thigh and shank upright (gravity on z),
    /// the foot swinging about y; `t(k)` gives each row's time.
    fn trial(n: usize, t: impl Fn(usize) -> f64, swing_axis: usize) -> String {
        let mut s = format!("{HEADER}\n");
        for k in 0..n {
            let mut foot = [0.0f64; 3];
            foot[swing_axis] = -3.0 * (k as f64 * 0.05).sin().max(0.0);
            s.push_str(&format!("{},0,0,0,0,0,9.81,0,0,0,0,0,9.81,{},{},{},0,0,9.81\n", t(k), foot[0], foot[1], foot[2]));
        }
        s
    }

    fn paper() -> exo_runtime::CheckedGains {
        exo_runtime::decode(include_bytes!("../../gains/paper-physical.gains")).unwrap()
    }

    #[test]
    fn a_trial_that_would_replay_wrong_is_refused_or_warned() {
        let g = paper();
        // Sound: 100 Hz, seconds, the swing about y.
        let good = parse_trial(&trial(800, |k| k as f64 * 0.01, 1)).unwrap();
        assert_eq!(check_trial(&g, &good).unwrap(), TrialCheck::default());
        // Milliseconds in t_s.
        let e = parse_trial(&trial(800, |k| k as f64 * 10.0, 1)).unwrap_err();
        assert!(e.contains("milliseconds"), "{e}");
        // A 2 s gap: warned with its row, and the estimator starts over after it.
        let gap = parse_trial(&trial(800, |k| k as f64 * 0.01 + if k >= 400 { 2.0 } else { 0.0 }, 1)).unwrap();
        let c = check_trial(&g, &gap).unwrap();
        assert_eq!(c.restarts, vec![400]);
        assert!(c.warnings[0].contains("row 402") && c.warnings[0].contains("gap of 2.010 s"), "{:?}", c.warnings);
        // 1 kHz against a 100 Hz artifact: warned.
        let fast = parse_trial(&trial(8000, |k| k as f64 * 0.001, 1)).unwrap();
        let c = check_trial(&g, &fast).unwrap();
        assert!(c.warnings.iter().any(|w| w.contains("1000.0 Hz") && w.contains("estimator.imu_rate_hz")), "{:?}", c.warnings);
        // The foot swinging about x: axes that do not match joint_axis.
        let swapped = parse_trial(&trial(800, |k| k as f64 * 0.01, 0)).unwrap();
        let e = check_trial(&g, &swapped).unwrap_err();
        assert!(e.contains("foot IMU") && e.contains("about its x axis"), "{e}");
        // Gravity along the joint axis at rest (an IMU strapped on its side).
        let text = trial(800, |k| k as f64 * 0.01, 1).replacen(",0,0,0,0,0,9.81,0,0,0,0,0,9.81,", ",0,0,0,0,9.81,0,0,0,0,0,0,9.81,", 1);
        let sideways: String = text.lines().map(|l| l.replacen(",0,0,0,0,0,9.81,0,", ",0,0,0,0,9.81,0,0,", 1) + "\n").collect();
        let e = check_trial(&g, &parse_trial(&sideways).unwrap()).unwrap_err();
        assert!(e.contains("thigh IMU") && e.contains("gravity along the joint axis"), "{e}");
        // A UTF-8 BOM is read; `;` as the separator is named.
        let bom = format!("\u{feff}{}", trial(800, |k| k as f64 * 0.01, 1));
        assert!(parse_trial(&bom).is_ok());
        let semi = trial(800, |k| k as f64 * 0.01, 1).replace(',', ";");
        let e = parse_trial(&semi).unwrap_err();
        assert!(e.contains("separated by `;`"), "{e}");
    }

    #[test]
    fn a_standing_trial_replays_to_a_straight_knee() {
        let g = exo_runtime::decode(include_bytes!("../../gains/paper.gains")).unwrap();
        let text = format!("{HEADER}\n{}\n", (0..100).map(|k| row(k as f64 * 0.01)).collect::<Vec<_>>().join("\n"));
        let rows = parse_trial(&text).unwrap();
        let out = replay(&g, &g.gait, &rows);
        assert_eq!(out.len(), 100);
        assert!(out.iter().all(|r| r.knee_angle.abs() < 1e-4 && r.ankle_acceleration.abs() < 1e-3));
        let csv = to_csv(&g, &out);
        assert!(csv.starts_with("t_s,knee_angle_rad") && csv.lines().count() == 101);
        assert!(calibrate(&g, &rows).is_err(), "standing still is not a walking trial");
    }
}

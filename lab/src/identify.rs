//! `exo-lab identify`: the robot and drive fitted to a bench recording
//! (the procedure of `exo_sim::bench`: no person attached; a blocked stage
//! with the cuff bolted to the bench through the F/T, a free stage with a
//! chirp and steps of the velocity command).
//!
//! Each parameter is a linear least-squares fit of the equation it appears
//! in, over the samples where that equation holds, with a 95 % interval
//! from the fit's residual (white-residual assumption: a lower bound on the
//! true uncertainty when the residual is coloured):
//! - **K_s** (eq. 3): the F/T's torque against the spring's deflection
//!   (wheel angle less link angle) while blocked, with an offset;
//! - **the velocity loop**: `ω[k+1] = a ω[k] + b u[k−d] + c τ_r[k]` over the
//!   free stage for each delay d of 0–4 ticks; the delay with the smallest
//!   residual, the bandwidth `−ln a / (2π T_s)` of the first-order loop the
//!   design model assumes (`model.drive = "velocity_loop"`);
//! - **J_r, B_r, the link's Coulomb friction and its weight** (eq. 4, no
//!   person): `τ_r = J_r φ̈_r + B_r φ̇_r + c_r sgn φ̇_r + m_r g d_r sin φ_r`;
//! - **J_w** (the wheel, eq. 5 with the drive's current): `N_r k_t I − τ_r g =
//!   J_w φ̈_w + N_r τ_f sgn ω_m`, `g` the gear's load factor from its data-sheet
//!   efficiencies, `τ_f` the motor's friction.
//!
//! Derivatives are central differences of a zero-phase low-pass (a
//! second-order Butterworth run forward and backward) applied to every
//! signal of a fit alike, so the filter does not bias the fit.
//!
//! A recording is refused, with the reason, when the drive's current
//! saturated (the loop was not linear), a stage is missing or too short,
//! or a model does not fit (the equation explains too little of the
//! torque: another mode, backlash, a person attached).

use exo_runtime::core::actuator::Actuator;
use exo_runtime::core::gains::RobotConstants;
use exo_runtime::core::normative::GRAVITY;
use exo_sim::bench::{BenchSample, Stage};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// What the procedure ran with: the tick, the robot and actuator as
/// configured (the data-sheet entries identification keeps), the limits
/// that bounded the excitation.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Setup {
    pub ts_s: f64,
    pub robot: RobotConstants,
    pub actuator: Actuator,
    pub max_tau_r_nm: f64,
    pub max_motor_velocity_rad_s: f64,
}

/// One tick of `/bench` as the log carries it.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
pub struct Row {
    pub t_s: f64,
    pub stage: StageName,
    pub command_rad_s: f64,
    pub motor_velocity_rad_s: f64,
    pub motor_angle_rad: f64,
    pub motor_current_a: f64,
    pub link_angle_rad: f64,
    pub link_velocity_rad_s: f64,
    pub ft_nm: f64,
}

/// A stage's name in the log (`blocked` or `free`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StageName {
    Blocked,
    Free,
}

impl From<&BenchSample> for Row {
    fn from(s: &BenchSample) -> Self {
        Row {
            t_s: s.t_s,
            stage: if s.stage == Stage::Blocked { StageName::Blocked } else { StageName::Free },
            command_rad_s: s.command_rad_s,
            motor_velocity_rad_s: s.motor_velocity_rad_s,
            motor_angle_rad: s.motor_angle_rad,
            motor_current_a: s.motor_current_a,
            link_angle_rad: s.link_angle_rad,
            link_velocity_rad_s: s.link_velocity_rad_s,
            ft_nm: s.ft_nm,
        }
    }
}

const SETUP_SCHEMA: &str =
    r#"{"title":"exo.BenchSetup","type":"object","required":["ts_s","robot","actuator","max_tau_r_nm","max_motor_velocity_rad_s"]}"#;
const BENCH_SCHEMA: &str = r#"{"title":"exo.Bench","type":"object","properties":{"t_s":{"type":"number"},"stage":{"enum":["blocked","free"]},
"command_rad_s":{"type":"number"},"motor_velocity_rad_s":{"type":"number"},"motor_angle_rad":{"type":"number"},
"motor_current_a":{"type":"number"},"link_angle_rad":{"type":"number"},"link_velocity_rad_s":{"type":"number"},"ft_nm":{"type":"number"}},
"required":["t_s","stage","command_rad_s","motor_velocity_rad_s","motor_angle_rad","motor_current_a","link_angle_rad","link_velocity_rad_s","ft_nm"]}"#;

/// The recording as MCAP: `/bench/setup` (one message), `/bench` (one per tick).
pub fn write_mcap(setup: &Setup, rows: &[Row]) -> Result<Vec<u8>, String> {
    let mut cursor = std::io::Cursor::new(Vec::new());
    {
        let err = |e: mcap::McapError| e.to_string();
        let mut w = mcap::WriteOptions::new().compression(None).profile("").create(&mut cursor).map_err(err)?;
        let meta = BTreeMap::new();
        let ss = w.add_schema("exo.BenchSetup", "jsonschema", SETUP_SCHEMA.as_bytes()).map_err(err)?;
        let bs = w.add_schema("exo.Bench", "jsonschema", BENCH_SCHEMA.as_bytes()).map_err(err)?;
        let sc = w.add_channel(ss, "/bench/setup", "json", &meta).map_err(err)?;
        let bc = w.add_channel(bs, "/bench", "json", &meta).map_err(err)?;
        let mut seq = 0;
        let mut put = |w: &mut mcap::Writer<_>, channel: u16, t_s: f64, json: Vec<u8>| {
            seq += 1;
            let ns = (t_s.max(0.0) * 1e9).round() as u64;
            let h = mcap::records::MessageHeader { channel_id: channel, sequence: seq, log_time: ns, publish_time: ns };
            w.write_to_known_channel(&h, &json).map_err(err)
        };
        put(&mut w, sc, 0.0, serde_json::to_vec(setup).map_err(|e| e.to_string())?)?;
        for r in rows {
            put(&mut w, bc, r.t_s, serde_json::to_vec(r).map_err(|e| e.to_string())?)?;
        }
        w.finish().map_err(err)?;
    }
    Ok(cursor.into_inner())
}

/// Read a bench recording; an error names the channel and message.
pub fn read_mcap(bytes: &[u8]) -> Result<(Setup, Vec<Row>), String> {
    let stream = mcap::MessageStream::new(bytes).map_err(|e| format!("not an MCAP file: {e}"))?;
    let (mut setup, mut rows) = (None, Vec::new());
    for (i, m) in stream.enumerate() {
        let m = m.map_err(|e| format!("the MCAP file is damaged at message {}: {e}", i + 1))?;
        match m.channel.topic.as_str() {
            "/bench/setup" => setup = Some(serde_json::from_slice(&m.data).map_err(|e| format!("/bench/setup: {e}"))?),
            "/bench" => rows.push(serde_json::from_slice::<Row>(&m.data).map_err(|e| format!("/bench message {}: {e}", rows.len() + 1))?),
            _ => {}
        }
    }
    let setup =
        setup.ok_or("no /bench/setup message: not a bench recording (record one with `exo-lab simulate FILE --bench --mcap X.mcap`)")?;
    rows.sort_by(|a: &Row, b: &Row| a.t_s.total_cmp(&b.t_s));
    Ok((setup, rows))
}

/// A fitted value and its 95 % interval half-width.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Estimate {
    pub value: f64,
    pub ci95: f64,
}

/// How well one equation fits: the share of the target's variance it
/// explains and its residual's RMS.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Fit {
    pub r2: f64,
    pub residual_rms: f64,
    pub samples: usize,
}

#[derive(Debug, Clone, Serialize)]
pub struct Identified {
    pub k_s: Estimate,
    pub ft_offset_nm: Estimate,
    pub j_r: Estimate,
    pub b_r: Estimate,
    /// The link's Coulomb friction [Nm].
    pub coulomb_r_nm: Estimate,
    /// The link's weight moment m_r d_r [kg m].
    pub m_r_d_r: Estimate,
    pub j_w: Estimate,
    /// The motor's own friction at its shaft [Nm].
    pub motor_friction_nm: Estimate,
    /// The first-order loop's bandwidth that fits best (output error): the
    /// design model's `actuator.velocity_loop_bandwidth_hz`.
    pub velocity_loop_bandwidth_hz: Estimate,
    pub command_delay_ticks: usize,
    /// The output error of each delay tried, 0–4 ticks, at its best bandwidth [rad/s RMS].
    pub delay_residuals: Vec<f64>,
    pub fits: BTreeMap<&'static str, Fit>,
}

/// Least squares `y ≈ X θ`: θ, the 95 % half-widths, the fit.
fn least_squares(x: &[Vec<f64>], y: &[f64]) -> Result<(Vec<f64>, Vec<f64>, Fit), String> {
    let (n, p) = (y.len(), x.first().map_or(0, Vec::len));
    if n < 5 * p.max(1) {
        return Err(format!("{n} samples for {p} parameters"));
    }
    // Normal equations with column scaling; Gauss–Jordan with partial pivoting.
    let scale: Vec<f64> = (0..p).map(|j| (x.iter().map(|r| r[j] * r[j]).sum::<f64>() / n as f64).sqrt().max(1e-300)).collect();
    let mut a = vec![vec![0.0; p + 1]; p];
    for (r, &yi) in x.iter().zip(y) {
        for i in 0..p {
            for j in 0..p {
                a[i][j] += r[i] / scale[i] * r[j] / scale[j];
            }
            a[i][p] += r[i] / scale[i] * yi;
        }
    }
    let mut inv = vec![vec![0.0; p]; p];
    for (i, row) in inv.iter_mut().enumerate() {
        row[i] = 1.0;
    }
    for c in 0..p {
        let pivot = (c..p).max_by(|&i, &j| a[i][c].abs().total_cmp(&a[j][c].abs())).unwrap_or(c);
        a.swap(c, pivot);
        inv.swap(c, pivot);
        let d = a[c][c];
        if !(d.abs() > 1e-12 * n as f64) {
            return Err("the excitation does not separate the parameters (singular regression)".into());
        }
        for j in 0..=p {
            a[c][j] /= d;
        }
        for j in 0..p {
            inv[c][j] /= d;
        }
        for i in 0..p {
            if i != c {
                let f = a[i][c];
                for j in 0..=p {
                    a[i][j] -= f * a[c][j];
                }
                for j in 0..p {
                    inv[i][j] -= f * inv[c][j];
                }
            }
        }
    }
    let theta: Vec<f64> = (0..p).map(|i| a[i][p] / scale[i]).collect();
    let residual: Vec<f64> = x.iter().zip(y).map(|(r, yi)| yi - r.iter().zip(&theta).map(|(a, b)| a * b).sum::<f64>()).collect();
    let sse: f64 = residual.iter().map(|e| e * e).sum();
    let mean = y.iter().sum::<f64>() / n as f64;
    let sst: f64 = y.iter().map(|v| (v - mean) * (v - mean)).sum();
    let sigma2 = sse / (n - p) as f64;
    let ci: Vec<f64> = (0..p).map(|i| 1.96 * (sigma2 * inv[i][i]).sqrt() / scale[i]).collect();
    Ok((theta, ci, Fit { r2: if sst > 0.0 { 1.0 - sse / sst } else { 0.0 }, residual_rms: (sse / n as f64).sqrt(), samples: n }))
}

/// A second-order Butterworth low-pass run forward and backward (zero phase).
fn zero_phase(x: &[f64], cutoff_hz: f64, ts_s: f64) -> Vec<f64> {
    let k = (std::f64::consts::PI * cutoff_hz * ts_s).tan();
    let q = std::f64::consts::FRAC_1_SQRT_2;
    let norm = 1.0 / (1.0 + k / q + k * k);
    let (b0, b1, b2) = (k * k * norm, 2.0 * k * k * norm, k * k * norm);
    let (a1, a2) = (2.0 * (k * k - 1.0) * norm, (1.0 - k / q + k * k) * norm);
    let pass = |v: &mut Vec<f64>| {
        let Some(&first) = v.first() else { return };
        let (mut x1, mut x2, mut y1, mut y2) = (first, first, first, first);
        for s in v.iter_mut() {
            let x0 = *s;
            let y0 = b0 * x0 + b1 * x1 + b2 * x2 - a1 * y1 - a2 * y2;
            (x2, x1, y2, y1) = (x1, x0, y1, y0);
            *s = y0;
        }
    };
    let mut v = x.to_vec();
    pass(&mut v);
    v.reverse();
    pass(&mut v);
    v.reverse();
    v
}

/// Central differences [per s].
fn derivative(x: &[f64], ts_s: f64) -> Vec<f64> {
    let n = x.len();
    (0..n).map(|i| (x[(i + 1).min(n - 1)] - x[i.saturating_sub(1)]) / (ts_s * ((i + 1).min(n - 1) - i.saturating_sub(1)) as f64)).collect()
}

/// The first-order loop with `d` ticks of delay and bandwidth `bw` [Hz] run
/// on the recorded commands from the first measured velocity: the velocity it predicts.
fn first_order(rows: &[&Row], d: usize, bw: f64, ts_s: f64) -> Vec<f64> {
    let a = (-2.0 * std::f64::consts::PI * bw * ts_s).exp();
    let mut w = rows.first().map_or(0.0, |r| r.motor_velocity_rad_s);
    let mut out = Vec::with_capacity(rows.len());
    out.push(w);
    for k in 1..rows.len() {
        // The command sent at tick k − 1 − d acts over the tick from k − 1 to k.
        w = a * w + (1.0 - a) * rows[(k - 1).saturating_sub(d)].command_rad_s;
        out.push(w);
    }
    out
}

/// RMS of the measured motor velocity less a prediction.
fn rms(predicted: &[f64], rows: &[&Row]) -> f64 {
    (predicted.iter().zip(rows).map(|(p, r)| (r.motor_velocity_rad_s - p).powi(2)).sum::<f64>() / rows.len().max(1) as f64).sqrt()
}

/// Smooth sign: friction changes direction over ±`width` of velocity.
fn smooth_sign(v: f64, width: f64) -> f64 {
    (v / width).tanh()
}

/// The smoothing of every fit: well above the link's and the loop's
/// motion in the procedure (≤ 4 Hz chirp, its harmonics), well below Nyquist.
const SMOOTHING_HZ: f64 = 15.0;
/// Samples cut at each end of a stage and after a stage change (filter edges, transients) [s].
const EDGE_S: f64 = 0.25;
/// The share of the target's variance a model must explain, or the
/// recording is refused. The link's rigid-body model explains 99.9 % of the
/// spring's torque on a noisy simulated bench; a leg left in the cuff, a
/// second body on the link, 97 %.
const MIN_R2_LINK: f64 = 0.99;
const MIN_R2: f64 = 0.95;
/// Current at or above this share of the drive's peak counts as saturated.
const SATURATED: f64 = 0.97;
/// The share of saturated samples that refuses a recording.
const MAX_SATURATED_SHARE: f64 = 0.005;
const DELAYS: usize = 5;
/// The loop bandwidths tried: a grid of 5 % steps up to this [Hz].
const LOOP_GRID_TOP_HZ: f64 = 350.0;
const LOOP_GRID_STEPS: usize = 120;

/// The velocity loop and the delay: the design model's first-order loop
/// with d ticks of delay, run on the commands alone (output error), against
/// the measured motor velocity; for each d the bandwidth that fits best.
/// Returns the delay, the bandwidth and its 95 % half-width, the output
/// error of each delay tried, the fit.
fn fit_loop(free: &[&Row], ts: f64) -> Result<(usize, f64, f64, Vec<f64>, Fit), String> {
    let loop_fit = |d: usize| -> (f64, f64) {
        let rms = |bw: f64| rms(&first_order(free, d, bw, ts), free);
        // A coarse logarithmic grid, then golden-section search around its best.
        let grid: Vec<f64> = (0..=LOOP_GRID_STEPS).map(|i| LOOP_GRID_TOP_HZ * 1.05f64.powi(i as i32 - LOOP_GRID_STEPS as i32)).collect();
        let (mut lo, mut hi) = {
            let best = (0..grid.len()).min_by(|&a, &b| rms(grid[a]).total_cmp(&rms(grid[b]))).unwrap_or(0);
            (grid[best.saturating_sub(1)], grid[(best + 1).min(grid.len() - 1)])
        };
        let phi = 0.5 * (5f64.sqrt() - 1.0);
        for _ in 0..40 {
            let (x1, x2) = (hi - phi * (hi - lo), lo + phi * (hi - lo));
            if rms(x1) < rms(x2) {
                hi = x2;
            } else {
                lo = x1;
            }
        }
        let bw = 0.5 * (lo + hi);
        (bw, rms(bw))
    };
    let tried: Vec<(f64, f64)> = (0..DELAYS).map(loop_fit).collect();
    let delay_residuals: Vec<f64> = tried.iter().map(|t| t.1).collect();
    let delay = (0..DELAYS).min_by(|&a, &b| delay_residuals[a].total_cmp(&delay_residuals[b])).unwrap_or(0);
    if delay == DELAYS - 1 {
        return Err(format!("the command's delay fits best at the longest tried, {delay} ticks: longer than a drive on this bus should have; check the recording's time base"));
    }
    let (bw, residual) = tried[delay];
    if bw > 0.9 * LOOP_GRID_TOP_HZ {
        return Err(format!(
            "the velocity loop fits best at {bw:.0} Hz, faster than a {:.0} ms tick resolves: a recording of the wrong signals, or a drive far faster than the design model needs",
            1e3 * ts
        ));
    }
    // The interval from the fit's sensitivity (Gauss–Newton): σ² / Σ (∂ω̂/∂bw)².
    let h = 1e-3 * bw;
    let (up, down) = (first_order(free, delay, bw + h, ts), first_order(free, delay, bw - h, ts));
    let sensitivity: f64 = up.iter().zip(&down).map(|(a, b)| ((a - b) / (2.0 * h)).powi(2)).sum();
    let n = free.len() as f64;
    let bw_ci = 1.96 * (residual * residual * n / (n - 1.0) / sensitivity.max(1e-300)).sqrt();
    let mean = free.iter().map(|r| r.motor_velocity_rad_s).sum::<f64>() / n;
    let var = free.iter().map(|r| (r.motor_velocity_rad_s - mean).powi(2)).sum::<f64>() / n;
    let fit = Fit { r2: 1.0 - residual * residual / var, residual_rms: residual, samples: free.len() };
    if fit.r2 < MIN_R2 {
        return Err(format!(
            "the motor's velocity does not follow a first-order loop with a delay: {:.1} % explained (at least {:.0} % needed); the drive's loop rings or the command did not reach it",
            100.0 * fit.r2,
            100.0 * MIN_R2
        ));
    }
    Ok((delay, bw, bw_ci, delay_residuals, fit))
}

pub fn identify(setup: &Setup, rows: &[Row]) -> Result<Identified, String> {
    let ts = setup.ts_s;
    if !(ts > 0.0 && ts < 1.0) {
        return Err(format!("/bench/setup: ts_s = {ts} is not a tick period"));
    }
    let a = &setup.actuator;
    let (n_r, k_t) = (setup.robot.n_r as f64, a.torque_constant_nm_a as f64);
    let peak = a.drive_peak_current_a as f64;
    let saturated = rows.iter().filter(|r| r.motor_current_a.abs() >= SATURATED * peak).count();
    if saturated as f64 > MAX_SATURATED_SHARE * rows.len() as f64 {
        let first = rows.iter().find(|r| r.motor_current_a.abs() >= SATURATED * peak).map_or(0.0, |r| r.t_s);
        return Err(format!(
            "the drive's current reached its peak ({peak} A) in {saturated} of {} samples (first at {first:.2} s): the loop was not linear there, so no fit holds; record again with a smaller excitation",
            rows.len()
        ));
    }
    let edge = (EDGE_S / ts).round() as usize;
    let stage = |s: StageName| -> Vec<&Row> {
        let all: Vec<&Row> = rows.iter().filter(|r| r.stage == s).collect();
        if all.len() > 2 * edge {
            all[edge..all.len() - edge].to_vec()
        } else {
            Vec::new()
        }
    };
    let (blocked, free) = (stage(StageName::Blocked), stage(StageName::Free));
    for (name, v, min_s) in [("blocked", &blocked, 3.0), ("free", &free, 10.0)] {
        if (v.len() as f64) * ts < min_s {
            return Err(format!("the {name} stage has {:.1} s of samples; the fits need at least {min_s} s", v.len() as f64 * ts));
        }
    }
    let mut fits = BTreeMap::new();
    let at = |what: &str, e: String| format!("{what}: {e}");

    // K_s: F/T torque = K_s (φ_w − φ_r) + offset, blocked.
    let x: Vec<Vec<f64>> = blocked.iter().map(|r| vec![r.motor_angle_rad / n_r - r.link_angle_rad, 1.0]).collect();
    let y: Vec<f64> = blocked.iter().map(|r| r.ft_nm).collect();
    let (th, ci, fit) = least_squares(&x, &y).map_err(|e| at("the spring (blocked stage)", e))?;
    fits.insert("spring", fit);
    let (k_s, ft_offset) = (Estimate { value: th[0], ci95: ci[0] }, Estimate { value: th[1], ci95: ci[1] });

    // Free stage signals, smoothed alike.
    let col = |f: &dyn Fn(&Row) -> f64| zero_phase(&free.iter().map(|r| f(r)).collect::<Vec<_>>(), SMOOTHING_HZ, ts);
    let dphi_r = col(&|r| r.link_velocity_rad_s);
    let ddphi_r = derivative(&dphi_r, ts);
    let omega = col(&|r| r.motor_velocity_rad_s);
    let tau_r: Vec<f64> = free.iter().map(|r| k_s.value * (r.motor_angle_rad / n_r - r.link_angle_rad)).collect();
    let tau_r_f = zero_phase(&tau_r, SMOOTHING_HZ, ts);
    let sign_r = zero_phase(&free.iter().map(|r| smooth_sign(r.link_velocity_rad_s, 0.05)).collect::<Vec<_>>(), SMOOTHING_HZ, ts);
    let sin_r = zero_phase(&free.iter().map(|r| r.link_angle_rad.sin()).collect::<Vec<_>>(), SMOOTHING_HZ, ts);
    // The link: τ_r = J_r φ̈ + B_r φ̇ + c sgn φ̇ + m g d sin φ.
    let x: Vec<Vec<f64>> = (0..free.len()).map(|i| vec![ddphi_r[i], dphi_r[i], sign_r[i], GRAVITY * sin_r[i]]).collect();
    let (th, ci, fit) = least_squares(&x, &tau_r_f).map_err(|e| at("the link (free stage)", e))?;
    if fit.r2 < MIN_R2_LINK {
        return Err(format!(
            "the link does not move as one rigid body on the spring: J φ̈ + B φ̇ + c sgn φ̇ + m g d sin φ explains {:.1} % of the spring's torque (at least {:.0} % needed). Another mode (a flexible link, backlash), something attached to the cuff, or a wrong K_s?",
            100.0 * fit.r2,
            100.0 * MIN_R2_LINK
        ));
    }
    fits.insert("link", fit);
    let (j_r, b_r, coulomb_r, m_r_d_r) = (
        Estimate { value: th[0], ci95: ci[0] },
        Estimate { value: th[1], ci95: ci[1] },
        Estimate { value: th[2], ci95: ci[2] },
        Estimate { value: th[3], ci95: ci[3] },
    );

    // The wheel: N_r k_t I − τ_r g = J_w φ̈_w + N_r τ_f sgn ω. The drive's
    // current is its average over the tick from sample k to k + 1, so the
    // acceleration is the forward difference and the torques the midpoint's.
    let (eta_f, eta_b) = (a.gear_efficiency_forward as f64, a.gear_efficiency_backward as f64);
    let m = free.len() - 1;
    let mid = |v: &[f64], i: usize| 0.5 * (v[i] + v[i + 1]);
    let y: Vec<f64> = (0..m)
        .map(|i| {
            let (tau, dphi_w) = (mid(&tau_r, i), mid(&omega, i) / n_r);
            let s = (tau * dphi_w / 0.05).tanh();
            let g = 0.5 * ((1.0 + s) / eta_f + (1.0 - s) * eta_b);
            n_r * k_t * free[i].motor_current_a - tau * g
        })
        .collect();
    let y = zero_phase(&y, SMOOTHING_HZ, ts);
    let sign_m = zero_phase(&free.iter().map(|r| n_r * smooth_sign(r.motor_velocity_rad_s, 1.0)).collect::<Vec<_>>(), SMOOTHING_HZ, ts);
    let x: Vec<Vec<f64>> = (0..m).map(|i| vec![(omega[i + 1] - omega[i]) / (ts * n_r), mid(&sign_m, i)]).collect();
    let (th, ci, fit) = least_squares(&x, &y).map_err(|e| at("the wheel (free stage)", e))?;
    if fit.r2 < MIN_R2 {
        return Err(format!(
            "the wheel does not follow J_w φ̈_w + friction from the motor's current: {:.1} % explained (at least {:.0} % needed). Check actuator.torque_constant_nm_a and the gear's efficiencies, or a current reading in other units",
            100.0 * fit.r2,
            100.0 * MIN_R2
        ));
    }
    fits.insert("wheel", fit);
    let (j_w, motor_friction) = (Estimate { value: th[0], ci95: ci[0] }, Estimate { value: th[1], ci95: ci[1] });

    let (delay, bw, bw_ci, delay_residuals, fit) = fit_loop(&free, ts)?;
    fits.insert("velocity_loop", fit);
    Ok(Identified {
        k_s,
        ft_offset_nm: ft_offset,
        j_r,
        b_r,
        coulomb_r_nm: coulomb_r,
        m_r_d_r,
        j_w,
        motor_friction_nm: motor_friction,
        velocity_loop_bandwidth_hz: Estimate { value: bw, ci95: bw_ci },
        command_delay_ticks: delay,
        delay_residuals,
        fits,
    })
}

/// Today's date (UTC) as YYYY-MM-DD, for a file's provenance.
pub fn today() -> String {
    let days = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs() / 86_400) as i64;
    // Civil from days (H. Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!("{y:04}-{m:02}-{d:02}")
}

/// Where an identified robot file comes from.
pub struct Provenance<'a> {
    pub recording: &'a str,
    pub sha256: &'a str,
    pub date: &'a str,
}

fn toml_number(x: f64) -> String {
    format!("{:.6e}", x).parse::<f64>().map_or_else(
        |_| x.to_string(),
        |v| {
            let s = format!("{v}");
            if s.contains('.') || s.contains('e') {
                s
            } else {
                format!("{s}.0")
            }
        },
    )
}

/// The robot file: `[robot]` from the fits (and the data sheet's b_w and
/// N_r), `[actuator]` as configured with the identified loop and delay,
/// each identified value with its interval and the fit's quality.
/// `link_mass_kg`: the link weighed, which splits m_r d_r; without it the
/// configured m_r is kept.
pub fn robot_file(setup: &Setup, id: &Identified, p: &Provenance, link_mass_kg: Option<f64>) -> Result<String, String> {
    let q = |name: &str| id.fits.get(name).map_or(String::new(), |f| format!("R² {:.4}", f.r2));
    let est = |e: &Estimate| format!("{} # ± {:.2e} (95 %)", toml_number(e.value), e.ci95);
    let r = &setup.robot;
    let m_r = link_mass_kg.unwrap_or(r.m_r as f64);
    if !(m_r > 0.0) {
        return Err(format!("--link-mass must be a positive mass in kg (got {m_r})"));
    }
    let mass_source = if link_mass_kg.is_some() { "weighed (--link-mass)" } else { "as configured: weigh the link and pass --link-mass" };
    let mut out = format!(
        "# Identified by `exo-lab identify` on {date} from {rec}\n# (sha256 {sha}): the bench procedure, no person attached.\n# The intervals assume white residuals: read them as lower bounds.\n\n",
        date = p.date,
        rec = p.recording,
        sha = p.sha256
    );
    out += "[robot]\n";
    out += &format!("j_r = {}, link fit {}\n", est(&id.j_r), q("link"));
    out += &format!(
        "b_r = {}; Coulomb friction {:.3} ± {:.3} Nm (not in the model)\n",
        est(&id.b_r),
        id.coulomb_r_nm.value,
        id.coulomb_r_nm.ci95
    );
    out += &format!("k_s = {}, spring fit {} (F/T offset {:.3} Nm)\n", est(&id.k_s), q("spring"), id.ft_offset_nm.value);
    out += &format!("j_w = {}, wheel fit {}; motor friction {:.2e} Nm\n", est(&id.j_w), q("wheel"), id.motor_friction_nm.value);
    out += &format!("b_w = {} # k_t² / R, the data sheet's (as configured)\n", toml_number(r.b_w as f64));
    out += &format!("n_r = {} # the gear's ratio, as configured\n", toml_number(r.n_r as f64));
    out += &format!("m_r = {} # {mass_source}\n", toml_number(m_r));
    out += &format!(
        "d_r = {} # m_r d_r = {:.4} ± {:.4} kg m from the swing, over m_r\n",
        toml_number(id.m_r_d_r.value / m_r),
        id.m_r_d_r.value,
        id.m_r_d_r.ci95
    );
    let mut a = setup.actuator.clone();
    a.velocity_loop_bandwidth_hz = id.velocity_loop_bandwidth_hz.value as f32;
    a.command_delay_ticks = u8::try_from(id.command_delay_ticks).map_err(|_| "the delay does not fit a byte".to_string())?;
    let actuator = toml::to_string(&a).map_err(|e| e.to_string())?;
    out += &format!(
        "\n[actuator]\n# velocity_loop_bandwidth_hz ({:.1} ± {:.1} Hz, {}) and command_delay_ticks are identified:\n# the first-order loop with a delay that best predicts the motor's velocity from the command.\n# Every other entry is the data sheets', as configured.\n",
        id.velocity_loop_bandwidth_hz.value,
        id.velocity_loop_bandwidth_hz.ci95,
        q("velocity_loop")
    );
    out += &actuator;
    Ok(out)
}

/// The identification for a person.
pub fn render(id: &Identified, source: &str) -> String {
    let row = |name: &str, unit: &str, e: &Estimate| format!("  {name:<28}{:>12.5} ± {:<10.2e} {unit}\n", e.value, e.ci95);
    let mut s = format!("{source}: identified (95 % intervals, white-residual assumption)\n");
    s += &row("K_s (SEA stiffness)", "Nm/rad", &id.k_s);
    s += &row("J_r (link inertia)", "kg m²", &id.j_r);
    s += &row("B_r (link damping)", "Nm s/rad", &id.b_r);
    s += &row("link Coulomb friction", "Nm", &id.coulomb_r_nm);
    s += &row("m_r d_r (link weight moment)", "kg m", &id.m_r_d_r);
    s += &row("J_w (wheel-side inertia)", "kg m²", &id.j_w);
    s += &row("motor friction", "Nm", &id.motor_friction_nm);
    s += &row("velocity loop (first order)", "Hz", &id.velocity_loop_bandwidth_hz);
    s += &format!(
        "  {:<28}{:>12} ticks (output error per delay 0–4: {})\n",
        "command delay",
        id.command_delay_ticks,
        id.delay_residuals.iter().map(|r| format!("{r:.2}")).collect::<Vec<_>>().join(", ")
    );
    s += "  fits:";
    for (name, f) in &id.fits {
        s += &format!(" {name} R² {:.4} ({} samples);", f.r2, f.samples);
    }
    s.pop();
    s + "\n"
}

#[cfg(test)]
mod tests {
    use super::*;
    use exo_sim::bench::{BenchOptions, Truth};
    use exo_sim::world::{Mismatch, Subject};

    fn gains() -> exo_runtime::CheckedGains {
        let bytes = std::fs::read(concat!(env!("CARGO_MANIFEST_DIR"), "/../gains/paper-physical.gains")).unwrap();
        exo_runtime::decode(&bytes).unwrap()
    }

    fn options(g: &exo_runtime::CheckedGains, sensors: exo_sim::sensors::SensorConfig, seed: u64) -> BenchOptions {
        BenchOptions {
            sensors,
            ts_s: g.ts_s as f64,
            delay_ticks: g.actuator.command_delay_ticks as usize,
            max_tau_r_nm: g.limits.max_tau_r_nm as f64,
            max_motor_velocity_rad_s: g.limits.max_motor_velocity_rad_s as f64,
            seed,
            person_attached: false,
        }
    }

    fn recording(subject: &Subject, g: &exo_runtime::CheckedGains, o: &BenchOptions) -> (Setup, Vec<Row>, Truth) {
        let (samples, truth) = exo_sim::bench::run(subject, o);
        let setup = Setup {
            ts_s: g.ts_s as f64,
            robot: g.robot,
            actuator: g.actuator.clone(),
            max_tau_r_nm: o.max_tau_r_nm,
            max_motor_velocity_rad_s: o.max_motor_velocity_rad_s,
        };
        (setup, samples.iter().map(Row::from).collect(), truth)
    }

    fn within(name: &str, got: f64, truth: f64, tol: f64) {
        assert!(
            ((got - truth) / truth).abs() <= tol,
            "{name}: identified {got}, the world's {truth} (more than {:.0} % apart)",
            100.0 * tol
        );
    }

    #[test]
    fn the_robot_is_recovered_within_5_percent_from_a_noisy_bench_recording() {
        let g = gains();
        // The nominal robot, and one drawn ±5 % away from the file (truth ≠ the file's values).
        let mut rng = exo_sim::rng::Rng::new(11);
        let drawn = Subject::nominal(&g).drawn(&Mismatch { human: 0.0, robot: 0.05 }, &mut rng);
        for (world, seed) in [(Subject::nominal(&g), 1), (drawn, 2)] {
            let (setup, rows, truth) = recording(&world, &g, &options(&g, exo_sim::sensors::SensorConfig::typical(), seed));
            let id = identify(&setup, &rows).unwrap();
            within("K_s", id.k_s.value, truth.k_s, 0.05);
            within("J_r", id.j_r.value, truth.j_r, 0.05);
            within("B_r", id.b_r.value, truth.b_r, 0.05);
            within("m_r d_r", id.m_r_d_r.value, truth.m_r_d_r, 0.05);
            within("J_w", id.j_w.value, truth.j_w, 0.05);
            assert!(id.coulomb_r_nm.value.abs() < 0.02, "the world's link has no Coulomb friction: {:?}", id.coulomb_r_nm);
            assert_eq!(id.command_delay_ticks, truth.delay_ticks);
            // The world's drive is a PI loop, not first order: its first-order
            // equivalent is held to the same fit on the noise-free recording.
            let (s0, r0, _) = recording(&world, &g, &options(&g, exo_sim::sensors::SensorConfig::ideal(), seed));
            within(
                "velocity loop",
                id.velocity_loop_bandwidth_hz.value,
                identify(&s0, &r0).unwrap().velocity_loop_bandwidth_hz.value,
                0.05,
            );
        }
    }

    #[test]
    fn a_first_order_loop_with_a_delay_is_recovered_exactly() {
        // An analytic loop: 40 Hz, 2 ticks, on the bench's commands; a little noise.
        let g = gains();
        let (setup, mut rows, _) = recording(&Subject::nominal(&g), &g, &options(&g, exo_sim::sensors::SensorConfig::ideal(), 3));
        let (a, d) = ((-2.0 * std::f64::consts::PI * 40.0 * setup.ts_s).exp(), 2);
        let commands: Vec<f64> = rows.iter().map(|r| r.command_rad_s).collect();
        let mut w = 0.0;
        let mut rng = exo_sim::rng::Rng::new(5);
        for k in 0..rows.len() {
            if k > 0 {
                w = a * w + (1.0 - a) * commands[(k - 1).saturating_sub(d)];
            }
            rows[k].motor_velocity_rad_s = w + 0.2 * rng.normal();
        }
        let free: Vec<&Row> = rows.iter().filter(|r| r.stage == StageName::Free).collect();
        let (delay, bw, ci, _, fit) = fit_loop(&free, setup.ts_s).unwrap();
        assert_eq!(delay, 2);
        within("bandwidth", bw, 40.0, 0.02);
        assert!(ci < 2.0 && fit.r2 > 0.99, "± {ci} Hz, R² {}", fit.r2);
    }

    #[test]
    fn a_saturated_recording_or_a_person_in_the_cuff_is_refused_with_the_reason() {
        let g = gains();
        // A drive with too little current for the procedure: the loop saturates.
        let mut weak = Subject::nominal(&g);
        weak.actuator.drive_peak_current_a = 3.0;
        let (mut setup, rows, _) = recording(&weak, &g, &options(&g, exo_sim::sensors::SensorConfig::typical(), 1));
        setup.actuator.drive_peak_current_a = 3.0;
        let e = identify(&setup, &rows).unwrap_err();
        assert!(e.contains("reached its peak (3 A)"), "{e}");
        // A leg left in the cuff: the link is no longer one body on the spring.
        let mut o = options(&g, exo_sim::sensors::SensorConfig::typical(), 1);
        o.person_attached = true;
        let (setup, rows, _) = recording(&Subject::nominal(&g), &g, &o);
        let e = identify(&setup, &rows).unwrap_err();
        assert!(e.contains("does not move as one rigid body"), "{e}");
    }

    #[test]
    fn the_recording_survives_its_mcap_and_the_robot_file_builds_a_subject() {
        let g = gains();
        let (setup, rows, _) = recording(&Subject::nominal(&g), &g, &options(&g, exo_sim::sensors::SensorConfig::typical(), 4));
        let (setup2, rows2) = read_mcap(&write_mcap(&setup, &rows).unwrap()).unwrap();
        assert_eq!(rows2.len(), rows.len());
        assert_eq!(rows2[100].ft_nm, rows[100].ft_nm);
        let id = identify(&setup2, &rows2).unwrap();
        let file = robot_file(&setup2, &id, &Provenance { recording: "bench.mcap", sha256: "00", date: "2026-12-25" }, Some(4.0)).unwrap();
        let doc: toml::Table = file.parse().unwrap();
        let j_r = doc["robot"]["j_r"].as_float().unwrap();
        assert!((j_r - id.j_r.value).abs() < 1e-4 * id.j_r.value);
        assert_eq!(doc["actuator"]["command_delay_ticks"].as_integer(), Some(id.command_delay_ticks as i64));
        assert!(read_mcap(b"nonsense").is_err());
    }
}

//! A walking trial of the three IMUs at any sample rate, with its exact
//! truth: for scoring the knee estimator at 100 Hz … 1 kHz (the rate a
//! subject file's estimator settings must not depend on).
//!
//! The kinematics are the simulator's ([`crate::motion::Gait`] at 2 km/h,
//! segment angles as in [`crate::sensors`]), with the knee following the
//! wearer's intent exactly (no robot). Accelerations are central differences
//! of the mount positions over a fixed 0.1 ms, not over the sample period,
//! so every rate sees the same physics; the gyros give the rate averaged
//! over each sample period, as a MEMS gyro's decimation filter does, and see
//! the pelvis's yaw.

use crate::human;
use crate::motion::{Gait, PAPER_STRIDE_S};
use crate::rng::Rng;
use crate::sensors::{mount_positions, specific_force, Geometry, SensorConfig};
use exo_runtime::core::tick::IMUS;

/// One sample of the three IMUs: gyro [rad/s] and accelerometer [m/s²] per
/// IMU (thigh, shank, foot) in their sensor frames, and the true knee flexion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuTrialSample {
    pub t_s: f64,
    pub gyro: [[f32; 3]; IMUS],
    pub acc: [[f32; 3]; IMUS],
    pub knee_rad: f64,
}

/// Segment angles and rates (thigh, shank, foot) at `t`, and the pelvis's yaw rate.
fn pose(gait: &mut Gait, t: f64) -> ([f64; IMUS], [f64; IMUS], f64, f64) {
    let m = gait.sample(t);
    let thigh = -m.hip[0];
    let shank = thigh + m.knee[0];
    let foot = shank - m.ankle[0];
    let (dthigh, dshank) = (-m.hip[1], -m.hip[1] + m.knee[1]);
    ([thigh, shank, foot], [dthigh, dshank, dshank - m.ankle[1]], m.pelvis_yaw_rate, m.knee[0])
}

/// The specific force of each IMU (sensor frame) at walking time `walk`:
/// central differences of the mount positions over `H`.
fn point_specific_force(gait: &mut Gait, geo: &Geometry, walk: f64) -> [[f64; 3]; IMUS] {
    const H: f64 = 1e-4;
    // Gait::sample only moves forward: the earlier point first.
    let (a0, ..) = pose(gait, (walk - H).max(0.0));
    let (angle, ..) = pose(gait, walk);
    let (a2, ..) = pose(gait, walk + H);
    let (p0, p1, p2) = (mount_positions(geo, &a0), mount_positions(geo, &angle), mount_positions(geo, &a2));
    let mut f = [[0.0; 3]; IMUS];
    for i in 0..IMUS {
        let acc = if walk >= H {
            [(p0[i][0] - 2.0 * p1[i][0] + p2[i][0]) / (H * H), (p0[i][1] - 2.0 * p1[i][1] + p2[i][1]) / (H * H)]
        } else {
            [0.0; 2]
        };
        f[i] = specific_force(angle[i], acc);
    }
    f
}

/// `standing_s` standing still in the gait's first posture (as before
/// arming: the estimator settles and learns the gyro bias), then 2 km/h
/// walking, `seconds` in all, sampled at `rate_hz`, with `sensors`' gyro and
/// accelerometer noise and gyro bias (seeded by `seed`). Like a MEMS IMU's
/// decimation filter, each sample is the mean over its period: the gyro's
/// exactly (the angle travelled over the period), the accelerometer's over
/// sub-samples 0.5 ms apart; a point sample would alias the gait's fast
/// accelerations at 100 Hz.
pub fn walking(seed: u64, seconds: f64, standing_s: f64, rate_hz: f64, sensors: &SensorConfig) -> Vec<ImuTrialSample> {
    let mut rng = Rng::new(seed);
    let gait_rng = rng.fork();
    // The same strides at every rate: the stride sequence depends on the seed only.
    let mut gait = Gait::new(gait_rng, human::PAPER_CLASS, PAPER_STRIDE_S, 0.03);
    let geo = Geometry::default();
    let mut bias = [[0.0; 3]; IMUS];
    for b in bias.iter_mut().flatten() {
        *b = sensors.gyro_bias * rng.normal();
    }
    let n = (seconds * rate_hz).round() as usize;
    let period = 1.0 / rate_hz;
    let subsamples = ((period / 5e-4).round() as usize).max(1);
    let mut out = Vec::with_capacity(n);
    let mut previous: Option<[f64; IMUS]> = None;
    for k in 0..n {
        let t = k as f64 * period;
        let walk = (t - standing_s).max(0.0);
        let mut force = [[0.0; 3]; IMUS];
        for j in 1..=subsamples {
            let sub = (t - period + j as f64 * period / subsamples as f64 - standing_s).max(0.0);
            let f = point_specific_force(&mut gait, &geo, sub);
            for i in 0..IMUS {
                for c in 0..3 {
                    force[i][c] += f[i][c] / subsamples as f64;
                }
            }
        }
        let (angle, mut rate, mut yaw_rate, knee) = pose(&mut gait, walk);
        if t < standing_s {
            (rate, yaw_rate) = ([0.0; IMUS], 0.0);
        }
        let mut s = ImuTrialSample { t_s: t, gyro: [[0.0; 3]; IMUS], acc: [[0.0; 3]; IMUS], knee_rad: knee };
        for i in 0..IMUS {
            let a = angle[i];
            let pitch = match previous {
                Some(p) if t > standing_s => (angle[i] - p[i]) * rate_hz,
                _ => rate[i],
            };
            let body = [-a.sin() * yaw_rate, pitch, a.cos() * yaw_rate];
            for c in 0..3 {
                s.gyro[i][c] = (body[c] + bias[i][c] + sensors.gyro_noise * rng.normal()) as f32;
                s.acc[i][c] = (force[i][c] + sensors.acc_noise * rng.normal()) as f32;
            }
        }
        out.push(s);
        previous = Some(angle);
    }
    out
}

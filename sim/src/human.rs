//! Human motion: the normative knee, hip and ankle curves of walking at the
//! declared speed class ([`exo_runtime::core::normative`], Schwartz 2008),
//! and the wearer's intent that makes the knee follow the curve.

use crate::plant::Physics;
use exo_runtime::core::normative::SpeedClass;

/// The equilibrium angle that makes a human of the given impedance move
/// along `phi(t)` when unloaded (τ_i = 0): eq. (2) with the shank's inertia,
/// gravity and the thigh's rotation solved for φ_eq,
/// `φ_eq = φ + (J_h φ̈ + B_h φ̇ − τ_hang,h) / K_h`.
pub fn equilibrium_for(p: &Physics, phi: f64, dphi: f64, ddphi: f64, thigh: [f64; 3]) -> f64 {
    phi + (p.b_h * dphi + p.j_h * ddphi - p.human_hanging_torque(phi, thigh)) / p.k_h
}

/// The class the paper's gait experiment walks (2 km/h).
pub const PAPER_CLASS: SpeedClass = SpeedClass::VerySlow;

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    #[test]
    fn the_curves_and_spreads_reproduce_the_tabulated_means_and_sds_of_every_class() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/gait-normative/schwartz2008_sagittal.csv");
        let Ok(text) = std::fs::read_to_string(&path) else {
            assert!(
                std::env::var_os("EXO_REQUIRE_DATA").is_none_or(|v| v != "1"),
                "{} is absent and EXO_REQUIRE_DATA=1 requires it",
                path.display()
            );
            eprintln!("SKIPPED: {} is absent", path.display());
            return;
        };
        let mut lines = text.lines();
        let header: Vec<&str> = lines.next().unwrap().split(',').collect();
        let rows: Vec<Vec<f64>> = lines.map(|l| l.split(',').map(|v| v.parse().unwrap()).collect()).collect();
        for class in SpeedClass::ALL {
            for (joint, curve, tolerance) in
                [("knee_flex", class.knee(), 0.45), ("hip_flex", class.hip(), 0.65), ("ankle_dorsi", class.ankle(), 0.6)]
            {
                let col = header.iter().position(|h| *h == format!("{joint}_{}_mean_deg", class.name())).unwrap();
                let worst = rows.iter().map(|f| (curve.angle(f[0] / 100.0).to_degrees() - f[col]).abs()).fold(0.0, f64::max);
                assert!(worst < tolerance, "{joint} {}: {worst}°", class.name());
            }
            // The between-subject spread: the knee's SD averaged over the
            // cycle (the 100 % sample is the 0 % one again) over the range of its mean.
            let column = |name: String| header.iter().position(|h| *h == name).unwrap();
            let (mean, sd) = (column(format!("knee_flex_{}_mean_deg", class.name())), column(format!("knee_flex_{}_sd_deg", class.name())));
            let cycle = &rows[..rows.len() - 1];
            let sd_mean = cycle.iter().map(|f| f[sd]).sum::<f64>() / cycle.len() as f64;
            let range =
                rows.iter().map(|f| f[mean]).fold(f64::NEG_INFINITY, f64::max) - rows.iter().map(|f| f[mean]).fold(f64::INFINITY, f64::min);
            assert!(
                (class.knee_spread() - sd_mean / range).abs() < 5e-5,
                "{}: spread {} vs {}",
                class.name(),
                class.knee_spread(),
                sd_mean / range
            );
        }
    }

    #[test]
    fn the_curve_has_the_shape_of_slow_walking() {
        // Swing peak near 70–75 % of the cycle; at this slow speed the peak is
        // lower than the ~60° of free walking (Schwartz 2008: about 45°).
        let knee = PAPER_CLASS.knee();
        let (mut peak, mut at) = (0.0, 0.0);
        for k in 0..1000 {
            let x = k as f64 / 1000.0;
            if knee.angle(x) > peak {
                peak = knee.angle(x);
                at = x;
            }
        }
        assert!((0.68..0.8).contains(&at), "peak at {at}");
        assert!((40.0..50.0).contains(&peak.to_degrees()), "peak {}°", peak.to_degrees());
        // The derivatives agree with central differences.
        for x in [0.1, 0.37, 0.72, 0.95] {
            let h = 1e-5;
            let numeric = (knee.angle(x + h) - knee.angle(x - h)) / (2.0 * h);
            assert!((numeric - knee.rate(x)).abs() < 1e-6);
            let numeric = (knee.rate(x + h) - knee.rate(x - h)) / (2.0 * h);
            assert!((numeric - knee.accel(x)).abs() < 1e-4);
        }
    }

    #[test]
    fn phases_follow_the_cycle_in_order() {
        let e = PAPER_CLASS.events();
        let mut last = 0;
        let mut seen = [false; 5];
        for k in 0..1000 {
            let p = e.phase(k as f64 / 1000.0);
            assert!(p == last || p == last + 1, "phase went {last} → {p}");
            last = p;
            seen[p] = true;
        }
        assert!(seen.iter().all(|&s| s));
        assert_eq!(e.phase(1.0), 0, "the cycle wraps to LR");
    }

    #[test]
    fn an_unloaded_human_driven_by_its_equilibrium_follows_the_curve() {
        // A shank with mass and inertia under gravity, the thigh swinging on
        // the hip curve, no attachment: J_h φ̈ = K_h (φ_eq − φ) − B_h φ̇ + τ_hang.
        let p = Physics { k_a: 0.0, b_a: 0.0, j_h: 0.46, m_h: 4.6, d_h: 0.26, thigh_length: 0.43, ..Physics::table_one(175.0, 2.0) };
        let period = 1.4;
        let (knee, hip) = (PAPER_CLASS.knee(), PAPER_CLASS.hip());
        let curve = |t: f64| knee.at(t / period, period);
        let thigh = |t: f64| {
            let h = hip.at(t / period, period);
            [-h[0], -h[1], -h[2]]
        };
        let [mut phi, mut dphi, _] = curve(0.0);
        let dt = 1e-5;
        let mut worst = 0.0f64;
        for k in 0..(2.0 * period / dt) as usize {
            let t = k as f64 * dt;
            let [c, dc, ddc] = curve(t);
            let eq = equilibrium_for(&p, c, dc, ddc, thigh(t));
            let acc = (p.k_h * (eq - phi) - p.b_h * dphi + p.human_hanging_torque(phi, thigh(t))) / p.j_h;
            dphi += dt * acc;
            phi += dt * dphi;
            worst = worst.max((phi - curve(t + dt)[0]).abs());
        }
        assert!(worst < 2e-3, "tracking error {worst} rad");
    }
}

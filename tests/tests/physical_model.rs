//! The design model's `physical` variant against exo-sim's plant, written
//! independently from the same equations: for random states, the design
//! model's derivative of [τ̇_r, τ_r, τ_i, φ̇_r, φ_r, φ̇_h, φ_h] must equal the
//! finite-difference derivative of the same quantities along the plant's
//! own motion. The paper's `derived` closure must NOT agree (it loads the
//! human with τ_r instead of the cuff's τ_i), which shows the test can fail.

use exo_runtime::core::settings::ModelVariant as Variant;
use exo_sim::plant::{Drive, Input, Physics, State};
use exo_sim::rng::Rng;
use exo_synth::model::{continuous, Physical};

fn quantities(p: &Physics, s: &State, drive: &Drive, u: &Input) -> [f64; 7] {
    let d = p.derivative(drive, s, u);
    // τ̇_r = K_s (φ̇_w − φ̇_r); φ̇_h is the massless human's algebraic velocity.
    [
        p.k_s * (s.dphi_w - s.dphi_r),
        p.spring_torque(s),
        p.interaction_torque(&State { dphi_h: d.phi_h, ..*s }),
        s.dphi_r,
        s.phi_r,
        d.phi_h,
        s.phi_h,
    ]
}

fn largest_mismatch(variant: Variant) -> f64 {
    let mut rng = Rng::new(4);
    let mut worst = 0.0f64;
    for _ in 0..50 {
        let (k_h, b_h) = (100.0 + 300.0 * rng.uniform(), 1.0 + 3.0 * rng.uniform());
        let physics = Physics::table_one(k_h, b_h);
        // The same Table I in both crates, written independently (sim's Physics, synth's Physical).
        let design = Physical::table_one(k_h, b_h);
        let drive = Drive::TorqueProportional { b_w: 0.00287 };
        let s = State {
            phi_w: rng.symmetric(),
            dphi_w: rng.symmetric(),
            phi_r: rng.symmetric(),
            dphi_r: rng.symmetric(),
            phi_h: rng.symmetric(),
            ..State::default()
        };
        let u =
            Input { omega_cmd: 50.0 * rng.symmetric(), enabled: true, phi_eq: rng.symmetric(), dphi_eq: rng.symmetric(), thigh: [0.0; 3] };
        let q0 = quantities(&physics, &s, &drive, &u);
        // One tiny explicit step along the plant (the human's φ̇_h stays algebraic).
        let h = 1e-7;
        let d = physics.derivative(&drive, &s, &u);
        let s1 = State {
            phi_w: s.phi_w + h * d.phi_w,
            dphi_w: s.dphi_w + h * d.dphi_w,
            phi_r: s.phi_r + h * d.phi_r,
            dphi_r: s.dphi_r + h * d.dphi_r,
            phi_h: s.phi_h + h * d.phi_h,
            ..s
        };
        let q1 = quantities(&physics, &s1, &drive, &Input { phi_eq: u.phi_eq + h * u.dphi_eq, ..u });
        let c = continuous(&design, variant);
        for i in 0..7 {
            let mut model = c.b[(i, 0)] * u.omega_cmd + c.g[(i, 0)] * u.dphi_eq;
            for (j, qj) in q0.iter().enumerate() {
                model += c.f[(i, j)] * qj;
            }
            let numeric = (q1[i] - q0[i]) / h;
            worst = worst.max((model - numeric).abs() / numeric.abs().max(1.0));
        }
    }
    worst
}

#[test]
fn the_physical_variant_is_the_simulated_plant() {
    let worst = largest_mismatch(Variant::Physical);
    assert!(worst < 1e-4, "relative mismatch {worst}");
}

#[test]
fn the_papers_closure_is_not_the_simulated_plant() {
    let worst = largest_mismatch(Variant::Derived);
    assert!(worst > 1e-2, "the derived closure should differ from Newton's cuff: {worst}");
}

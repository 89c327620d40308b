//! Property tests (proptest, with shrinking): the artifact decoder never
//! panics, encode → decode round-trips, and whatever the inputs the
//! supervisor and the whole tick never let a command beyond the limits out.
//! The tick's test here starts from a new leg, which its 150 ticks never
//! settle far enough to arm (`estimator.settle_s` is 10 s): a running leg
//! under hostile inputs is `hostile_running.rs`'s.

use exo_runtime::core::artifact::MAX_ARTIFACT_LEN;
use exo_runtime::core::control::{ControllerKind, Measured};
use exo_runtime::core::load;
use exo_runtime::core::supervisor::{self, Operator, Source, State, Supervisor};
use exo_runtime::core::tick::{DriveSample, ForceTorqueSample, ImuSample, Leg, LegInputs, LinkSample, MotorVelocitySample};
use exo_runtime::CheckedGains;
use proptest::prelude::*;

fn paper() -> CheckedGains {
    let bytes = std::fs::read(concat!(env!("CARGO_MANIFEST_DIR"), "/../gains/paper.gains")).unwrap();
    exo_runtime::decode(&bytes).unwrap()
}

/// Any f32, with the hostile values over-represented.
fn hostile_f32() -> impl Strategy<Value = f32> {
    prop_oneof![
        3 => -1e3f32..1e3,
        1 => Just(f32::NAN),
        1 => Just(f32::INFINITY),
        1 => Just(f32::NEG_INFINITY),
        1 => any::<f32>(),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    #[test]
    fn the_decoder_never_panics(bytes in proptest::collection::vec(any::<u8>(), 0..1500)) {
        let _ = exo_runtime::decode(&bytes);
    }

    #[test]
    fn encode_then_decode_gives_the_same_gains_or_the_proof_refuses_them(k in proptest::collection::vec(-1e4f32..1e4, 8), mode in 0usize..5, scale in prop_oneof![Just(1.0f32), 0.999f32..1.001], digest in any::<[u8; 32]>()) {
        let bytes = std::fs::read(concat!(env!("CARGO_MANIFEST_DIR"), "/../gains/paper.gains")).unwrap();
        let proof = load::decode_parts(&bytes).unwrap().proof.to_vec();
        let mut g = paper().into_inner();
        // Random gains, or the shipped ones slightly scaled (which must still be proved).
        if scale == 1.0 {
            g.modes[mode].k[..8].copy_from_slice(&k);
        } else {
            g.modes[mode].k.iter_mut().for_each(|v| *v *= scale);
        }
        let g = CheckedGains::new(g).unwrap();
        let mut buf = [0u8; MAX_ARTIFACT_LEN];
        let n = load::encode(&g, &proof, &digest, &mut buf).unwrap();
        prop_assert_eq!(load::digest(&buf[..n]).unwrap(), digest);
        match exo_runtime::decode(&buf[..n]) {
            Ok(back) => prop_assert_eq!(back, g),
            Err(e) => {
                prop_assert!(matches!(e, exo_runtime::LoadError::Unproven(_)), "{:?}", e);
                prop_assert!(scale == 1.0, "gains scaled by {} from the proved ones must still be proved", scale);
            }
        }
    }

    #[test]
    fn the_supervisor_never_lets_a_command_beyond_the_limits_out(
        steps in proptest::collection::vec((hostile_f32(), hostile_f32(), hostile_f32(), 0u64..40_000, any::<bool>(), any::<bool>(), any::<bool>(), hostile_f32()), 1..120)
    ) {
        let g = paper();
        let mut s = Supervisor::new();
        let mut now = 0u64;
        for (tau_i, tau_r, dphi_h, age, start, reset, stuck, requested) in steps {
            now += 5000;
            let inputs = supervisor::Inputs {
                now_us: now,
                last_sample_us: [Some(now.saturating_sub(age)); Source::COUNT],
                invalid: [false; Source::COUNT],
                measured: Measured { tau_i, tau_r, dphi_h, ..Measured::default() },
                gait_stuck: stuck,
                ft_inconsistent: false,
                ft_implausible: false,
                estimator_unhealthy: None,
                knee_drift: false,
                tick_overrun: false,
                drive_starting: false,
                estimator_settled: true,
                drive_fault: false,
                drive_enabled: start || reset,
                operator: Operator { arm: start, stop: false, reset, lost: false },
            };
            let d = s.step(&g.limits, g.derived().stale_us, &inputs, || requested);
            prop_assert!(d.command.is_finite());
            prop_assert!(d.command.abs() <= g.limits.max_motor_velocity_rad_s);
            if d.state != State::Running {
                prop_assert_eq!(d.command, 0.0);
            }
            prop_assert!(d.command == 0.0 || d.enable_drive);
        }
    }

    #[test]
    fn the_tick_never_lets_a_command_beyond_the_limits_out(
        steps in proptest::collection::vec((hostile_f32(), hostile_f32(), hostile_f32(), hostile_f32(), any::<bool>(), 0u8..8), 1..150)
    ) {
        let g = paper();
        let mut leg = Leg::new(ControllerKind::Markovian);
        let step = g.limits.max_motor_slew_rad_s2 * g.ts_s;
        let mut last = 0.0f32;
        for (k, (a, b, c, d, start, missing)) in steps.into_iter().enumerate() {
            let t_us = 5000 * (k as u64 + 1);
            let imu = ImuSample { t_us, gyro: [a, 0.1, c], acc: [b, 0.0, 9.81] };
            let inputs = LegInputs {
                imu: [Some(imu), (missing & 1 == 0).then_some(imu), Some(imu)],
                force_torque: (missing & 2 == 0).then_some(ForceTorqueSample { t_us, tau_i: a }),
                drive: (missing & 4 == 0).then_some(DriveSample { t_us, motor_position: b, enabled: true, fault: false, starting: false }),
                motor_velocity: (missing & 4 == 0).then_some(MotorVelocitySample { t_us, motor_velocity: c }),
                link: (missing & 4 == 0).then_some(LinkSample { t_us, angle: d, velocity: a, sequence: None }),
                mode: None,
            };
            let o = leg.step(&g, t_us, &inputs, Operator { arm: start, ..Operator::default() });
            prop_assert!(o.command.is_finite());
            prop_assert!(o.command.abs() <= g.limits.max_motor_velocity_rad_s);
            prop_assert!((o.command - last).abs() <= step * 1.0001 + 1e-3, "slew: {} after {}", o.command, last);
            last = o.command;
        }
    }
}

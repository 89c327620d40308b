//! The 5 ms tick: one leg, both legs, and each stage.
//! `cargo bench -p exo-runtime --bench tick`

use criterion::{criterion_group, criterion_main, Criterion};
use exo_runtime::control::{Controller, ControllerKind, Measured};
use exo_runtime::estimator::ImuFilter;
use exo_runtime::gait::{GaitDetector, GaitSample};
use exo_runtime::supervisor::{self, Source, Supervisor};
use exo_runtime::tick::{self, DriveSample, ForceTorqueSample, ImuSample, Inputs, Leg, LegInputs, Runtime, IMUS};
use std::hint::black_box;

fn gains() -> exo_runtime::Gains {
    exo_runtime::decode(include_bytes!("../../gains/paper.gains")).unwrap()
}

/// A leg moving through a stride: varying gyro, accelerometer and torques.
fn leg_inputs(k: u64) -> LegInputs {
    let t_us = k * 5000;
    let ph = k as f32 * 0.026;
    let imu = |i: usize| ImuSample {
        t_us,
        gyro: [0.1 * (ph + i as f32).sin(), 2.0 * ph.cos(), 0.05],
        acc: [1.0 * ph.sin(), 0.3, 9.81 + 0.5 * ph.cos()],
    };
    LegInputs {
        imu: [Some(imu(0)), Some(imu(1)), Some(imu(2))],
        force_torque: Some(ForceTorqueSample { t_us, tau_i: 0.5 * ph.sin() }),
        drive: Some(DriveSample {
            t_us,
            motor_position: 0.3 * ph.sin(),
            motor_velocity: 20.0 * ph.cos(),
            link_angle: 0.002 * ph.sin(),
            link_velocity: 0.1 * ph.cos(),
            fault: false,
        }),
        mode: None,
    }
}

fn ticks(c: &mut Criterion) {
    let g = gains();
    println!(
        "state sizes: Leg {} bytes, Runtime (2 legs) {} bytes, Gains {} bytes",
        size_of::<Leg>(),
        size_of::<Runtime>(),
        size_of::<exo_runtime::Gains>()
    );
    let inputs: Vec<LegInputs> = (0..1000).map(leg_inputs).collect();

    let mut leg = Leg::new(ControllerKind::Markovian);
    let mut k = 0usize;
    c.bench_function("tick: one leg", |b| {
        b.iter(|| {
            k += 1;
            let i = &inputs[k % inputs.len()];
            black_box(leg.step(&g, (k as u64) * 5000, black_box(i), k == 2, false))
        })
    });

    let mut rt = Runtime::new(ControllerKind::Markovian);
    let mut k = 0usize;
    c.bench_function("tick: both legs", |b| {
        b.iter(|| {
            k += 1;
            let i = &inputs[k % inputs.len()];
            let inp = Inputs { now_us: (k as u64) * 5000, legs: [*i, *i], start: k == 2, reset: false };
            black_box(tick::step(&mut rt, &g, black_box(&inp)))
        })
    });

    let mut filters = [ImuFilter::new(); IMUS];
    let mut k = 0usize;
    c.bench_function("stage: 3 IMU filters", |b| {
        b.iter(|| {
            k += 1;
            let i = &inputs[k % inputs.len()];
            for (f, s) in filters.iter_mut().zip(i.imu.iter().flatten()) {
                black_box(f.update(&g.estimator, &s.gyro, &s.acc, 0.01));
            }
        })
    });

    let mut gait = GaitDetector::new();
    let mut k = 0usize;
    c.bench_function("stage: gait detector", |b| {
        b.iter(|| {
            k += 1;
            black_box(gait.update(
                &g.gait,
                &GaitSample { ankle_acceleration: (k as f32 * 0.01).sin(), foot_rate: 3.0 * (k as f32 * 0.026).sin() },
                0.005,
            ))
        })
    });

    let mut ctl = Controller::new(ControllerKind::Markovian);
    let mut k = 0usize;
    c.bench_function("stage: cascade control", |b| {
        b.iter(|| {
            k += 1;
            let m = Measured { tau_r: (k as f32 * 0.01).sin(), tau_i: 0.3, dphi_r: 0.1, dphi_h: 0.12, ..Measured::default() };
            black_box(ctl.step(&g, k % 5, black_box(&m)))
        })
    });

    let mut sup = Supervisor::new();
    let mut k = 0u64;
    c.bench_function("stage: supervisor", |b| {
        b.iter(|| {
            k += 1;
            let inp = supervisor::Inputs {
                now_us: k * 5000,
                last_sample_us: [Some(k * 5000); Source::COUNT],
                invalid: [false; Source::COUNT],
                measured: Measured { tau_i: 0.3, ..Measured::default() },
                gait_stuck: false,
                drive_fault: false,
                start: k == 2,
                reset: false,
            };
            black_box(sup.step(&g.limits, black_box(&inp), 3.0))
        })
    });
}

criterion_group!(benches, ticks);
criterion_main!(benches);

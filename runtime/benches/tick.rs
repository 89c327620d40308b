//! The 5 ms tick: one leg, both legs, each stage, and one leg's bus
//! (a tick's frames decoded into inputs, the command encoded into frames).
//! `cargo bench -p exo-runtime --bench tick`

use criterion::{criterion_group, criterion_main, Criterion};
use exo_runtime::core::control::{Controller, ControllerKind, Measured};
use exo_runtime::core::estimator::ImuFilter;
use exo_runtime::core::gait::{GaitDetector, GaitSample};
use exo_runtime::core::supervisor::{self, Operator, Source, Supervisor};
use exo_runtime::core::tick::{DriveSample, ForceTorqueSample, ImuSample, Leg, LegInputs, LinkSample, MotorVelocitySample, IMUS};
use std::hint::black_box;

fn gains() -> exo_runtime::CheckedGains {
    exo_runtime::decode(include_bytes!("../../gains/paper-physical.gains")).unwrap()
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
        drive: Some(DriveSample { t_us, motor_position: 0.3 * ph.sin(), enabled: true, fault: false, starting: false }),
        motor_velocity: Some(MotorVelocitySample { t_us, motor_velocity: 20.0 * ph.cos() }),
        link: Some(LinkSample { t_us, angle: 0.002 * ph.sin(), velocity: 0.1 * ph.cos(), sequence: None }),
        mode: None,
    }
}

fn ticks(c: &mut Criterion) {
    let g = gains();
    println!(
        "state sizes: Leg {} bytes, both legs {} bytes, CheckedGains {} bytes",
        size_of::<Leg>(),
        2 * size_of::<Leg>(),
        size_of::<exo_runtime::CheckedGains>()
    );
    let inputs: Vec<LegInputs> = (0..1000).map(leg_inputs).collect();

    let mut leg = Leg::new(ControllerKind::Markovian);
    let mut k = 0usize;
    c.bench_function("tick: one leg", |b| {
        b.iter(|| {
            k += 1;
            let i = &inputs[k % inputs.len()];
            black_box(leg.step(&g, (k as u64) * 5000, black_box(i), Operator { arm: k == 2, ..Operator::default() }))
        })
    });

    let mut legs = [Leg::new(ControllerKind::Markovian), Leg::new(ControllerKind::Markovian)];
    let mut k = 0usize;
    c.bench_function("tick: both legs", |b| {
        b.iter(|| {
            k += 1;
            let i = black_box(&inputs[k % inputs.len()]);
            let now = (k as u64) * 5000;
            let op = Operator { arm: k == 2, ..Operator::default() };
            black_box([legs[0].step(&g, now, i, op), legs[1].step(&g, now, i, op)])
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
                &GaitSample { ankle_acceleration: (k as f32 * 0.01).sin(), foot_rate: 3.0 * (k as f32 * 0.026).sin(), knee_rate: 0.0 },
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
                ft_inconsistent: false,
                ft_implausible: false,
                estimator_unhealthy: None,
                knee_drift: false,
                tick_overrun: false,
                drive_starting: false,
                estimator_settled: true,
                drive_fault: false,
                drive_enabled: true,
                operator: Operator { arm: k == 2, ..Operator::default() },
            };
            black_box(sup.step(&g.limits, g.derived().stale_us, black_box(&inp), || 3.0))
        })
    });

    // One running leg's bus: a tick's 9 received frames (gyro + acc of three
    // IMUs, F/T torque, link encoder, TPDO1, TPDO2) in, the inputs out, the
    // heartbeat/SYNC/RPDO out.
    use exo_runtime::bus::canopen::RawFrame;
    use exo_runtime::bus::leg::LegBus;
    use exo_runtime::bus::sensors::{encode_link, encode_triple, ACC_SCALE, GYRO_SCALE, TORQUE_SCALE};
    let mut bus = LegBus::new(exo_runtime::bus::BusGains::check(&g).unwrap());
    let node = g.can.epos_node_id as u16;
    let tick_frames = |k: u64| -> Vec<RawFrame> {
        let seq = k as u8;
        let mut v = Vec::new();
        for &id in &g.can.imu_cob_ids {
            v.push(encode_triple(id, [0.1, 2.0, 0.05], GYRO_SCALE, seq));
            v.push(encode_triple(id + 0x10, [1.0, 0.3, 9.81], ACC_SCALE, seq));
        }
        v.push(encode_triple(g.can.ft_cob_id + 1, [0.0, 0.4, 0.0], TORQUE_SCALE, seq));
        v.push(encode_link(g.can.link_cob_id, 0.3, 0.1, seq));
        v.push(RawFrame::new(0x180 + node, &[0x37, 0x02, 0x10, 0x27, 0, 0]).unwrap());
        v.push(RawFrame::new(0x280 + node, &(k as i32).to_le_bytes()).unwrap());
        v
    };
    let frames: Vec<Vec<RawFrame>> = (0..100).map(tick_frames).collect();
    let mut out = heapless::Vec::new();
    // Walk the drive to running: boot-up, an answer to every start-up SDO, operation enabled.
    bus.transmit(0, 0.0, true, &mut out);
    bus.receive(1, &RawFrame::new(0x700 + node, &[0]).unwrap());
    let mut k = 1u64;
    while bus.drive.link() != exo_runtime::bus::drive::Link::Running {
        k += 1;
        bus.transmit(k * 5000, 0.0, true, &mut out);
        for f in out.iter().filter(|f| f.id == 0x600 + node) {
            let value: u32 = if f.data[1..3] == [0x00, 0x10] { 0x0002_0192 } else { 0xFE };
            let reply = if f.data[0] == 0x40 { 0x43 } else { 0x60 };
            let v = value.to_le_bytes();
            bus.receive(k * 5000, &RawFrame::new(0x580 + node, &[reply, f.data[1], f.data[2], f.data[3], v[0], v[1], v[2], v[3]]).unwrap());
        }
        bus.receive(k * 5000, &RawFrame::new(0x180 + node, &[0x37, 0x02, 0, 0, 0, 0]).unwrap());
        bus.receive(k * 5000, &RawFrame::new(0x700 + node, &[0x05]).unwrap());
        assert!(k < 100, "the drive did not start: {:?}", bus.drive.link());
    }
    c.bench_function("bus: one leg's frames in and out", |b| {
        b.iter(|| {
            k += 1;
            let now = k * 5000;
            // The drive's heartbeat every 5th tick, as it would come.
            if k % 5 == 0 {
                bus.receive(now, &RawFrame::new(0x700 + node, &[0x05]).unwrap());
            }
            for f in &frames[(k % 100) as usize] {
                bus.receive(now, black_box(f));
            }
            let inputs = bus.take_inputs(now);
            bus.transmit(now, 12.0, true, &mut out);
            black_box((inputs, out.len()))
        })
    });
    println!("state size: LegBus {} bytes", size_of::<LegBus>());
}

criterion_group!(benches, ticks);
criterion_main!(benches);

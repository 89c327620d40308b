//! Quick per-phase table: `cargo run --release -p exo-sim --example table -- gains/paper.gains gait 30`
use exo_runtime::control::ControllerKind;
use exo_sim::experiment::{run, Actuation, Experiment, Setup};

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let mut g = exo_runtime::decode(&std::fs::read(&a[1]).unwrap()).unwrap();
    let env = |k: &str| std::env::var(k).ok().map(|v| v.parse::<f32>().unwrap());
    if env("WIDE").is_some() {
        g.limits.max_tau_i_nm = 1e3;
        g.limits.max_tau_r_nm = 1e3;
        g.limits.max_motor_velocity_rad_s = 1e4;
        g.limits.max_motor_slew_rad_s2 = 1e7;
        g.limits.max_joint_velocity_rad_s = 20.0;
        g.limits.max_misalignment_rad = 2.0;
    }
    if let Some(v) = env("SLEW") {
        g.limits.max_motor_slew_rad_s2 = v;
    }
    if let Some(v) = env("CUT") {
        g.outer.derivative_cutoff_hz = v;
    }
    if let Some(v) = env("FF") {
        g.outer.link_feedforward = v;
    }
    if let Some(v) = env("GAIN") {
        g.outer.interaction_gain = v;
    }
    if let Some(v) = env("KP") {
        g.pid.kp = v;
    }
    if let Some(v) = env("KI") {
        g.pid.ki = v;
    }
    if let Some(v) = env("KD") {
        g.pid.kd = v;
    }
    let exp = if a[2] == "free" { Experiment::Free } else { Experiment::Gait };
    let mut setup = Setup::new(exp, a[3].parse().unwrap(), 1);
    if std::env::var("IDEAL").is_ok() {
        setup.sensors = exo_sim::sensors::SensorConfig::ideal();
    }
    for (name, act) in [
        ("markovian", Actuation::Runtime(ControllerKind::Markovian)),
        ("pid", Actuation::Runtime(ControllerKind::Pid)),
        ("motor-off", Actuation::MotorOff),
    ] {
        let r = run(&g, &g, &setup, act);
        println!(
            "{name}: stop {:?}; τ_i rms {:.2} peak {:.1}; knee err rms {:.4} mean {:.4}; agreement {:.3}; |u| peak {:.0}; τ_r peak {:.0}",
            r.stop,
            r.metrics.tau_i.rms(),
            r.metrics.tau_i.peak,
            r.metrics.knee_error.rms(),
            r.metrics.knee_error.mean(),
            r.metrics.phase_agreement.mean(),
            r.metrics.command.peak,
            r.metrics.tau_r.peak
        );
        for (i, p) in r.metrics.phases.iter().enumerate() {
            println!("  {i}: τ_i {:7.2} ± {:5.2}  Δφ {:6.3} ± {:5.3}", p.tau_i.mean(), p.tau_i.std(), p.dphi.mean(), p.dphi.std());
        }
    }
}
#[allow(dead_code)]
fn unused() {}

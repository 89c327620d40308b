use exo_runtime::control::ControllerKind;
use exo_sim::experiment::{run, Actuation, Experiment, Setup};
fn main() {
    let a: Vec<String> = std::env::args().collect();
    let mut g = exo_runtime::decode(&std::fs::read(&a[1]).unwrap()).unwrap();
    if a.len() > 2 {
        g.estimator.lowpass_hz = a[2].parse().unwrap();
        g.estimator.mu0 = a[3].parse().unwrap();
        g.estimator.beta = a[4].parse().unwrap();
        g.estimator.process_noise = a[5].parse().unwrap();
    }
    let mut setup = Setup::new(Experiment::Gait, 8.0, 1);
    setup.record = true;
    setup.sensors = exo_sim::sensors::SensorConfig::ideal();
    let r = run(&g, &g, &setup, Actuation::MotorOff);
    let _ = ControllerKind::Pid;
    for s in r.samples.iter().step_by(14).skip(50).take(30) {
        println!(
            "t {:.3} true {:.3} est {:.3} err {:.3} mode {} det {}",
            s.t,
            s.phi_h,
            s.knee_estimate,
            s.knee_estimate - s.phi_h,
            s.true_mode,
            s.mode
        );
    }
    println!("rms {:.4}", r.metrics.knee_error.rms());
}

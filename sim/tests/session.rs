//! exo-run's session (exo_runtime::host::Session: ports → tick → ports,
//! shutdown, logs) against the simulated nodes and a walking wearer on an
//! in-process bus: everything exo-run does except SocketCAN and the clock.
//! The SocketCAN path itself runs in tests/vcan-vm.sh.

use exo_runtime::bus::canopen::{DriveState, RawFrame};
use exo_runtime::bus::drive::Link;
use exo_runtime::core::control::ControllerKind;
use exo_runtime::core::supervisor::{Operator, State};
use exo_runtime::host::logs::Logs;
use exo_runtime::host::{Port, Received, Session};
use exo_sim::bus::WorldNodes;
use exo_sim::scene::Scene;
use exo_sim::setup::{Experiment, Setup};
use std::cell::RefCell;
use std::collections::VecDeque;
use std::io::Write;
use std::rc::Rc;

/// Frames both ways between the runtime's port and the nodes.
#[derive(Default)]
struct Wire {
    to_runtime: VecDeque<Received>,
    to_nodes: Vec<RawFrame>,
}

/// The runtime's end of the wire; `fail_reads` makes the next reads fail (the interface went down).
struct WirePort(Rc<RefCell<Wire>>, u32);

impl WirePort {
    fn new(wire: &Rc<RefCell<Wire>>) -> Self {
        Self(Rc::clone(wire), 0)
    }
}

impl Port for WirePort {
    fn receive(&mut self) -> std::io::Result<Option<Received>> {
        if self.1 > 0 {
            self.1 -= 1;
            return Err(std::io::Error::new(std::io::ErrorKind::NetworkDown, "Network is down"));
        }
        Ok(self.0.borrow_mut().to_runtime.pop_front())
    }
    fn send(&mut self, f: &RawFrame) -> std::io::Result<()> {
        self.0.borrow_mut().to_nodes.push(*f);
        Ok(())
    }
    fn name(&self) -> &str {
        "sim0"
    }
}

/// A shared byte buffer for the logs, which fails ("disk full") past `capacity` bytes.
#[derive(Clone)]
struct Buffer(Rc<RefCell<Vec<u8>>>, usize);

impl Default for Buffer {
    fn default() -> Self {
        Self(Rc::default(), usize::MAX)
    }
}

impl Write for Buffer {
    fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
        if self.0.borrow().len() + b.len() > self.1 {
            return Err(std::io::Error::new(std::io::ErrorKind::StorageFull, "No space left on device"));
        }
        self.0.borrow_mut().extend_from_slice(b);
        Ok(b.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

struct Bench {
    g: exo_runtime::CheckedGains,
    scene: Scene,
    nodes: WorldNodes,
    wire: Rc<RefCell<Wire>>,
    ports: Vec<WirePort>,
    k: usize,
    /// True interaction torque per tick once the drive runs [Nm].
    tau_i: Vec<f64>,
    /// The simulated operator arms once, when every leg is first ready.
    auto_arm: bool,
    armed: bool,
}

impl Bench {
    fn new() -> Self {
        let bytes = std::fs::read(concat!(env!("CARGO_MANIFEST_DIR"), "/../gains/paper-physical.gains")).unwrap();
        let g = exo_runtime::decode(&bytes).unwrap();
        let setup = Setup::new(Experiment::Gait, 60.0, 1);
        let scene = Scene::new(&g, &g, &setup);
        let nodes = WorldNodes::new(&g);
        let wire = Rc::new(RefCell::new(Wire::default()));
        let ports = vec![WirePort::new(&wire)];
        Self { g, scene, nodes, wire, ports, k: 0, tau_i: Vec::new(), auto_arm: true, armed: false }
    }

    /// The sensors' frames of tick `k` onto the wire.
    fn sense(&mut self) {
        let now_us = self.k as u64 * 5000;
        let inputs = self.scene.sense(self.k, self.nodes.epos.powered());
        let mut out = Vec::new();
        self.nodes.transmit(&self.g, now_us, &inputs, &self.scene.p, &self.scene.s, &mut out);
        self.wire.borrow_mut().to_runtime.extend(out.into_iter().map(Received::Frame));
    }

    /// One 5 ms tick: the session reads what the nodes sent, the nodes take
    /// its frames at once (TPDOs for the next tick, the setpoint for this
    /// one), the plant moves, the sensors read the next tick. The command
    /// acts in the tick it was computed for, as when the drive gets the RPDO
    /// within the tick.
    fn tick(&mut self, session: &mut Session, logs: &mut Logs) {
        let op = self.operator(session);
        self.tick_with(session, logs, op);
    }

    /// The simulated operator: arm once, when every leg is first ready.
    fn operator(&mut self, session: &Session) -> Operator {
        let arm = self.auto_arm && !self.armed && session.states().iter().all(|s| *s == State::Ready);
        self.armed |= arm;
        Operator { arm, ..Operator::default() }
    }

    /// The wearer stands until the operator arms, and walks half a second later.
    fn walk_once_armed(&mut self, operator: &Operator) {
        if operator.arm && self.scene.moves_from.is_none() {
            self.scene.moves_from = Some(self.k as f64 * 0.005 + exo_sim::scene::WALK_AFTER_ARM_S);
        }
    }

    fn tick_with(&mut self, session: &mut Session, logs: &mut Logs, operator: Operator) -> Vec<exo_runtime::core::tick::LegOutputs> {
        self.walk_once_armed(&operator);
        self.begin();
        let out = session.tick(self.k as u64 * 5000, 0, &mut self.ports, logs, operator);
        if session.links()[0] == Link::Running {
            self.tau_i.push(self.scene.p.interaction_torque(&self.scene.s));
        }
        self.end();
        out
    }

    /// Before the session's first tick: the sensors' first samples.
    fn begin(&mut self) {
        if self.k == 0 {
            self.sense();
        }
    }

    /// After the session's tick: the nodes answer, the plant moves, the next samples go out.
    fn end(&mut self) {
        let mut answers = Vec::new();
        for f in std::mem::take(&mut self.wire.borrow_mut().to_nodes) {
            self.nodes.receive(&f, &mut answers);
        }
        self.wire.borrow_mut().to_runtime.extend(answers.into_iter().map(Received::Frame));
        let setpoint = if self.nodes.epos.powered() { self.nodes.setpoint_rad_s() } else { 0.0 };
        assert!(self.scene.act(setpoint, self.nodes.epos.powered(), 0.0), "the plant diverged");
        self.k += 1;
        self.sense();
    }

    fn run(&mut self, session: &mut Session, logs: &mut Logs, seconds: f64) {
        for _ in 0..(seconds / 0.005) as usize {
            self.tick(session, logs);
        }
    }

    /// Through the start-up (the estimator settles, the operator arms, the
    /// drive enables) to running, then `seconds` more; the arming time [µs].
    fn run_armed(&mut self, session: &mut Session, logs: &mut Logs, seconds: f64) -> u64 {
        let mut armed_at = None;
        while !session.states().iter().all(|s| *s == State::Running) {
            self.tick(session, logs);
            if self.armed {
                armed_at.get_or_insert(self.k as u64 * 5000);
            }
            assert!(self.k < 6000, "not running after 30 s: {:?} {:?}", session.states(), session.links());
        }
        self.run(session, logs, seconds);
        armed_at.unwrap_or(0)
    }
}

fn rms(v: &[f64]) -> f64 {
    (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt()
}

#[test]
fn the_session_enables_the_drive_walks_with_the_wearer_and_shuts_down_cleanly() {
    let mut bench = Bench::new();
    let g = bench.g.clone();
    let (candump, telemetry) = (Buffer::default(), Buffer::default());
    let mut logs = Logs::new(Some(Box::new(candump.clone())), Some(Box::new(telemetry.clone())), 1_700_000_000_000_000).unwrap();
    let mut session = Session::new(&g, 1, ControllerKind::Markovian, false);
    let armed_at = bench.run_armed(&mut session, &mut logs, 20.0);
    let s = session.stats.clone();
    let enabled = s.enabled_at_us[0].expect("the drive reached operation enabled");
    assert!(enabled - armed_at < 100_000, "enabled {} µs after the operator's arm: the CiA 402 walk", enabled - armed_at);
    assert_eq!(s.first_fault[0], None, "no fault in 20 s of walking");
    assert_eq!(s.over_limit, 0);
    assert!(s.max_sent_rpm > 0 && s.max_sent_rpm <= s.limit_rpm, "{} rpm", s.max_sent_rpm);
    // The controller works through the session: the wearer feels a fraction
    // of the 23.4 Nm RMS a motor-off robot gives (`exo-lab simulate`, seed 1).
    let after_warmup = &bench.tau_i[bench.tau_i.len() - 3000..];
    let r = rms(after_warmup);
    assert!(r < 8.0, "τ_i RMS {r:.2} Nm over the last 15 s");
    // Per tick: SYNC + RPDO, the nodes' 2 TPDOs, F/T, link, IMUs at 100 Hz (3 frames a tick), heartbeats.
    let per_tick = (s.frames_in + s.frames_out) as f64 / s.ticks as f64;
    assert!((9.0..10.0).contains(&per_tick), "{per_tick} frames per tick");

    // Shutdown: quick stop, then disabled, then NMT reset communication.
    session.begin_shutdown(bench.k as u64 * 5000);
    let mut ticks = 0;
    while !session.shutdown_done(bench.k as u64 * 5000) {
        bench.tick(&mut session, &mut logs);
        ticks += 1;
        assert!(ticks < 200, "the shutdown did not settle");
    }
    assert_eq!(bench.nodes.epos.state, DriveState::SwitchOnDisabled, "after {ticks} ticks");
    assert_eq!(bench.nodes.epos.setpoint_rpm, 0);
    session.release(bench.k as u64 * 5000, &mut bench.ports, &mut logs);
    for f in std::mem::take(&mut bench.wire.borrow_mut().to_nodes) {
        bench.nodes.receive(&f, &mut Vec::new());
    }
    assert_eq!(bench.nodes.epos.object(0x1016, 1), Some(0), "the drive no longer watches the runtime's heartbeat");
    // A second of silence afterwards: the drive does not fault.
    let mut emcy = Vec::new();
    for k in 0..200 {
        bench.nodes.epos.advance((bench.k + k) as u64 * 5000, &mut emcy);
    }
    assert_ne!(bench.nodes.epos.state, DriveState::Fault);

    // The logs: one candump line per frame, one telemetry row per tick.
    let candump = String::from_utf8(candump.0.borrow().clone()).unwrap();
    let lines: Vec<&str> = candump.lines().collect();
    assert_eq!(lines.len() as u64, session.stats.frames_in + session.stats.frames_out + 1);
    assert!(lines[0].starts_with("(1700000000.000000) sim0 ") && lines.iter().all(|l| l.contains('#')));
    assert!(lines.last().unwrap().ends_with(" 000#8201"), "last: NMT reset communication of node 1: {}", lines.last().unwrap());
    let telemetry = String::from_utf8(telemetry.0.borrow().clone()).unwrap();
    let rows: Vec<&str> = telemetry.lines().collect();
    assert_eq!(rows[0], exo_runtime::host::logs::TELEMETRY_HEADER);
    assert_eq!(rows.len() as u64, session.stats.ticks + 1);
    let columns = rows[0].split(',').count();
    assert!(rows.iter().all(|r| r.split(',').count() == columns));
    assert!(rows.iter().any(|r| r.contains(",running,,running,OperationEnabled,")), "supervisor and drive running at some tick");
}

#[test]
fn a_dry_run_starts_the_drive_but_never_enables_it() {
    let mut bench = Bench::new();
    let g = bench.g.clone();
    let mut session = Session::new(&g, 1, ControllerKind::Markovian, true);
    let mut logs = Logs::none();
    let mut max_setpoint = 0;
    for _ in 0..1000 {
        bench.tick(&mut session, &mut logs);
        max_setpoint = max_setpoint.max(bench.nodes.epos.setpoint_rpm.abs());
        assert_ne!(bench.nodes.epos.state, DriveState::OperationEnabled);
    }
    assert!(bench.nodes.epos.operational, "configured and NMT-started");
    assert_eq!((max_setpoint, session.stats.max_sent_rpm), (0, 0));
    // The drive is held disabled, not faulted (the operator's arm is refused in a dry run).
    assert_eq!(session.links()[0], Link::Disabled, "{:?}", session.links());
}

#[test]
fn the_drive_is_enabled_only_when_the_operator_arms() {
    // 40ed771 enabled the drive at start-up and ran the controller 5 ticks
    // before the drive was enabled.
    let mut bench = Bench::new();
    bench.auto_arm = false;
    let g = bench.g.clone();
    let mut session = Session::new(&g, 1, ControllerKind::Markovian, false);
    let mut logs = Logs::none();
    bench.run(&mut session, &mut logs, 15.0);
    assert_eq!(session.links()[0], Link::Disabled, "configured, never enabled without the operator");
    assert_eq!(session.stats.max_sent_rpm, 0);
    assert!(matches!(session.states()[0], State::Ready | State::Init), "{:?}", session.states());
    assert_ne!(bench.nodes.epos.state, DriveState::OperationEnabled);
    // The operator arms: enabled within a few ticks, and the controller
    // runs only once the drive reports operation enabled.
    let arm = Operator { arm: true, ..Operator::default() };
    while session.states()[0] != State::Ready {
        bench.tick_with(&mut session, &mut logs, Operator::default());
    }
    bench.tick_with(&mut session, &mut logs, arm);
    assert_eq!(session.states()[0], State::Arming);
    let mut ticks = 0;
    while session.states()[0] == State::Arming {
        assert_eq!(session.stats.max_sent_rpm, 0, "no setpoint before the drive is enabled");
        bench.tick_with(&mut session, &mut logs, Operator::default());
        ticks += 1;
        assert!(ticks < 20);
    }
    assert_eq!((session.states()[0], session.links()[0]), (State::Running, Link::Running));
    // The operator's stop: a quick stop, then disable voltage; a stop stays a stop.
    bench.run(&mut session, &mut logs, 2.0);
    bench.tick_with(&mut session, &mut logs, Operator { stop: true, ..Operator::default() });
    bench.run(&mut session, &mut logs, 1.0);
    assert_eq!((session.states()[0], session.links()[0]), (State::SafeStop, Link::Disabled));
    assert_eq!(bench.nodes.epos.state, DriveState::SwitchOnDisabled);
    bench.tick_with(&mut session, &mut logs, arm);
    assert_eq!(session.states()[0], State::SafeStop, "arming does not undo a stop: only a reset does");
    assert_eq!(session.stats.first_fault[0], None, "the operator's stop is not a fault");
}

#[test]
fn a_stop_the_drive_makes_by_itself_is_latched_and_only_the_operator_undoes_it() {
    // The EPOS quick-stops on its own (its quick-stop input) while walking:
    // 40ed771 walked it back to operation enabled within 40 ms and stepped
    // the setpoint 0 → 6352 rpm, the supervisor still running.
    let mut bench = Bench::new();
    let g = bench.g.clone();
    let mut session = Session::new(&g, 1, ControllerKind::Markovian, false);
    let mut logs = Logs::none();
    bench.run_armed(&mut session, &mut logs, 5.0);
    assert_eq!(session.links()[0], Link::Running);
    bench.nodes.epos.quick_stop_by_itself();
    // From here the drive's own quick-stop ramp (0x6085) owns its setpoint:
    // it may only fall, to 0 (a walking setpoint larger than one tick of the
    // ramp leaves a remainder for a tick), never rise again.
    let mut last = bench.nodes.epos.setpoint_rpm.abs();
    for _ in 0..400 {
        bench.tick(&mut session, &mut logs);
        let now = bench.nodes.epos.setpoint_rpm.abs();
        assert!(now <= last, "the setpoint rose from {last} to {now} rpm after the drive's own stop");
        last = now;
        assert_ne!(bench.nodes.epos.state, DriveState::OperationEnabled, "never re-enabled by the runtime");
    }
    assert_eq!(last, 0);
    assert_eq!(session.states()[0], State::Fault);
    let fault = session.stats.first_fault[0].clone().expect("named");
    assert!(fault.contains("left operation enabled by itself"), "{fault}");
    // The operator resets and arms again: the first setpoint is within the
    // slew limit of the measured motor velocity.
    bench.tick_with(&mut session, &mut logs, Operator { reset: true, ..Operator::default() });
    let mut ticks = 0;
    while session.states()[0] != State::Ready {
        bench.tick_with(&mut session, &mut logs, Operator::default());
        ticks += 1;
        assert!(ticks < 400, "ready again after the reset: {:?} {:?}", session.states(), session.links());
    }
    bench.tick_with(&mut session, &mut logs, Operator { arm: true, ..Operator::default() });
    let step_rpm = g.limits.max_motor_slew_rad_s2 * g.ts_s * 60.0 / (2.0 * std::f32::consts::PI);
    // "Measured" is what the runtime measured in that tick (the drive's TPDO2).
    let mut first = None;
    for _ in 0..40 {
        let out = bench.tick_with(&mut session, &mut logs, Operator::default());
        let measured_rpm = out[0].telemetry.measured.motor_velocity * 60.0 / (2.0 * std::f32::consts::PI);
        if first.is_none() && bench.nodes.epos.setpoint_rpm != 0 {
            first = Some((bench.nodes.epos.setpoint_rpm, measured_rpm));
        }
    }
    let (setpoint, measured) = first.expect("running again after reset and arm");
    assert!(
        (setpoint as f32 - measured).abs() <= step_rpm + 2.0,
        "first setpoint {setpoint} rpm, measured {measured} rpm, slew step {step_rpm:.0} rpm"
    );
}

#[test]
fn bus_off_reported_by_the_port_stops_the_leg_in_that_tick() {
    let mut bench = Bench::new();
    let g = bench.g.clone();
    let mut session = Session::new(&g, 1, ControllerKind::Markovian, false);
    let mut logs = Logs::none();
    bench.run_armed(&mut session, &mut logs, 5.0);
    assert_eq!(session.stats.first_fault[0], None);
    bench.wire.borrow_mut().to_runtime.push_back(Received::BusOff);
    let legs = session.tick(bench.k as u64 * 5000, 0, &mut bench.ports, &mut logs, Operator::default());
    assert_eq!(legs[0].command, 0.0, "the safe command in the tick the bus-off arrives");
    assert_eq!(session.stats.first_fault[0].as_deref(), Some("the CAN controller is bus-off"));
}

#[test]
fn the_legs_are_independent_a_bus_off_on_one_leaves_the_other_walking() {
    // Two benches (worlds and buses), one session with both legs.
    let (mut left, mut right) = (Bench::new(), Bench::new());
    let g = left.g.clone();
    let mut session = Session::new(&g, 2, ControllerKind::Markovian, false);
    let mut logs = Logs::none();
    let mut ports = vec![WirePort::new(&left.wire), WirePort::new(&right.wire)];
    let step = |session: &mut Session, logs: &mut Logs, ports: &mut Vec<WirePort>, left: &mut Bench, right: &mut Bench| {
        left.begin();
        right.begin();
        let op = left.operator(session);
        left.walk_once_armed(&op);
        right.walk_once_armed(&op);
        let legs = session.tick(left.k as u64 * 5000, 0, ports, logs, op);
        left.end();
        right.end();
        legs
    };
    while !session.states().iter().all(|s| *s == State::Running) {
        step(&mut session, &mut logs, &mut ports, &mut left, &mut right);
        assert!(left.k < 6000, "not running: {:?}", session.states());
    }
    for _ in 0..1000 {
        step(&mut session, &mut logs, &mut ports, &mut left, &mut right);
    }
    assert_eq!(session.stats.first_fault, vec![None, None], "both legs walk for 5 s");
    right.wire.borrow_mut().to_runtime.push_back(Received::BusOff);
    let mut left_commands = Vec::new();
    for _ in 0..1000 {
        let legs = step(&mut session, &mut logs, &mut ports, &mut left, &mut right);
        assert_eq!(legs[1].command, 0.0, "the right leg stays in the safe state");
        left_commands.push(legs[0].command.abs());
    }
    assert_eq!(session.stats.first_fault[0], None, "the left leg is untouched");
    assert_eq!(session.stats.first_fault[1].as_deref(), Some("the CAN controller is bus-off"));
    assert!(left_commands.iter().any(|&c| c > 1.0), "the left leg's controller keeps commanding");
    assert_eq!(session.links()[0], Link::Running);
}

#[test]
fn a_failing_interface_is_that_legs_bus_off_and_a_full_disk_only_closes_the_log() {
    let mut bench = Bench::new();
    let g = bench.g.clone();
    let full = Buffer(Rc::default(), 100_000);
    let mut logs = Logs::new(Some(Box::new(full.clone())), None, 0).unwrap();
    let mut session = Session::new(&g, 1, ControllerKind::Markovian, false);
    bench.run_armed(&mut session, &mut logs, 5.0);
    assert_eq!(session.stats.first_fault[0], None, "the controller ran on after the log filled up");
    assert_eq!(logs.failures.len(), 1, "{:?}", logs.failures);
    assert!(logs.failures[0].contains("candump") && logs.failures[0].contains("No space left"));
    assert!(full.0.borrow().len() <= 100_000);
    // The interface goes down: the leg's drive is unreachable, the command 0 at once.
    bench.ports[0].1 = 1;
    let legs = session.tick(bench.k as u64 * 5000, 0, &mut bench.ports, &mut logs, Operator::default());
    assert_eq!(legs[0].command, 0.0);
    assert_eq!(session.stats.receive_errors, vec![1]);
    assert_eq!(session.stats.first_drive_fault[0].as_deref(), Some("sim0: Network is down"));
}

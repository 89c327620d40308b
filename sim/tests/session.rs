//! exo-run's session (exo_runtime::host::Session: ports → tick → ports,
//! shutdown, logs) against the simulated nodes and a walking wearer on an
//! in-process bus: everything exo-run does except SocketCAN and the clock.
//! The SocketCAN path itself runs in tests/vcan-vm.sh.

use exo_runtime::bus::canopen::{DriveState, RawFrame};
use exo_runtime::bus::drive::Link;
use exo_runtime::bus::BusGains;
use exo_runtime::core::control::ControllerKind;
use exo_runtime::core::supervisor::{Operator, State};
use exo_runtime::host::logs::Writers;
use exo_runtime::host::record::{self, Receiver, Recorder};
use exo_runtime::host::{FirstFault, Port, Received, Session};
use exo_sim::bus::WorldNodes;
use exo_sim::scene::Scene;
use exo_sim::setup::{Experiment, Setup};
use std::cell::RefCell;
use std::collections::VecDeque;
use std::io::Write;
use std::rc::Rc;
use std::sync::{Arc, Mutex};

/// The system allocator, counting the allocations of a thread while its
/// `COUNTING` flag is on (the session's ticks; the simulated world around
/// them allocates as it likes).
struct CountingAllocator;

thread_local! {
    static COUNTING: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}
static ALLOCATIONS: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);

// SAFETY: every call goes to the system allocator unchanged; the count is a side effect.
unsafe impl std::alloc::GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: std::alloc::Layout) -> *mut u8 {
        if COUNTING.with(|c| c.get()) {
            ALLOCATIONS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        }
        unsafe { std::alloc::System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: std::alloc::Layout) {
        unsafe { std::alloc::System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: std::alloc::Layout, size: usize) -> *mut u8 {
        if COUNTING.with(|c| c.get()) {
            ALLOCATIONS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        }
        unsafe { std::alloc::System.realloc(ptr, layout, size) }
    }
}

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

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
struct Buffer(Arc<Mutex<Vec<u8>>>, usize);

impl Default for Buffer {
    fn default() -> Self {
        Self(Arc::default(), usize::MAX)
    }
}

impl Buffer {
    fn text(&self) -> String {
        String::from_utf8(self.0.lock().unwrap().clone()).unwrap()
    }
}

impl Write for Buffer {
    fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
        let mut v = self.0.lock().unwrap();
        if v.len() + b.len() > self.1 {
            return Err(std::io::Error::new(std::io::ErrorKind::StorageFull, "No space left on device"));
        }
        v.extend_from_slice(b);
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
    /// Count the heap allocations of the session's ticks ([`ALLOCATIONS`]).
    count_allocations: bool,
    /// NMT reset communication commands the session sent.
    nmt_resets: usize,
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
        Self {
            g,
            scene,
            nodes,
            wire,
            ports,
            k: 0,
            tau_i: Vec::new(),
            auto_arm: true,
            armed: false,
            count_allocations: false,
            nmt_resets: 0,
        }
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
    fn tick(&mut self, session: &mut Session, logs: &mut Recorder) {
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

    fn tick_with(
        &mut self,
        session: &mut Session,
        logs: &mut Recorder,
        operator: Operator,
    ) -> heapless::Vec<exo_runtime::core::tick::LegOutputs, 2> {
        self.walk_once_armed(&operator);
        self.begin();
        COUNTING.with(|c| c.set(self.count_allocations));
        let out = session.tick(self.k as u64 * 5000, 0, &mut self.ports, logs, operator);
        COUNTING.with(|c| c.set(false));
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
        // Drained, not taken: the port's buffer keeps its room (the port's
        // pushes are inside the ticks whose allocations are counted).
        let sent: Vec<RawFrame> = self.wire.borrow_mut().to_nodes.drain(..).collect();
        for f in sent {
            self.nmt_resets += usize::from(f.id == 0 && f.bytes().first() == Some(&0x82));
            self.nodes.receive(&f, &mut answers);
        }
        self.wire.borrow_mut().to_runtime.extend(answers.into_iter().map(Received::Frame));
        let setpoint = if self.nodes.epos.powered() { self.nodes.setpoint_rad_s() } else { 0.0 };
        assert!(self.scene.act(setpoint, self.nodes.epos.powered(), 0.0), "the plant diverged");
        self.k += 1;
        self.sense();
    }

    fn run(&mut self, session: &mut Session, logs: &mut Recorder, seconds: f64) {
        for _ in 0..(seconds / 0.005) as usize {
            self.tick(session, logs);
        }
    }

    /// Through the start-up (the estimator settles, the operator arms, the
    /// drive enables) to running, then `seconds` more; the arming time [µs].
    fn run_armed(&mut self, session: &mut Session, logs: &mut Recorder, seconds: f64) -> u64 {
        self.run_armed_draining(session, logs, seconds, || {})
    }

    /// [`Bench::run_armed`], calling `drain` every 100 ticks (the writers' turn).
    fn run_armed_draining(&mut self, session: &mut Session, logs: &mut Recorder, seconds: f64, mut drain: impl FnMut()) -> u64 {
        let mut armed_at = None;
        while !session.states().iter().all(|s| *s == State::Running) {
            self.tick(session, logs);
            if self.armed {
                armed_at.get_or_insert(self.k as u64 * 5000);
            }
            if self.k % 100 == 0 {
                drain();
            }
            assert!(self.k < 6000, "not running after 30 s: {:?} {:?}", session.states(), session.links());
        }
        for _ in 0..(seconds / 0.005) as usize {
            self.tick(session, logs);
            if self.k % 100 == 0 {
                drain();
            }
        }
        armed_at.unwrap_or(0)
    }
}

fn rms(v: &[f64]) -> f64 {
    (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt()
}

/// Logs on: a candump and a telemetry buffer behind the record queues, and
/// the writers that drain them (in the test's thread, between ticks).
fn logged() -> (Recorder, Receiver, Writers, Buffer, Buffer) {
    let (candump, telemetry) = (Buffer::default(), Buffer::default());
    let (rec, rx) = record::channel(record::RECORDS_CAPACITY, record::EVENTS_CAPACITY);
    let writers =
        Writers::new(Some(Box::new(candump.clone())), Some(Box::new(telemetry.clone())), vec!["sim0".into()], 1_700_000_000_000_000)
            .unwrap();
    (rec, rx, writers, candump, telemetry)
}

/// Shut the session down as exo-run does: the stops settle, then the drives are released.
fn shut_down(bench: &mut Bench, session: &mut Session, logs: &mut Recorder) -> usize {
    session.begin_shutdown(bench.k as u64 * 5000);
    let mut ticks = 0;
    while !session.shutdown_done(bench.k as u64 * 5000) {
        bench.tick(session, logs);
        ticks += 1;
        assert!(ticks < 200, "the shutdown did not settle");
    }
    session.begin_release(bench.k as u64 * 5000);
    while !session.released() {
        bench.tick(session, logs);
        ticks += 1;
        assert!(ticks < 300, "the release did not end: {:?}", session.links());
    }
    ticks
}

#[test]
fn the_session_enables_the_drive_walks_with_the_wearer_and_shuts_down_cleanly() {
    let mut bench = Bench::new();
    let g = bench.g.clone();
    let (mut logs, mut rx, mut writers, candump, telemetry) = logged();
    let mut session = Session::new(BusGains::check(&g).unwrap(), 1, ControllerKind::Markovian, false);
    let armed_at = bench.run_armed_draining(&mut session, &mut logs, 20.0, || {
        writers.drain(&mut rx);
    });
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

    // Shutdown: quick stop, then disabled as the statusword confirms, then
    // the drive's heartbeat watch off (0x1016:1 = 0) and NMT stop.
    let ticks = shut_down(&mut bench, &mut session, &mut logs);
    writers.drain(&mut rx);
    assert_eq!(bench.nodes.epos.state, DriveState::SwitchOnDisabled, "after {ticks} ticks");
    assert_eq!(bench.nodes.epos.setpoint_rpm, 0);
    assert!(matches!(session.stats.stop_outcomes[0], Some(exo_runtime::bus::drive::StopOutcome::Confirmed { .. })));
    for f in std::mem::take(&mut bench.wire.borrow_mut().to_nodes) {
        bench.nodes.receive(&f, &mut Vec::new());
    }
    assert_eq!(bench.nodes.epos.object(0x1016, 1), Some(0), "the drive no longer watches the runtime's heartbeat");
    assert!(bench.nodes.epos.stopped, "NMT stopped: no PDO or SDO moves it");
    // A second of silence afterwards: the drive does not fault.
    let mut emcy = Vec::new();
    for k in 0..200 {
        bench.nodes.epos.advance((bench.k + k) as u64 * 5000, &mut emcy);
    }
    assert_ne!(bench.nodes.epos.state, DriveState::Fault);

    // The logs: one candump line per frame, one telemetry row per tick.
    writers.finish();
    assert!(writers.failures.is_empty(), "{:?}", writers.failures);
    assert_eq!((logs.dropped_records, logs.dropped_events), (0, 0));
    let candump = candump.text();
    let lines: Vec<&str> = candump.lines().collect();
    assert_eq!(lines.len() as u64, session.stats.frames_in + session.stats.frames_out);
    assert!(lines[0].starts_with("(1700000000.000000) sim0 ") && lines.iter().all(|l| l.contains('#')));
    assert!(lines.iter().any(|l| l.ends_with(" 601#2316100100000000")), "the watch switched off by SDO (0x1016:1 = 0)");
    assert!(lines.last().unwrap().ends_with(" 000#0201"), "last: NMT stop of node 1: {}", lines.last().unwrap());
    assert!(!lines.iter().any(|l| l.contains(" 000#8201") && l > &lines[10]), "no NMT reset communication at the end");
    let telemetry = telemetry.text();
    let rows: Vec<&str> = telemetry.lines().collect();
    assert_eq!(rows[0], exo_runtime::host::logs::TELEMETRY_HEADER);
    assert_eq!(rows.len() as u64, session.stats.ticks + 1);
    let columns = rows[0].split(',').count();
    assert!(rows.iter().all(|r| r.split(',').count() == columns));
    assert!(rows.iter().any(|r| r.contains(",running,,running,operation_enabled,")), "supervisor and drive running at some tick");
}

#[test]
fn a_dry_run_starts_the_drive_but_never_enables_it() {
    let mut bench = Bench::new();
    let g = bench.g.clone();
    let mut session = Session::new(BusGains::check(&g).unwrap(), 1, ControllerKind::Markovian, true);
    let mut logs = Recorder::none();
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
    let mut session = Session::new(BusGains::check(&g).unwrap(), 1, ControllerKind::Markovian, false);
    let mut logs = Recorder::none();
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
    let mut session = Session::new(BusGains::check(&g).unwrap(), 1, ControllerKind::Markovian, false);
    let mut logs = Recorder::none();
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
    let fault = session.stats.first_fault[0].expect("named").to_string();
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
    let mut session = Session::new(BusGains::check(&g).unwrap(), 1, ControllerKind::Markovian, false);
    let mut logs = Recorder::none();
    bench.run_armed(&mut session, &mut logs, 5.0);
    assert_eq!(session.stats.first_fault[0], None);
    bench.wire.borrow_mut().to_runtime.push_back(Received::BusOff);
    let legs = session.tick(bench.k as u64 * 5000, 0, &mut bench.ports, &mut logs, Operator::default());
    assert_eq!(legs[0].command, 0.0, "the safe command in the tick the bus-off arrives");
    assert_eq!(session.stats.first_fault[0], Some(FirstFault::Drive(exo_runtime::bus::drive::DriveFault::BusOff)));
}

#[test]
fn the_legs_are_independent_a_bus_off_on_one_leaves_the_other_walking() {
    // Two benches (worlds and buses), one session with both legs.
    let (mut left, mut right) = (Bench::new(), Bench::new());
    let g = left.g.clone();
    let mut session = Session::new(BusGains::check(&g).unwrap(), 2, ControllerKind::Markovian, false);
    let mut logs = Recorder::none();
    let mut ports = vec![WirePort::new(&left.wire), WirePort::new(&right.wire)];
    let step = |session: &mut Session, logs: &mut Recorder, ports: &mut Vec<WirePort>, left: &mut Bench, right: &mut Bench| {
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
    assert_eq!(session.stats.first_fault[1].map(|f| f.to_string()).as_deref(), Some("the CAN controller is bus-off"));
    assert!(left_commands.iter().any(|&c| c > 1.0), "the left leg's controller keeps commanding");
    assert_eq!(session.links()[0], Link::Running);
}

#[test]
fn a_failing_interface_is_that_legs_bus_off_and_a_full_disk_only_closes_the_log() {
    let mut bench = Bench::new();
    let g = bench.g.clone();
    let full = Buffer(Arc::default(), 100_000);
    let (mut logs, mut rx) = record::channel(record::RECORDS_CAPACITY, record::EVENTS_CAPACITY);
    let mut writers = Writers::new(Some(Box::new(full.clone())), None, vec!["sim0".into()], 0).unwrap();
    let mut session = Session::new(BusGains::check(&g).unwrap(), 1, ControllerKind::Markovian, false);
    bench.run_armed_draining(&mut session, &mut logs, 5.0, || {
        writers.drain(&mut rx);
    });
    assert_eq!(session.stats.first_fault[0], None, "the controller ran on after the log filled up");
    assert_eq!(writers.failures.len(), 1, "{:?}", writers.failures);
    assert!(writers.failures[0].contains("candump") && writers.failures[0].contains("No space left"));
    assert!(full.0.lock().unwrap().len() <= 100_000);
    // A console that fails (a closed pipe) tells the shell, which quits on it.
    let (mut events, events_rx) = record::channel(16, 16);
    let writers = Writers::new(None, None, vec!["sim0".into()], 0).unwrap().with_console(Box::new(Buffer(Arc::default(), 0)), "exo-run");
    let lost = writers.console_lost();
    let handle = writers.spawn(events_rx);
    assert!(!lost.load(std::sync::atomic::Ordering::Relaxed));
    events.event(record::Event::Overrun { t_us: 0, interval_us: 30_000 });
    drop(events);
    handle.join().unwrap();
    assert!(lost.load(std::sync::atomic::Ordering::Relaxed), "the failed console write was not flagged");
    // An MCAP log on a full disk is refused with the system's reason, before the session.
    if let Ok(dev_full) = std::fs::File::options().write(true).open("/dev/full") {
        let refused = Writers::new(None, None, vec!["sim0".into()], 0).unwrap().with_mcap(dev_full).err();
        assert!(refused.is_some_and(|e| e.to_string().contains("No space left")));
    }
    // The interface goes down: the leg's drive is unreachable, the command 0 at once.
    bench.ports[0].1 = 1;
    let legs = session.tick(bench.k as u64 * 5000, 0, &mut bench.ports, &mut logs, Operator::default());
    assert_eq!(legs[0].command, 0.0);
    assert_eq!(session.stats.receive_errors, vec![1]);
    assert_eq!(session.stats.first_drive_fault[0], Some(FirstFault::Port(std::io::ErrorKind::NetworkDown)));
}

/// Walk 5 s, then run `attack` at the next swing peak (knee rate above 2
/// rad/s) and 3 s more: (ticks the drive stayed powered after it, worst and
/// RMS true interaction torque over those 3 s [Nm]).
fn swing_attack(bench: &mut Bench, session: &mut Session, logs: &mut Recorder, attack: impl FnOnce(&mut Bench)) -> (usize, f64, f64) {
    bench.run_armed(session, logs, 5.0);
    while bench.scene.s.dphi_h.abs() < 2.0 {
        bench.tick(session, logs);
    }
    attack(bench);
    let (mut powered, mut tau) = (0, Vec::new());
    for _ in 0..600 {
        bench.tick(session, logs);
        powered += bench.nodes.epos.powered() as usize;
        tau.push(bench.scene.p.interaction_torque(&bench.scene.s));
    }
    let worst = tau.iter().fold(0.0f64, |m, t| m.max(t.abs()));
    (powered, worst, rms(&tau))
}

#[test]
fn another_masters_nmt_pre_operational_at_a_swing_peak_stops_the_drive_within_ticks() {
    // One NMT "enter pre-operational" to all nodes from a second master: the
    // runtime stopped its leg but only by RPDO, which the drive ignores there;
    // it stayed powered the whole 3 s (τ_i worst 55.2 Nm, RMS 41.6 Nm).
    let mut bench = Bench::new();
    let g = bench.g.clone();
    let mut session = Session::new(BusGains::check(&g).unwrap(), 1, ControllerKind::Markovian, false);
    let mut logs = Recorder::none();
    let preop = exo_runtime::bus::canopen::nmt(exo_runtime::bus::canopen::NmtCommand::EnterPreOperational, 0);
    let (powered, worst, r) = swing_attack(&mut bench, &mut session, &mut logs, |b| {
        b.nodes.epos.receive(&preop, &mut Vec::new());
        b.wire.borrow_mut().to_runtime.push_back(Received::Frame(preop));
    });
    eprintln!("NMT pre-operational at a swing peak: drive powered {powered} ticks after, tau_i worst {worst:.1} Nm, RMS {r:.1} Nm");
    assert!(powered <= 8, "the drive stayed powered {powered} ticks");
    assert!(!bench.nodes.epos.operational && !bench.nodes.epos.powered());
    assert_eq!(session.states()[0], State::Fault);
    assert!(matches!(session.stats.first_fault[0], Some(FirstFault::Drive(exo_runtime::bus::drive::DriveFault::ForeignFrame(0)))));
    assert!(matches!(session.stats.stop_outcomes[0], Some(exo_runtime::bus::drive::StopOutcome::Confirmed { .. })));
    // And quit while the drive is still pre-operational: released, the stop
    // having been confirmed by SDO; so the watch is switched off.
    shut_down(&mut bench, &mut session, &mut logs);
    for f in std::mem::take(&mut bench.wire.borrow_mut().to_nodes) {
        bench.nodes.receive(&f, &mut Vec::new());
    }
    assert!(!bench.nodes.epos.powered() && bench.nodes.epos.stopped);
}

#[test]
fn a_quit_while_the_drive_ignores_its_stop_leaves_its_heartbeat_watch_armed() {
    // The last frame used to be NMT reset communication, which switched the
    // drive's heartbeat watch off whatever the drive was doing: a drive that
    // had not stopped ran on, watched by nothing (230 rpm 2 s after exit).
    let mut bench = Bench::new();
    let g = bench.g.clone();
    let mut session = Session::new(BusGains::check(&g).unwrap(), 1, ControllerKind::Markovian, false);
    let mut logs = Recorder::none();
    bench.run_armed(&mut session, &mut logs, 3.0);
    bench.nodes.epos.ignore_controlword = true;
    bench.nodes.epos.has_abort_connection = false;
    shut_down(&mut bench, &mut session, &mut logs);
    assert_eq!(session.stats.stop_outcomes[0], Some(exo_runtime::bus::drive::StopOutcome::Unconfirmed));
    assert_ne!(bench.nodes.epos.object(0x1016, 1), Some(0), "the watch stays armed");
    // The runtime withheld its heartbeat once the stop went unconfirmed: the
    // drive's own watch (100 ms) has stopped it by the time exo-run exits.
    assert_eq!((bench.nodes.epos.state, bench.nodes.epos.powered()), (DriveState::Fault, false));
}

#[test]
fn a_minute_of_walking_with_every_log_on_allocates_nothing_in_the_loop() {
    // The loop allocated about 12 times a tick without logs and 44 with them.
    let mut bench = Bench::new();
    let g = bench.g.clone();
    let candump = Buffer::default();
    let telemetry = Buffer::default();
    let mcap = std::fs::File::create(std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("allocations.mcap")).unwrap();
    let writers = Writers::new(Some(Box::new(candump.clone())), Some(Box::new(telemetry)), vec!["sim0".into()], 0)
        .unwrap()
        .with_mcap(mcap)
        .unwrap()
        .with_console(Box::new(Buffer::default()), "test");
    let (mut logs, rx) = record::channel(record::RECORDS_CAPACITY, record::EVENTS_CAPACITY);
    let writers = writers.spawn(rx);
    let mut session = Session::new(BusGains::check(&g).unwrap(), 1, ControllerKind::Markovian, false);
    // Start-up: the first ticks may set things up.
    for _ in 0..10 {
        bench.tick(&mut session, &mut logs);
    }
    bench.count_allocations = true;
    let before = ALLOCATIONS.load(std::sync::atomic::Ordering::Relaxed);
    // Far faster than real time: a pause now and then lets the writers keep up.
    bench.run_armed_draining(&mut session, &mut logs, 60.0, || std::thread::sleep(std::time::Duration::from_millis(2)));
    shut_down(&mut bench, &mut session, &mut logs);
    let allocations = ALLOCATIONS.load(std::sync::atomic::Ordering::Relaxed) - before;
    bench.count_allocations = false;
    let ticks = bench.k;
    // Under emulation (qemu-user) the writers fall behind and the queue
    // drops records: ticks and frames; the frames are counted apart.
    let logs_dropped = logs.dropped_frames;
    drop(logs);
    let writers = writers.join().unwrap();
    assert!(writers.failures.is_empty(), "{:?}", writers.failures);
    let lines = candump.text().lines().count() as u64;
    assert_eq!(lines + logs_dropped, session.stats.frames_in + session.stats.frames_out, "every frame written or counted as dropped");
    assert!(lines > 0);
    assert_eq!(session.stats.first_fault[0], None);
    assert_eq!(allocations, 0, "{allocations} allocations in {ticks} ticks");
}

/// Ticks with no command until `done` (at most `limit` ticks); the ticks taken.
fn tick_until(bench: &mut Bench, session: &mut Session, logs: &mut Recorder, limit: usize, done: impl Fn(&Session) -> bool) -> usize {
    let mut ticks = 0;
    while !done(session) {
        bench.tick_with(session, logs, Operator::default());
        ticks += 1;
        assert!(ticks < limit, "not there after {ticks} ticks: {:?} {:?}", session.states(), session.links());
    }
    ticks
}

#[test]
fn after_a_bus_off_the_reset_starts_the_drive_again_from_its_nmt_reset_and_only_arming_enables_it() {
    let mut bench = Bench::new();
    let g = bench.g.clone();
    let mut session = Session::new(BusGains::check(&g).unwrap(), 1, ControllerKind::Markovian, false);
    let mut logs = Recorder::none();
    bench.run_armed(&mut session, &mut logs, 3.0);
    bench.wire.borrow_mut().to_runtime.push_back(Received::BusOff);
    bench.tick_with(&mut session, &mut logs, Operator::default());
    assert_eq!(session.states()[0], State::Fault);
    bench.run(&mut session, &mut logs, 1.0);
    // The drive's configuration is unknown after a bus-off (it may have
    // restarted meanwhile): the reset configures it again from the NMT reset.
    let nmt_resets_before = bench.nmt_resets;
    bench.tick_with(&mut session, &mut logs, Operator { reset: true, ..Operator::default() });
    tick_until(&mut bench, &mut session, &mut logs, 2000, |s| s.states()[0] == State::Ready);
    assert_eq!(bench.nmt_resets, nmt_resets_before + 1, "one NMT reset communication after the reset");
    assert_eq!(session.links()[0], Link::Disabled);
    assert!(!bench.nodes.epos.powered(), "configured again, not enabled");
    bench.run(&mut session, &mut logs, 1.0);
    assert!(!bench.nodes.epos.powered(), "a reset never arms");
    bench.tick_with(&mut session, &mut logs, Operator { arm: true, ..Operator::default() });
    tick_until(&mut bench, &mut session, &mut logs, 40, |s| s.states()[0] == State::Running);
    assert!(bench.nodes.epos.powered());
}

#[test]
fn a_reset_while_the_fault_persists_never_reaches_arming() {
    // The drive's heartbeat stops (a cut cable, a node that hung) and stays
    // stopped: the reset cannot clear the fault, the operator's arm is refused.
    let mut bench = Bench::new();
    let g = bench.g.clone();
    let mut session = Session::new(BusGains::check(&g).unwrap(), 1, ControllerKind::Markovian, false);
    let mut logs = Recorder::none();
    bench.run_armed(&mut session, &mut logs, 3.0);
    bench.nodes.epos.mute = true;
    tick_until(&mut bench, &mut session, &mut logs, 100, |s| s.states()[0] == State::Fault);
    // The stop the fault began: the drive's quick-stop ramp, then disabled.
    let mut ramp = 0;
    while bench.nodes.epos.powered() {
        bench.tick_with(&mut session, &mut logs, Operator::default());
        ramp += 1;
        assert!(ramp < 200, "the drive still powered {ramp} ticks after the fault");
    }
    for k in 0..600 {
        let op = match k % 100 {
            0 => Operator { reset: true, ..Operator::default() },
            50 => Operator { arm: true, ..Operator::default() },
            _ => Operator::default(),
        };
        let out = bench.tick_with(&mut session, &mut logs, op);
        assert_eq!(out[0].command, 0.0);
        assert!(!matches!(session.states()[0], State::Arming | State::Running | State::Ready), "{:?}", session.states());
        assert!(!bench.nodes.epos.powered() && bench.nodes.epos.setpoint_rpm == 0);
    }
}

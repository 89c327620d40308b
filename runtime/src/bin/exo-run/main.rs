//! exo-run: the runtime on a Linux controller over SocketCAN.
//!
//! Loads a gain artifact, opens one CAN interface per leg, configures the
//! EPOS drives (NMT, SDO) and runs the 5 ms tick on absolute deadlines until
//! SIGINT, SIGTERM, SIGHUP, `quit` or `--seconds`; then quick stop and
//! disable, confirmed by each drive's statusword, and NMT stop (the drive's
//! heartbeat watch switched off only where the stop was confirmed), exit.
//! The drives are enabled only when the operator arms (`arm` on standard
//! input); `stop` stops, `reset` clears a latched stop; the end of standard
//! input stops the legs. The logs, the stream and the console are written
//! by a thread of their own: the loop never waits for them. Prints the
//! loop-jitter histogram and a `result` line a script can check.

use clap::{Parser, ValueEnum};
use exo_runtime::bus::drive::StopOutcome;
use exo_runtime::core::control::ControllerKind;
use exo_runtime::core::supervisor::{Operator, State};
use exo_runtime::host::jitter::Jitter;
use exo_runtime::host::linux::{epoch_us, monotonic_ns, realtime, sleep_until_ns, wait_until_output_closed, SocketPort};
use exo_runtime::host::logs::{Sink, Writers, TELEMETRY_HEADER};
use exo_runtime::host::operator::{read_commands, Input, MAX_LINE};
use exo_runtime::host::record::{self, ChannelLoss, Command, Event, Origin};
use exo_runtime::host::stream::UdpStream;
use exo_runtime::host::{FirstFault, Session};
use std::io::{BufWriter, Write};
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

#[derive(Debug, Clone, Copy, ValueEnum)]
enum Controller {
    /// The artifact's cascade: eq. (18) outer loop, robust Markovian inner loop.
    Markovian,
    /// The PID transparency baseline on τ_i ([baseline.pid] of the subject file).
    Pid,
}

/// Run the transparency controller on the exoskeleton over SocketCAN.
///
/// Every 5 ms (the artifact's T_s): read the CAN frames (EPOS TPDOs, F/T,
/// IMUs, link encoder), run estimator → gait phase → cascade → supervisor,
/// send SYNC + RPDO. The drive is configured by SDO at start and stays
/// disabled until the operator arms.
///
/// Operator commands, one per line on standard input (or a letter):
///   arm    (a)  enable the drives and run the controller (every leg must be ready)
///   stop   (s)  quick stop and disable the drives; latched until reset
///   reset  (r)  clear a latched stop or drive fault (once every check passes)
///   quit   (q)  stop, disable, release the drives and exit
/// SIGINT, SIGTERM and SIGHUP are `quit`. The end of standard input (a
/// closed terminal or pipe) stops the legs: nobody could stop them from
/// there; quit with a signal then. A console that fails (standard output
/// closed) is `quit`. Start-up never arms; a dry run never arms.
///
/// The artifact must be signed by a key given with --trusted-key
/// (`exo-synth build --sign KEY`); --development-allow-unsigned lifts that
/// on a bench.
///
/// Bring the interface up first, e.g.
/// `ip link set can0 up type can bitrate 1000000` (the artifact's can.bitrate).
///
/// Exit status: 0 clean run, 1 a drive fault or supervisor stop (not the
/// operator's) happened, the operator's input ended, the console failed,
/// or a log is incomplete,
/// 2 the artifact, a log file or an interface could not be used (before
/// any drive traffic).
#[derive(Debug, Parser)]
#[command(name = "exo-run", version, verbatim_doc_comment)]
struct Args {
    /// Gain artifact made by `exo-synth build` (e.g. gains/paper.gains).
    artifact: PathBuf,
    /// CAN interface of a leg: once for one leg, twice for both (left, then right).
    #[arg(long = "iface", default_value = "can0", num_args = 1, action = clap::ArgAction::Append)]
    ifaces: Vec<String>,
    /// Stop after this many seconds (default: run until SIGINT/SIGTERM).
    #[arg(long)]
    seconds: Option<f64>,
    /// Write one CSV row per leg and tick here (columns: see --help-telemetry).
    /// Refused if the file exists (see --overwrite).
    #[arg(long)]
    telemetry: Option<PathBuf>,
    /// Write every frame sent and received here in candump -L format.
    /// Refused if the file exists (see --overwrite).
    #[arg(long)]
    candump: Option<PathBuf>,
    /// Write the telemetry and every frame as MCAP here (Foxglove, PlotJuggler
    /// open it: JSON messages with JSON Schemas, channels /telemetry and /can).
    /// Refused if the file exists (see --overwrite).
    #[arg(long)]
    mcap: Option<PathBuf>,
    /// Stream the telemetry live as JSON datagrams to HOST:PORT (PlotJuggler's
    /// UDP server), at most --stream-rate-hz per leg; never delays the loop.
    #[arg(long, value_name = "HOST:PORT")]
    stream: Option<std::net::SocketAddr>,
    /// Rate of the live stream [Hz], up to 200.
    #[arg(long, default_value_t = 50.0)]
    stream_rate_hz: f64,
    /// Replace existing --telemetry, --candump and --mcap files.
    #[arg(long)]
    overwrite: bool,
    /// Configure and start the drives, run everything, but never arm (zero setpoint, drives disabled).
    #[arg(long)]
    dry_run: bool,
    /// Which controller runs.
    #[arg(long, value_enum, default_value = "markovian")]
    controller: Controller,
    /// SCHED_FIFO priority of the loop (1–99).
    #[arg(long, default_value_t = 80, value_parser = clap::value_parser!(i32).range(1..=99))]
    priority: i32,
    /// Do not ask for SCHED_FIFO and locked memory.
    #[arg(long)]
    no_realtime: bool,
    /// Public-key file of a key whose signed artifacts this controller runs
    /// (`exo-synth keygen` writes it as KEY.pub); give it once per key.
    #[arg(long = "trusted-key", value_name = "FILE", action = clap::ArgAction::Append)]
    trusted_keys: Vec<PathBuf>,
    /// DEVELOPMENT ONLY, never with a person in the exoskeleton: run an
    /// artifact that is unsigned or signed by a key not given with
    /// --trusted-key. Its checksum, rules and load-time proof still apply.
    #[arg(long)]
    development_allow_unsigned: bool,
    /// Print the telemetry CSV columns and exit.
    #[arg(long, exclusive = true)]
    help_telemetry: bool,
}

/// A line on standard output that never panics: a closed pipe or a full
/// disk loses the line, never the session (println! would panic).
macro_rules! say {
    ($($arg:tt)*) => {{
        let mut out = std::io::stdout().lock();
        let _ = writeln!(out, $($arg)*);
        let _ = out.flush();
    }};
}

fn main() -> ExitCode {
    let args = Args::parse();
    if args.help_telemetry {
        say!("{TELEMETRY_HEADER}");
        return ExitCode::SUCCESS;
    }
    match run(&args) {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => ExitCode::from(1),
        Err(e) => {
            let _ = writeln!(std::io::stderr(), "exo-run: {e}");
            ExitCode::from(2)
        }
    }
}

/// Longest the drives' release takes before exo-run exits anyway [µs] (a
/// statusword read and the watch switched off by SDO, then NMT stop).
const RELEASE_TIMEOUT_US: u64 = 500_000;

/// Open a log file: never over an existing one unless `overwrite`.
fn open_file(p: &std::path::Path, what: &str, overwrite: bool) -> Result<std::fs::File, String> {
    let mut options = std::fs::OpenOptions::new();
    options.write(true);
    if overwrite {
        options.create(true).truncate(true);
    } else {
        options.create_new(true);
    }
    options.open(p).map_err(|e| match e.kind() {
        std::io::ErrorKind::AlreadyExists => format!("the {what} {} exists: give another file, or --overwrite to replace it", p.display()),
        _ => format!("cannot write the {what} {}: {e}", p.display()),
    })
}

fn open_log(path: &Option<PathBuf>, what: &str, overwrite: bool) -> Result<Option<Sink>, String> {
    path.as_ref().map(|p| open_file(p, what, overwrite).map(|f| Box::new(BufWriter::new(f)) as Sink)).transpose()
}

/// What the reader thread hands the loop.
enum FromOperator {
    Command(Command),
    Lost(ChannelLoss),
}

/// Read the operator's commands from standard input on a thread of its own
/// (the loop never blocks on it). Bad bytes and unknown or over-long lines
/// are reported and skipped; the end of input or a read error is the
/// channel's loss, which stops the legs.
/// A thread that raises `lost` once standard output has nobody reading it
/// (found without writing: a quiet console is watched too).
fn watch_console(lost: Arc<AtomicBool>) {
    std::thread::spawn(move || {
        if wait_until_output_closed().is_ok() {
            lost.store(true, Ordering::Relaxed);
        }
    });
}

fn operator_commands() -> std::sync::mpsc::Receiver<FromOperator> {
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        read_commands(std::io::stdin().lock(), |input| {
            let complain = |text: &str| {
                let _ = writeln!(std::io::stderr(), "exo-run: {text}: commands are arm, stop, reset, quit (or a, s, r, q), one per line");
            };
            match input {
                Input::Command(c) => tx.send(FromOperator::Command(c)).is_ok(),
                Input::Lost(why) => {
                    let _ = tx.send(FromOperator::Lost(why));
                    false
                }
                Input::Unknown(line) => {
                    complain(&format!("`{line}`"));
                    true
                }
                Input::NotText => {
                    complain("a line that is not text was ignored");
                    true
                }
                Input::TooLong => {
                    complain(&format!("a line longer than {MAX_LINE} bytes was ignored"));
                    true
                }
            }
        });
    });
    rx
}

/// The signals that end a session with a quick stop: SIGINT, SIGTERM, SIGHUP.
struct Signals {
    flags: [(i32, Arc<AtomicBool>); 3],
}

impl Signals {
    fn install() -> Result<Self, String> {
        use signal_hook::consts::{SIGHUP, SIGINT, SIGTERM};
        let flags = [SIGINT, SIGTERM, SIGHUP].map(|s| (s, Arc::new(AtomicBool::new(false))));
        for (signal, flag) in &flags {
            signal_hook::flag::register(*signal, Arc::clone(flag)).map_err(|e| format!("cannot install the signal handler: {e}"))?;
        }
        Ok(Self { flags })
    }

    /// The first signal received, if any.
    fn received(&self) -> Option<i32> {
        self.flags.iter().find(|(_, f)| f.load(Ordering::Relaxed)).map(|(s, _)| *s)
    }
}

/// The session; true when it ended without a fault.
fn run(args: &Args) -> Result<bool, String> {
    if args.ifaces.len() > 2 {
        return Err(format!("--iface given {} times: one per leg, at most two", args.ifaces.len()));
    }
    if args.ifaces.len() == 2 && args.ifaces[0] == args.ifaces[1] {
        return Err(format!("--iface {} given twice: each leg has its own interface", args.ifaces[0]));
    }
    if let Some(s) = args.seconds {
        if !(s > 0.0 && s.is_finite()) {
            return Err(format!("--seconds must be a positive number of seconds, not {s}"));
        }
    }
    let bytes = std::fs::read(&args.artifact).map_err(|e| format!("cannot read the artifact {}: {e}", args.artifact.display()))?;
    let trusted = args
        .trusted_keys
        .iter()
        .map(|p| {
            let text = std::fs::read_to_string(p).map_err(|e| format!("cannot read the trusted key {}: {e}", p.display()))?;
            exo_runtime::host::keys::parse_public_key(&text).map_err(|e| format!("{}: {e}", p.display()))
        })
        .collect::<Result<Vec<_>, _>>()?;
    let shown = args.artifact.display();
    let decoded = exo_runtime::core::load::decode_parts(&bytes).map_err(|e| format!("{shown}: {e}"))?;
    match decoded.origin.require_trusted(&trusted) {
        Ok(()) => say!("exo-run: {shown}: signed by a trusted key; load-time proof passed"),
        Err(e) if args.development_allow_unsigned => {
            say!("exo-run: WARNING: {shown}: {e}; running it only because of --development-allow-unsigned (never with a person in the exoskeleton)")
        }
        Err(e) => {
            return Err(format!(
                "{shown}: {e}. Sign it (`exo-synth build FILE --sign KEY`) and give the key's .pub file with --trusted-key; on a bench without a wearer, --development-allow-unsigned"
            ))
        }
    }
    let gains = decoded.gains;
    let bus = exo_runtime::bus::BusGains::check(&gains).map_err(|v| format!("{shown}: its bus configuration is refused: {v}"))?;
    if gains.actuator.simulation_only {
        return Err(format!(
            "{shown}: the artifact is marked for simulation only (actuator.simulation_only: its limits or its gait exceed {} on {}); build one from a subject file the feasibility check accepts",
            gains.actuator.drive, gains.actuator.motor
        ));
    }
    let period_ns = (gains.ts_s as f64 * 1e9).round() as u64;
    // Every file and socket is opened before any drive traffic: one that
    // cannot be used ends the run here (exit 2), with the drives untouched.
    let mut writers = Writers::new(
        open_log(&args.candump, "candump log", args.overwrite)?,
        open_log(&args.telemetry, "telemetry", args.overwrite)?,
        args.ifaces.clone(),
        epoch_us(),
    )
    .map_err(|e| format!("cannot start the telemetry log: {e}"))?;
    if let Some(p) = &args.mcap {
        writers = writers
            .with_mcap(open_file(p, "MCAP log", args.overwrite)?)
            .map_err(|e| format!("cannot start the MCAP log {}: {e}", p.display()))?;
    }
    if let Some(to) = args.stream {
        writers = writers.with_stream(UdpStream::new(to, args.stream_rate_hz).map_err(|e| format!("--stream {to}: {e}"))?);
    }
    let mut ports = args.ifaces.iter().map(|i| SocketPort::open(i)).collect::<Result<Vec<_>, _>>().map_err(|e| e.to_string())?;
    let kind = match args.controller {
        Controller::Markovian => ControllerKind::Markovian,
        Controller::Pid => ControllerKind::Pid,
    };
    say!(
        "exo-run: {} ({} modes, T_s {} ms), drive node {} in {}, legs on {}{}",
        gains.subject,
        gains.modes.len(),
        gains.ts_s * 1e3,
        gains.can.epos_node_id,
        gains.can.drive_mode,
        args.ifaces.join(", "),
        if args.dry_run { " — dry run: the drives are never enabled" } else { "" }
    );
    let signals = Signals::install()?;
    let (mut rec, rx) = record::channel(record::RECORDS_CAPACITY, record::EVENTS_CAPACITY);
    let writers = writers.with_console(Box::new(std::io::stdout()), "exo-run");
    let console_lost = writers.console_lost();
    watch_console(Arc::clone(&console_lost));
    // The helper threads (logs, console, the operator's commands) start
    // before the real-time set-up: a thread inherits its creator's
    // SCHED_FIFO, and only the loop should have it.
    let writers = writers.spawn(rx);
    let commands = operator_commands();
    if args.no_realtime {
        say!("exo-run: real-time set-up skipped (--no-realtime)");
    } else {
        let rt = realtime(args.priority);
        match &rt.memory_locked {
            Ok(()) => say!("exo-run: memory locked (mlockall)"),
            Err(e) => say!("exo-run: memory NOT locked ({e}); page faults may add latency"),
        }
        match &rt.fifo_priority {
            Ok(p) => say!("exo-run: SCHED_FIFO priority {p}"),
            Err(e) => say!("exo-run: SCHED_FIFO NOT set ({e}; needs CAP_SYS_NICE or root); running at normal priority"),
        }
    }
    let mut session = Session::new(bus, ports.len(), kind, args.dry_run);
    let mut jitter = Jitter::default();
    let start_ns = monotonic_ns();
    let end_us = args.seconds.map(|s| (s * 1e6) as u64);
    let mut k: u64 = 0;
    let mut quit = None;
    let mut channel_lost = false;
    let mut release_since: Option<u64> = None;
    say!("exo-run: the drives stay disabled until you arm: type `arm` (then `stop`, `reset`, `quit`)");
    loop {
        let deadline = start_ns + k * period_ns;
        sleep_until_ns(deadline);
        let woke = monotonic_ns();
        let late_us = woke.saturating_sub(deadline) / 1000;
        let now_us = (woke - start_ns) / 1000;
        let mut operator = Operator { lost: channel_lost, ..Operator::default() };
        while let Ok(input) = commands.try_recv() {
            match input {
                FromOperator::Command(c) => {
                    rec.event(Event::Operator { t_us: now_us, command: c, origin: Origin::Terminal });
                    match c {
                        Command::Arm => operator.arm = true,
                        Command::Stop => operator.stop = true,
                        Command::Reset => operator.reset = true,
                        Command::Quit => quit = quit.or(Some(Origin::Terminal)),
                    }
                }
                FromOperator::Lost(why) => {
                    channel_lost = true;
                    operator.lost = true;
                    rec.event(Event::ChannelLost { t_us: now_us, why });
                }
            }
        }
        if let (None, Some(signal)) = (quit, signals.received()) {
            quit = Some(Origin::Signal(signal));
            rec.event(Event::Operator { t_us: now_us, command: Command::Quit, origin: Origin::Signal(signal) });
        }
        // Nobody sees the legs any more (a closed pipe or terminal): a quit.
        if quit.is_none() && console_lost.load(Ordering::Relaxed) {
            quit = Some(Origin::ConsoleLost);
            rec.event(Event::Operator { t_us: now_us, command: Command::Quit, origin: Origin::ConsoleLost });
            let _ = writeln!(std::io::stderr(), "exo-run: the console (standard output) failed: quick stop, disable, exit");
        }
        if operator.arm {
            if let Some((i, s)) = session.states().iter().enumerate().find(|(_, s)| **s != State::Ready) {
                rec.event(Event::ArmRefused { t_us: now_us, leg: i as u8, state: *s });
                operator.arm = false;
            }
        }
        session.tick(now_us, late_us, &mut ports, &mut rec, operator);
        if !session.stopping() {
            if quit.is_some() || end_us.is_some_and(|e| now_us >= e) {
                session.begin_shutdown(now_us);
            }
        } else if release_since.is_none() && session.shutdown_done(now_us) {
            release_since = Some(now_us);
            session.begin_release(now_us);
        } else if session.released() || release_since.is_some_and(|t| now_us.saturating_sub(t) > RELEASE_TIMEOUT_US) {
            break;
        }
        let work_us = (monotonic_ns() - woke) / 1000;
        jitter.record(late_us, work_us, period_ns / 1000);
        // Keep the absolute schedule; after an overrun skip the deadlines already past.
        k = ((monotonic_ns() - start_ns) / period_ns + 1).max(k + 1);
    }
    let (dropped_records, dropped_events) = (rec.dropped_records, rec.dropped_events);
    drop(rec);
    let writers = writers.join().map_err(|_| "the log writer stopped unexpectedly".to_string())?;
    let logs_lost = !writers.failures.is_empty() || dropped_records > 0 || dropped_events > 0;
    say!("{jitter}");
    let s = &session.stats;
    let ticks = s.ticks.max(1) as f64;
    let bits_per_tick = s.bits as f64 / ticks;
    let load = bits_per_tick / (gains.ts_s as f64 * gains.can.bitrate as f64) * 100.0;
    let enabled: Vec<String> = s.enabled_at_us.iter().map(|e| e.map_or("no".into(), |t| format!("{:.3}s", t as f64 * 1e-6))).collect();
    let described = |v: &[Option<FirstFault>]| {
        v.iter().map(|f| f.map_or_else(|| "none".into(), |f| f.to_string())).collect::<Vec<_>>().join(" | ").replace(' ', "_")
    };
    let stops = s
        .stop_outcomes
        .iter()
        .map(|o| match o {
            None => "none",
            Some(StopOutcome::Confirmed { .. }) => "confirmed",
            Some(StopOutcome::Unconfirmed) => "unconfirmed",
        })
        .collect::<Vec<_>>()
        .join(",");
    let watch = session.drives().map(|d| if d.watch_disarmed() { "off" } else { "armed" }).collect::<Vec<_>>().join(",");
    say!(
        "exo-run: result legs={} ticks={} enabled={} frames_per_tick={:.1} bits_per_tick={:.0} bus_load_pct={:.1} max_rpm={} limit_rpm={} over_limit={} send_errors={} receive_errors={} late_p99_le_us={} late_max_us={} overruns={} stops={stops} drive_watch={watch} dropped_records={dropped_records} faults={} drive_faults={}",
        ports.len(),
        s.ticks,
        enabled.join(","),
        (s.frames_in + s.frames_out) as f64 / ticks,
        bits_per_tick,
        load,
        s.max_sent_rpm,
        s.limit_rpm,
        s.over_limit,
        s.send_errors,
        s.receive_errors.iter().sum::<u64>(),
        match jitter.quantile_bound_us(0.99) {
            u64::MAX => format!("over_{}", exo_runtime::host::jitter::EDGES_US[exo_runtime::host::jitter::EDGES_US.len() - 2]),
            b => b.to_string(),
        },
        jitter.max_late_us,
        jitter.overruns,
        described(&s.first_fault),
        described(&s.first_drive_fault),
    );
    if let Some((sent, dropped)) = writers.stream_counts() {
        say!("exo-run: stream sent={sent} dropped={dropped}");
    }
    if logs_lost {
        say!(
            "exo-run: a log is incomplete ({} failures, {dropped_records} records and {dropped_events} events the writers could not keep up with): exit status 1",
            writers.failures.len()
        );
    }
    Ok(s.first_fault.iter().all(Option::is_none) && !logs_lost && !channel_lost && quit != Some(Origin::ConsoleLost))
}

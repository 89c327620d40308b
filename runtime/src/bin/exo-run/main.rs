//! exo-run: the runtime on a Linux controller over SocketCAN.
//!
//! Loads a gain artifact, opens one CAN interface per leg, configures the
//! EPOS drives (NMT, SDO) and runs the 5 ms tick on absolute deadlines until
//! SIGINT/SIGTERM, `quit` or `--seconds`; then quick stop, disable, NMT reset
//! communication, exit. The drives are enabled only when the operator arms
//! (`arm` on standard input); `stop` stops, `reset` clears a latched stop.
//! Prints the loop-jitter histogram and a `result` line a script can check.

use clap::{Parser, ValueEnum};
use exo_runtime::core::control::ControllerKind;
use exo_runtime::core::supervisor::{Operator, State};
use exo_runtime::host::jitter::Jitter;
use exo_runtime::host::linux::{epoch_us, monotonic_ns, realtime, sleep_until_ns, SocketPort};
use exo_runtime::host::logs::{state_name, telemetry_message, Logs, TELEMETRY_HEADER};
use exo_runtime::host::stream::UdpStream;
use exo_runtime::host::Session;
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
/// SIGINT or SIGTERM is `quit`. Start-up never arms; a dry run never arms.
///
/// The artifact must be signed by a key given with --trusted-key
/// (`exo-synth build --sign KEY`); --development-allow-unsigned lifts that
/// on a bench.
///
/// Bring the interface up first, e.g.
/// `ip link set can0 up type can bitrate 1000000` (the artifact's can.bitrate).
///
/// Exit status: 0 clean run, 1 a drive fault or supervisor stop (not the
/// operator's) happened, or a log was lost, 2 the artifact or an interface
/// could not be used.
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

fn main() -> ExitCode {
    let args = Args::parse();
    if args.help_telemetry {
        println!("{TELEMETRY_HEADER}");
        return ExitCode::SUCCESS;
    }
    match run(&args) {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => ExitCode::from(1),
        Err(e) => {
            eprintln!("exo-run: {e}");
            ExitCode::from(2)
        }
    }
}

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

fn open_log(path: &Option<PathBuf>, what: &str, overwrite: bool) -> Result<Option<Box<dyn Write>>, String> {
    path.as_ref().map(|p| open_file(p, what, overwrite).map(|f| Box::new(BufWriter::new(f)) as Box<dyn Write>)).transpose()
}

/// An operator's command from standard input.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Command {
    Arm,
    Stop,
    Reset,
    Quit,
}

impl Command {
    fn parse(line: &str) -> Option<Self> {
        match line.trim() {
            "arm" | "a" => Some(Command::Arm),
            "stop" | "s" => Some(Command::Stop),
            "reset" | "r" => Some(Command::Reset),
            "quit" | "q" => Some(Command::Quit),
            _ => None,
        }
    }
}

/// Read the operator's commands from standard input on a thread of its own
/// (the loop never blocks on it); an unknown line gets the list.
fn operator_commands() -> std::sync::mpsc::Receiver<Command> {
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in std::io::stdin().lines() {
            let Ok(line) = line else { break };
            match Command::parse(&line) {
                Some(c) => {
                    if tx.send(c).is_err() {
                        break;
                    }
                }
                None if line.trim().is_empty() => {}
                None => eprintln!("exo-run: `{}`: commands are arm, stop, reset, quit (or a, s, r, q)", line.trim()),
            }
        }
    });
    rx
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
    let decoded = exo_runtime::core::gains::decode_parts(&bytes).map_err(|e| format!("{shown}: {e}"))?;
    match decoded.origin.require_trusted(&trusted) {
        Ok(()) => println!("exo-run: {shown}: signed by a trusted key; load-time proof passed"),
        Err(e) if args.development_allow_unsigned => {
            println!("exo-run: WARNING: {shown}: {e}; running it only because of --development-allow-unsigned (never with a person in the exoskeleton)")
        }
        Err(e) => {
            return Err(format!(
                "{shown}: {e}. Sign it (`exo-synth build FILE --sign KEY`) and give the key's .pub file with --trusted-key; on a bench without a wearer, --development-allow-unsigned"
            ))
        }
    }
    let gains = decoded.gains;
    if gains.actuator.simulation_only {
        return Err(format!(
            "{shown}: the artifact is marked for simulation only (actuator.simulation_only: its limits or its gait exceed {} on {}); build one from a subject file the feasibility check accepts",
            gains.actuator.drive, gains.actuator.motor
        ));
    }
    let period_ns = (gains.ts_s as f64 * 1e9).round() as u64;
    let mut ports = args.ifaces.iter().map(|i| SocketPort::open(i)).collect::<Result<Vec<_>, _>>().map_err(|e| e.to_string())?;
    let kind = match args.controller {
        Controller::Markovian => ControllerKind::Markovian,
        Controller::Pid => ControllerKind::Pid,
    };
    println!(
        "exo-run: {} ({} modes, T_s {} ms), drive node {} in {:?}, legs on {}{}",
        gains.subject,
        gains.modes.len(),
        gains.ts_s * 1e3,
        gains.can.epos_node_id,
        gains.can.drive_mode,
        args.ifaces.join(", "),
        if args.dry_run { " — dry run: the drives are never enabled" } else { "" }
    );
    if args.no_realtime {
        println!("exo-run: real-time set-up skipped (--no-realtime)");
    } else {
        let rt = realtime(args.priority);
        match &rt.memory_locked {
            Ok(()) => println!("exo-run: memory locked (mlockall)"),
            Err(e) => println!("exo-run: memory NOT locked ({e}); page faults may add latency"),
        }
        match &rt.fifo_priority {
            Ok(p) => println!("exo-run: SCHED_FIFO priority {p}"),
            Err(e) => println!("exo-run: SCHED_FIFO NOT set ({e}; needs CAP_SYS_NICE or root); running at normal priority"),
        }
    }
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&stop)).map_err(|e| format!("cannot install the signal handler: {e}"))?;
    }
    let logs = Logs::new(
        open_log(&args.candump, "candump log", args.overwrite)?,
        open_log(&args.telemetry, "telemetry", args.overwrite)?,
        epoch_us(),
    )
    .map_err(|e| e.to_string())?;
    let mut logs = match &args.mcap {
        Some(p) => logs
            .with_mcap(open_file(p, "MCAP log", args.overwrite)?)
            .map_err(|e| format!("cannot start the MCAP log {}: {e}", p.display()))?,
        None => logs,
    };
    let mut stream =
        args.stream.map(|to| UdpStream::new(to, args.stream_rate_hz).map_err(|e| format!("--stream {to}: {e}"))).transpose()?;
    let mut session = Session::new(&gains, ports.len(), kind, args.dry_run);
    let mut jitter = Jitter::default();
    let start_ns = monotonic_ns();
    let end_us = args.seconds.map(|s| (s * 1e6) as u64);
    let mut k: u64 = 0;
    let mut printed: Vec<Vec<String>> = vec![Vec::new(); ports.len()];
    let commands = operator_commands();
    let mut quit = false;
    let mut logs_lost = false;
    let mut shown_states: Vec<Option<State>> = vec![None; ports.len()];
    println!("exo-run: the drives stay disabled until you arm: type `arm` (then `stop`, `reset`, `quit`)");
    loop {
        let deadline = start_ns + k * period_ns;
        sleep_until_ns(deadline);
        let woke = monotonic_ns();
        let late_us = woke.saturating_sub(deadline) / 1000;
        let now_us = (woke - start_ns) / 1000;
        let mut operator = Operator::default();
        while let Ok(c) = commands.try_recv() {
            match c {
                Command::Arm => operator.arm = true,
                Command::Stop => operator.stop = true,
                Command::Reset => operator.reset = true,
                Command::Quit => quit = true,
            }
        }
        if operator.arm {
            let states = session.states();
            if let Some((i, s)) = states.iter().enumerate().find(|(_, s)| **s != State::Ready) {
                println!("exo-run: not armed: leg {i} is {} (every leg must be ready; a latched stop needs `reset` first)", state_name(*s));
                operator.arm = false;
            }
        }
        let outputs = session.tick(now_us, late_us, &mut ports, &mut logs, operator);
        if let Some(s) = stream.as_mut() {
            if s.due(now_us) {
                let messages: Vec<_> = outputs.iter().enumerate().map(|(i, o)| telemetry_message(now_us, i, o, None, None)).collect();
                s.send(&messages);
            }
        }
        for f in logs.failures.drain(..) {
            eprintln!("exo-run: {f}; the run goes on, and the exit status will say the log is incomplete");
            logs_lost = true;
        }
        for (i, out) in outputs.iter().enumerate() {
            let state = out.supervisor.state;
            if shown_states[i] != Some(state) {
                shown_states[i] = Some(state);
                let why = out.supervisor.latched.map_or(String::new(), |r| format!(": {r}"));
                println!("exo-run: leg {i} at {:.3} s: {}{why}", now_us as f64 * 1e-6, state_name(state));
            }
        }
        // Each leg's first stop and first drive fault, once each, as they happen.
        for (i, (fault, drive)) in session.stats.first_fault.iter().zip(&session.stats.first_drive_fault).enumerate() {
            for f in [fault, drive].into_iter().flatten() {
                if !printed[i].contains(f) {
                    println!("exo-run: leg {i} at {:.3} s: {f}", now_us as f64 * 1e-6);
                    printed[i].push(f.clone());
                }
            }
        }
        if !session.stopping() {
            if stop.load(Ordering::Relaxed) || quit {
                println!(
                    "exo-run: {} at {:.3} s: quick stop, then disable",
                    if quit { "quit" } else { "signal received" },
                    now_us as f64 * 1e-6
                );
                session.begin_shutdown(now_us);
            } else if end_us.is_some_and(|e| now_us >= e) {
                session.begin_shutdown(now_us);
            }
        } else if session.shutdown_done(now_us) {
            session.release(now_us, &mut ports, &mut logs);
            break;
        }
        let work_us = (monotonic_ns() - woke) / 1000;
        jitter.record(late_us, work_us, period_ns / 1000);
        // Keep the absolute schedule; after an overrun skip the deadlines already past.
        k = ((monotonic_ns() - start_ns) / period_ns + 1).max(k + 1);
    }
    logs.flush();
    logs.finish();
    for f in logs.failures.drain(..) {
        eprintln!("exo-run: {f}");
        logs_lost = true;
    }
    println!("{jitter}");
    let s = &session.stats;
    let ticks = s.ticks.max(1) as f64;
    let bits_per_tick = s.bits as f64 / ticks;
    let load = bits_per_tick / (gains.ts_s as f64 * gains.can.bitrate as f64) * 100.0;
    let enabled: Vec<String> = s.enabled_at_us.iter().map(|e| e.map_or("no".into(), |t| format!("{:.3}s", t as f64 * 1e-6))).collect();
    let described = |v: &[Option<String>]| {
        v.iter().map(|f| f.clone().unwrap_or_else(|| "none".into())).collect::<Vec<_>>().join(" | ").replace(' ', "_")
    };
    println!(
        "exo-run: result legs={} ticks={} enabled={} frames_per_tick={:.1} bits_per_tick={:.0} bus_load_pct={:.1} max_rpm={} limit_rpm={} over_limit={} send_errors={} receive_errors={} late_p99_le_us={} late_max_us={} overruns={} faults={} drive_faults={}",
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
    if let Some(st) = &stream {
        println!("exo-run: stream sent={} dropped={}", st.sent, st.dropped);
    }
    if logs_lost {
        println!("exo-run: a log stopped during the run: it is incomplete (exit status 1)");
    }
    Ok(s.first_fault.iter().all(Option::is_none) && !logs_lost)
}

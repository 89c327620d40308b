//! The exoskeleton controller's firmware for an STM32G474 (NUCLEO-G474RE
//! pinout): the same runtime as exo-run, on two FDCAN buses, one per leg.
//!
//! Sources of the board facts: STM32G474xx datasheet DS12288 (memory sizes,
//! FDCAN1 on PA11/PA12 and FDCAN2 on PB12/PB13 as AF9, USART2 on PA2/PA3
//! as AF7), reference manual RM0440 (FDCAN, IWDG on the 32 kHz LSI, flash
//! pages), NUCLEO-G474RE user manual UM2505 (the 24 MHz crystal X3 on the
//! HSE, USART2 wired to the ST-LINK virtual COM port).
//!
//! - **Boot.** The artifact is read from its own flash partition (the
//!   `GAINS` region of `memory.x`, written by `exo-synth image`), checked
//!   by CRC, signature (keys from `EXO_TRUSTED_KEYS` at build time), every
//!   rule and the load-time proof, and decoded into a static. On a refusal
//!   the CAN controllers are never started, so no drive is ever configured
//!   or enabled, and the reason goes out on the log (defmt over RTT) every
//!   two seconds.
//! - **Buses.** FDCAN1 (PA11 RX, PA12 TX) for the left leg, FDCAN2 (PB12
//!   RX, PB13 TX) for the right, in classic CAN mode at the artifact's
//!   `can.bitrate`, no automatic bus-off recovery (a bus-off reaches the
//!   leg, which latches its stop). Frames are taken by a task per bus and
//!   handed to the tick through a queue.
//! - **Tick.** Every `model.ts_s` from the time driver's hardware timer
//!   (TIM2), in an interrupt executor at the highest priority: the frames
//!   of each leg in, both legs' tick, their frames out (the runtime's
//!   SYNC, setpoint and heartbeat), the watchdog fed.
//! - **Watchdog.** The independent watchdog (its own LSI clock) resets the
//!   controller when three ticks go by without the tick; the reset boots
//!   disarmed, and each drive stops by itself once the runtime's heartbeat
//!   is missing (its heartbeat consumer, configured at start-up).
//! - **Operator.** One byte on USART2 (PA3, the NUCLEO's ST-LINK virtual COM
//!   port): `a` arm, `s` stop, `r` reset, as exo-run's stdin.
//! - **Telemetry.** Per leg and tick a 32-byte record, COBS-framed
//!   (`exo_firmware::telemetry`), on USART2 TX (PA2) at 230 400 baud by DMA;
//!   a record the UART cannot take in time is dropped and counted, never
//!   waited for.
//!
//! Untested on hardware: this builds in CI and shares every line of its
//! logic with the QEMU check (`exo_firmware`), but the peripherals, clock
//! tree, pins and timing have not run on a board.
#![no_std]
#![no_main]

use core::sync::atomic::{AtomicU32, AtomicU8, Ordering};
use defmt::{error, info, warn};
use defmt_rtt as _;
use embassy_executor::{Executor, InterruptExecutor};
use embassy_stm32::can::{self, CanRx, CanTx, Properties};
use embassy_stm32::interrupt;
use embassy_stm32::interrupt::{InterruptExt, Priority};
use embassy_stm32::peripherals::{DMA1_CH1, DMA1_CH2, FDCAN1, FDCAN2, IWDG, USART2};
use embassy_stm32::usart::{self, Uart, UartRx, UartTx};
use embassy_stm32::wdg::IndependentWatchdog;
use embassy_stm32::{bind_interrupts, dma, Config, Peri};
use embassy_sync::blocking_mutex::raw::CriticalSectionRawMutex;
use embassy_sync::channel::Channel;
use embassy_time::{Duration, Instant, Ticker};
use exo_firmware::{telemetry, Bilateral, Outgoing};
use exo_runtime::bus::canopen::RawFrame;
use exo_runtime::bus::leg::LegRuntime;
use exo_runtime::bus::BusGains;
use exo_runtime::core::artifact::{self, ArtifactError};
use exo_runtime::core::control::ControllerKind;
use exo_runtime::core::load::LoadError;
use exo_runtime::core::partition::{self, PartitionError};
use exo_runtime::core::supervisor::Operator;
use exo_runtime::core::tick::LEGS;
use exo_runtime::CheckedGains;
use static_cell::StaticCell;

include!(concat!(env!("OUT_DIR"), "/trusted_keys.rs"));

/// A panic: its location on the log, then a fault the probe shows. The
/// drives stop by themselves once the runtime's heartbeat is missing (or the
/// watchdog resets the controller, which boots disarmed). The message is not
/// formatted: that would bring core's float formatting into the image.
#[panic_handler]
fn panic(info: &core::panic::PanicInfo) -> ! {
    match info.location() {
        Some(l) => error!("panic at {}:{}", l.file(), l.line()),
        None => error!("panic"),
    }
    cortex_m::asm::udf()
}

bind_interrupts!(struct Irqs {
    FDCAN1_IT0 => can::IT0InterruptHandler<FDCAN1>;
    FDCAN1_IT1 => can::IT1InterruptHandler<FDCAN1>;
    FDCAN2_IT0 => can::IT0InterruptHandler<FDCAN2>;
    FDCAN2_IT1 => can::IT1InterruptHandler<FDCAN2>;
    USART2 => usart::InterruptHandler<USART2>;
    DMA1_CHANNEL1 => dma::InterruptHandler<DMA1_CH1>;
    DMA1_CHANNEL2 => dma::InterruptHandler<DMA1_CH2>;
});

/// What a bus task hands to the tick.
enum Received {
    Frame(RawFrame),
    BusOff,
}

/// Frames per leg between two ticks: 9.3 per tick on the simulated bus
/// (tests/vcan-vm.sh), room for a burst of seven ticks.
const QUEUE: usize = 64;
static RECEIVED: [Channel<CriticalSectionRawMutex, Received, QUEUE>; LEGS] = [Channel::new(), Channel::new()];
/// Received frames dropped because the tick did not take them (a full queue).
static RECEIVE_OVERFLOWS: AtomicU32 = AtomicU32::new(0);
/// The operator's edges since the last tick: bit 0 arm, 1 stop, 2 reset.
static OPERATOR: AtomicU8 = AtomicU8::new(0);
static TELEMETRY: Channel<CriticalSectionRawMutex, [u8; telemetry::FRAMED_LEN], 16> = Channel::new();
static TELEMETRY_DROPPED: AtomicU32 = AtomicU32::new(0);

static TICK_EXECUTOR: InterruptExecutor = InterruptExecutor::new();
static BACKGROUND: StaticCell<Executor> = StaticCell::new();
static GAINS: StaticCell<Option<CheckedGains>> = StaticCell::new();
static LEFT_LEG: StaticCell<LegRuntime> = StaticCell::new();
static RIGHT_LEG: StaticCell<LegRuntime> = StaticCell::new();
static LEGS_RUNTIME: StaticCell<Bilateral<'static>> = StaticCell::new();
static OUTGOING: StaticCell<Outgoing> = StaticCell::new();

// UART4 is not used: its vector runs the tick's executor.
#[interrupt]
unsafe fn UART4() {
    // SAFETY: the executor was started on this interrupt (embassy's contract).
    unsafe { TICK_EXECUTOR.on_interrupt() }
}

extern "C" {
    static _gains_start: u8;
    static _gains_len: u8;
}

/// The gains partition's bytes (linker symbols of memory.x).
fn partition() -> &'static [u8] {
    // SAFETY: memory.x declares GAINS as flash this firmware never writes;
    // `_gains_len` is an absolute symbol whose address is the length.
    unsafe {
        let start = core::ptr::addr_of!(_gains_start);
        let len = core::ptr::addr_of!(_gains_len) as usize;
        core::slice::from_raw_parts(start, len)
    }
}

/// Why the firmware will not run.
#[derive(Clone, Copy)]
enum Refusal {
    Partition(PartitionError),
    Artifact(LoadError),
    /// The bus's identifier rules (`exo_runtime::bus::ids`).
    Bus(exo_runtime::core::rules::Violation),
}

/// The refusal in words, formatted by defmt on the host: `core::fmt`'s
/// `Display` of the same errors would link about 3 KB of formatting
/// machinery into an image whose budget is 128 KB. The words follow the
/// runtime's `Display` of each error (exo-run prints those).
impl defmt::Format for Refusal {
    fn format(&self, f: defmt::Formatter<'_>) {
        use defmt::write;
        use exo_runtime::core::proof::ProofError;
        match self {
            Self::Partition(PartitionError::Empty) => {
                write!(f, "the gains partition is empty (erased flash): flash an artifact with `exo-synth image`")
            }
            Self::Partition(PartitionError::BadLength { declared, partition }) => write!(
                f,
                "the gains partition's length prefix says {=u32} bytes, which is 0, too long, or past the partition's {=usize} bytes",
                declared,
                partition
            ),
            Self::Artifact(LoadError::Artifact(e)) => match e {
                ArtifactError::TooShort { len } => write!(f, "artifact too short: {=usize} bytes", len),
                ArtifactError::TooLong { len } => write!(f, "artifact too long: {=usize} bytes", len),
                ArtifactError::BadMagic => write!(f, "not a gain artifact (bad magic)"),
                ArtifactError::UnsupportedVersion { major, minor } => {
                    write!(f, "artifact format {=u16}.{=u16} is not supported by this firmware", major, minor)
                }
                ArtifactError::LengthMismatch { declared, actual } => write!(
                    f,
                    "artifact body length mismatch: header says {=usize} bytes, {=usize} present",
                    declared,
                    actual
                ),
                ArtifactError::BadChecksum { stored, computed } => {
                    write!(f, "artifact checksum mismatch: stored {=u32:#010x}, computed {=u32:#010x}", stored, computed)
                }
                ArtifactError::BadSignature => {
                    write!(f, "artifact signature does not verify: the bytes were changed after signing")
                }
                ArtifactError::Malformed => write!(f, "artifact body is malformed"),
                ArtifactError::Unsigned => {
                    write!(f, "artifact is not signed, and this controller runs only artifacts signed by a trusted key")
                }
                ArtifactError::UntrustedKey(k) => {
                    write!(f, "artifact is signed by key {=[u8]:02x}..., which this controller does not trust", k[..8])
                }
                _ => write!(f, "artifact refused"),
            },
            Self::Artifact(LoadError::Invalid(v)) => write!(f, "artifact refused: `{=str}`: {=str}", v.field, v.rule),
            Self::Artifact(LoadError::Unproven(ProofError::Malformed)) => {
                    write!(f, "artifact refused: the carried design model and certificate are missing or malformed")
                }
            Self::Artifact(LoadError::Unproven(ProofError::Shape(why))) => {
                    write!(f, "artifact refused: the carried design model does not fit the gains: {=str}", why)
                }
            Self::Artifact(LoadError::Unproven(ProofError::GainOutsideProof { mode, state })) => write!(
                    f,
                    "artifact refused: mode {=usize}: the gain on state {=usize} is not 0, but that state is outside the proof",
                    mode,
                    state
                ),
            Self::Artifact(LoadError::Unproven(ProofError::Fails { mode, inequality })) => write!(
                    f,
                    "artifact refused: mode {=usize}: the load-time proof fails ({=str}): the shipped gains are not proved mean-square stable on the carried model",
                    mode,
                    inequality
                ),

            Self::Bus(v) => write!(f, "artifact refused: its bus configuration: `{=str}`: {=str}", v.field, v.rule),
        }
    }
}

/// The artifact of the partition, checked as exo-run checks it, in a static.
fn load() -> Result<BusGains<'static>, Refusal> {
    let bytes = partition::artifact_in(partition()).map_err(Refusal::Partition)?;
    let container = |e: ArtifactError| Refusal::Artifact(LoadError::Artifact(e));
    let origin = artifact::open(bytes).map_err(container)?.origin;
    if TRUSTED_KEYS.is_empty() {
        warn!("development build (no EXO_TRUSTED_KEYS): an unsigned artifact runs");
    } else {
        origin.require_trusted(TRUSTED_KEYS).map_err(container)?;
    }
    let slot = GAINS.init(None);
    let gains = exo_runtime::core::load::decode_into(bytes, slot).map_err(Refusal::Artifact)?;
    BusGains::check(gains).map_err(Refusal::Bus)
}

/// A refused artifact: no bus is started, the reason is logged forever.
fn refuse(why: Refusal) -> ! {
    loop {
        error!("the artifact is refused, no drive will be enabled: {}", why);
        cortex_m::asm::delay(2 * CORE_HZ);
    }
}

const CORE_HZ: u32 = 160_000_000;
/// FDCAN's kernel clock: PLL Q (`clocks`).
const FDCAN_HZ: embassy_stm32::time::Hertz = embassy_stm32::time::Hertz(40_000_000);

/// 160 MHz from the NUCLEO's 24 MHz crystal (UM2505; the G474 runs to
/// 170 MHz, DS12288) — 24 MHz / 6 × 80 = 320 MHz VCO, R / 2; FDCAN from PLL Q at 40 MHz,
/// a whole number of time quanta for every bitrate the artifact may name
/// (`exo_runtime::core::settings::BITRATES`, 10 kbit/s to 1 Mbit/s).
fn clocks() -> Config {
    use embassy_stm32::rcc::{mux, Hse, HseMode, Pll, PllMul, PllPreDiv, PllQDiv, PllRDiv, PllSource, Sysclk};
    use embassy_stm32::time::Hertz;
    let mut config = Config::default();
    config.rcc.hse = Some(Hse { freq: Hertz(24_000_000), mode: HseMode::Oscillator });
    config.rcc.pll = Some(Pll {
        source: PllSource::HSE,
        prediv: PllPreDiv::DIV6,
        mul: PllMul::MUL80,
        divp: None,
        divq: Some(PllQDiv::DIV8),
        divr: Some(PllRDiv::DIV2),
    });
    config.rcc.mux.fdcansel = mux::Fdcansel::PLL1_Q;
    config.rcc.sys = Sysclk::PLL1_R;
    config
}

/// A bus in classic CAN mode at `bitrate`, every standard frame taken.
fn start_bus(mut bus: can::CanConfigurator<'static>, bitrate: u32) -> (CanTx<'static>, CanRx<'static>, Properties) {
    bus.set_config(bus.config().set_automatic_bus_off_recovery(false));
    bus.properties().set_standard_filter(can::filter::StandardFilterSlot::_0, can::filter::StandardFilter::accept_all_into_fifo0());
    // The timing is computed here rather than by `set_bitrate`, whose
    // `unwrap` would link core's `Debug` formatting of the error into the
    // image; defmt reports it instead (every bitrate the artifact may name
    // divides the 40 MHz FDCAN clock, so this refusal is for a wrong clock).
    let timing = match can::util::calc_can_timings(FDCAN_HZ, bitrate) {
        Ok(t) => t,
        Err(e) => defmt::panic!("no FDCAN bit timing for {=u32} bit/s from 40 MHz: {}", bitrate, e),
    };
    let nominal = can::config::NominalBitTiming {
        sync_jump_width: timing.sync_jump_width,
        prescaler: timing.prescaler,
        seg1: timing.seg1,
        seg2: timing.seg2,
    };
    bus.set_config(bus.config().set_nominal_bit_timing(nominal));
    bus.start(can::OperatingMode::NormalOperationMode).split()
}

#[cortex_m_rt::entry]
fn main() -> ! {
    let p = embassy_stm32::init(clocks());
    let bus = match load() {
        Ok(b) => b,
        Err(why) => refuse(why),
    };
    let gains = bus.gains();
    info!("artifact accepted: subject {}, {} modes, T_s = {} s", gains.subject.as_str(), gains.modes.len(), gains.ts_s);
    let bitrate = gains.can.bitrate;
    let left = start_bus(can::CanConfigurator::new(p.FDCAN1, p.PA11, p.PA12, Irqs), bitrate);
    let right = start_bus(can::CanConfigurator::new(p.FDCAN2, p.PB12, p.PB13, Irqs), bitrate);
    let mut uart_config = usart::Config::default();
    uart_config.baudrate = 230_400;
    let uart = match Uart::new(p.USART2, p.PA3, p.PA2, p.DMA1_CH1, p.DMA1_CH2, Irqs, uart_config) {
        Ok(u) => u,
        Err(_) => defmt::panic!("USART2 configuration refused"),
    };
    let (uart_tx, uart_rx) = uart.split();
    // The drivers' interrupts below the tick's.
    for irq in [interrupt::FDCAN1_IT0, interrupt::FDCAN1_IT1, interrupt::FDCAN2_IT0, interrupt::FDCAN2_IT1] {
        irq.set_priority(Priority::P2);
    }
    interrupt::USART2.set_priority(Priority::P3);
    interrupt::DMA1_CHANNEL1.set_priority(Priority::P3);
    interrupt::DMA1_CHANNEL2.set_priority(Priority::P3);

    // One leg at a time (see `Bilateral`): the stack holds one, not both.
    let left_leg = LEFT_LEG.init(LegRuntime::new(bus, ControllerKind::Markovian));
    let right_leg = RIGHT_LEG.init(LegRuntime::new(bus, ControllerKind::Markovian));
    let runtime = LEGS_RUNTIME.init(Bilateral::new(gains, [left_leg, right_leg]));
    let out = OUTGOING.init(Outgoing::new());
    interrupt::UART4.set_priority(Priority::P0);
    let tick_spawner = TICK_EXECUTOR.start(interrupt::UART4);
    tick_spawner.spawn(defmt::unwrap!(tick(gains, runtime, out, [left.0, right.0], p.IWDG)));
    let background = BACKGROUND.init(Executor::new());
    background.run(|spawner| {
        spawner.spawn(defmt::unwrap!(receive(0, left.1, left.2)));
        spawner.spawn(defmt::unwrap!(receive(1, right.1, right.2)));
        spawner.spawn(defmt::unwrap!(operator(uart_rx)));
        spawner.spawn(defmt::unwrap!(send_telemetry(uart_tx)));
    })
}

/// One leg's received frames into its queue; a bus-off as such.
#[embassy_executor::task(pool_size = 2)]
async fn receive(leg: usize, mut rx: CanRx<'static>, properties: Properties) {
    loop {
        let message = match rx.read().await {
            Ok(envelope) => match RawFrame::from_frame(&envelope.frame) {
                Some(f) => Received::Frame(f),
                None => continue, // extended or remote frames: not the runtime's
            },
            Err(_) if matches!(properties.bus_error_mode(), can::enums::BusErrorMode::BusOff) => Received::BusOff,
            Err(_) => continue, // a protocol error the controller recovers from
        };
        if RECEIVED[leg].try_send(message).is_err() {
            RECEIVE_OVERFLOWS.fetch_add(1, Ordering::Relaxed);
        }
    }
}

/// The operator's commands, one byte each.
#[embassy_executor::task]
async fn operator(mut rx: UartRx<'static, embassy_stm32::mode::Async>) {
    let mut byte = [0u8; 1];
    loop {
        if rx.read(&mut byte).await.is_err() {
            continue;
        }
        let bit = match byte[0] {
            b'a' => 1,
            b's' => 2,
            b'r' => 4,
            _ => 0,
        };
        OPERATOR.fetch_or(bit, Ordering::AcqRel);
    }
}

#[embassy_executor::task]
async fn send_telemetry(mut tx: UartTx<'static, embassy_stm32::mode::Async>) {
    loop {
        let record = TELEMETRY.receive().await;
        let _ = tx.write(&record).await;
    }
}

/// The tick: every `model.ts_s`, both legs, at the highest priority.
#[embassy_executor::task]
async fn tick(
    gains: &'static CheckedGains,
    runtime: &'static mut Bilateral<'static>,
    out: &'static mut Outgoing,
    mut tx: [CanTx<'static>; LEGS],
    iwdg: Peri<'static, IWDG>,
) {
    let period_us = (gains.ts_s * 1e6 + 0.5) as u32;
    let mut watchdog = IndependentWatchdog::new(iwdg, 3 * period_us);
    watchdog.unleash();
    let mut ticker = Ticker::every(Duration::from_micros(period_us as u64));
    let mut k: u32 = 0;
    loop {
        ticker.next().await;
        let now_us = Instant::now().as_micros();
        for (leg, queue) in RECEIVED.iter().enumerate() {
            while let Ok(m) = queue.try_receive() {
                match m {
                    Received::Frame(f) => runtime.receive(leg, now_us, &f),
                    Received::BusOff => runtime.bus_off(leg),
                }
            }
        }
        let bits = OPERATOR.swap(0, Ordering::AcqRel);
        let operator = Operator { arm: bits & 1 != 0, stop: bits & 2 != 0, reset: bits & 4 != 0, lost: false };
        let outputs = runtime.tick(now_us, operator, out);
        for (leg, frames) in out.0.iter().enumerate() {
            for f in frames {
                if let Some(frame) = f.to_frame::<can::Frame>() {
                    tx[leg].write(&frame).await;
                }
            }
        }
        watchdog.pet();
        for (leg, o) in outputs.iter().enumerate() {
            if TELEMETRY.try_send(telemetry::frame(&telemetry::record(k, leg as u8, o))).is_err() {
                TELEMETRY_DROPPED.fetch_add(1, Ordering::Relaxed);
            }
        }
        k = k.wrapping_add(1);
    }
}

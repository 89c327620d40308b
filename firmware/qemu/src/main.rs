//! The QEMU check (firmware/qemu-check.sh): on mps2-an386 (Cortex-M4F,
//! `-icount shift=0`: one instruction is one nanosecond of virtual time),
//! decode the artifact, replay the recorded input sequence through both
//! legs, and print
//! `firmware: result flash=<bytes> ram=<bytes> stack=<bytes> instructions_per_tick=<n> checksum=<hex> host_checksum=<hex>`.
//!
//! Instructions are counted with SysTick on the core clock, calibrated
//! against a loop of known length (2 instructions per iteration), so the
//! figure does not depend on the clock QEMU gives the board. Stack: the
//! stack is painted before each stage (decode, the legs' construction, the
//! replay) and the deepest overwritten word found after it, counted from
//! the stack's top; the result is the deepest stage. Flash and RAM: from the linker's symbols, without the embedded
//! recording and artifact.
#![no_std]
#![no_main]

use core::ptr::addr_of;
use cortex_m::peripheral::syst::SystClkSource;
use cortex_m_rt::entry;
use cortex_m_semihosting::{debug, hprintln};
use exo_firmware::recording::Recording;
use exo_firmware::{Bilateral, Checksum, Outgoing};
use exo_runtime::bus::leg::LegRuntime;
use exo_runtime::bus::BusGains;
use exo_runtime::core::control::ControllerKind;
use exo_runtime::core::supervisor::State;

/// gains/paper-physical.gains signed by the record tool's test key.
static GAINS: &[u8] = include_bytes!(env!("EXO_FIRMWARE_GAINS"));
static INPUTS: &[u8] = include_bytes!(env!("EXO_FIRMWARE_INPUTS"));
const HOST_CHECKSUM: &str = env!("EXO_HOST_CHECKSUM");
const PAINT: u32 = 0x5A5A_A5A5;
/// Left unpainted below the stack pointer at entry (the painter's own frame).
const PAINT_MARGIN: usize = 256;

extern "C" {
    static __sidata: u8;
    static __sdata: u8;
    static __edata: u8;
    static __ebss: u8;
    static _stack_start: u8;
}

#[panic_handler]
fn panic(info: &core::panic::PanicInfo) -> ! {
    // The location only: formatting the message could pull float formatting into the image.
    if let Some(l) = info.location() {
        hprintln!("firmware: panic at {}:{}", l.file(), l.line());
    }
    finish(false)
}

/// End QEMU's run with a status (semihosting exit).
fn finish(ok: bool) -> ! {
    debug::exit(if ok { debug::EXIT_SUCCESS } else { debug::EXIT_FAILURE });
    loop {
        cortex_m::asm::wfi();
    }
}

fn paint_stack() {
    let bottom = addr_of!(__ebss) as usize;
    let sp = cortex_m::register::msp::read() as usize - PAINT_MARGIN;
    let mut p = (bottom + 3) & !3;
    while p < sp {
        // SAFETY: [end of .bss, stack pointer − margin) is RAM no one uses yet.
        unsafe { core::ptr::write_volatile(p as *mut u32, PAINT) };
        p += 4;
    }
}

fn stack_used() -> usize {
    let bottom = (addr_of!(__ebss) as usize + 3) & !3;
    let top = addr_of!(_stack_start) as usize;
    let mut p = bottom;
    // SAFETY: reads of RAM between the end of .bss and the stack's top.
    while p < top && unsafe { core::ptr::read_volatile(p as *const u32) } == PAINT {
        p += 4;
    }
    top - p
}

/// SysTick counts elapsed while `f` runs (down-counter, 24 bits).
fn timed<R>(f: impl FnOnce() -> R) -> (R, u32) {
    let start = cortex_m::peripheral::SYST::get_current();
    let r = f();
    let end = cortex_m::peripheral::SYST::get_current();
    (r, start.wrapping_sub(end) & 0x00FF_FFFF)
}

/// Instructions per SysTick count, ×1000: a loop of 2 instructions × N.
fn instructions_per_count_milli() -> u64 {
    const N: u32 = 200_000;
    let ((), counts) = timed(|| unsafe {
        // SAFETY: a register-only countdown loop.
        core::arch::asm!("1:", "subs {0}, {0}, #1", "bne 1b", inout(reg) N => _, options(nomem, nostack));
    });
    2 * N as u64 * 1000 / counts.max(1) as u64
}

/// The artifact decoded into a static, as on the controller; on a refusal
/// the reason and exit. Its own frame: the decode's stack is measured, not
/// added to the replay's.
#[inline(never)]
fn load() -> &'static exo_runtime::CheckedGains {
    let slot = cortex_m::singleton!(: Option<exo_runtime::CheckedGains> = None).unwrap();
    // black_box: the bytes are not constants to the compiler, as a partition in flash is not.
    match exo_runtime::core::load::decode_into(core::hint::black_box(GAINS), slot) {
        Ok(g) => g,
        Err(e) => {
            hprintln!("firmware: artifact refused: {}", e);
            finish(false)
        }
    }
}

/// The bus's identifier rules on the decoded gains; on a refusal the reason
/// and exit. Its own frame, after the decode's (not on top of it).
#[inline(never)]
fn on_the_bus(gains: &'static exo_runtime::CheckedGains) -> BusGains<'static> {
    match BusGains::check(gains) {
        Ok(bus) => bus,
        Err(v) => {
            hprintln!("firmware: artifact refused: its bus configuration: {}", v);
            finish(false)
        }
    }
}

/// Both legs, each in a static of its own (the `&'static mut` is the
/// singleton's, made once), one built at a time (see [`Bilateral`]).
#[inline(never)]
#[allow(clippy::mut_from_ref)]
fn legs(bus: BusGains<'static>) -> &'static mut Bilateral<'static> {
    let left = cortex_m::singleton!(: LegRuntime = LegRuntime::new(bus, ControllerKind::Markovian)).unwrap();
    let right = cortex_m::singleton!(: LegRuntime = LegRuntime::new(bus, ControllerKind::Markovian)).unwrap();
    cortex_m::singleton!(: Bilateral<'static> = Bilateral::new(bus.gains(), [left, right])).unwrap()
}

#[entry]
fn main() -> ! {
    paint_stack();
    let mut core = cortex_m::Peripherals::take().unwrap();
    core.SYST.set_clock_source(SystClkSource::Core);
    core.SYST.set_reload(0x00FF_FFFF);
    core.SYST.clear_current();
    core.SYST.enable_counter();
    let per_count = instructions_per_count_milli();
    let instructions = |counts: u64| counts * per_count / 1000;

    let (gains, decode_counts) = timed(load);
    let bus = on_the_bus(gains);
    // The peak of each stage, the stack painted again before the next.
    let stack_decode = stack_used();
    paint_stack();
    let rec = match Recording::parse(INPUTS) {
        Ok(r) => r,
        Err(e) => {
            hprintln!("firmware: recording refused: {}", e);
            finish(false)
        }
    };
    let runtime = legs(bus);
    let stack_legs = stack_used();
    paint_stack();
    let out = cortex_m::singleton!(: Outgoing = Outgoing::new()).unwrap();
    let mut sum = Checksum::default();
    let (mut running, mut running_counts, mut max_counts, mut all_counts) = (0u64, 0u64, 0u32, 0u64);
    for (k, tick) in rec.iter().enumerate() {
        let (outputs, counts) = timed(|| runtime.replay(k as u32, rec.tick_us, &tick, out));
        sum.tick(&outputs, out);
        all_counts += counts as u64;
        if outputs.iter().all(|o| o.supervisor.state == State::Running) {
            running += 1;
            running_counts += counts as u64;
            max_counts = max_counts.max(counts);
        }
    }
    let stack_tick = stack_used();
    let stack = stack_decode.max(stack_legs).max(stack_tick);
    let addr = |s: *const u8| s as usize;
    let (sidata, sdata, edata, ebss) = (addr(addr_of!(__sidata)), addr(addr_of!(__sdata)), addr(addr_of!(__edata)), addr(addr_of!(__ebss)));
    let flash = sidata + (edata - sdata) - INPUTS.len() - GAINS.len();
    let ram = ebss - sdata;
    let checksum = sum.0;
    hprintln!(
        "firmware: {} ticks ({} with both legs running); decode {} instructions; per two-leg tick: mean {} running, max {} running, mean {} overall ({} instructions per SysTick count); stack: decode {}, legs' construction {}, replay {}",
        rec.ticks,
        running,
        instructions(decode_counts as u64),
        instructions(running_counts / running.max(1)),
        instructions(max_counts as u64),
        instructions(all_counts / rec.ticks.max(1) as u64),
        per_count / 1000,
        stack_decode,
        stack_legs,
        stack_tick
    );
    hprintln!(
        "firmware: result flash={} ram={} stack={} instructions_per_tick={} checksum={:016x} host_checksum={}",
        flash,
        ram,
        stack,
        instructions(running_counts / running.max(1)),
        checksum,
        HOST_CHECKSUM
    );
    let same = {
        let mut hex = [0u8; 16];
        for (i, h) in hex.iter_mut().enumerate() {
            *h = b"0123456789abcdef"[(checksum >> (60 - 4 * i)) as usize & 0xF];
        }
        HOST_CHECKSUM.as_bytes() == hex
    };
    finish(same && running > 0)
}

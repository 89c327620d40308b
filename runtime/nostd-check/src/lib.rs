#![no_std]

use exo_runtime::control::ControllerKind;
use exo_runtime::tick::{self, Inputs, Runtime};

#[panic_handler]
fn panic(_: &core::panic::PanicInfo) -> ! {
    loop {}
}

/// Decode an artifact and run one tick of both legs (estimator, gait,
/// control, supervisor); returns the left command, or NaN when the artifact
/// is refused.
#[no_mangle]
pub extern "C" fn exo_nostd_tick(artifact: *const u8, len: usize, now_us: u64) -> f32 {
    if artifact.is_null() {
        return f32::NAN;
    }
    // SAFETY: the caller passes a valid buffer of `len` bytes.
    let bytes = unsafe { core::slice::from_raw_parts(artifact, len) };
    let Ok(gains) = exo_runtime::decode(bytes) else { return f32::NAN };
    let mut runtime = Runtime::new(ControllerKind::Markovian);
    let out = tick::step(&mut runtime, &gains, &Inputs { now_us, ..Inputs::default() });
    out[0].command
}

#![no_std]

use exo_runtime::control::{Controller, ControllerKind, Measured};
use exo_runtime::supervisor::{Inputs, Source, Supervisor};

#[panic_handler]
fn panic(_: &core::panic::PanicInfo) -> ! {
    loop {}
}

/// Decode an artifact and run one control and supervisor tick; returns the
/// command, or NaN when the artifact is refused.
#[no_mangle]
pub extern "C" fn exo_nostd_tick(artifact: *const u8, len: usize, tau_i: f32) -> f32 {
    if artifact.is_null() {
        return f32::NAN;
    }
    // SAFETY: the caller passes a valid buffer of `len` bytes.
    let bytes = unsafe { core::slice::from_raw_parts(artifact, len) };
    let Ok(gains) = exo_runtime::decode(bytes) else { return f32::NAN };
    let mut controller = Controller::new(ControllerKind::Markovian);
    let measured = Measured { tau_i, ..Measured::default() };
    let out = controller.step(&gains, 0, &measured);
    let mut supervisor = Supervisor::new();
    let inputs = Inputs {
        now_us: 0,
        last_sample_us: [Some(0); Source::COUNT],
        measured,
        gait_stuck: false,
        drive_fault: false,
        start: true,
        reset: false,
    };
    supervisor.step(&gains.limits, &inputs, out.command).command
}

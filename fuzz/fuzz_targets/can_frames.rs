//! Any classic CAN frame (id, length byte, data) through every CANopen
//! and sensor-frame decoder, for any node id: a value or `None`, never a panic.
#![no_main]
use exo_runtime::canopen::{self, RawFrame};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|input: (u16, u8, [u8; 8], u8)| {
    let (id, len, data, node) = input;
    let f = RawFrame { id, len, data };
    let _ = f.bytes();
    let _ = canopen::heartbeat(&f, node);
    if let Some(e) = canopen::emergency(&f, node) {
        let _ = e.name();
    }
    let _ = canopen::tpdo1(&f, node);
    let _ = canopen::tpdo2(&f, node);
    if let Some(canopen::SdoReply::Abort { code, .. }) = canopen::sdo_reply(&f, node) {
        let _ = canopen::abort_name(code);
    }
    let _ = exo_runtime::sensors::decode_triple(&f, id, exo_runtime::sensors::GYRO_SCALE);
    let _ = exo_runtime::sensors::ImuAssembler::default().receive(&f, id.wrapping_sub(0x10));
    let _ = canopen::drive_state(u16::from_le_bytes([data[0], data[1]]));
    let _ = canopen::rpm_setpoint(f32::from_le_bytes([data[0], data[1], data[2], data[3]]), 600.0);
});

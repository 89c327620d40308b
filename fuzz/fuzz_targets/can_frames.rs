//! Any classic CAN frames (id, length byte, data) through every CANopen and
//! sensor-frame decoder, for any node id, and as a sequence into one leg's
//! bus intake (exo_runtime::bus::leg::LegBus, the drive's start-up and state
//! machine) between ticks: a value or `None`, never a panic, and never a
//! setpoint beyond the artifact's limit.
#![no_main]
use exo_runtime::bus::leg::LegBus;
use exo_runtime::bus::canopen::{self, RawFrame};
use libfuzzer_sys::fuzz_target;

static PAPER: &[u8] = include_bytes!("../../gains/paper.gains");

fuzz_target!(|input: (Vec<(u16, u8, [u8; 8])>, u8, f32)| {
    let (frames, node, command) = input;
    let gains = exo_runtime::decode(PAPER).expect("gains/paper.gains decodes");
    let limit = canopen::rpm_setpoint(gains.limits.max_motor_velocity_rad_s, gains.limits.max_motor_velocity_rad_s).unsigned_abs();
    let mut bus = LegBus::new(exo_runtime::bus::BusGains::check(&gains).expect("gains/paper.gains passes the bus rules"));
    let mut out = heapless::Vec::new();
    for (k, &(id, len, data)) in frames.iter().enumerate() {
        let f = RawFrame { id, len, data };
        let _ = f.bytes();
        let _ = canopen::heartbeat(&f, node);
        if let Some(e) = canopen::emergency(&f, node) {
            let _ = e.name();
        }
        let _ = canopen::tpdo1(&f, node);
        let _ = canopen::tpdo2(&f, node);
        let _ = canopen::rpdo1_decode(&f, node);
        if let Some(canopen::SdoReply::Abort { code, .. }) = canopen::sdo_reply(&f, node) {
            let _ = canopen::abort_name(code);
        }
        let _ = exo_runtime::bus::sensors::decode_triple(&f, id, exo_runtime::bus::sensors::GYRO_SCALE);
        let _ = exo_runtime::bus::sensors::decode_link(&f, id);
        let _ = exo_runtime::bus::sensors::ImuAssembler::default().receive(&f, id.wrapping_sub(0x10));
        let _ = canopen::drive_state(u16::from_le_bytes([data[0], data[1]]));
        let now = k as u64 * 1000;
        bus.receive(now, &f);
        if k % 5 == 4 {
            let _ = bus.take_inputs(now);
            bus.transmit(now, command, true, &mut out);
            for (_, rpm) in out.iter().filter_map(|o| canopen::rpdo1_decode(o, gains.can.epos_node_id)) {
                assert!(rpm.unsigned_abs() <= limit, "setpoint {rpm} rpm beyond {limit}");
            }
            if let Some(fault) = bus.drive.fault() {
                let _ = format!("{fault}");
            }
        }
    }
});

//! The identifier rules of a bus configuration: every frame the leg's bus
//! carries has its own 11-bit identifier, and none is NMT (0x000) or SYNC
//! (0x080). One definition, applied by the compiler and by every leg's bus
//! when it is built: a leg's bus takes [`BusGains`], gains whose identifiers
//! passed, so no shell can put a bus on the wire without this check. The
//! runtime's core knows nothing of these rules.

use super::canopen::{COB_EMCY, COB_HEARTBEAT, COB_RPDO1, COB_SDO_RX, COB_SDO_TX, COB_SYNC, COB_TPDO1, COB_TPDO2};
use super::sensors::ACC_ID_OFFSET;
use crate::core::gains::CheckedGains;
use crate::core::rules::{Check, Violation};
use crate::core::settings::CanConfig;

/// Every identifier `can` puts on the bus, with the name of its field: the
/// sensor frames and the drive's CANopen COB-IDs (EMCY, PDOs, SDO both ways,
/// heartbeat) and the runtime's heartbeat.
pub fn identifiers(can: &CanConfig) -> [(&'static str, u16); 17] {
    let node = can.epos_node_id as u16;
    let imu = |i: usize| can.imu_cob_ids[i];
    [
        ("can.ft_cob_id", can.ft_cob_id),
        ("can.ft_cob_id", can.ft_cob_id.wrapping_add(1)),
        ("can.imu_cob_ids", imu(0)),
        ("can.imu_cob_ids", imu(1)),
        ("can.imu_cob_ids", imu(2)),
        ("can.imu_cob_ids", imu(0).wrapping_add(ACC_ID_OFFSET)),
        ("can.imu_cob_ids", imu(1).wrapping_add(ACC_ID_OFFSET)),
        ("can.imu_cob_ids", imu(2).wrapping_add(ACC_ID_OFFSET)),
        ("can.link_cob_id", can.link_cob_id),
        ("can.epos_node_id", COB_EMCY + node),
        ("can.epos_node_id", COB_TPDO1 + node),
        ("can.epos_node_id", COB_TPDO2 + node),
        ("can.epos_node_id", COB_RPDO1 + node),
        ("can.epos_node_id", COB_SDO_RX + node),
        ("can.epos_node_id", COB_SDO_TX + node),
        ("can.epos_node_id", COB_HEARTBEAT + node),
        ("can.master_node_id", COB_HEARTBEAT + can.master_node_id as u16),
    ]
}

/// The first field whose identifier is out of the 11-bit range, is NMT or
/// SYNC (0x000, 0x080), or collides with another's: (field, id).
pub fn conflict(can: &CanConfig) -> Option<(&'static str, u16)> {
    let ids = identifiers(can);
    ids.iter().enumerate().find_map(|(i, &(name, id))| {
        let clash = id > 0x7FF || id == 0 || id == COB_SYNC || ids[..i].iter().any(|&(_, other)| other == id);
        clash.then_some((name, id))
    })
}

/// The identifier rule as a check.
pub fn validate(can: &CanConfig) -> Check {
    match conflict(can) {
        None => Ok(()),
        Some((field, _)) => Err(Violation {
            field,
            rule: "identifier out of the 11-bit range, NMT (0x000) or SYNC (0x080), or used twice (sensor frames, each IMU's gyro id + 0x10, the F/T id + 1, the drive's COB-IDs 0x080/0x180/0x200/0x280/0x580/0x600/0x700 + node id, the runtime's heartbeat 0x700 + master id)",
        }),
    }
}

/// Gains whose bus configuration passed [`validate`]: what a leg's bus is
/// built from ([`crate::bus::leg::LegBus::new`]).
#[derive(Debug, Clone, Copy)]
pub struct BusGains<'g>(&'g CheckedGains);

impl<'g> BusGains<'g> {
    /// The gains, if every identifier their bus needs is its own.
    pub fn check(gains: &'g CheckedGains) -> Result<Self, Violation> {
        validate(&gains.can)?;
        Ok(Self(gains))
    }

    pub fn gains(self) -> &'g CheckedGains {
        self.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn can(node: u8) -> CanConfig {
        CanConfig { epos_node_id: node, ..crate::core::paper().can }
    }

    #[test]
    fn the_drive_s_identifiers_are_the_predefined_connection_set_of_its_node() {
        // CiA 301 §7.3.5, the predefined connection set: function code + node id.
        let node = 5;
        let drive: heapless::Vec<u16, 8> =
            identifiers(&can(node)).iter().filter(|(field, _)| *field == "can.epos_node_id").map(|&(_, id)| id).collect();
        assert_eq!(drive.as_slice(), &[0x085, 0x185, 0x285, 0x205, 0x585, 0x605, 0x705]);
    }

    #[test]
    fn a_sensor_frame_on_any_of_the_drive_s_identifiers_is_refused() {
        for id in [0x085, 0x185, 0x285, 0x205, 0x585, 0x605, 0x705] {
            let mut c = can(5);
            c.link_cob_id = id;
            assert_eq!(conflict(&c).map(|(_, i)| i), Some(id), "link encoder on {id:#05x}");
        }
        assert_eq!(conflict(&can(5)), None);
    }
}

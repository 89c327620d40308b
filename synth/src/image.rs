//! Flash images of an artifact for a controller's gains partition
//! (`exo-synth image`): the partition's bytes ([`exo_runtime::core::partition`]:
//! a length prefix, then the artifact) as raw `.bin` and as Intel HEX at the
//! partition's address, for `probe-rs download` or `dfu-util`. A new
//! subject is a new image, never a firmware rebuild.

use std::fmt::Write;

/// The gains partition of the STM32G474RE firmware: the last 16 KiB of its
/// 512 KiB flash (eight 2 KiB pages), as `firmware/stm32g4/memory.x`
/// declares it (a test holds the two equal).
pub const STM32G4_GAINS_ADDRESS: u32 = 0x0807_C000;
/// The partition's size [bytes].
pub const STM32G4_GAINS_LEN: usize = 16 * 1024;

/// Intel HEX (I8HEX data records with I32HEX extended linear address
/// records, as objcopy writes them) of `bytes` at `address`: 16 data bytes
/// per record, a type-04 record at every 64 KiB boundary, the end-of-file
/// record last. `None` when the bytes would pass the 32-bit address space.
pub fn intel_hex(address: u32, bytes: &[u8]) -> Option<String> {
    address.checked_add(u32::try_from(bytes.len()).ok()?)?;
    let mut out = String::new();
    let record = |out: &mut String, kind: u8, offset: u16, data: &[u8]| {
        let [hi, lo] = offset.to_be_bytes();
        let mut sum = (data.len() as u8).wrapping_add(hi).wrapping_add(lo).wrapping_add(kind);
        let _ = write!(out, ":{:02X}{offset:04X}{kind:02X}", data.len());
        for b in data {
            let _ = write!(out, "{b:02X}");
            sum = sum.wrapping_add(*b);
        }
        let _ = writeln!(out, "{:02X}", sum.wrapping_neg());
    };
    let mut upper = None;
    let mut at = 0usize;
    while at < bytes.len() {
        let a = address + at as u32;
        if upper != Some(a >> 16) {
            upper = Some(a >> 16);
            record(&mut out, 0x04, 0, &((a >> 16) as u16).to_be_bytes());
        }
        // A record never crosses a 64 KiB boundary.
        let to_boundary = 0x1_0000 - (a & 0xFFFF) as usize;
        let n = 16.min(bytes.len() - at).min(to_boundary);
        record(&mut out, 0x00, (a & 0xFFFF) as u16, &bytes[at..at + n]);
        at += n;
    }
    record(&mut out, 0x01, 0, &[]);
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn records_carry_their_checksums_and_split_at_64_kib() {
        // The example of the Intel HEX specification (rev. A, 1988), p. 6:
        // the checksum of `:0300300002337A` is 0x1E.
        let hex = intel_hex(0x0030, &[0x02, 0x33, 0x7A]).unwrap();
        assert_eq!(hex, ":020000040000FA\n:0300300002337A1E\n:00000001FF\n");
        // Two bytes either side of a 64 KiB boundary: two data records, two
        // extended-address records.
        let hex = intel_hex(0x0800_FFFE, &[1, 2, 3, 4]).unwrap();
        assert_eq!(hex, ":020000040800F2\n:02FFFE000102FE\n:020000040801F1\n:020000000304F7\n:00000001FF\n");
        assert!(intel_hex(u32::MAX, &[0, 0]).is_none());
    }

    #[test]
    fn the_partition_address_is_the_firmwares() {
        let memory_x = include_str!("../../firmware/stm32g4/memory.x");
        let want = format!("GAINS : ORIGIN = {STM32G4_GAINS_ADDRESS:#010X}, LENGTH = {}K", STM32G4_GAINS_LEN / 1024).replace("0X", "0x");
        assert!(memory_x.contains(&want), "firmware/stm32g4/memory.x does not declare `{want}`");
    }
}

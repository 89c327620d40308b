//! A gain artifact in a controller's flash partition: a 4-byte little-endian
//! length, then the artifact, then whatever the flash held (erased 0xFF, or
//! the tail of a longer artifact flashed before). The length is what makes
//! the tail harmless: [`artifact::open`](super::artifact::open) decides from
//! the exact byte count whether a signature block follows, so a stale tail
//! read as part of the artifact would be refused (or, worse, read as a
//! signature). The firmware reads its partition with [`artifact_in`];
//! `exo-synth image` writes one with [`write`]. The partition's address and
//! size are the firmware's (`firmware/stm32g4/memory.x`).

use super::artifact::{ArtifactError, MAX_ARTIFACT_LEN};
use core::fmt;

/// Bytes before the artifact.
pub const LENGTH_PREFIX: usize = 4;
/// The smallest partition that holds any artifact this runtime accepts.
pub const MIN_PARTITION_LEN: usize = LENGTH_PREFIX + MAX_ARTIFACT_LEN;

/// Why a partition holds no artifact to decode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PartitionError {
    /// The length prefix is erased flash (0xFFFFFFFF): nothing was flashed.
    Empty,
    /// The length prefix is 0, larger than an artifact may be, or runs
    /// past the end of the partition.
    BadLength { declared: u32, partition: usize },
}

impl fmt::Display for PartitionError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Empty => write!(f, "the gains partition is empty (erased flash): flash an artifact with `exo-synth image`"),
            Self::BadLength { declared, partition } => write!(
                f,
                "the gains partition's length prefix says {declared} bytes, which is 0, over {MAX_ARTIFACT_LEN}, or past the partition's {partition} bytes"
            ),
        }
    }
}

/// The artifact's bytes in `partition` (not yet checked: decode them).
pub fn artifact_in(partition: &[u8]) -> Result<&[u8], PartitionError> {
    let Some(prefix) = partition.first_chunk::<LENGTH_PREFIX>() else {
        return Err(PartitionError::BadLength { declared: 0, partition: partition.len() });
    };
    let declared = u32::from_le_bytes(*prefix);
    if declared == u32::MAX {
        return Err(PartitionError::Empty);
    }
    let n = declared as usize;
    if n == 0 || n > MAX_ARTIFACT_LEN || LENGTH_PREFIX + n > partition.len() {
        return Err(PartitionError::BadLength { declared, partition: partition.len() });
    }
    Ok(&partition[LENGTH_PREFIX..LENGTH_PREFIX + n])
}

/// The partition image of `artifact` into `out`: the length prefix, then the
/// artifact; returns the bytes used (flash only those).
pub fn write(artifact: &[u8], out: &mut [u8]) -> Result<usize, ArtifactError> {
    if artifact.len() > MAX_ARTIFACT_LEN {
        return Err(ArtifactError::TooLong { len: artifact.len() });
    }
    let total = LENGTH_PREFIX + artifact.len();
    let dst = out.get_mut(..total).ok_or(ArtifactError::BufferTooSmall)?;
    dst[..LENGTH_PREFIX].copy_from_slice(&(artifact.len() as u32).to_le_bytes());
    dst[LENGTH_PREFIX..].copy_from_slice(artifact);
    Ok(total)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_artifact_comes_back_without_the_stale_tail_of_a_longer_one() {
        let mut flash = [0xFFu8; 64];
        // A longer artifact flashed before leaves its tail behind.
        flash[..40].fill(0xAB);
        let n = write(&[1, 2, 3, 4, 5], &mut flash).unwrap();
        assert_eq!(n, 9);
        assert_eq!(artifact_in(&flash).unwrap(), &[1, 2, 3, 4, 5]);
    }

    #[test]
    fn erased_zero_oversized_and_truncated_partitions_are_refused() {
        assert_eq!(artifact_in(&[0xFF; 64]), Err(PartitionError::Empty));
        assert_eq!(artifact_in(&[0, 0, 0, 0, 9]), Err(PartitionError::BadLength { declared: 0, partition: 5 }));
        assert_eq!(artifact_in(&[10, 0, 0, 0, 1, 2]), Err(PartitionError::BadLength { declared: 10, partition: 6 }));
        let over = (MAX_ARTIFACT_LEN as u32 + 1).to_le_bytes();
        let mut big = [0u8; MIN_PARTITION_LEN + 8];
        big[..4].copy_from_slice(&over);
        assert!(matches!(artifact_in(&big), Err(PartitionError::BadLength { .. })));
        assert!(matches!(artifact_in(&[1, 0]), Err(PartitionError::BadLength { .. })));
        assert_eq!(write(&[0; 8], &mut [0; 11]), Err(ArtifactError::BufferTooSmall));
    }
}

//! The versioned container of a gain artifact: header, body, CRC-32C
//! trailer and an optional Ed25519 signature. It knows nothing of what the
//! body holds ([`crate::core::gains`] does); it only frames bytes, refuses
//! damaged ones, and says who signed them.
//!
//! Layout (all integers little-endian; spec in `schemas/artifact.md`):
//!
//! | offset | size | field |
//! |---|---|---|
//! | 0  | 8  | magic `EXOGAINS` |
//! | 8  | 2  | format major |
//! | 10 | 2  | format minor |
//! | 12 | 4  | body length in bytes |
//! | 16 | 32 | SHA-256 of the canonicalised subject parameter file |
//! | 48 | n  | body (postcard) |
//! | 48+n | 4 | CRC-32C (Castagnoli) of bytes `0..48+n` |
//! | 52+n | 0 or 96 | signature: Ed25519 public key (32) and signature (64) of bytes `0..52+n` |
//!
//! A runtime refuses an artifact of another major version; a newer minor
//! version only adds meaning to reserved values and still decodes. A
//! signature that does not verify is damage, refused everywhere; whether an
//! unsigned artifact, or one signed by a key the controller does not trust,
//! may run is the host's decision ([`Origin`]).

use core::fmt;

/// The eight bytes every artifact starts with.
pub const MAGIC: [u8; 8] = *b"EXOGAINS";
/// Bumped when an older runtime could misread the body.
pub const FORMAT_MAJOR: u16 = 12;
/// Bumped for compatible additions.
pub const FORMAT_MINOR: u16 = 0;
/// Bytes before the body.
pub const HEADER_LEN: usize = 48;
/// Bytes after the body.
pub const TRAILER_LEN: usize = 4;
/// Bytes of the optional signature block: public key, then signature.
pub const SIGNATURE_LEN: usize = 32 + 64;
/// Largest artifact this runtime accepts, in bytes (eight modes with their
/// carried design model and certificate, signed, fit).
pub const MAX_ARTIFACT_LEN: usize = 16384;

const CRC32C: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISCSI);

/// Why an artifact's container was refused (its framing, checksum,
/// signature or encoding). What its body breaks, a rule or the load-time
/// proof, is the loader's [`crate::core::load::LoadError`]: the container
/// knows nothing of what it carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum ArtifactError {
    /// Fewer bytes than a header and trailer.
    TooShort { len: usize },
    /// More bytes than [`MAX_ARTIFACT_LEN`].
    TooLong { len: usize },
    /// The first eight bytes are not `EXOGAINS`.
    BadMagic,
    /// Another major format version.
    UnsupportedVersion { major: u16, minor: u16 },
    /// The header's body length does not match the bytes present (with
    /// or without a signature block).
    LengthMismatch { declared: usize, actual: usize },
    /// The CRC-32C trailer does not match.
    BadChecksum { stored: u32, computed: u32 },
    /// The signature block is there, but the signature does not verify
    /// with its key over the artifact's bytes.
    BadSignature,
    /// The body does not decode as postcard.
    Malformed,
    /// Unsigned, and the host requires a signature by a trusted key.
    Unsigned,
    /// Signed by a key the host does not trust (the key).
    UntrustedKey([u8; 32]),
    /// The output buffer is too small to encode into.
    BufferTooSmall,
}

impl fmt::Display for ArtifactError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::TooShort { len } => write!(f, "artifact too short: {len} bytes"),
            Self::TooLong { len } => {
                write!(f, "artifact too long: {len} bytes (max {MAX_ARTIFACT_LEN})")
            }
            Self::BadMagic => write!(f, "not a gain artifact (bad magic)"),
            Self::UnsupportedVersion { major, minor } => {
                write!(f, "artifact format {major}.{minor} is not supported (this runtime reads {FORMAT_MAJOR}.x)")
            }
            Self::LengthMismatch { declared, actual } => {
                write!(f, "artifact body length mismatch: header says {declared} bytes, {actual} present")
            }
            Self::BadChecksum { stored, computed } => {
                write!(f, "artifact checksum mismatch: stored {stored:#010x}, computed {computed:#010x}")
            }
            Self::BadSignature => write!(f, "artifact signature does not verify: the bytes were changed after signing"),
            Self::Malformed => write!(f, "artifact body is malformed"),
            Self::Unsigned => write!(f, "artifact is not signed, and this controller runs only artifacts signed by a trusted key"),
            Self::UntrustedKey(k) => {
                write!(f, "artifact is signed by key ")?;
                for b in &k[..8] {
                    write!(f, "{b:02x}")?;
                }
                write!(f, "…, which this controller does not trust")
            }
            Self::BufferTooSmall => write!(f, "output buffer too small for the artifact"),
        }
    }
}

/// Who signed an artifact.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Origin {
    /// No signature block.
    Unsigned,
    /// A valid signature by this public key.
    SignedBy([u8; 32]),
}

impl Origin {
    /// `Ok` when signed by one of `trusted`; otherwise why not.
    pub fn require_trusted(&self, trusted: &[[u8; 32]]) -> Result<(), ArtifactError> {
        match self {
            Origin::Unsigned => Err(ArtifactError::Unsigned),
            Origin::SignedBy(k) if trusted.contains(k) => Ok(()),
            Origin::SignedBy(k) => Err(ArtifactError::UntrustedKey(*k)),
        }
    }
}

/// A framed artifact whose checksum and signature (if any) hold.
#[derive(Debug, Clone, Copy)]
pub struct Opened<'a> {
    pub body: &'a [u8],
    pub digest: [u8; 32],
    pub origin: Origin,
}

/// Check framing (magic, version, length, CRC, signature) and return the
/// body, digest and origin.
pub fn open(bytes: &[u8]) -> Result<Opened<'_>, ArtifactError> {
    let len = bytes.len();
    if len < HEADER_LEN + TRAILER_LEN {
        return Err(ArtifactError::TooShort { len });
    }
    if len > MAX_ARTIFACT_LEN {
        return Err(ArtifactError::TooLong { len });
    }
    if bytes[0..8] != MAGIC {
        return Err(ArtifactError::BadMagic);
    }
    let major = u16::from_le_bytes([bytes[8], bytes[9]]);
    let minor = u16::from_le_bytes([bytes[10], bytes[11]]);
    let declared = u32::from_le_bytes([bytes[12], bytes[13], bytes[14], bytes[15]]) as usize;
    // Signed when exactly a signature block follows the declared body's CRC.
    let signed = declared.checked_add(HEADER_LEN + TRAILER_LEN + SIGNATURE_LEN) == Some(len);
    let end = if signed { len - SIGNATURE_LEN - TRAILER_LEN } else { len - TRAILER_LEN };
    // The checksum covers the version and length fields, so check it first:
    // a flipped bit anywhere is then reported as corruption, not as a
    // misleading "unsupported version".
    let stored = u32::from_le_bytes([bytes[end], bytes[end + 1], bytes[end + 2], bytes[end + 3]]);
    let computed = CRC32C.checksum(&bytes[..end]);
    if stored != computed {
        return Err(ArtifactError::BadChecksum { stored, computed });
    }
    if major != FORMAT_MAJOR {
        return Err(ArtifactError::UnsupportedVersion { major, minor });
    }
    let actual = end - HEADER_LEN;
    if declared != actual {
        return Err(ArtifactError::LengthMismatch { declared, actual });
    }
    let origin = if signed {
        let signed_part = &bytes[..end + TRAILER_LEN];
        let block = &bytes[end + TRAILER_LEN..];
        let mut key = [0u8; 32];
        key.copy_from_slice(&block[..32]);
        let mut signature = [0u8; 64];
        signature.copy_from_slice(&block[32..]);
        if !ed25519_verifies(&key, signed_part, &signature) {
            return Err(ArtifactError::BadSignature);
        }
        Origin::SignedBy(key)
    } else {
        Origin::Unsigned
    };
    let mut digest = [0u8; 32];
    digest.copy_from_slice(&bytes[16..48]);
    Ok(Opened { body: &bytes[HEADER_LEN..end], digest, origin })
}

/// Whether `signature` is `key`'s Ed25519 signature of `message` (RFC 8032,
/// cofactorless check `[S]B = R + [k]A`), with `S` canonical (`S < L`, as
/// RFC 8032 §5.1.7 requires, so a signature has one encoding) and `A` a
/// point of the curve. The verifier is `salty` (written for Cortex-M: its
/// verify needs 1.3 KB of stack, ed25519-compact's 5.9 KB, over the firmware's budget); the host
/// signs with ed25519-compact, so every signed-artifact test checks one
/// implementation against the other.
pub fn ed25519_verifies(key: &[u8; 32], message: &[u8], signature: &[u8; 64]) -> bool {
    let mut s = [0u8; 32];
    s.copy_from_slice(&signature[32..]);
    if !below_group_order(&s) {
        return false;
    }
    let Ok(public) = salty::PublicKey::try_from(key) else { return false };
    public.verify(message, &salty::Signature::from(signature)).is_ok()
}

/// The order of the base point, `L = 2²⁵² + 27742317777372353535851937790883648493`
/// (RFC 8032 §5.1), little-endian.
const GROUP_ORDER: [u8; 32] = [
    0xed, 0xd3, 0xf5, 0x5c, 0x1a, 0x63, 0x12, 0x58, 0xd6, 0x9c, 0xf7, 0xa2, 0xde, 0xf9, 0xde, 0x14, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0,
    0, 0, 0x10,
];

/// `s < L` for a little-endian `s`: a comparison from the top byte down
/// (salty's own `is_canonical` reduces the scalar, 5 KB of flash).
fn below_group_order(s: &[u8; 32]) -> bool {
    for i in (0..32).rev() {
        if s[i] != GROUP_ORDER[i] {
            return s[i] < GROUP_ORDER[i];
        }
    }
    false
}

/// Append the signature block to an unsigned artifact `bytes[..len]` in
/// `out` (which holds it); `sign` returns the Ed25519 signature of the
/// bytes it is given, made with the secret key of `public_key`. Returns the
/// signed length.
pub fn append_signature(
    out: &mut [u8],
    len: usize,
    public_key: &[u8; 32],
    sign: impl FnOnce(&[u8]) -> [u8; 64],
) -> Result<usize, ArtifactError> {
    let total = len + SIGNATURE_LEN;
    if total > MAX_ARTIFACT_LEN {
        return Err(ArtifactError::TooLong { len: total });
    }
    if out.len() < total {
        return Err(ArtifactError::BufferTooSmall);
    }
    let unsigned = open(&out[..len])?;
    if unsigned.origin != Origin::Unsigned {
        return Err(ArtifactError::Malformed);
    }
    let sig = sign(&out[..len]);
    out[len..len + 32].copy_from_slice(public_key);
    out[len + 32..total].copy_from_slice(&sig);
    Ok(total)
}

/// Frame `body` (written by `write_body` into the buffer it is given, which
/// returns the length used) with provenance `digest` into `out`; returns the
/// artifact's length.
pub fn seal(digest: &[u8; 32], out: &mut [u8], write_body: impl FnOnce(&mut [u8]) -> Option<usize>) -> Result<usize, ArtifactError> {
    if out.len() < HEADER_LEN + TRAILER_LEN {
        return Err(ArtifactError::BufferTooSmall);
    }
    let body_cap = out.len() - HEADER_LEN - TRAILER_LEN;
    let body_len = write_body(&mut out[HEADER_LEN..HEADER_LEN + body_cap]).ok_or(ArtifactError::BufferTooSmall)?;
    let total = HEADER_LEN + body_len + TRAILER_LEN;
    if total > MAX_ARTIFACT_LEN {
        return Err(ArtifactError::TooLong { len: total });
    }
    out[0..8].copy_from_slice(&MAGIC);
    out[8..10].copy_from_slice(&FORMAT_MAJOR.to_le_bytes());
    out[10..12].copy_from_slice(&FORMAT_MINOR.to_le_bytes());
    out[12..16].copy_from_slice(&(body_len as u32).to_le_bytes());
    out[16..48].copy_from_slice(digest);
    let end = HEADER_LEN + body_len;
    let crc = CRC32C.checksum(&out[..end]);
    out[end..end + TRAILER_LEN].copy_from_slice(&crc.to_le_bytes());
    Ok(total)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hex<const N: usize>(s: &str) -> [u8; N] {
        core::array::from_fn(|i| u8::from_str_radix(&s[2 * i..2 * i + 2], 16).unwrap())
    }

    /// RFC 8032 §7.1, TEST 1 (empty message) and TEST 2 (one byte 0x72).
    fn rfc8032() -> [([u8; 32], &'static [u8], [u8; 64]); 2] {
        [
            (
                hex("d75a980182b10ab7d54bfed3c964073a0ee172f3daa62325af021a68f707511a"),
                b"",
                hex("e5564300c360ac729086e2cc806e828a84877f1eb8e5d974d873e065224901555fb8821590a33bacc61e39701cf9b46bd25bf5f0595bbe24655141438e7a100b"),
            ),
            (
                hex("3d4017c3e843895a92b70aa74d1b7ebc9c982ccf2ec4968cc0cd55f12af4660c"),
                &[0x72],
                hex("92a009a9f0d4cab8720e820b5f642540a2b27b5416503f8fb3762223ebdb69da085ac1e43e15996e458f3613d0f11d8c387b2eaeb4302aeeb00d291612bb0c00"),
            ),
        ]
    }

    #[test]
    fn the_rfc_8032_vectors_verify_and_their_alterations_do_not() {
        for (key, message, signature) in rfc8032() {
            assert!(ed25519_verifies(&key, message, &signature));
            for byte in [0, 31, 32, 63] {
                let mut s = signature;
                s[byte] ^= 0x01;
                assert!(!ed25519_verifies(&key, message, &s), "signature byte {byte} changed");
            }
            let mut k = key;
            k[0] ^= 0x01;
            assert!(!ed25519_verifies(&k, message, &signature), "another key");
            assert!(!ed25519_verifies(&key, b"another message", &signature));
        }
    }

    #[test]
    fn a_non_canonical_s_is_refused() {
        // S + L encodes the same scalar mod L: the equation holds, the encoding is not canonical.
        let (key, message, signature) = rfc8032()[0];
        let mut s = signature;
        let mut carry = 0u16;
        for i in 0..32 {
            let v = s[32 + i] as u16 + GROUP_ORDER[i] as u16 + carry;
            s[32 + i] = v as u8;
            carry = v >> 8;
        }
        assert_eq!(carry, 0);
        assert!(!ed25519_verifies(&key, message, &s));
        // The comparison at its edges: L − 1 is below L, L and 2²⁵⁵ are not, 0 is.
        let mut below = GROUP_ORDER;
        below[0] -= 1;
        assert!(below_group_order(&below) && below_group_order(&[0; 32]));
        let mut top = [0u8; 32];
        top[31] = 0x80;
        assert!(!below_group_order(&GROUP_ORDER) && !below_group_order(&top));
        // Salty's own reduction agrees on every case here.
        for s in [below, [0; 32], GROUP_ORDER, top] {
            assert_eq!(below_group_order(&s), salty::Scalar::from(&s).is_canonical(), "{s:?}");
        }
    }

    #[test]
    fn a_key_off_the_curve_is_refused() {
        // y = 2 has no x on edwards25519 (x² = (y² − 1)/(d y² + 1) is not a square).
        let mut key = [0u8; 32];
        key[0] = 2;
        let (_, message, signature) = rfc8032()[0];
        assert!(salty::PublicKey::try_from(&key).is_err(), "y = 2 decompresses");
        assert!(!ed25519_verifies(&key, message, &signature));
    }

    #[test]
    fn a_signature_block_is_the_public_key_then_the_signature() {
        // RFC 8032 §5.1.5–5.1.6: a 32-byte public key and a 64-byte signature;
        // TEST 1's secret key signs a small artifact with salty's signer.
        let secret = hex::<32>("9d61b19deffd5a60ba844af492ec2cc44449c5697b326919703bac031cae7f60");
        let pair = salty::Keypair::from(&secret);
        let public = pair.public.to_bytes();
        assert_eq!(public, rfc8032()[0].0, "TEST 1's public key");
        let mut out = [0u8; 256];
        let unsigned = seal(&[7; 32], &mut out, |body| {
            body[..5].copy_from_slice(b"gains");
            Some(5)
        })
        .unwrap();
        let signed = append_signature(&mut out, unsigned, &public, |m| pair.sign(m).to_bytes()).unwrap();
        assert_eq!(signed, unsigned + 32 + 64);
        assert_eq!(&out[unsigned..unsigned + 32], &public);
        let opened = open(&out[..signed]).unwrap();
        assert_eq!((opened.body, opened.origin), (&b"gains"[..], Origin::SignedBy(public)));
        assert_eq!(open(&out[..unsigned]).unwrap().origin, Origin::Unsigned);
    }
}

//! Public-key files: the keys a controller trusts to sign artifacts.
//!
//! One line, `exo-ed25519-public-key <64 hex digits>`, optionally followed
//! by a comment after a space (who holds the secret key). `exo-synth keygen`
//! writes them next to the secret key; `exo-run --trusted-key FILE` reads
//! them. The secret key never leaves the machine that signs.

use std::format;
use std::string::String;

/// The first word of a public-key file.
pub const PUBLIC_KEY_TAG: &str = "exo-ed25519-public-key";

/// Lower-case hex of `bytes`.
pub fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// 32 bytes from exactly 64 hex digits.
pub fn parse_hex32(text: &str) -> Option<[u8; 32]> {
    if text.len() != 64 || !text.bytes().all(|b| b.is_ascii_hexdigit()) {
        return None;
    }
    let mut out = [0u8; 32];
    for (i, o) in out.iter_mut().enumerate() {
        *o = u8::from_str_radix(&text[2 * i..2 * i + 2], 16).ok()?;
    }
    Some(out)
}

/// The public key in a public-key file's text.
pub fn parse_public_key(text: &str) -> Result<[u8; 32], String> {
    let line = text.lines().next().unwrap_or("").trim();
    let mut words = line.split_whitespace();
    if words.next() != Some(PUBLIC_KEY_TAG) {
        return Err(format!("not an exo public-key file: the first word must be `{PUBLIC_KEY_TAG}`"));
    }
    let key = words.next().ok_or("the key (64 hex digits) is missing after the tag")?;
    let bytes = parse_hex32(key).ok_or("the key must be 64 hex digits")?;
    salty::PublicKey::try_from(&bytes).map_err(|_| String::from("the key is not an Ed25519 public key"))?;
    Ok(bytes)
}

/// A public-key file's text for `key`, with `comment`.
pub fn public_key_file(key: &[u8; 32], comment: &str) -> String {
    format!("{PUBLIC_KEY_TAG} {} {comment}\n", hex(key))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_written_key_reads_back_and_damage_is_named() {
        // RFC 8032 §7.1 TEST 1's public key.
        let key = parse_hex32("d75a980182b10ab7d54bfed3c964073a0ee172f3daa62325af021a68f707511a").unwrap();
        let text = public_key_file(&key, "lab signing key");
        assert_eq!(parse_public_key(&text), Ok(key));
        // 32 bytes that are no point of the curve (y = 2).
        let mut off = [0u8; 32];
        off[0] = 2;
        assert!(parse_public_key(&public_key_file(&off, "")).unwrap_err().contains("not an Ed25519 public key"));
        assert!(parse_public_key("ssh-ed25519 AAAA").unwrap_err().contains("first word"));
        assert!(parse_public_key(&format!("{PUBLIC_KEY_TAG} abcd")).unwrap_err().contains("64 hex"));
        assert!(parse_public_key(PUBLIC_KEY_TAG).unwrap_err().contains("missing"));
        assert_eq!(parse_hex32(&"zz".repeat(32)), None);
    }
}

// Linker scripts (cortex-m-rt's link.x with this crate's memory.x, defmt's
// defmt.x) and the trusted signing keys: EXO_TRUSTED_KEYS, a comma-separated
// list of the 64-hex-digit public keys `exo-synth keygen` prints (`key …`).
// Unset, the firmware is a development build that runs unsigned artifacts
// and says so at boot.
use std::fmt::Write;

fn main() {
    let out = std::path::PathBuf::from(std::env::var_os("OUT_DIR").unwrap());
    std::fs::copy("memory.x", out.join("memory.x")).unwrap();
    println!("cargo:rustc-link-search={}", out.display());
    println!("cargo:rustc-link-arg-bins=-Tlink.x");
    println!("cargo:rustc-link-arg-bins=-Tdefmt.x");
    println!("cargo:rerun-if-changed=memory.x");
    println!("cargo:rerun-if-env-changed=EXO_TRUSTED_KEYS");
    let keys = std::env::var("EXO_TRUSTED_KEYS").unwrap_or_default();
    let mut rs = String::from("/// The public keys whose signatures this build trusts.\npub const TRUSTED_KEYS: &[[u8; 32]] = &[\n");
    for key in keys.split(',').map(str::trim).filter(|k| !k.is_empty()) {
        assert!(key.len() == 64 && key.bytes().all(|b| b.is_ascii_hexdigit()), "EXO_TRUSTED_KEYS: `{key}` is not 64 hex digits");
        rs.push_str("    [");
        for i in 0..32 {
            write!(rs, "0x{}, ", &key[2 * i..2 * i + 2]).unwrap();
        }
        rs.push_str("],\n");
    }
    rs.push_str("];\n");
    std::fs::write(out.join("trusted_keys.rs"), rs).unwrap();
}

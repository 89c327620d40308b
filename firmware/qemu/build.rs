// The linker script: cortex-m-rt's link.x includes this crate's memory.x.
fn main() {
    let out = std::path::PathBuf::from(std::env::var_os("OUT_DIR").unwrap());
    std::fs::copy("memory.x", out.join("memory.x")).unwrap();
    println!("cargo:rustc-link-search={}", out.display());
    println!("cargo:rustc-link-arg-bins=-Tlink.x");
    println!("cargo:rerun-if-changed=memory.x");
    println!("cargo:rerun-if-env-changed=EXO_FIRMWARE_INPUTS");
    println!("cargo:rerun-if-env-changed=EXO_HOST_CHECKSUM");
    println!("cargo:rerun-if-env-changed=EXO_FIRMWARE_GAINS");
}

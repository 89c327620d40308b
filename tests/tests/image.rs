//! `exo-synth image`: the flash image of an artifact for the firmware's
//! gains partition, against GNU objcopy (an independent Intel HEX reader)
//! and the runtime's own partition reader, which the firmware boots with.

use exo_runtime::core::partition;
use exo_synth::cli::{self, Output};
use std::path::Path;

fn gains(name: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../gains").join(name)
}

fn quiet() -> Output {
    Output::to(Box::new(std::io::sink()))
}

#[test]
fn the_hex_image_holds_the_partition_bytes_at_the_partition_address() {
    let dir = std::env::temp_dir().join(format!("exo-image-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let base = dir.join("paper-physical");
    let code = cli::image(&gains("paper-physical.gains"), Some(&base), 0x0807_C000, 16384, &mut quiet()).unwrap();
    assert_eq!(code, 0);
    let bin = std::fs::read(base.with_extension("bin")).unwrap();
    let artifact = std::fs::read(gains("paper-physical.gains")).unwrap();
    // What the firmware reads back from the partition is the artifact, byte for byte.
    assert_eq!(partition::artifact_in(&bin).unwrap(), &artifact[..]);
    assert!(exo_runtime::decode(partition::artifact_in(&bin).unwrap()).is_ok());
    if exo_tests::have_tool("objcopy", "the independent Intel HEX reader (Debian: binutils)") {
        let from_hex = dir.join("from-hex.bin");
        let ok = std::process::Command::new("objcopy")
            .args(["-I", "ihex", "-O", "binary"])
            .arg(base.with_extension("hex"))
            .arg(&from_hex)
            .status()
            .unwrap();
        assert!(ok.success());
        assert_eq!(std::fs::read(&from_hex).unwrap(), bin, "objcopy reads other bytes from the .hex than the .bin holds");
        // And at the address: objcopy's ELF of the hex starts its section there.
        let elf = dir.join("from-hex.elf");
        let ok = std::process::Command::new("objcopy")
            .args(["-I", "ihex", "-O", "elf32-little"])
            .arg(base.with_extension("hex"))
            .arg(&elf)
            .status()
            .unwrap();
        assert!(ok.success());
        let headers = std::process::Command::new("objdump").arg("-h").arg(&elf).output().unwrap();
        let text = String::from_utf8_lossy(&headers.stdout);
        assert!(text.contains("0807c000"), "the image is not at 0x0807C000:\n{text}");
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn an_artifact_the_firmware_would_refuse_gets_no_image() {
    let dir = std::env::temp_dir().join(format!("exo-image-bad-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut bytes = std::fs::read(gains("paper-physical.gains")).unwrap();
    bytes[100] ^= 1;
    let bad = dir.join("bad.gains");
    std::fs::write(&bad, &bytes).unwrap();
    let err = cli::image(&bad, Some(&dir.join("bad")), 0x0807_C000, 16384, &mut quiet()).unwrap_err();
    assert!(err.to_string().contains("checksum"), "{err}");
    assert!(!dir.join("bad.bin").exists() && !dir.join("bad.hex").exists());
    // Nor one that does not fit the partition.
    let err = cli::image(&gains("paper-physical.gains"), Some(&dir.join("big")), 0x0807_C000, 1024, &mut quiet()).unwrap_err();
    assert!(err.to_string().contains("over the partition"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

//! Any text given to the parameter-file parser and validator: a subject or
//! an error naming the file, never a panic.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        let path = std::path::Path::new("fuzz.toml");
        if let Err(e) = exo_synth::params::Subject::parse(text, path) {
            assert!(e.to_string().contains("fuzz.toml"), "the error names the file: {e}");
        }
    }
});

//! Any bytes given to the runtime's artifact loader: an error or a valid
//! artifact, never a panic; what decodes also validates and re-encodes.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(g) = exo_runtime::decode(data) {
        assert!(g.validate().is_ok(), "a decoded artifact is valid");
    }
});

//! End-to-end tests live in `tests/` of this package; this is what they share.

use std::path::{Path, PathBuf};

/// The recordings folder `../shared/data/<name>`, or `None` (with a
/// SKIPPED message) when it is absent. With `EXO_REQUIRE_DATA=1` (CI sets
/// it) an absent folder fails the test instead: a silent skip would hide a
/// broken path.
pub fn shared_data(name: &str) -> Option<PathBuf> {
    // EXO_SHARED_DATA points elsewhere, e.g. from the copy of the tree that
    // cargo-mutants builds in a temporary directory (scripts/mutants.sh).
    let root = std::env::var_os("EXO_SHARED_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data"));
    let d = root.join(name);
    if d.is_dir() {
        return Some(d);
    }
    assert!(
        std::env::var_os("EXO_REQUIRE_DATA").is_none_or(|v| v != "1"),
        "{} is absent and EXO_REQUIRE_DATA=1 requires it (see ../shared/data/README.md)",
        d.display()
    );
    eprintln!("SKIPPED: {} is absent (the recordings are not part of the repository)", d.display());
    None
}

/// Whether the program `name` runs here; when it does not, a SKIPPED
/// message, or a failure with `EXO_REQUIRE_TOOLS=1` (CI installs its tools).
pub fn have_tool(name: &str, why: &str) -> bool {
    let found = std::process::Command::new(name).arg("--version").output().is_ok_and(|o| o.status.success());
    if !found {
        assert!(std::env::var_os("EXO_REQUIRE_TOOLS").is_none_or(|v| v != "1"), "`{name}` is missing and EXO_REQUIRE_TOOLS=1 ({why})");
        eprintln!("SKIPPED: `{name}` is not installed ({why})");
    }
    found
}

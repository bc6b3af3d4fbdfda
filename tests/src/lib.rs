//! Helpers shared by the cross-process and HIL tests: where the release binaries are, and
//! whether `rodyman hil` can run here.

use std::path::{Path, PathBuf};
use std::process::Command;

/// The workspace root.
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ has a parent")
        .to_path_buf()
}

/// A release binary of the workspace; panics with the command to build it when missing.
pub fn bin(name: &str) -> PathBuf {
    let p = root().join("target/release").join(name);
    assert!(
        p.is_file(),
        "{} missing: run `cargo build --release --workspace --bins` first",
        p.display()
    );
    p
}

/// `Some(mode)` (`native` or `vm`) where `rodyman hil` can run, `None` (reason printed) where
/// it cannot.
pub fn hil_mode() -> Option<String> {
    let out = Command::new(bin("rodyman"))
        .args(["hil", "--probe"])
        .output()
        .expect("rodyman runs");
    if out.status.success() {
        Some(String::from_utf8_lossy(&out.stdout).trim().to_owned())
    } else {
        eprintln!(
            "SKIPPED: neither native vcan nor the HIL VM is available: {}",
            String::from_utf8_lossy(&out.stderr).trim()
        );
        None
    }
}

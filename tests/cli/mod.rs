//! Helpers the command-line tests share: running the real binary, reading its JSON outputs, and
//! finding the third-party data in `../shared/data` (skipping, with a message, when it is absent).

#![allow(dead_code)] // each test crate uses its own subset

use std::path::{Path, PathBuf};
use std::process::Command;

/// Run `skelcap` with `args`; panics with its stderr unless it succeeds. Returns its stdout.
pub fn skelcap(args: &[&str]) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_skelcap")).args(args).output().expect("run skelcap");
    assert!(out.status.success(), "skelcap {args:?} failed: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stdout).into_owned()
}

pub fn read_json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))).unwrap()
}

/// `../shared/data/c3d/NAME` when present; else prints why the test skips and returns None.
pub fn shared_c3d(name: &str) -> Option<PathBuf> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/c3d").join(name);
    if path.exists() {
        Some(path)
    } else {
        eprintln!("skipping: {} not found (../shared/data is absent)", path.display());
        None
    }
}

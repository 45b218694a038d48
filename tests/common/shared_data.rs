//! Finding the third-party data in `../shared/data`. A fresh clone without it still passes: the
//! tests that need it skip with a message. CI sets `SKELCAP_REQUIRE_DATA=1`, and then a missing
//! file fails the test instead, so a data test can never pass there by not running.

use std::path::{Path, PathBuf};

/// `../shared/data/REL` when it exists; else None after printing why the test skips, or a panic
/// when `SKELCAP_REQUIRE_DATA=1`.
pub fn shared_data(rel: &str) -> Option<PathBuf> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data").join(rel);
    if path.exists() {
        return Some(path);
    }
    if std::env::var("SKELCAP_REQUIRE_DATA").as_deref() == Ok("1") {
        panic!("SKELCAP_REQUIRE_DATA=1 but {} is missing", path.display());
    }
    eprintln!("skipping: {} not found (../shared/data is absent)", path.display());
    None
}

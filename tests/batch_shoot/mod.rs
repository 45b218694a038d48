//! The small shoot the `skelcap batch` tests run on: CMU subject 135's skeleton (its ASF) in a
//! shortened gym routine (1,000 frames: 12 of 13 key joints located in 3 s) and three short takes
//! of the fast routine (240 frames each, noise seeds 2-4), as `skelcap simulate` films them.

use std::path::{Path, PathBuf};

use super::cli::{shared_c3d, skelcap};

/// The capture takes of [`small_shoot`], in folder-name order.
pub const CAPTURE_TAKES: [&str; 3] = ["fast_2", "fast_3", "fast_4"];

/// Write the small shoot into `dir/shoot` (truth beside it, in `dir/truth`) and return its path;
/// None (with a message) when ../shared/data is absent.
pub fn small_shoot(dir: &Path) -> Option<PathBuf> {
    let asf = shared_c3d("cmu/135.asf")?;
    let asf = asf.to_str().unwrap();
    let shoot = dir.join("shoot");
    let film = |name: &str, routine: &str, frames: &str, seed: &str| {
        let (take, truth) = (shoot.join(name), dir.join("truth").join(name));
        let (take, truth) = (take.to_str().unwrap(), truth.to_str().unwrap());
        skelcap(&[
            "simulate",
            "--skeleton",
            asf,
            "--routine",
            routine,
            "--frames",
            frames,
            "--seed",
            seed,
            "--out",
            take,
            "--truth",
            truth,
        ]);
    };
    film("gym", "gym", "1000", "1");
    for (k, name) in CAPTURE_TAKES.iter().enumerate() {
        film(name, "fast", "240", &(k + 2).to_string());
    }
    Some(shoot)
}

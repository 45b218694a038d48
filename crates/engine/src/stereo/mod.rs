//! Stereo reconstruction (§3.1.1): pairwise matching of 2-D centroids along epipolar lines,
//! trinocular confirmation by reprojection into the other views, binocular matches flagged for
//! confirmation.

pub mod triangulation;

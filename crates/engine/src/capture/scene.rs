//! The frame being captured ([`Scene`]): its undistorted centroids and their spatial index (which
//! records the centroids the steps claim), the skeleton predicted for it with its body solids,
//! and the lone views step 5 placed markers on.

use crate::capture::body_solids::PosedBody;
use crate::geometry::camera::Camera;
use crate::io::centroids::Centroids;
use crate::skeleton::kinematics::JointFrames;
use crate::stereo::triangulation::FrameIndex;

/// This frame's observations and prediction.
pub(super) struct Scene {
    /// The frame's centroids, undistorted, numbered from 0.
    pub(super) undistorted: Centroids,
    /// Index in the pushed store of the loaded frame's first centroid.
    pub(super) frame_base: usize,
    pub(super) index: FrameIndex,
    /// The predicted posture's joint frames …
    pub(super) predicted_frames: JointFrames,
    /// … and its body solids (the visibility and occlusion checks).
    pub(super) body: PosedBody,
    /// Per marker, the lone view step 5 placed it on in this frame (camera, centroid).
    pub(super) lone_views: Vec<Option<(u16, u32)>>,
}

impl Scene {
    pub(super) fn new(markers: usize, cameras: usize) -> Self {
        Self {
            undistorted: Centroids::with_capacity(cameras, 0),
            frame_base: 0,
            index: FrameIndex::default(),
            predicted_frames: JointFrames::default(),
            body: PosedBody::default(),
            lone_views: vec![None; markers],
        }
    }

    /// Undistort frame `frame` of `raw` into the one-frame working store and index it.
    pub(super) fn load_frame(&mut self, cameras: &[Camera], raw: &Centroids, frame: usize) {
        let mut store = Centroids::with_capacity(cameras.len(), raw.frame_range(frame).len());
        for (c, camera) in cameras.iter().enumerate() {
            store.push_cell(raw.points(frame, c).map(|p| camera.undistort_pixel(p)));
        }
        self.undistorted = store;
        self.frame_base = raw.frame_range(frame).start;
        self.index.build(cameras, &self.undistorted, 0);
    }
}

//! The GUI's "Auto-label" (issue 21): the open take's first frame labelled from the loaded
//! subject by the engine's automatic labelling ([`skelcap_engine::capture::auto_label`], the same
//! call `skelcap capture` makes on a take without labels), as first-frame label decisions.
//!
//! In: the session (a take of cameras and centroids, or a file of 3-D points) and the subject.
//! Out: the labels found and what the search measured, or the engine's refusal (a subject that is
//! not this performer, or another marker set), whose text is shown as the error. Only the first
//! frame is searched, since the labels the application keeps are first-frame labels; the
//! labelling dialog then lists the points and names the search left.

use crate::gui::project::LabelDecision;
use crate::gui::session::Session;
use skelcap_engine::calibration::subject::Subject;
use skelcap_engine::capture::auto_label::{auto_label, triangulate_frame, AutoLabelConfig, AutoLabelError, AutoLabels, FramePoints};
use skelcap_engine::capture::CaptureConfig;

/// The session's first-frame points as the automatic labelling reads them.
fn first_frame_points(session: &Session, config: &CaptureConfig) -> FramePoints {
    match &session.points_input {
        // 3-D input: its own points, whose noise the subject's spreads already hold.
        Some(points) => FramePoints { points: points.frame(0).iter().copied().filter(|p| p.is_finite()).collect(), sigma_mm: 0.0 },
        None => triangulate_frame(&session.take.cameras, &session.take.centroids, 0, config),
    }
}

/// Label the session's first frame from `subject`.
pub fn auto_label_first_frame(session: &Session, subject: &Subject) -> Result<(Vec<LabelDecision>, AutoLabels), AutoLabelError> {
    let config = CaptureConfig::default();
    let points = first_frame_points(session, &config);
    let found = auto_label(subject, 0..1, &mut |_| points.clone(), &config, &AutoLabelConfig::default())?;
    let labels = found
        .labels
        .iter()
        .map(|l| LabelDecision { marker: l.marker.clone(), joint: l.joint.clone(), position: l.position.to_array() })
        .collect();
    Ok((labels, found))
}

//! The skeleton's opinion of a binocular match, for the confirm dialog and the review.
//!
//! In: the open session, the subject (the run's fitted one, else the loaded or calibrated one),
//! the run and one of its decisions. Out: an [`Opinion`]: a sentence for the user with its
//! figures, and whether it recommends accepting the match. Algorithm: the subject is fitted to the
//! frame's other observed markers ([`skelcap_engine::capture::skeleton_opinion`]) and the
//! candidate compared with where the fitted skeleton carries each marker; a point the capture
//! bound onto its joint sphere is judged where its own two views place it.

use glam::DVec2;

use crate::gui::session::{RunResult, Session};
use skelcap_engine::calibration::subject::Subject;
use skelcap_engine::io::trajectories::{Ident, Source};
use skelcap_engine::tracking::Decision;

/// What the skeleton says about one decision.
#[derive(Debug, Clone, PartialEq)]
pub struct Opinion {
    /// For the user, with its figures.
    pub text: String,
    /// Some(true): accept recommended, Some(false): reject recommended; None: the skeleton has no
    /// opinion (no subject, no position, no views kept).
    pub accept: Option<bool>,
}

impl Opinion {
    fn none(text: impl Into<String>) -> Self {
        Self { text: text.into(), accept: None }
    }
}

/// The skeleton's opinion of `decision` of `run` (see the module doc). `loaded` is the subject
/// loaded or calibrated in the app, used when the run fitted none.
pub fn skeleton_opinion(session: &Session, loaded: Option<&Subject>, run: &RunResult, decision: &Decision) -> Opinion {
    let fitted = run.skeleton.as_deref();
    let Some(subject) = fitted.map(|k| k.subject.as_ref()).or(loaded) else {
        return Opinion::none("no subject: load or calibrate one (Subject…, Calibrate subject) for the skeleton's opinion");
    };
    let Some(claimed) = subject.marker_index(&decision.marker) else {
        return Opinion::none(format!("subject {} has no marker {}: no opinion", subject.name, decision.marker));
    };
    let f = decision.frame.saturating_sub(run.trajectories.first_frame);
    let Some(sample) = run.trajectories.marker_index(&decision.marker).and_then(|m| run.trajectories.get(f, m)) else {
        return Opinion::none("the marker has no position in this frame: no opinion");
    };
    if sample.ident == Ident::Predicted {
        return Opinion::none(format!(
            "capture withdrew this match in frame {} (the fitted skeleton or the joint sphere disowned it): {} is only predicted there",
            decision.frame, decision.marker
        ));
    }
    // A point the capture bound onto its joint sphere is judged where its two views put it.
    let mut candidate = sample.position;
    let mut note = "";
    if sample.source == Source::Bound {
        let m = run.trajectories.marker_index(&decision.marker);
        let observations: Vec<(usize, DVec2)> = m
            .and_then(|m| run.support(f, m))
            .map(|s| {
                s.views
                    .iter()
                    .filter(|&&(_, i)| (i as usize) < session.undistorted.len())
                    .map(|&(c, i)| (c as usize, session.undistorted.point(i as usize)))
                    .collect()
            })
            .unwrap_or_default();
        let cameras = &session.take.cameras;
        match skelcap_engine::stereo::triangulation::triangulate_linear(cameras, &observations)
            .and_then(|x| skelcap_engine::stereo::triangulation::refine(cameras, &observations, x, 10))
        {
            Some(x) if observations.len() >= 2 => {
                candidate = x;
                note = "the point as its views place it, before capture bound it to its joint sphere: ";
            }
            _ => return Opinion::none("capture bound the point to its joint sphere and its views are not kept: no opinion"),
        }
    }
    let frame = run.trajectories.frame(f);
    let observed: Vec<(usize, skelcap_engine::io::trajectories::MarkerSample)> =
        run.trajectories.marker_names.iter().zip(frame).filter_map(|(name, s)| Some((subject.marker_index(name)?, (*s)?))).collect();
    // The capture's own fitted posture of the frame is the best start (only when the subject is
    // the run's: another subject's posture is none).
    let start = fitted.and_then(|k| k.poses.get(f));
    let config = skelcap_engine::capture::CaptureConfig::default();
    match skelcap_engine::capture::skeleton_opinion(subject, &config, &observed, start, claimed, candidate) {
        Ok(o) => {
            Opinion { text: format!("{note}{}", describe_opinion(&o, subject, claimed)), accept: Some(o.recommends_accepting(claimed)) }
        }
        Err(e) => Opinion::none(format!("no opinion: {e}")),
    }
}

/// The skeleton's opinion as the binocular dialog shows it.
pub fn describe_opinion(o: &skelcap_engine::capture::SkeletonOpinion, subject: &Subject, claimed: usize) -> String {
    let name = |m: usize| subject.markers.get(m).map_or("?", |k| k.name.as_str());
    let verdict = if o.recommends_accepting(claimed) { "accept recommended" } else { "reject recommended" };
    let gate = format!(
        "search radius {:.1} mm, {:.1} mm off its joint sphere (gate {:.1} mm)",
        o.search_radius_mm, o.off_sphere_mm, o.sphere_gate_mm
    );
    if o.nearest_marker == claimed {
        format!(
            "nearest model marker {} at {:.1} mm, {} its gates ({gate}); fitted to {} other markers: {verdict}",
            name(claimed),
            o.nearest_distance_mm,
            if o.within_gate { "within" } else { "outside" },
            o.fitted_markers
        )
    } else {
        format!(
            "nearest model marker {} at {:.1} mm, not {} (at {:.1} mm; {gate}); fitted to {} other markers: {verdict}",
            name(o.nearest_marker),
            o.nearest_distance_mm,
            name(claimed),
            o.claimed_distance_mm,
            o.fitted_markers
        )
    }
}

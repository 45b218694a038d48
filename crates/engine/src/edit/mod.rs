//! The animator's edits on labelled trajectories: unlabel, relabel, swap two labels, delete, and
//! gap fill, each over a range of frames.
//!
//! In: [`Trajectories`] (a run's labelled marker positions with their source), a list of
//! [`Edit`]s in the order the user made them, and what a fill may need besides the trajectories
//! ([`EditContext`]: the fitted skeleton's poses and the subject's marker offsets). Out: the
//! trajectories with every edit applied in order, and per edit an [`EditOutcome`] (samples
//! changed, frames filled and left unfilled, samples unlabelled) or the [`EditError`] that made
//! it not apply.
//!
//! An edit is a small, serialisable decision naming markers by name and frames by their take
//! numbers, never by index: applied again to the trajectories of a new run of the same take (a
//! re-run of capture after other decisions changed), it does the same thing to the same markers
//! and frames. The application keeps the edits with its other decisions, so undo and redo walk
//! them and a re-run re-applies them.
//!
//! - [`Edit::Unlabel`], [`Edit::Delete`]: the marker's samples in the range go. An unlabelled
//!   sample is handed back ([`EditOutcome::unlabelled`]: the observation stays, anonymous); a
//!   deleted one is dropped.
//! - [`Edit::Relabel`]: `from`'s samples in the range become `to`'s; a sample `to` had in those
//!   frames is unlabelled (handed back), never silently lost.
//! - [`Edit::Swap`]: the two markers exchange their samples frame by frame.
//! - [`Edit::Fill`]: every frame of the range where the marker is not observed (no sample, or a
//!   capture's `predicted` one), by one of the
//!   [`FillMethod`]s of [`gap_fill`] (spline, pattern from a neighbour, rigid body, skeleton).
//!   A filled sample rests on no camera view: `source` and `ident` are `predicted`, `views` 0
//!   (take-format.md's closed set; the outcome counts what the fill placed).
//!
//! Relabel, swap, unlabel and delete move samples unchanged (position, source, ident, views).

pub mod gap_fill;

use serde::{Deserialize, Serialize};

use crate::io::trajectories::{MarkerSample, Trajectories};

pub use gap_fill::{FillError, FillMethod, SkeletonMotion};

/// Frames `start..end` in the take's numbering (end exclusive), as `--frames A..B` counts them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct FrameSpan {
    pub start: usize,
    pub end: usize,
}

impl FrameSpan {
    pub fn new(start: usize, end: usize) -> Self {
        Self { start, end }
    }

    /// The stored frame indices of `trajectories` the span covers (clipped to what is stored).
    pub fn stored(self, trajectories: &Trajectories) -> std::ops::Range<usize> {
        let (first, n) = (trajectories.first_frame, trajectories.frame_count());
        let start = self.start.saturating_sub(first).min(n);
        let end = self.end.saturating_sub(first).min(n).max(start);
        start..end
    }

    pub fn len(self) -> usize {
        self.end.saturating_sub(self.start)
    }

    pub fn is_empty(self) -> bool {
        self.len() == 0
    }
}

impl std::fmt::Display for FrameSpan {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}..{}", self.start, self.end)
    }
}

/// One edit the user made over a range of frames (saved by its `op` name).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "op", rename_all = "snake_case")]
pub enum Edit {
    /// The marker's samples in `frames` lose their label (the observations stay, anonymous).
    Unlabel { marker: String, frames: FrameSpan },
    /// `from`'s samples in `frames` become `to`'s.
    Relabel { from: String, to: String, frames: FrameSpan },
    /// Markers `a` and `b` exchange their samples in `frames`.
    Swap { a: String, b: String, frames: FrameSpan },
    /// The marker's samples in `frames` are deleted.
    Delete { marker: String, frames: FrameSpan },
    /// The frames of `frames` where the marker is not observed (no sample, or a predicted one)
    /// are filled by `method`.
    Fill { marker: String, frames: FrameSpan, method: FillMethod },
}

impl Edit {
    pub fn frames(&self) -> FrameSpan {
        match self {
            Edit::Unlabel { frames, .. }
            | Edit::Relabel { frames, .. }
            | Edit::Swap { frames, .. }
            | Edit::Delete { frames, .. }
            | Edit::Fill { frames, .. } => *frames,
        }
    }

    /// A one-line description ("swap LFHD and RFHD over frames 120..180"), for the undo history.
    pub fn describe(&self) -> String {
        match self {
            Edit::Unlabel { marker, frames } => format!("unlabel {marker} over frames {frames}"),
            Edit::Relabel { from, to, frames } => format!("relabel {from} as {to} over frames {frames}"),
            Edit::Swap { a, b, frames } => format!("swap {a} and {b} over frames {frames}"),
            Edit::Delete { marker, frames } => format!("delete {marker} over frames {frames}"),
            Edit::Fill { marker, frames, method } => format!("fill {marker} over frames {frames} by {}", method.describe()),
        }
    }
}

/// What the edits may need besides the trajectories.
#[derive(Debug, Clone, Copy, Default)]
pub struct EditContext<'a> {
    /// The run's fitted skeleton (a capture or calibration run); None: skeleton fills refuse.
    pub skeleton: Option<SkeletonMotion<'a>>,
}

/// A sample an edit took off its marker without deleting it: the observation is still there,
/// without a label.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UnlabelledSample {
    /// Stored frame index.
    pub frame: usize,
    /// The marker (index into the trajectories' names) it belonged to.
    pub was: usize,
    pub sample: MarkerSample,
}

/// What one edit did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct EditOutcome {
    /// Marker samples set, moved or removed.
    pub changed: usize,
    /// Frames a fill gave a sample.
    pub filled: usize,
    /// Frames of the range a fill could not fill (no neighbour on either side, the donor or too
    /// few cluster markers missing there).
    pub unfilled: usize,
    /// Samples taken off their marker without being deleted.
    pub unlabelled: Vec<UnlabelledSample>,
}

/// Why an edit does not apply (to these trajectories: a re-run may lack a marker it names).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EditError {
    #[error("no marker `{marker}` in these trajectories")]
    UnknownMarker { marker: String },
    #[error("`{marker}` named twice: an edit between two markers needs two different ones")]
    SameMarker { marker: String },
    #[error("frames {frames} hold none of these trajectories' frames {first}..{end}")]
    OutsideFrames { frames: FrameSpan, first: usize, end: usize },
    #[error(transparent)]
    Fill(#[from] FillError),
}

/// Apply `edit` to `trajectories`.
pub fn apply_edit(trajectories: &mut Trajectories, edit: &Edit, context: &EditContext) -> Result<EditOutcome, EditError> {
    let span = edit.frames();
    let frames = span.stored(trajectories);
    if frames.is_empty() {
        let (first, end) = (trajectories.first_frame, trajectories.first_frame + trajectories.frame_count());
        return Err(EditError::OutsideFrames { frames: span, first, end });
    }
    let index = |name: &str| trajectories.marker_index(name).ok_or_else(|| EditError::UnknownMarker { marker: name.to_string() });
    let two = |a: &str, b: &str| -> Result<(usize, usize), EditError> {
        let (i, j) = (index(a)?, index(b)?);
        if i == j {
            return Err(EditError::SameMarker { marker: a.to_string() });
        }
        Ok((i, j))
    };
    let mut outcome = EditOutcome::default();
    match edit {
        Edit::Unlabel { marker, .. } | Edit::Delete { marker, .. } => {
            let m = index(marker)?;
            let keep = matches!(edit, Edit::Unlabel { .. });
            for f in frames {
                if let Some(sample) = trajectories.get(f, m).copied() {
                    trajectories.set(f, m, None);
                    outcome.changed += 1;
                    if keep {
                        outcome.unlabelled.push(UnlabelledSample { frame: f, was: m, sample });
                    }
                }
            }
        }
        Edit::Relabel { from, to, .. } => {
            let (a, b) = two(from, to)?;
            for f in frames {
                let Some(sample) = trajectories.get(f, a).copied() else { continue };
                if let Some(displaced) = trajectories.get(f, b).copied() {
                    outcome.unlabelled.push(UnlabelledSample { frame: f, was: b, sample: displaced });
                }
                trajectories.set(f, b, Some(sample));
                trajectories.set(f, a, None);
                outcome.changed += 1;
            }
        }
        Edit::Swap { a, b, .. } => {
            let (i, j) = two(a, b)?;
            for f in frames {
                let (x, y) = (trajectories.get(f, i).copied(), trajectories.get(f, j).copied());
                if x.is_some() || y.is_some() {
                    trajectories.set(f, i, y);
                    trajectories.set(f, j, x);
                    outcome.changed += 1;
                }
            }
        }
        Edit::Fill { marker, method, .. } => {
            let m = index(marker)?;
            let (filled, unfilled) = gap_fill::fill(trajectories, m, frames, method, context.skeleton)?;
            outcome.filled = filled;
            outcome.unfilled = unfilled;
            outcome.changed = filled;
        }
    }
    Ok(outcome)
}

/// Apply `edits` in order, each to the result of the ones before; an edit that does not apply
/// leaves the trajectories as they were and reports why.
pub fn apply_edits(trajectories: &mut Trajectories, edits: &[Edit], context: &EditContext) -> Vec<Result<EditOutcome, EditError>> {
    edits.iter().map(|edit| apply_edit(trajectories, edit, context)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::trajectories::{Ident, Source};
    use glam::DVec3;

    fn sample(x: f64, source: Source) -> Option<MarkerSample> {
        Some(MarkerSample { position: DVec3::new(x, 0.0, 0.0), source, ident: Ident::Tracked, views: 3 })
    }

    /// Markers A, B, C over take frames 100..106; A at x = frame, B at x = 1000 + frame, C
    /// only in frames 102 and 103 (binocular).
    fn three() -> Trajectories {
        let mut t = Trajectories::new(vec!["A".into(), "B".into(), "C".into()], 100, 6, 100.0);
        for f in 0..6 {
            t.set(f, 0, sample(100.0 + f as f64, Source::Trinocular));
            t.set(f, 1, sample(1100.0 + f as f64, Source::Trinocular));
        }
        t.set(2, 2, sample(-2.0, Source::Binocular));
        t.set(3, 2, sample(-3.0, Source::Binocular));
        t
    }

    fn x(t: &Trajectories, f: usize, m: usize) -> Option<f64> {
        t.get(f, m).map(|s| s.position.x)
    }

    fn column(t: &Trajectories, m: usize) -> Vec<Option<f64>> {
        (0..t.frame_count()).map(|f| x(t, f, m)).collect()
    }

    #[test]
    fn swap_exchanges_exactly_the_range_and_keeps_each_sample_whole() {
        let mut t = three();
        let out =
            apply_edit(&mut t, &Edit::Swap { a: "A".into(), b: "C".into(), frames: FrameSpan::new(101, 104) }, &EditContext::default())
                .unwrap();
        assert_eq!(out.changed, 3);
        assert_eq!(column(&t, 0), [Some(100.0), None, Some(-2.0), Some(-3.0), Some(104.0), Some(105.0)]);
        assert_eq!(column(&t, 2), [None, Some(101.0), Some(102.0), Some(103.0), None, None]);
        assert_eq!(t.get(2, 0).unwrap().source, Source::Binocular);
        assert_eq!(t.get(2, 2).unwrap().source, Source::Trinocular);
        // Swapping back restores the trajectories exactly.
        apply_edit(&mut t, &Edit::Swap { a: "C".into(), b: "A".into(), frames: FrameSpan::new(101, 104) }, &EditContext::default())
            .unwrap();
        assert_eq!(t, three());
    }

    #[test]
    fn relabel_moves_samples_and_hands_back_what_it_displaced() {
        let mut t = three();
        let out = apply_edit(
            &mut t,
            &Edit::Relabel { from: "C".into(), to: "A".into(), frames: FrameSpan::new(0, 1000) },
            &EditContext::default(),
        )
        .unwrap();
        assert_eq!(out.changed, 2);
        assert_eq!(column(&t, 2), [None; 6]);
        assert_eq!(column(&t, 0), [Some(100.0), Some(101.0), Some(-2.0), Some(-3.0), Some(104.0), Some(105.0)]);
        let displaced: Vec<(usize, usize, f64)> = out.unlabelled.iter().map(|u| (u.frame, u.was, u.sample.position.x)).collect();
        assert_eq!(displaced, [(2, 0, 102.0), (3, 0, 103.0)]);
    }

    #[test]
    fn unlabel_keeps_the_observations_and_delete_drops_them() {
        let context = EditContext::default();
        let mut t = three();
        let out = apply_edit(&mut t, &Edit::Unlabel { marker: "B".into(), frames: FrameSpan::new(104, 106) }, &context).unwrap();
        assert_eq!((out.changed, out.unlabelled.len()), (2, 2));
        assert_eq!(out.unlabelled[1].sample, three().get(5, 1).copied().unwrap());
        assert_eq!(column(&t, 1), [Some(1100.0), Some(1101.0), Some(1102.0), Some(1103.0), None, None]);
        let out = apply_edit(&mut t, &Edit::Delete { marker: "B".into(), frames: FrameSpan::new(100, 102) }, &context).unwrap();
        assert_eq!((out.changed, out.unlabelled.len()), (2, 0));
        assert_eq!(column(&t, 1), [None, None, Some(1102.0), Some(1103.0), None, None]);
        // The other markers are untouched.
        assert_eq!(column(&t, 0), column(&three(), 0));
    }

    #[test]
    fn edits_name_markers_and_frames_so_a_new_run_gets_the_same_edit() {
        // A re-run with the markers in another order and one frame more at the start.
        let edits = vec![
            Edit::Swap { a: "A".into(), b: "B".into(), frames: FrameSpan::new(102, 104) },
            Edit::Delete { marker: "A".into(), frames: FrameSpan::new(105, 106) },
        ];
        let mut first = three();
        assert!(apply_edits(&mut first, &edits, &EditContext::default()).iter().all(Result::is_ok));
        let mut rerun = Trajectories::new(vec!["B".into(), "A".into()], 99, 7, 100.0);
        for f in 0..7 {
            rerun.set(f, 1, sample(99.0 + f as f64, Source::Trinocular));
            rerun.set(f, 0, sample(1099.0 + f as f64, Source::Trinocular));
        }
        assert!(apply_edits(&mut rerun, &edits, &EditContext::default()).iter().all(Result::is_ok));
        for frame in 100..106 {
            for name in ["A", "B"] {
                let (i, j) = (first.marker_index(name).unwrap(), rerun.marker_index(name).unwrap());
                assert_eq!(x(&first, frame - 100, i), x(&rerun, frame - 99, j), "{name} at {frame}");
            }
        }
        assert_eq!(x(&rerun, 0, 1), Some(99.0), "frame 99 is outside every edit");
    }

    #[test]
    fn an_edit_that_does_not_apply_says_why_and_changes_nothing() {
        let context = EditContext::default();
        let mut t = three();
        let e = apply_edit(&mut t, &Edit::Delete { marker: "Z".into(), frames: FrameSpan::new(100, 106) }, &context).unwrap_err();
        assert_eq!(e, EditError::UnknownMarker { marker: "Z".into() });
        let e = apply_edit(&mut t, &Edit::Swap { a: "A".into(), b: "A".into(), frames: FrameSpan::new(100, 106) }, &context).unwrap_err();
        assert_eq!(e.to_string(), "`A` named twice: an edit between two markers needs two different ones");
        let e = apply_edit(&mut t, &Edit::Delete { marker: "A".into(), frames: FrameSpan::new(200, 210) }, &context).unwrap_err();
        assert_eq!(e.to_string(), "frames 200..210 hold none of these trajectories' frames 100..106");
        let e = apply_edit(
            &mut t,
            &Edit::Fill { marker: "C".into(), frames: FrameSpan::new(100, 106), method: FillMethod::Skeleton },
            &context,
        )
        .unwrap_err();
        assert_eq!(e, EditError::Fill(FillError::NoSkeleton));
        assert_eq!(t, three());
    }

    #[test]
    fn edits_are_saved_by_name() {
        let edit =
            Edit::Fill { marker: "LFHD".into(), frames: FrameSpan::new(10, 70), method: FillMethod::Pattern { donor: "RFHD".into() } };
        let json = serde_json::to_string(&edit).unwrap();
        assert_eq!(json, r#"{"op":"fill","marker":"LFHD","frames":{"start":10,"end":70},"method":{"kind":"pattern","donor":"RFHD"}}"#);
        assert_eq!(serde_json::from_str::<Edit>(&json).unwrap(), edit);
        let swap = serde_json::to_string(&Edit::Swap { a: "A".into(), b: "B".into(), frames: FrameSpan::new(1, 2) }).unwrap();
        assert_eq!(swap, r#"{"op":"swap","a":"A","b":"B","frames":{"start":1,"end":2}}"#);
    }
}

//! The review queue as a person works through it: one item per *episode*, not per frame.
//!
//! In: a run's [`Decision`]s (one per frame and marker the program was unsure about), the take's
//! frame rate and an [`EpisodeConfig`]. Out: [`Episode`]s, ranked most doubtful first.
//!
//! Algorithm: the decisions that still need a look (doubt > 0) are grouped by marker and sorted
//! by frame; consecutive ones whose frames are at most [`EpisodeConfig::max_gap_secs`] × frame
//! rate apart join one episode, whatever their kinds (a marker binocular at 1194, 1195 and 1197,
//! its views rejected at 1196, is one event to look at, not four: on CMU's karate take a capture
//! often records two or three kinds of decision for one marker in one frame). An episode's doubt is its most doubtful decision's; ties go to the longer
//! episode, then the earlier one, then the marker name, so the order is stable between repaints.
//! A verdict on an episode is a verdict on each decision in it (the GUI records them as decisions
//! of the project), so settled episodes leave the queue and undo brings them back.

use std::collections::BTreeMap;

use crate::tracking::{Decision, DecisionKind};

/// How decisions are grouped into episodes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpisodeConfig {
    /// Largest gap between two decisions of one marker and kind that still belong to one
    /// episode, seconds (converted to frames with the take's rate, at least one frame). Default
    /// 0.25 s: a quarter second is about how long an arm or a leg takes to sweep across a marker
    /// in the fast routine's kicks and punches (crates/sim's `fast` routine, 6.2 s of them), the
    /// occlusions that break a marker's support on and off; doubts closer together than that are
    /// one event to a person scrubbing the take.
    pub max_gap_secs: f64,
}

impl Default for EpisodeConfig {
    fn default() -> Self {
        Self { max_gap_secs: 0.25 }
    }
}

impl EpisodeConfig {
    /// The largest gap in frames at `frame_rate` (Hz): at least 1, so consecutive frames always
    /// join.
    pub fn max_gap_frames(&self, frame_rate: f64) -> usize {
        let frames = (self.max_gap_secs * frame_rate).round();
        if frames.is_finite() && frames >= 1.0 {
            frames as usize
        } else {
            1
        }
    }
}

/// A marker over a run of frames that the program was unsure about.
#[derive(Debug, Clone, PartialEq)]
pub struct Episode {
    pub marker: String,
    /// The kind of its most doubtful decision.
    pub kind: DecisionKind,
    /// Every kind among its decisions, with how many, in order of first appearance.
    pub kinds: Vec<(DecisionKind, usize)>,
    /// First and last frame of its decisions (take frame numbers, as [`Decision::frame`]).
    pub first_frame: usize,
    pub last_frame: usize,
    /// Indices of its decisions in the list it was built from, in frame order.
    pub decisions: Vec<usize>,
    /// The largest doubt of its decisions, 0..1.
    pub doubt: f64,
    /// The frame of that most doubtful decision (where the review shows it).
    pub peak_frame: usize,
}

impl Episode {
    /// Frames it spans, first to last inclusive.
    pub fn span_frames(&self) -> usize {
        self.last_frame - self.first_frame + 1
    }
}

/// Whether a decision is still waiting for a person (the GUI sets a settled one's doubt to 0).
pub fn needs_review(decision: &Decision) -> bool {
    decision.doubt > 0.0
}

/// The episodes of `decisions` still needing review, ranked: most doubtful first, then longer,
/// then earlier, then by marker name and kind.
pub fn episodes(decisions: &[Decision], frame_rate: f64, config: &EpisodeConfig) -> Vec<Episode> {
    let gap = config.max_gap_frames(frame_rate);
    let mut by_marker: BTreeMap<&str, Vec<usize>> = BTreeMap::new();
    for (i, d) in decisions.iter().enumerate().filter(|(_, d)| needs_review(d)) {
        by_marker.entry(d.marker.as_str()).or_default().push(i);
    }
    let mut out: Vec<Episode> = Vec::new();
    for mut indices in by_marker.into_values() {
        indices.sort_by_key(|&i| (decisions[i].frame, std::cmp::Reverse(decisions[i].doubt.to_bits())));
        let mut current: Option<Episode> = None;
        for i in indices {
            let d = &decisions[i];
            match &mut current {
                Some(e) if d.frame <= e.last_frame + gap => {
                    e.last_frame = d.frame;
                    e.decisions.push(i);
                    match e.kinds.iter_mut().find(|(k, _)| *k == d.kind) {
                        Some((_, n)) => *n += 1,
                        None => e.kinds.push((d.kind, 1)),
                    }
                    if d.doubt > e.doubt {
                        e.doubt = d.doubt;
                        e.peak_frame = d.frame;
                        e.kind = d.kind;
                    }
                }
                _ => {
                    out.extend(current.take());
                    current = Some(Episode {
                        marker: d.marker.clone(),
                        kind: d.kind,
                        kinds: vec![(d.kind, 1)],
                        first_frame: d.frame,
                        last_frame: d.frame,
                        decisions: vec![i],
                        doubt: d.doubt,
                        peak_frame: d.frame,
                    });
                }
            }
        }
        out.extend(current);
    }
    out.sort_by(|a, b| {
        b.doubt
            .total_cmp(&a.doubt)
            .then(b.span_frames().cmp(&a.span_frames()))
            .then(a.first_frame.cmp(&b.first_frame))
            .then(a.marker.cmp(&b.marker))
    });
    out
}

/// The episode after `current` in the ranked list (wrapping; the first when `current` is None or
/// no longer listed), as the review's "next" steps through the order shown.
pub fn next_episode(episodes: &[Episode], current: Option<&EpisodeKey>) -> Option<usize> {
    if episodes.is_empty() {
        return None;
    }
    let at = current.and_then(|key| episodes.iter().position(|e| key.matches(e)));
    Some(at.map_or(0, |k| (k + 1) % episodes.len()))
}

/// What identifies an episode across re-derivations of the queue (settling another episode does
/// not change it): its marker and first frame.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct EpisodeKey {
    pub marker: String,
    pub first_frame: usize,
}

impl EpisodeKey {
    pub fn of(episode: &Episode) -> Self {
        Self { marker: episode.marker.clone(), first_frame: episode.first_frame }
    }

    pub fn matches(&self, episode: &Episode) -> bool {
        self.marker == episode.marker && self.first_frame == episode.first_frame
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn d(frame: usize, marker: &str, kind: DecisionKind, doubt: f64) -> Decision {
        Decision { frame, marker: marker.into(), kind, reason: String::new(), doubt }
    }

    /// CLAV binocular at 1194, 1195, 1197, its views rejected at 1196, and again a second later:
    /// two episodes at 120 Hz (gap 30 frames), the settled decision left out, another marker apart.
    #[test]
    fn nearby_decisions_of_one_marker_and_kind_are_one_episode() {
        use DecisionKind::*;
        let decisions = [
            d(1194, "CLAV", BinocularMatch, 0.5),
            d(1195, "CLAV", BinocularMatch, 0.7),
            d(1197, "CLAV", BinocularMatch, 0.5),
            d(1227, "CLAV", BinocularMatch, 0.5),
            d(1400, "CLAV", BinocularMatch, 0.5),
            d(1196, "CLAV", RejectedBySphere, 0.3),
            d(1195, "STRN", BinocularMatch, 0.5),
            d(1300, "CLAV", BinocularMatch, 0.0),
        ];
        let config = EpisodeConfig::default();
        assert_eq!(config.max_gap_frames(120.0), 30);
        let e = episodes(&decisions, 120.0, &config);
        let summary: Vec<(&str, DecisionKind, usize, usize, usize)> =
            e.iter().map(|e| (e.marker.as_str(), e.kind, e.first_frame, e.last_frame, e.decisions.len())).collect();
        assert_eq!(
            summary,
            [("CLAV", BinocularMatch, 1194, 1227, 5), ("STRN", BinocularMatch, 1195, 1195, 1), ("CLAV", BinocularMatch, 1400, 1400, 1),]
        );
        assert_eq!(e[0].kinds, [(BinocularMatch, 4), (RejectedBySphere, 1)]);
        assert_eq!((e[0].doubt, e[0].peak_frame, e[0].span_frames()), (0.7, 1195, 34));
        // At 60 Hz the same quarter second is 15 frames: 1227 starts a new episode.
        assert_eq!(episodes(&decisions, 60.0, &config).len(), 4);
        // A rate of 0 (unknown) still joins consecutive frames.
        assert_eq!(config.max_gap_frames(0.0), 1);
    }

    #[test]
    fn next_follows_the_ranked_order_and_wraps() {
        use DecisionKind::*;
        let decisions = [d(10, "A", Lost, 0.2), d(50, "B", Lost, 0.9), d(90, "C", Lost, 0.5)];
        let e = episodes(&decisions, 120.0, &EpisodeConfig::default());
        let order: Vec<&str> = e.iter().map(|e| e.marker.as_str()).collect();
        assert_eq!(order, ["B", "C", "A"]);
        assert_eq!(next_episode(&e, None), Some(0));
        let b = EpisodeKey::of(&e[0]);
        assert_eq!(next_episode(&e, Some(&b)), Some(1));
        assert_eq!(next_episode(&e, Some(&EpisodeKey::of(&e[2]))), Some(0));
        let gone = EpisodeKey { marker: "Z".into(), first_frame: 0 };
        assert_eq!(next_episode(&e, Some(&gone)), Some(0));
        assert_eq!(next_episode(&[], None), None);
    }
}

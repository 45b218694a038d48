//! The review panel: the run's doubtful decisions as episodes an animator can finish.
//!
//! In: the open session (the shown run, and the raw run it is derived from), the user's verdicts
//! and the subject the skeleton's opinion is asked of. Out: [`ReviewAction`]s the application
//! applies: show an episode (jump to it, select its marker, frame it), or record verdicts (one
//! undoable step, whatever their number).
//!
//! The queue is [`skelcap_engine::tracking::review::episodes`]: one item per marker over a run of
//! frames, most doubtful first; the list, "Next" (`N`) and the count follow that order, and a
//! settled episode leaves it. An episode's recommended verdict is the skeleton's when it holds a
//! binocular match (asked of its most doubtful one, [`skeleton_opinion`]), otherwise "accept": the
//! program's choice stands unless the user says otherwise. Before a verdict is applied the panel
//! shows what it changes: the frames a reject un-identifies the marker in, computed by applying
//! the verdicts to a copy of the raw run ([`apply_verdicts`]) and comparing it with the shown one;
//! "Accept all recommended" shows the same totals for every episode and asks before it applies.

use std::collections::HashMap;

use crate::gui::opinion::skeleton_opinion;
use crate::gui::project::Verdict;
use crate::gui::session::{apply_verdicts, RunResult, Session};
use skelcap_engine::calibration::subject::Subject;
use skelcap_engine::tracking::review::{episodes, next_episode, Episode, EpisodeConfig, EpisodeKey};
use skelcap_engine::tracking::Decision;

/// Episodes listed at most (a take with thousands still lists the most doubtful ones quickly).
const MAX_LISTED: usize = 300;

/// What the user asked of the review.
#[derive(Debug, Clone, PartialEq)]
pub enum ReviewAction {
    /// Jump to the episode's most doubtful frame, select its marker and frame it.
    Show(EpisodeKey),
    /// Record these verdicts as one undoable step named `what`.
    Apply { verdicts: Vec<Verdict>, what: String },
}

/// What a set of verdicts would change, before it is applied.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct VerdictPreview {
    /// Per marker, the take frames (first..=last ranges) where it would lose its position.
    pub removed: Vec<(String, Vec<(usize, usize)>)>,
}

impl VerdictPreview {
    /// Marker-frames that lose their position.
    pub fn removed_count(&self) -> usize {
        self.removed.iter().flat_map(|(_, r)| r).map(|(a, b)| b - a + 1).sum()
    }

    /// One line for the user: which frames lose which marker, or that none does.
    pub fn describe(&self) -> String {
        if self.removed.is_empty() {
            return "changes no position".into();
        }
        let parts: Vec<String> = self.removed.iter().map(|(m, ranges)| format!("{m} in frames {}", describe_ranges(ranges))).collect();
        format!("un-identifies {} ({} marker-frames)", parts.join("; "), self.removed_count())
    }
}

/// Ranges as `1194–1199, 1227`, the first few and a count of the rest.
fn describe_ranges(ranges: &[(usize, usize)]) -> String {
    let shown: Vec<String> = ranges.iter().take(6).map(|&(a, b)| if a == b { a.to_string() } else { format!("{a}–{b}") }).collect();
    match ranges.len() {
        n if n > 6 => format!("{} and {} more runs", shown.join(", "), n - 6),
        _ => shown.join(", "),
    }
}

/// Sorted frames as inclusive runs of consecutive frames.
pub fn frame_ranges(frames: &[usize]) -> Vec<(usize, usize)> {
    let mut out: Vec<(usize, usize)> = Vec::new();
    for &f in frames {
        match out.last_mut() {
            Some((_, b)) if f == *b + 1 => *b = f,
            _ => out.push((f, f)),
        }
    }
    out
}

/// What `proposed` verdicts would change in the shown run: `raw` with `verdicts` and `proposed`
/// applied, compared, for each marker `proposed` names, with `shown` (raw with `verdicts` alone).
pub fn preview_verdicts(raw: &RunResult, shown: &RunResult, verdicts: &[Verdict], proposed: &[Verdict]) -> VerdictPreview {
    if proposed.iter().all(|v| v.accepted) {
        // An accept keeps the shown positions: it only settles the decisions.
        return VerdictPreview::default();
    }
    let mut all: Vec<Verdict> = verdicts.to_vec();
    for v in proposed {
        all.retain(|w| !(w.frame == v.frame && w.marker == v.marker && w.kind == v.kind));
        all.push(v.clone());
    }
    let mut trajectories = raw.trajectories.clone();
    let mut stats = raw.stats.clone();
    let mut decisions = raw.decisions.clone();
    apply_verdicts(&all, &mut trajectories, &mut stats, &mut decisions, None);
    let mut markers: Vec<&str> = proposed.iter().filter(|v| !v.accepted).map(|v| v.marker.as_str()).collect();
    markers.sort_unstable();
    markers.dedup();
    let first = shown.trajectories.first_frame;
    let mut removed = Vec::new();
    for name in markers {
        let (Some(m), Some(n)) = (shown.trajectories.marker_index(name), trajectories.marker_index(name)) else { continue };
        let frames: Vec<usize> = (0..shown.trajectories.frame_count().min(trajectories.frame_count()))
            .filter(|&f| shown.trajectories.get(f, m).is_some() && trajectories.get(f, n).is_none())
            .map(|f| first + f)
            .collect();
        if !frames.is_empty() {
            removed.push((name.to_string(), frame_ranges(&frames)));
        }
    }
    VerdictPreview { removed }
}

/// The verdicts that settle `episode` of `decisions` as `accepted`.
pub fn episode_verdicts(decisions: &[Decision], episode: &Episode, accepted: bool) -> Vec<Verdict> {
    episode
        .decisions
        .iter()
        .filter_map(|&i| decisions.get(i))
        .map(|d| Verdict { frame: d.frame, marker: d.marker.clone(), kind: d.kind, accepted })
        .collect()
}

/// The verdict recommended for an episode, and why.
#[derive(Debug, Clone, PartialEq)]
pub struct Recommendation {
    pub accept: bool,
    pub why: String,
}

/// A pending "accept all recommended": the verdicts and what they change, shown before applying.
#[derive(Debug, Clone, PartialEq)]
struct AcceptAllPlan {
    /// The queue it was planned on: a verdict, an undo or a run since drops the plan.
    planned_on: Fingerprint,
    verdicts: Vec<Verdict>,
    episodes: usize,
    accepts: usize,
    preview: VerdictPreview,
}

/// What the queue of a decision list depends on: the list's address and length (it is replaced
/// whenever a verdict, an undo or a run changes it), its pending count and a hash of their frames.
type Fingerprint = (usize, usize, usize, u64);

/// The [`Fingerprint`] of a decision list.
fn fingerprint(decisions: &[Decision]) -> Fingerprint {
    let pending = decisions.iter().filter(|d| d.doubt > 0.0);
    let (count, frames) = pending.fold((0usize, 0u64), |(c, s), d| (c + 1, s.wrapping_mul(31).wrapping_add(d.frame as u64)));
    (decisions.as_ptr() as usize, decisions.len(), count, frames)
}

/// The review panel's state: the episodes of the shown run (derived once per change), the episode
/// shown, its preview, the recommendations asked so far.
#[derive(Debug, Default)]
pub struct ReviewPanel {
    pub config: EpisodeConfig,
    cache: Option<(Fingerprint, Vec<Episode>)>,
    /// The episode shown (selected in the list, by Next, or after a verdict).
    pub current: Option<EpisodeKey>,
    /// The shown episode's reject preview, for (episode, queue fingerprint).
    preview: Option<((EpisodeKey, Fingerprint), VerdictPreview)>,
    /// Recommendations asked of the skeleton, per (marker, first frame, peak frame), for the raw
    /// run they were asked on (its decisions' address and length).
    recommended: HashMap<(String, usize, usize), Recommendation>,
    recommended_for: (usize, usize),
    accept_all: Option<AcceptAllPlan>,
    /// The list scrolls to the shown episode once after it changed.
    scroll_pending: bool,
}

impl ReviewPanel {
    /// Make `key` the shown episode (the list scrolls to it).
    pub fn show(&mut self, key: EpisodeKey) {
        self.current = Some(key);
        self.scroll_pending = true;
    }

    /// The ranked episodes of `run` still needing review.
    pub fn episodes(&mut self, run: &RunResult) -> &[Episode] {
        let key = fingerprint(&run.decisions);
        if self.cache.as_ref().is_none_or(|(k, _)| *k != key) {
            let list = episodes(&run.decisions, run.trajectories.frame_rate, &self.config);
            self.cache = Some((key, list));
        }
        self.cache.as_ref().map_or(&[], |(_, e)| e.as_slice())
    }

    /// The episode Next shows: the one after the shown one in the ranked order (wrapping).
    pub fn next(&mut self, run: &RunResult) -> Option<EpisodeKey> {
        let current = self.current.clone();
        let list = self.episodes(run);
        next_episode(list, current.as_ref()).map(|k| EpisodeKey::of(&list[k]))
    }

    /// The listed episode `key` names.
    pub fn find(&mut self, run: &RunResult, key: &EpisodeKey) -> Option<Episode> {
        self.episodes(run).iter().find(|e| key.matches(e)).cloned()
    }

    /// The recommended verdict for `episode` (asked of the skeleton once per episode and raw run).
    pub fn recommendation(&mut self, session: &Session, loaded: Option<&Subject>, run: &RunResult, episode: &Episode) -> Recommendation {
        let raw_key = session.raw_run.as_ref().map_or((0, 0), |r| (r.decisions.as_ptr() as usize, r.decisions.len()));
        if self.recommended_for != raw_key {
            self.recommended.clear();
            self.recommended_for = raw_key;
        }
        let key = (episode.marker.clone(), episode.first_frame, episode.peak_frame);
        if let Some(r) = self.recommended.get(&key) {
            return r.clone();
        }
        // The skeleton is asked about the episode's most doubtful binocular match.
        let binocular = episode
            .decisions
            .iter()
            .filter_map(|&i| run.decisions.get(i))
            .filter(|d| d.kind.is_binocular())
            .max_by(|a, b| a.doubt.total_cmp(&b.doubt).then(b.frame.cmp(&a.frame)));
        let r = match binocular {
            Some(d) => {
                let o = skeleton_opinion(session, loaded, run, d);
                Recommendation { accept: o.accept != Some(false), why: o.text }
            }
            _ => Recommendation { accept: true, why: "the program's choice stands unless you say otherwise".into() },
        };
        self.recommended.insert(key, r.clone());
        r
    }

    /// Every listed episode's recommended verdicts (an accept-all).
    fn plan_accept_all(&mut self, session: &Session, loaded: Option<&Subject>, run: &RunResult, verdicts: &[Verdict]) -> AcceptAllPlan {
        let list: Vec<Episode> = self.episodes(run).to_vec();
        let mut plan = AcceptAllPlan {
            planned_on: fingerprint(&run.decisions),
            verdicts: Vec::new(),
            episodes: list.len(),
            accepts: 0,
            preview: VerdictPreview::default(),
        };
        for e in &list {
            let r = self.recommendation(session, loaded, run, e);
            plan.accepts += usize::from(r.accept);
            plan.verdicts.extend(episode_verdicts(&run.decisions, e, r.accept));
        }
        if let Some(raw) = &session.raw_run {
            plan.preview = preview_verdicts(raw, run, verdicts, &plan.verdicts);
        }
        plan
    }

    /// Draw the panel for the open session's shown run; returns what the user asked.
    pub fn review_ui(
        &mut self,
        ui: &mut egui::Ui,
        session: &Session,
        loaded: Option<&Subject>,
        verdicts: &[Verdict],
    ) -> Option<ReviewAction> {
        let run = session.run.as_ref()?;
        let mut action = None;
        let (count, pending) = {
            let list = self.episodes(run);
            (list.len(), list.iter().map(|e| e.decisions.len()).sum::<usize>())
        };
        ui.label(format!("Review queue: {count} episodes to look at ({pending} decisions)"));
        ui.horizontal(|ui| {
            if ui.add_enabled(count > 0, egui::Button::new("Next review")).clicked() {
                action = self.next(run).map(ReviewAction::Show);
            }
            if ui.add_enabled(count > 0, egui::Button::new("Accept all recommended…")).clicked() {
                self.accept_all = Some(self.plan_accept_all(session, loaded, run, verdicts));
            }
        });
        if self.accept_all.as_ref().is_some_and(|p| p.planned_on != fingerprint(&run.decisions)) {
            self.accept_all = None;
        }
        if let Some(plan) = &self.accept_all {
            let mut close = false;
            egui::Frame::group(ui.style()).show(ui, |ui| {
                ui.label(format!(
                    "Accept all recommended: {} episodes ({} decisions): {} accepted, {} rejected; {}",
                    plan.episodes,
                    plan.verdicts.len(),
                    plan.accepts,
                    plan.episodes - plan.accepts,
                    plan.preview.describe()
                ));
                ui.horizontal(|ui| {
                    if ui.button("Apply all").clicked() {
                        action = Some(ReviewAction::Apply {
                            verdicts: plan.verdicts.clone(),
                            what: format!("accept all recommended ({} episodes)", plan.episodes),
                        });
                        close = true;
                    }
                    if ui.button("Cancel").clicked() {
                        close = true;
                    }
                });
            });
            if close {
                self.accept_all = None;
            }
        }
        let list: Vec<Episode> = self.episodes(run).iter().take(MAX_LISTED).cloned().collect();
        egui::ScrollArea::vertical().id_salt("review queue").max_height(200.0).show(ui, |ui| {
            for e in &list {
                let frames = if e.first_frame == e.last_frame {
                    format!("frame {}", e.first_frame)
                } else {
                    format!("frames {}–{}", e.first_frame, e.last_frame)
                };
                let text = format!("{} · {frames} · {} ({}) · {:.0}%", e.marker, e.kind, e.decisions.len(), 100.0 * e.doubt);
                let selected = self.current.as_ref().is_some_and(|k| k.matches(e));
                let reason =
                    e.decisions.iter().filter_map(|&i| run.decisions.get(i)).find(|d| d.frame == e.peak_frame).map(|d| d.reason.as_str());
                let r = ui.selectable_label(selected, text).on_hover_text(reason.unwrap_or_default());
                if r.clicked() {
                    action = Some(ReviewAction::Show(EpisodeKey::of(e)));
                }
                if selected && self.scroll_pending {
                    r.scroll_to_me(None);
                    self.scroll_pending = false;
                }
            }
            if count > list.len() {
                ui.weak(format!("… and {} more", count - list.len()));
            }
        });
        let shown = self.current.clone().and_then(|k| self.find(run, &k));
        if let Some(e) = shown {
            ui.separator();
            let recommendation = self.recommendation(session, loaded, run, &e);
            let key = (EpisodeKey::of(&e), fingerprint(&run.decisions));
            if self.preview.as_ref().is_none_or(|(k, _)| *k != key) {
                let reject = episode_verdicts(&run.decisions, &e, false);
                let preview = session.raw_run.as_ref().map(|raw| preview_verdicts(raw, run, verdicts, &reject)).unwrap_or_default();
                self.preview = Some((key, preview));
            }
            let preview = self.preview.as_ref().map(|(_, p)| p.clone()).unwrap_or_default();
            let kinds: Vec<String> = e.kinds.iter().map(|(k, n)| format!("{k} ×{n}")).collect();
            ui.label(format!(
                "{}: frames {}–{}, {} decisions ({}), most doubtful at frame {} ({:.0}%)",
                e.marker,
                e.first_frame,
                e.last_frame,
                e.decisions.len(),
                kinds.join(", "),
                e.peak_frame,
                100.0 * e.doubt
            ));
            ui.label(format!("Recommended: {} ({})", if recommendation.accept { "accept" } else { "reject" }, recommendation.why));
            ui.label(format!("Accept: settles {} decisions, changes no position", e.decisions.len()));
            ui.label(format!("Reject: {}", preview.describe()));
            ui.horizontal(|ui| {
                let settle = |accepted: bool| ReviewAction::Apply {
                    verdicts: episode_verdicts(&run.decisions, &e, accepted),
                    what: format!(
                        "{} {} at frames {}–{}",
                        if accepted { "accept" } else { "reject" },
                        e.marker,
                        e.first_frame,
                        e.last_frame
                    ),
                };
                if ui.button("Accept episode").clicked() {
                    action = Some(settle(true));
                }
                if ui.button("Reject episode").clicked() {
                    action = Some(settle(false));
                }
                if ui.button("Accept recommended").clicked() {
                    action = Some(settle(recommendation.accept));
                }
            });
        }
        action
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_become_runs_and_the_preview_names_them() {
        assert_eq!(frame_ranges(&[3, 4, 5, 9, 11, 12]), [(3, 5), (9, 9), (11, 12)]);
        assert_eq!(frame_ranges(&[]), []);
        let p = VerdictPreview { removed: vec![("CLAV".into(), vec![(1194, 1199), (1227, 1227)])] };
        assert_eq!(p.removed_count(), 7);
        assert_eq!(p.describe(), "un-identifies CLAV in frames 1194–1199, 1227 (7 marker-frames)");
        assert_eq!(VerdictPreview::default().describe(), "changes no position");
        let many: Vec<(usize, usize)> = (0..8).map(|k| (10 * k, 10 * k)).collect();
        assert_eq!(describe_ranges(&many), "0, 10, 20, 30, 40, 50 and 2 more runs");
    }
}

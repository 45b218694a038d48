//! The first-frame labelling dialog (§3.1.1: "the user is asked to associate each marker to a
//! joint"; §3.2 for capture takes: to a marker of the subject model).
//!
//! The dialog is the list of what is still unlabelled: the first frame's unlabelled points and the
//! names not yet given. One point is highlighted (it becomes the selection, so the 3-D view and
//! the camera views show it); any other is highlighted by clicking it in the list or in the 3-D
//! view, in any order. The user picks what it is: a model marker (with its joint) when a marker
//! model is known, otherwise one of the H-Anim joints of a calibration (gym) take, naming the
//! marker after it. The model's suggestion is preselected. Click-to-label works both ways: click
//! the point, then the name (double-click, Enter or Accept), or pick the name (click, type or
//! arrow to it), then click the point in the 3-D view ([`LabelMarkersDialog::clicked`]).
//! Keyboard: type to filter (on marker names only, whole names first), Up/Down to move, Enter to
//! accept, Tab to skip to the next point; the keys of a frame apply after its typing. The answers
//! are [`LabelAction`]s the application records as decisions and writes to `labels.csv`.

use egui::{Key, TextEdit};

use skelcap_engine::io::labels::LABEL_JOINT_NAMES;
use skelcap_engine::skeleton::markerset::MarkerSet;

/// One thing a point can be labelled as.
#[derive(Debug, Clone, PartialEq)]
pub struct LabelChoice {
    pub marker: String,
    pub joint: String,
}

impl LabelChoice {
    pub fn text(&self) -> String {
        if self.marker == self.joint {
            self.joint.clone()
        } else {
            format!("{} ({})", self.marker, self.joint)
        }
    }
}

/// A marker set's markers as the dialog offers them: each marker with the joint the set attaches
/// it to (`assets/markersets/*.toml`), the attachment the simulator writes into a take's
/// labels.csv and the commands read back, so a label typed here is the take's own.
pub fn marker_set_choices(set: &MarkerSet) -> Vec<LabelChoice> {
    set.markers.iter().map(|m| LabelChoice { marker: m.marker.clone(), joint: m.joint.clone() }).collect()
}

/// The choices for a take: the model's markers, or every label joint for a gym take.
pub fn label_choices(model: &[LabelChoice]) -> Vec<LabelChoice> {
    if model.is_empty() {
        LABEL_JOINT_NAMES.iter().map(|j| LabelChoice { marker: j.to_string(), joint: j.to_string() }).collect()
    } else {
        model.to_vec()
    }
}

/// What the user answered for the highlighted point.
#[derive(Debug, Clone, PartialEq)]
pub enum LabelAction {
    Accept { point: usize, choice: LabelChoice },
    Skip,
    Close,
}

/// Dialog state: the points still to label, the one highlighted, and the cursor in the filtered
/// list of names.
#[derive(Debug, Clone, PartialEq)]
pub struct LabelMarkersDialog {
    /// The unlabelled first-frame point indices, in the order they are listed.
    pub queue: Vec<usize>,
    /// The highlighted point's place in `queue`.
    pub position: usize,
    pub filter: String,
    /// Index into the filtered choices.
    pub cursor: usize,
    /// The user picked a name (clicked, typed or arrowed to it): a click on a point in the 3-D
    /// view then labels that point with it; otherwise the click only highlights the point.
    pub picked: bool,
    /// A point clicked in the 3-D view since the last frame of the dialog.
    clicked: Option<usize>,
    /// Whether the filter still has to take the keyboard focus.
    focus_pending: bool,
}

impl LabelMarkersDialog {
    pub fn new(queue: Vec<usize>) -> Self {
        Self { queue, position: 0, filter: String::new(), cursor: 0, picked: false, clicked: None, focus_pending: true }
    }

    /// A first-frame point was clicked in the 3-D view: labelled with the picked name, or else
    /// highlighted, in the dialog's next frame.
    pub fn clicked(&mut self, point: usize) {
        self.clicked = Some(point);
    }

    /// Point `point` got its label: it leaves the list; the highlight moves to the point listed
    /// after it (or stays on the highlighted one when another point was labelled).
    pub fn labelled(&mut self, point: usize) {
        let Some(k) = self.queue.iter().position(|&q| q == point) else { return };
        let highlighted = self.current();
        self.queue.remove(k);
        self.position = match highlighted {
            Some(h) if h != point => self.queue.iter().position(|&q| q == h).unwrap_or(0),
            _ if self.position >= self.queue.len() => 0,
            _ => self.position,
        };
        self.reset_name();
    }

    fn reset_name(&mut self) {
        self.filter.clear();
        self.cursor = 0;
        self.picked = false;
        self.focus_pending = true;
    }

    /// The point highlighted now.
    pub fn current(&self) -> Option<usize> {
        self.queue.get(self.position).copied()
    }

    /// Move to the next point, preselecting `suggestion` (an index into all choices).
    pub fn advance(&mut self) {
        self.position += 1;
        self.reset_name();
    }

    pub fn preselect(&mut self, suggestion: usize) {
        if self.filter.is_empty() {
            self.cursor = suggestion;
        }
    }
}

/// How well `choice` matches the typed `filter`, on its marker name only (the joint is shown,
/// not searched: `t10` must find T10, not STRN on joint vt10), ignoring case: 0 the whole name,
/// 1 its start, 2 anywhere in it; None no match. An empty filter matches everything alike.
fn match_rank(choice: &LabelChoice, filter: &str) -> Option<u8> {
    let f = filter.trim().to_lowercase();
    let name = choice.marker.to_lowercase();
    if f.is_empty() || name == f {
        Some(0)
    } else if name.starts_with(&f) {
        Some(1)
    } else {
        name.contains(&f).then_some(2)
    }
}

/// The choices `filter` matches, best first (a whole name, then a start, then anywhere; ties
/// in the model's order).
fn filtered<'a>(available: &'a [LabelChoice], filter: &str) -> Vec<&'a LabelChoice> {
    let mut hits: Vec<(u8, &LabelChoice)> = available.iter().filter_map(|c| Some((match_rank(c, filter)?, c))).collect();
    hits.sort_by_key(|&(rank, _)| rank);
    hits.into_iter().map(|(_, c)| c).collect()
}

/// Draw the dialog. `available` are the choices not yet used; `describe` tells where the point is.
pub fn label_markers_dialog(
    ctx: &egui::Context,
    dialog: &mut LabelMarkersDialog,
    available: &[LabelChoice],
    describe: &str,
) -> Option<LabelAction> {
    let mut action = None;
    // The keys are taken before the filter field sees them, and applied after it has taken this
    // frame's typing: "t10" and Enter arriving in one frame accept what "t10" matches, not what
    // the list showed before the letters.
    let (up, down, enter, tab) = ctx.input_mut(|i| {
        (
            i.consume_key(egui::Modifiers::NONE, Key::ArrowUp),
            i.consume_key(egui::Modifiers::NONE, Key::ArrowDown),
            i.consume_key(egui::Modifiers::NONE, Key::Enter),
            i.consume_key(egui::Modifiers::NONE, Key::Tab),
        )
    });
    egui::Window::new("Label markers").collapsible(false).default_width(300.0).show(ctx, |ui| {
        let Some(point) = dialog.current() else {
            ui.label("Every first-frame point is labelled.");
            if ui.button("Close").clicked() {
                action = Some(LabelAction::Close);
            }
            return;
        };
        ui.label(format!("Point {} of {}", dialog.position + 1, dialog.queue.len()));
        ui.label(describe);
        let filter = ui.add(TextEdit::singleline(&mut dialog.filter).hint_text("type a marker name").id_salt("label filter"));
        ui.weak("The filter matches marker names (the joint in brackets is where the marker set attaches it).");
        if dialog.focus_pending {
            filter.request_focus();
            dialog.focus_pending = false;
        }
        if filter.changed() {
            dialog.cursor = 0;
            dialog.picked = !dialog.filter.is_empty();
        }
        let filtered = filtered(available, &dialog.filter);
        dialog.cursor = dialog.cursor.min(filtered.len().saturating_sub(1));
        if up {
            dialog.cursor = dialog.cursor.saturating_sub(1);
            dialog.picked = true;
        }
        if down && dialog.cursor + 1 < filtered.len() {
            dialog.cursor += 1;
            dialog.picked = true;
        }
        egui::ScrollArea::vertical().id_salt("label names").max_height(220.0).show(ui, |ui| {
            for (k, choice) in filtered.iter().enumerate() {
                let selected = k == dialog.cursor;
                let r = ui.selectable_label(selected, choice.text());
                if selected && (up || down) {
                    r.scroll_to_me(None);
                }
                if r.clicked() {
                    dialog.cursor = k;
                    dialog.picked = true;
                }
                if r.double_clicked() {
                    action = Some(LabelAction::Accept { point, choice: (*choice).clone() });
                }
            }
        });
        let chosen = filtered.get(dialog.cursor).map(|c| (*c).clone());
        // A click in the 3-D view: the picked name goes to the clicked point, or the clicked
        // point is highlighted to be named.
        if let Some(c) = dialog.clicked.take() {
            match (dialog.queue.iter().position(|&q| q == c), &chosen) {
                (Some(_), Some(choice)) if dialog.picked => action = Some(LabelAction::Accept { point: c, choice: choice.clone() }),
                (Some(k), _) => {
                    dialog.position = k;
                    dialog.reset_name();
                }
                (None, _) => {}
            }
        }
        match (&chosen, dialog.picked) {
            (Some(c), true) => ui.label(format!("Click a point in the 3-D view to label it {}, or Accept for point {point}", c.marker)),
            _ => ui.weak("Click a point in the 3-D view to highlight it, or pick a name first and then click its point"),
        };
        ui.horizontal(|ui| {
            if ui.add_enabled(chosen.is_some(), egui::Button::new("Accept label")).clicked() || (enter && chosen.is_some()) {
                if let Some(choice) = chosen.clone() {
                    action = Some(LabelAction::Accept { point, choice });
                }
            }
            if ui.button("Skip").clicked() || tab {
                action = Some(LabelAction::Skip);
            }
            if ui.button("Done").clicked() {
                action = Some(LabelAction::Close);
            }
        });
        ui.separator();
        ui.label(format!("Still unlabelled: {} points, {} names", dialog.queue.len(), available.len()));
        egui::ScrollArea::vertical().id_salt("unlabelled points").max_height(120.0).show(ui, |ui| {
            ui.horizontal_wrapped(|ui| {
                for k in 0..dialog.queue.len() {
                    let q = dialog.queue[k];
                    if ui.selectable_label(k == dialog.position, format!("point {q}")).clicked() && k != dialog.position {
                        dialog.position = k;
                        dialog.reset_name();
                    }
                }
            });
        });
    });
    action
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gym_choices_are_the_label_joints_and_filtering_is_case_blind() {
        let choices = label_choices(&[]);
        assert_eq!(choices.len(), 20);
        let hits: Vec<String> = filtered(&choices, "L_KN").iter().map(|c| c.text()).collect();
        assert_eq!(hits, vec!["l_knee".to_string()]);
        let model = [LabelChoice { marker: "LKNE".into(), joint: "l_knee".into() }];
        assert_eq!(label_choices(&model)[0].text(), "LKNE (l_knee)");
    }

    /// Marker names only, the whole name first: `t10` is T10, never STRN or RBAC (joint vt10);
    /// `c7` is C7, not CLAV (joint vc7).
    #[test]
    fn the_filter_matches_marker_names_whole_names_first() {
        let set = MarkerSet::cmu41().unwrap();
        let choices = marker_set_choices(&set);
        let names = |f: &str| filtered(&choices, f).iter().map(|c| c.marker.clone()).collect::<Vec<_>>();
        assert_eq!(names("t10"), vec!["T10"]);
        assert_eq!(names("c7"), vec!["C7"]);
        assert_eq!(names("vt10"), Vec::<String>::new());
        let fin = names("fin");
        assert_eq!(fin.len(), 2, "{fin:?}");
        // A whole name beats a start: "LSHO" before "LSHN"-like longer names it begins.
        let l = names("lsho");
        assert_eq!(l[0], "LSHO", "{l:?}");
    }
}

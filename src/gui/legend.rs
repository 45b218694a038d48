//! The legend of the 3-D view's and the graphs' colours: each marker source (or identification,
//! as View ▸ colour by sets), unlabeled points, imported points, skeleton joints, the selection,
//! gaps and the frame cursor.
//!
//! In: how markers are coloured. Out: rows of a swatch and a name ([`legend_entries`], which the
//! tests read), drawn by [`legend_ui`]. The colours are the constants the views draw with, so the
//! legend cannot drift from them.

use egui::Color32;
use skelcap_engine::io::trajectories::{Ident, Source};

use crate::gui::app::{ident_colour, source_colour, ColourBy, IMPORTED_COLOUR, UNLABELED_COLOUR};
use crate::gui::viewport::scene::{JOINT_COLOUR, SELECTION_COLOUR};

/// The legend's rows for markers coloured `by`.
pub fn legend_entries(by: ColourBy) -> Vec<(Color32, String)> {
    let mut entries: Vec<(Color32, String)> = match by {
        ColourBy::Source => Source::ALL.iter().map(|&s| (source_colour(s), format!("{} marker", s.as_str()))).collect(),
        ColourBy::Ident => Ident::ALL.iter().map(|&i| (ident_colour(i), format!("{} marker", i.as_str()))).collect(),
    };
    entries.push((UNLABELED_COLOUR, "unlabeled point".into()));
    entries.push((IMPORTED_COLOUR, "imported point (C3D)".into()));
    entries.push((JOINT_COLOUR, "skeleton joint".into()));
    // Close to the bound yellow; the selection is told apart by its size.
    entries.push((SELECTION_COLOUR, "selection (drawn larger)".into()));
    entries
}

/// Swatches and names, two to a row.
pub fn legend_ui(ui: &mut egui::Ui, by: ColourBy) {
    egui::Grid::new("legend").num_columns(4).spacing([6.0, 2.0]).show(ui, |ui| {
        for (i, (colour, name)) in legend_entries(by).into_iter().enumerate() {
            let (rect, _) = ui.allocate_exact_size(egui::vec2(12.0, 12.0), egui::Sense::hover());
            ui.painter().circle_filled(rect.center(), 5.5, colour);
            ui.label(name);
            if i % 2 == 1 {
                ui.end_row();
            }
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every entry has its own colour: joints are not confused with any marker source.
    #[test]
    fn legend_colours_are_distinct() {
        for by in [ColourBy::Source, ColourBy::Ident] {
            let entries = legend_entries(by);
            for (i, a) in entries.iter().enumerate() {
                for b in &entries[i + 1..] {
                    assert_ne!(a.0, b.0, "{} and {} share a colour", a.1, b.1);
                }
            }
        }
    }
}

//! Steps of the user's job the GUI tests drive by the application's own labels (menus, buttons),
//! shared by the tests that need them (`mod gui_steps;`).

use egui_kittest::kittest::Queryable;
use egui_kittest::Harness;
use skelcap::gui::SkelcapApp;

/// File menu → `item` (an export: the test's dialogs answer where it goes).
pub fn export(h: &mut Harness<'static, SkelcapApp>, item: &str) {
    h.get_by_label("File").click();
    h.run();
    h.get_by_label(item).click();
    h.run();
}

/// The timeline's in and out at stored frames `first` and `last`, as a user sets them: go to the
/// frame, "Set in"; go to the other, "Set out".
pub fn set_in_out(h: &mut Harness<'static, SkelcapApp>, first: usize, last: usize) {
    h.state_mut().set_frame(first);
    h.run();
    h.get_by_label("Set in").click();
    h.run();
    h.state_mut().set_frame(last);
    h.run();
    h.get_by_label("Set out").click();
    h.run();
}

//! The application: one take, the user's decisions, the views, dialogs and jobs.
//!
//! Each frame: poll the running job, build the frame's view of the current frame (a few hundred
//! array reads: scrubbing never reconstructs), draw the panels (which only emit [`Command`]s or
//! small actions), then apply the commands. Decisions go through [`History`] so they can be
//! undone, and so does every result a run replaces ([`ResultState`]): no action loses work.
//! Verdicts re-derive the shown run from the job's raw result at once; changed labels ask for a
//! new run (started by itself only when there is no run yet to replace). Every file the app reads
//! or writes is asked for through [`FileDialogs`], falling back to the in-app chooser.

use std::path::{Path, PathBuf};

use egui::Color32;
use glam::{DVec2, DVec3};

use crate::gui::body::{BodyPose, SegmentSpec};
use crate::gui::camera_views::{add_selection, camera_views_ui, empty_views_ui, ViewOverlay};
use crate::gui::commands::Command;
use crate::gui::confirm_binocular_dialog::{confirm_binocular_dialog, is_binocular, BinocularAction, BinocularCandidate};
use crate::gui::edit_panel::{build_edit, edit_markers_ui, EditPanel, EditRequest};
use crate::gui::files::{ChooserAnswer, ChooserKind, FileDialogs, InAppChooser};
use crate::gui::jobs::{CalibrateJob, CaptureJob, CapturePointsJob, JobOutcome, RunningJob, TrackJob};
use crate::gui::label_markers_dialog::{label_choices, label_markers_dialog, LabelAction, LabelChoice, LabelMarkersDialog};
use crate::gui::marker_list::MarkerPanels;
use crate::gui::opinion::skeleton_opinion;
use crate::gui::project::{
    default_project_path, recovery_path, Decisions, History, LabelDecision, ProjectFile, Verdict, PROJECT_FORMAT_VERSION,
};
use crate::gui::review_panel::{ReviewAction, ReviewPanel};
use crate::gui::session::{FrameStatus, RunResult, Session};
use crate::gui::timeline::{timeline_ui, Playback};
use crate::gui::transport::{FrameRange, Transport};
use crate::gui::viewport::eye::Eye;
use crate::gui::viewport::overlay::{overlay_ui, OverlayOptions, Trail, Trails, TRAIL_SECS};
use crate::gui::viewport::renderer::ViewportRenderer;
use crate::gui::viewport::scene::{bounds, performer_bounds, MarkerDraw, SceneInput, SceneStyle};
use crate::gui::viewport::viewport_ui;
use skelcap_engine::calibration::subject::Subject;
use skelcap_engine::io::confine;
use skelcap_engine::io::output_dir::write_atomically;
use skelcap_engine::io::take::{take_file, Take};
use skelcap_engine::io::trajectories::{Ident, Source};

/// Replaced results kept for undo. A run of CMU's 5,202-frame karate take holds ~20 MB
/// (trajectories and every frame's reconstructed points), so eight bound the history to ~160 MB;
/// past them the oldest replaced result is let go (its decisions' steps stay).
const RESULT_UNDO_DEPTH: usize = 8;
/// Half the side of the box the review frames around a marker, mm: the marker and the limb
/// around it fill the view.
const REVIEW_FRAME_MM: f32 = 700.0;
/// Seconds between autosaves of a changed project to its recovery file.
const AUTOSAVE_SECS: f64 = 30.0;
/// Drawn marker radius, mm (a 14 mm marker, a little enlarged to be seen from afar).
const MARKER_RADIUS_MM: f32 = 12.0;

mod panels;

/// How the application starts.
pub struct StartOptions {
    pub take_dir: Option<PathBuf>,
    /// Segments the body is drawn from (a marker set's).
    pub body_segments: Vec<SegmentSpec>,
    /// The subject model's markers offered by the labelling dialog (empty: a gym take, label joints).
    pub model_markers: Vec<LabelChoice>,
    pub dialogs: Box<dyn FileDialogs>,
    /// Run tracking as soon as a take with labels is open.
    pub autostart_tracking: bool,
}

/// The file dialog a command asks with.
struct FileSpec {
    kind: ChooserKind,
    title: &'static str,
    default_name: &'static str,
    extensions: &'static [&'static str],
}

impl FileSpec {
    fn of(command: Command) -> Option<Self> {
        let spec = |kind, title, default_name, extensions| Some(Self { kind, title, default_name, extensions });
        match command {
            Command::OpenTake => spec(ChooserKind::Folder, "Open a take folder", "", &[]),
            Command::OpenC3d => spec(ChooserKind::Open, "Open a C3D file", "", &["c3d"]),
            Command::OpenProject => spec(ChooserKind::Open, "Open a skelcap project", "", &["json"]),
            Command::LoadSubject => spec(ChooserKind::Open, "Load a subject (skelcap calibrate's subject.json)", "", &["json"]),
            Command::SaveSubject => spec(ChooserKind::Save, "Save the subject", "subject.json", &["json"]),
            Command::ExportCsv => spec(ChooserKind::Save, "Export markers.csv", "markers.csv", &["csv"]),
            Command::ExportBvh => spec(ChooserKind::Save, "Export BVH", "motion.bvh", &["bvh"]),
            Command::ExportC3d => spec(ChooserKind::Save, "Export C3D", "markers.c3d", &["c3d"]),
            Command::ExportGlb => spec(ChooserKind::Save, "Export glTF", "motion.glb", &["glb"]),
            _ => None,
        }
    }
}

/// How markers are coloured.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ColourBy {
    Source,
    Ident,
}

/// What a drawn marker is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Item {
    /// A labeled marker of the run.
    Marker(usize),
    /// A reconstructed point of the shown frame that no marker claimed (or an unlabeled
    /// first-frame point before any run).
    Point(usize),
}

#[derive(Debug, Clone, PartialEq)]
struct Message {
    text: String,
    error: bool,
}

pub fn source_colour(source: Source) -> Color32 {
    match source {
        Source::Trinocular => Color32::from_rgb(80, 220, 110),
        Source::Binocular => Color32::from_rgb(80, 190, 255),
        Source::Bound => Color32::from_rgb(240, 220, 70),
        Source::Predicted => Color32::from_rgb(255, 140, 50),
    }
}

pub fn ident_colour(ident: Ident) -> Color32 {
    match ident {
        Ident::Label => Color32::from_rgb(250, 250, 250),
        // Labelled by the automatic labelling: a paler teal than the tracked green.
        Ident::Auto => Color32::from_rgb(170, 235, 225),
        Ident::Tracked => Color32::from_rgb(80, 220, 110),
        Ident::Joint => Color32::from_rgb(200, 120, 255),
        Ident::Predicted => Color32::from_rgb(255, 140, 50),
    }
}

pub const UNLABELED_COLOUR: Color32 = Color32::from_gray(130);
pub const LABELLED_COLOUR: Color32 = Color32::from_rgb(250, 250, 250);
/// Points read from a C3D file (their source is unknown).
pub const IMPORTED_COLOUR: Color32 = Color32::from_rgb(230, 200, 255);

/// The result a run replaces and an undo restores: the job's raw run and the subject in use
/// (a calibration replaces both).
#[derive(Default)]
pub struct ResultState {
    raw_run: Option<RunResult>,
    subject: Option<(Option<PathBuf>, std::sync::Arc<Subject>)>,
}

/// The markers of one frame as drawn, with what each one is.
#[derive(Debug, Default, Clone, PartialEq)]
pub struct FrameView {
    pub draws: Vec<MarkerDraw>,
    pub items: Vec<Item>,
}

pub struct SkelcapApp {
    session: Option<Session>,
    project_path: Option<PathBuf>,
    decisions: Decisions,
    history: History<ResultState>,
    /// The labels when the labelling dialog opened (its Close writes and runs nothing unless
    /// they changed).
    labels_at_dialog_open: Vec<LabelDecision>,
    playback: Playback,
    /// Zoom, in/out, loop and speed of the timeline.
    transport: Transport,
    /// The frames the graphs' drag selected: what range edits act on.
    selected_range: Option<FrameRange>,
    /// The marker list and trajectory graphs.
    marker_panels: MarkerPanels,
    eye: Eye,
    style: SceneStyle,
    colour_by: ColourBy,
    selection: Option<Item>,
    label_dialog: Option<LabelMarkersDialog>,
    binocular_dialog: Option<usize>,
    job: Option<RunningJob>,
    /// The calibrated subject capture runs with, and the file it came from (None: calibrated in
    /// this session and not saved yet).
    subject: Option<(Option<PathBuf>, std::sync::Arc<Subject>)>,
    /// Calibrate on the take's first this many frames (None: all of them).
    calibration_frames: Option<usize>,
    /// The skeleton's opinion of the binocular candidate shown, computed once per candidate:
    /// (frame, marker, kind) and the text.
    opinion: Option<((usize, String, skelcap_engine::tracking::DecisionKind), String)>,
    messages: Vec<Message>,
    pending: Vec<Command>,
    /// The in-app file chooser open for a command (no native dialog could be shown).
    chooser: Option<(Command, InAppChooser)>,
    /// A command that asks first (why, in a line per reason) before it runs.
    confirm: Option<(Command, Vec<String>)>,
    /// The command the user has just confirmed: it runs without asking again.
    confirmed: Option<Command>,
    gpu: bool,
    dialogs: Box<dyn FileDialogs>,
    model_markers: Vec<LabelChoice>,
    body_segments: Vec<SegmentSpec>,
    autostart_tracking: bool,
    /// Labels changed since the shown run.
    labels_stale: bool,
    dirty: bool,
    last_autosave: Option<f64>,
    frame_all_pending: bool,
    last_time: Option<f64>,
    /// The Edit panel's marker, range and request.
    edit_panel: EditPanel,
    /// The review queue of episodes, and what was asked of it this frame.
    review: ReviewPanel,
    pending_review: Vec<ReviewAction>,
    /// Marker names and trails over the 3-D view (View menu).
    overlay: OverlayOptions,
    /// Where the 3-D view was drawn last frame.
    viewport_rect: Option<egui::Rect>,
}

impl SkelcapApp {
    pub fn new(cc: &eframe::CreationContext<'_>, options: StartOptions) -> Self {
        let gpu = match cc.wgpu_render_state.as_ref() {
            Some(render_state) => {
                ViewportRenderer::install(render_state);
                true
            }
            None => false,
        };
        let mut app = Self {
            session: None,
            project_path: None,
            decisions: Decisions::default(),
            history: History::default(),
            labels_at_dialog_open: Vec::new(),
            playback: Playback::default(),
            transport: Transport::default(),
            selected_range: None,
            marker_panels: MarkerPanels::default(),
            eye: Eye::default(),
            style: SceneStyle::default(),
            colour_by: ColourBy::Source,
            selection: None,
            label_dialog: None,
            binocular_dialog: None,
            job: None,
            subject: None,
            calibration_frames: None,
            opinion: None,
            messages: Vec::new(),
            pending: Vec::new(),
            chooser: None,
            confirm: None,
            confirmed: None,
            gpu,
            dialogs: options.dialogs,
            model_markers: options.model_markers,
            body_segments: options.body_segments,
            autostart_tracking: options.autostart_tracking,
            labels_stale: false,
            dirty: false,
            last_autosave: None,
            frame_all_pending: false,
            last_time: None,
            edit_panel: EditPanel::default(),
            review: ReviewPanel::default(),
            pending_review: Vec::new(),
            overlay: OverlayOptions::default(),
            viewport_rect: None,
        };
        if let Some(dir) = options.take_dir {
            app.open_take(&dir);
        }
        app
    }

    fn info(&mut self, text: impl Into<String>) {
        self.messages.push(Message { text: text.into(), error: false });
    }

    fn error(&mut self, text: impl Into<String>) {
        self.messages.push(Message { text: text.into(), error: true });
    }

    /// Open a take folder, with its project file when there is one.
    pub fn open_take(&mut self, dir: &Path) {
        let take = match Take::load(dir) {
            Ok(take) => take,
            Err(e) => return self.error(format!("cannot open the take: {e}")),
        };
        for warning in &take.warnings {
            self.messages.push(Message { text: warning.clone(), error: false });
        }
        // The take's own marker set, when its labels name one of the built-in sets: its segments
        // are the body drawn and its markers the labelling dialog's choices (as calibrate
        // recognises it). A take without labels keeps the sets the app started with.
        let labelled: Vec<&str> = take.labels.iter().map(|l| l.marker.as_str()).collect();
        if let Some((name, set)) = skelcap_engine::skeleton::markerset::MarkerSet::recognise(&labelled) {
            self.body_segments = crate::gui::demo::segments_of(&set);
            self.model_markers = crate::gui::label_markers_dialog::marker_set_choices(&set);
            self.info(format!("Marker set: {name} (recognised from the take's labels)"));
        }
        let project_path = default_project_path(dir);
        let mut decisions = Decisions {
            labels: take
                .labels
                .iter()
                .map(|l| LabelDecision { marker: l.marker.clone(), joint: l.joint.clone(), position: l.position.to_array() })
                .collect(),
            ..Decisions::default()
        };
        let mut eye = None;
        if project_path.exists() {
            match confine_to_take(dir, &project_path).and_then(|()| ProjectFile::load(&project_path).map_err(|e| anyhow::anyhow!("{e}"))) {
                Ok(project) => {
                    decisions = project.decisions;
                    eye = project.eye;
                    self.info(format!("Project {} loaded", project_path.display()));
                }
                Err(e) => self.error(format!("project not loaded, starting from the take's files: {e}")),
            }
        }
        let name = take.manifest.name.clone();
        let session = Session::new(take, self.body_segments.clone());
        self.info(format!(
            "Opened take {name}: {} cameras, {} frames at {} Hz",
            session.take.cameras.len(),
            session.frame_count(),
            session.take.manifest.frame_rate
        ));
        self.session = Some(session);
        self.project_path = Some(project_path);
        self.decisions = decisions;
        self.history = History::default();
        self.playback = Playback::default();
        (self.transport, self.selected_range) = (Transport::default(), None);
        self.selection = None;
        self.label_dialog = None;
        self.binocular_dialog = None;
        self.labels_stale = false;
        self.dirty = false;
        match eye {
            Some(eye) => self.eye = eye,
            None => self.frame_all_pending = true,
        }
        if self.autostart_tracking && !self.decisions.labels.is_empty() {
            self.start_tracking();
        }
    }

    /// Open a C3D file on its own: its labeled points, no cameras (view, scrub and export only).
    pub fn open_c3d(&mut self, path: &Path) {
        let points = match skelcap_engine::io::c3d::C3dPoints::read(path) {
            Ok(points) => points,
            Err(e) => return self.error(format!("cannot open the C3D: {e}")),
        };
        let session = crate::gui::session::session_from_c3d(path, &points, self.body_segments.clone());
        self.info(format!(
            "Opened {}: {} markers, {} frames at {} Hz",
            path.display(),
            points.labels.len(),
            points.frame_count,
            points.frame_rate
        ));
        self.session = Some(session);
        // A C3D is not a take: no project file beside it. Its first-frame labels are its own
        // point labels that name a marker of the marker set (with the set's joint), as the
        // command takes the ones that name subject markers; capture with no labels takes those.
        self.project_path = None;
        let labels = points
            .labels
            .iter()
            .enumerate()
            .filter_map(|(p, name)| {
                let model = self.model_markers.iter().find(|m| &m.marker == name)?;
                let position = points.position(0, p)?;
                Some(LabelDecision { marker: name.clone(), joint: model.joint.clone(), position: position.to_array() })
            })
            .collect();
        self.decisions = Decisions { labels, ..Decisions::default() };
        self.history = History::default();
        self.playback = Playback::default();
        (self.transport, self.selected_range) = (Transport::default(), None);
        self.selection = None;
        self.label_dialog = None;
        self.binocular_dialog = None;
        self.labels_stale = false;
        self.dirty = false;
        self.frame_all_pending = true;
    }

    fn start_tracking(&mut self) {
        let Some(session) = &self.session else { return self.error("open a take first") };
        if self.job.is_some() {
            return self.error("a job is already running");
        }
        if session.points_input.is_some() {
            return self.error(
                "this is a file of 3-D points: tracking needs a take's 2-D centroids; Run capture (with a subject) identifies the points",
            );
        }
        let job = TrackJob {
            take: session.take.clone(),
            undistorted: session.undistorted.clone(),
            labels: self.decisions.labels(),
            config: session.tracking,
        };
        self.job = Some(RunningJob::start(Box::new(job)));
    }

    /// Load a subject file (`skelcap calibrate`'s output) for capture runs; an unreadable file
    /// is a message and keeps the subject that was loaded.
    pub fn load_subject(&mut self, path: &Path) {
        match Subject::load(path) {
            Ok(subject) => {
                self.info(format!(
                    "Subject {} loaded from {}: {} markers, {} joints",
                    subject.name,
                    path.display(),
                    subject.markers.len(),
                    subject.skeleton.len()
                ));
                self.subject = Some((Some(path.to_path_buf()), std::sync::Arc::new(subject)));
                self.opinion = None;
            }
            Err(e) => self.error(format!("cannot load the subject: {e}")),
        }
    }

    /// Start the capture job (as the "Run capture" action does).
    pub fn run_capture(&mut self) {
        self.start_capture();
    }

    /// Calibrate on the take's first `frames` frames (None: the whole take), as the frame field
    /// beside "Calibrate subject" sets it.
    pub fn set_calibration_frames(&mut self, frames: Option<usize>) {
        self.calibration_frames = frames;
    }

    /// A take with cameras and first-frame labels is open, and no job is running.
    fn can_calibrate(&self) -> bool {
        self.session.as_ref().is_some_and(|s| !s.take.cameras.is_empty()) && !self.decisions.labels.is_empty() && self.job.is_none()
    }

    fn start_calibration(&mut self) {
        let Some(session) = &self.session else { return self.error("open a take first") };
        if self.job.is_some() {
            return self.error("a job is already running");
        }
        if session.take.cameras.is_empty() {
            return self.error("calibration needs a take with cameras and centroids, not a C3D file");
        }
        if !self.asked_first(Command::RunCalibration) {
            return;
        }
        let Some(session) = &self.session else { return };
        let job = CalibrateJob {
            take: session.take.clone(),
            labels: self.decisions.labels(),
            frames: self.calibration_frames,
            config: skelcap_engine::calibration::TakeCalibrationConfig::default(),
        };
        self.job = Some(RunningJob::start(Box::new(job)));
    }

    /// Whether `command` may run now: yes when the labels agree with the marker set and with the
    /// take's own labels.csv, or when the user has confirmed; otherwise the confirm window asks
    /// first, naming each disagreement, and the answer is no for now.
    fn asked_first(&mut self, command: Command) -> bool {
        if self.confirmed.take() == Some(command) {
            return true;
        }
        let reasons = self.label_disagreements();
        if reasons.is_empty() {
            return true;
        }
        self.confirm = Some((command, reasons));
        false
    }

    /// Why the first-frame labels look wrong: a marker attached to another joint than the marker
    /// set attaches it to, or a marker on the point where the take's own labels.csv has another
    /// one (two labels swapped). Calibration would accept either and build a wrong subject.
    fn label_disagreements(&self) -> Vec<String> {
        let Some(session) = &self.session else { return Vec::new() };
        let gate = session.tracking.label_gate_mm;
        let mut reasons = Vec::new();
        for label in &self.decisions.labels {
            if let Some(model) = self.model_markers.iter().find(|m| m.marker == label.marker) {
                if model.joint != label.joint {
                    reasons.push(format!(
                        "{} is labelled on joint {}, but the marker set attaches it to {}",
                        label.marker, label.joint, model.joint
                    ));
                }
            }
            let position = DVec3::from_array(label.position);
            let nearest = session
                .take
                .labels
                .iter()
                .map(|l| (l, (l.position - position).length()))
                .filter(|&(_, d)| d <= gate)
                .min_by(|a, b| a.1.total_cmp(&b.1));
            if let Some((reference, _)) = nearest {
                if reference.marker != label.marker {
                    reasons.push(format!("{} is where the take's labels.csv has {}", label.marker, reference.marker));
                }
            }
        }
        reasons
    }

    /// The confirm window of a command that asks first.
    fn confirm_ui(&mut self, ctx: &egui::Context) {
        let Some((command, reasons)) = &self.confirm else { return };
        let command = *command;
        let mut answer = None;
        egui::Window::new("Check the labels").collapsible(false).default_width(420.0).show(ctx, |ui| {
            ui.label(format!("{} would use labels that look wrong:", command.label()));
            egui::ScrollArea::vertical().max_height(200.0).show(ui, |ui| {
                for reason in reasons {
                    ui.label(reason);
                }
            });
            ui.horizontal(|ui| {
                if ui.button(format!("{} anyway", command.label())).clicked() {
                    answer = Some(true);
                }
                if ui.button("Cancel").clicked() {
                    answer = Some(false);
                }
            });
        });
        match answer {
            Some(true) => {
                self.confirm = None;
                self.confirmed = Some(command);
                self.pending.push(command);
            }
            Some(false) => {
                self.confirm = None;
                self.info(format!("{} cancelled: fix the labels (Label markers…) first", command.label()));
            }
            None => {}
        }
    }

    /// Write the subject (a calibrated one, or a copy of the loaded one) as `skelcap calibrate`
    /// writes it.
    fn save_subject_to(&mut self, path: PathBuf) {
        let Some((_, subject)) = &self.subject else { return self.error("no subject to save: calibrate or load one first") };
        let subject = std::sync::Arc::clone(subject);
        let json = match serde_json::to_string_pretty(&subject.file) {
            Ok(json) => json,
            Err(e) => return self.error(format!("subject not saved: {e}")),
        };
        if let Err(e) = self.check_take_write(&path) {
            return self.error(format!("subject not saved: {e}"));
        }
        match write_atomically(&path, json.as_bytes()) {
            Ok(()) => {
                self.info(format!("Saved subject {} to {}", subject.name, path.display()));
                self.subject = Some((Some(path), subject));
            }
            Err(e) => self.error(format!("subject not saved: {e}")),
        }
    }

    /// The markers the labelling dialog offers (the take's marker set).
    pub fn label_model(&self) -> &[LabelChoice] {
        &self.model_markers
    }

    /// The loaded subject, if any.
    pub fn subject(&self) -> Option<&Subject> {
        self.subject.as_ref().map(|(_, s)| s.as_ref())
    }

    /// A take with first-frame labels (or a file of 3-D points, whose own labels serve) and a
    /// subject are open, and no job is running.
    fn can_capture(&self) -> bool {
        let input = self
            .session
            .as_ref()
            .is_some_and(|s| s.points_input.is_some() || (!s.take.cameras.is_empty() && !self.decisions.labels.is_empty()));
        input && self.subject.is_some() && self.job.is_none()
    }

    fn start_capture(&mut self) {
        let Some(session) = &self.session else { return self.error("open a take first") };
        if self.job.is_some() {
            return self.error("a job is already running");
        }
        if self.subject.is_none() {
            return self.error(
                "load a subject first (Process > Subject…, the file skelcap calibrate writes) or calibrate one (Calibrate subject)",
            );
        }
        if let Some(points) = &session.points_input {
            let Some((_, subject)) = &self.subject else { return };
            let job = CapturePointsJob {
                points: std::sync::Arc::clone(points),
                name: session.take.manifest.name.clone(),
                subject: std::sync::Arc::clone(subject),
                labels: self.decisions.labels(),
                config: skelcap_engine::capture::CaptureConfig::default(),
            };
            self.job = Some(RunningJob::start(Box::new(job)));
            return;
        }
        if session.take.cameras.is_empty() {
            return self.error("capture needs a take with cameras and centroids, or a file of 3-D points");
        }
        if !self.asked_first(Command::RunCapture) {
            return;
        }
        let (Some(session), Some((_, subject))) = (&self.session, &self.subject) else { return };
        let job = CaptureJob {
            take: session.take.clone(),
            subject: subject.clone(),
            labels: self.decisions.labels(),
            config: skelcap_engine::capture::CaptureConfig::default(),
        };
        self.job = Some(RunningJob::start(Box::new(job)));
    }

    fn poll_job(&mut self) {
        let Some(job) = &self.job else { return };
        let Some(outcome) = job.poll() else { return };
        let name = job.name.clone();
        self.job = None;
        self.job_finished(name, outcome);
    }

    fn job_finished(&mut self, name: String, outcome: JobOutcome) {
        match outcome {
            JobOutcome::Done(run) => {
                let summary = format!(
                    "{name} finished: {} frames, {:.1}% of marker-frames identified, {} decisions to review ({:.2} s)",
                    run.report.frames,
                    run.report.identified_percent_overall,
                    run.decisions.iter().filter(|d| d.doubt > 0.0).count(),
                    run.report.seconds
                );
                let calibrated = run.calibrated.then(|| run.skeleton.as_ref().map(|k| std::sync::Arc::clone(&k.subject))).flatten();
                if let Some(session) = &mut self.session {
                    // The run it replaces stays an undo step: no run loses a result for good.
                    if let Some(previous) = session.raw_run.take() {
                        let what = format!("{name} run (replaced the {} run)", previous.report.command);
                        self.history.replaced(
                            &what,
                            ResultState { raw_run: Some(previous), subject: self.subject.clone() },
                            RESULT_UNDO_DEPTH,
                        );
                    }
                    session.set_run(*run, &self.decisions);
                    // An edit the new run cannot take (a marker it does not have) is said, not dropped.
                    for (edit, outcome) in self.decisions.edits.iter().zip(&session.edit_outcomes) {
                        if let Err(e) = outcome {
                            self.messages
                                .push(Message { text: format!("edit not applied to this run: {}: {e}", edit.describe()), error: true });
                        }
                    }
                }
                self.labels_stale = false;
                self.opinion = None;
                self.info(summary);
                if let Some(subject) = calibrated {
                    let file = &subject.file;
                    let located = file.joint_fits.iter().filter(|f| f.method.is_located()).count();
                    self.info(format!(
                        "Subject {} calibrated on frames {}..{}: {located} of {} key joints located, marker residual {:.2} mm RMS; Run capture uses it (Save subject… writes it)",
                        subject.name,
                        file.frames[0],
                        file.frames[1],
                        file.joint_fits.len(),
                        file.marker_residual_rms_mm
                    ));
                    self.subject = Some((None, subject));
                }
            }
            JobOutcome::Cancelled => self.info(format!("{name} cancelled")),
            JobOutcome::Failed(message) => self.error(format!("{name} failed: {message}")),
        }
    }

    /// Wait for the running job (tests; the UI itself never blocks).
    pub fn wait_for_job(&mut self) {
        if let Some(job) = self.job.take() {
            let name = job.name.clone();
            let outcome = job.wait();
            self.job_finished(name, outcome);
        }
    }

    pub fn frame(&self) -> usize {
        self.playback.frame
    }

    /// The viewer's eye (what F and the mouse move).
    pub fn eye(&self) -> Eye {
        self.eye
    }

    /// Scrub to stored frame `frame` (as the timeline's slider does).
    pub fn set_frame(&mut self, frame: usize) {
        let count = self.frame_count();
        self.playback.set_frame(frame, count);
    }

    /// The open take, if any.
    pub fn session(&self) -> Option<&Session> {
        self.session.as_ref()
    }

    pub fn decisions(&self) -> &Decisions {
        &self.decisions
    }

    /// A take and a subject are open and no job is running.
    fn can_auto_label(&self) -> bool {
        self.session.is_some() && self.subject.is_some() && self.job.is_none()
    }

    /// Label the first frame from the loaded subject (issue 21), as one undoable edit: the labels
    /// found replace those of the same markers or points, the user's others stay, and the
    /// labelling dialog then lists what is left.
    pub fn auto_label(&mut self) {
        let (Some(session), Some((_, subject))) = (&self.session, &self.subject) else {
            self.error("Auto-label needs an open take and a loaded subject (Process menu, Subject…)");
            return;
        };
        match crate::gui::auto_label::auto_label_first_frame(session, subject) {
            Ok((found, summary)) => {
                let same_point = |a: &LabelDecision, b: &LabelDecision| {
                    glam::DVec3::from_array(a.position).distance(glam::DVec3::from_array(b.position)) < 1.0
                };
                let mut labels = found.clone();
                for own in &self.decisions.labels {
                    if !found.iter().any(|f| f.marker == own.marker || same_point(f, own)) {
                        labels.push(own.clone());
                    }
                }
                let left = summary.markers - summary.labelled;
                self.set_labels(labels);
                self.info(format!(
                    "Auto-label: {} of {} markers labelled in the first frame in {:.2} s (normalised residual {:.2}); {}",
                    summary.labelled,
                    summary.markers,
                    summary.seconds,
                    summary.normalised_rms,
                    if left == 0 { "nothing left to label".to_string() } else { format!("Label markers… lists the {left} left") }
                ));
            }
            Err(e) => self.error(format!("Auto-label: {e}")),
        }
    }

    /// Replace the first-frame labels (an undoable edit, as the labelling dialog's are).
    pub fn set_labels(&mut self, labels: Vec<LabelDecision>) {
        let before = self.decisions.clone();
        self.history.edit(&mut self.decisions, "set labels", |d| d.labels = labels);
        self.after_decisions_changed(&before);
    }

    /// No job running.
    pub fn is_idle(&self) -> bool {
        self.job.is_none()
    }

    /// Where the point the labelling dialog highlights is, mm (None when the dialog is closed or done).
    pub fn labelling_position(&self) -> Option<glam::Vec3> {
        let point = self.label_dialog.as_ref()?.current()?;
        Some(self.session.as_ref()?.first_frame_points.frame(0).get(point)?.position)
    }

    fn frame_count(&self) -> usize {
        self.session.as_ref().map_or(0, |s| s.frame_count())
    }

    /// The markers drawn at the current frame.
    pub fn frame_view(&self) -> FrameView {
        let mut view = FrameView::default();
        let Some(session) = &self.session else { return view };
        let f = self.playback.frame;
        if self.label_dialog.is_some() && f == 0 {
            return self.first_frame_view();
        }
        if let Some(run) = &session.run {
            if f < run.trajectories.frame_count() {
                for (m, sample) in run.trajectories.frame(f).iter().enumerate() {
                    let Some(s) = sample else { continue };
                    let colour = match self.colour_by {
                        _ if run.imported => IMPORTED_COLOUR,
                        ColourBy::Source => source_colour(s.source),
                        ColourBy::Ident => ident_colour(s.ident),
                    };
                    view.draws.push(MarkerDraw { position: s.position.as_vec3(), colour, radius_mm: MARKER_RADIUS_MM });
                    view.items.push(Item::Marker(m));
                }
                let claimed: Vec<glam::Vec3> = run.trajectories.frame(f).iter().flatten().map(|s| s.position.as_vec3()).collect();
                for (i, p) in run.points.frame(f).iter().enumerate() {
                    if claimed.iter().all(|q| (*q - p.position).length_squared() > 1e-4) {
                        view.draws.push(MarkerDraw { position: p.position, colour: UNLABELED_COLOUR, radius_mm: MARKER_RADIUS_MM * 0.8 });
                        view.items.push(Item::Point(i));
                    }
                }
                return view;
            }
        }
        if f == 0 {
            return self.first_frame_view();
        }
        view
    }

    /// The first-frame points, labelled ones white and the others grey (what labelling shows).
    fn first_frame_view(&self) -> FrameView {
        let mut view = FrameView::default();
        let Some(session) = &self.session else { return view };
        let labels = self.decisions.labels();
        let unlabeled = session.unlabeled_first_frame_points(&labels);
        for (i, p) in session.first_frame_points.frame(0).iter().enumerate() {
            let colour = if unlabeled.contains(&i) { UNLABELED_COLOUR } else { LABELLED_COLOUR };
            view.draws.push(MarkerDraw { position: p.position, colour, radius_mm: MARKER_RADIUS_MM });
            view.items.push(Item::Point(i));
        }
        view
    }

    /// The names and trails drawn over the 3-D view this frame (View ▸ Marker names, trails): the
    /// run's markers by name, and while labelling the first-frame labels given so far.
    fn overlay_items(&self, view: &FrameView) -> (Vec<(glam::Vec3, String, Color32)>, Vec<Trail>) {
        let (mut names, mut trails) = (Vec::new(), Vec::new());
        let Some(session) = &self.session else { return (names, trails) };
        let f = self.playback.frame;
        if self.label_dialog.is_some() && f == 0 {
            // Labelling: every given label by its point, whatever the View menu says.
            for label in &self.decisions.labels {
                names.push((DVec3::from_array(label.position).as_vec3(), label.marker.clone(), LABELLED_COLOUR));
            }
            return (names, trails);
        }
        let Some(run) = &session.run else { return (names, trails) };
        if self.overlay.names {
            for (draw, item) in view.draws.iter().zip(&view.items) {
                if let Item::Marker(m) = item {
                    names.push((draw.position, run.trajectories.marker_names[*m].clone(), Color32::from_gray(220)));
                }
            }
        }
        let markers: Vec<usize> = match (self.overlay.trails, self.selection) {
            (Trails::All, _) => (0..run.trajectories.marker_count()).collect(),
            (Trails::Selected, Some(Item::Marker(m))) => vec![m],
            _ => Vec::new(),
        };
        let half = (TRAIL_SECS * run.trajectories.frame_rate).round() as usize;
        let (from, to) = (f.saturating_sub(half), (f + half + 1).min(run.trajectories.frame_count()));
        for m in markers {
            let positions = (from..to).map(|g| run.trajectories.get(g, m).map(|s| s.position.as_vec3())).collect();
            trails.push(Trail { positions, now: f - from, colour: Color32::from_rgb(255, 230, 120) });
        }
        (names, trails)
    }

    /// Where world point `p` (mm) is drawn in the window, as of the last frame (None before the
    /// 3-D view was drawn, or behind the eye): what a click there picks.
    pub fn screen_position(&self, p: glam::Vec3) -> Option<egui::Pos2> {
        let rect = self.viewport_rect?;
        let size = glam::Vec2::new(rect.width(), rect.height());
        let s = self.eye.screen_position(&self.eye.clip_from_world(size.x / size.y.max(1.0)), p, size)?;
        Some(rect.min + egui::vec2(s.x, s.y))
    }

    /// Select a drawn item, as a click in the 3-D view does (None: clear the selection).
    pub fn select(&mut self, item: Option<Item>) {
        self.selection = item;
    }

    /// The selection's supporting views in the current frame: (camera, raw centroid pixel), the
    /// centroids its rays and the camera views' rings go through. Empty when nothing is selected
    /// or the selection rests on no view (a predicted marker).
    pub fn selection_views(&self) -> Vec<(usize, DVec2)> {
        self.selection.map(|item| self.selection_geometry(item).0).unwrap_or_default()
    }

    /// The selection's supporting views (camera, raw pixel) and 3-D position in the current frame.
    fn selection_geometry(&self, item: Item) -> (Vec<(usize, DVec2)>, Option<DVec3>) {
        let Some(session) = &self.session else { return (Vec::new(), None) };
        let f = self.playback.frame;
        let (views, position) = match (item, &session.run) {
            (Item::Marker(m), Some(run)) => match run.support(f, m) {
                Some(support) => (support.views, support.position),
                None => return (Vec::new(), None),
            },
            (Item::Point(i), Some(run)) if f < run.trajectories.frame_count() && !(self.label_dialog.is_some() && f == 0) => {
                match run.points.frame(f).get(i) {
                    Some(p) => (run.points.views(p), p.position),
                    None => return (Vec::new(), None),
                }
            }
            (Item::Point(i), _) => match session.first_frame_points.frame(0).get(i) {
                Some(p) => (session.first_frame_points.views(p), p.position),
                None => return (Vec::new(), None),
            },
            _ => return (Vec::new(), None),
        };
        let views = views
            .iter()
            .filter(|&&(_, i)| (i as usize) < session.take.centroids.len())
            .map(|&(c, i)| (c as usize, session.take.centroids.point(i as usize)))
            .collect();
        (views, Some(position.as_dvec3()))
    }

    fn overlays(&self, view: &FrameView) -> Vec<ViewOverlay> {
        let Some(session) = &self.session else { return Vec::new() };
        let cameras = &session.take.cameras;
        let f = self.playback.frame;
        let mut overlays = vec![ViewOverlay::default(); cameras.len()];
        for (c, overlay) in overlays.iter_mut().enumerate() {
            if f < session.take.centroids.frame_count() {
                overlay.centroids = session.take.centroids.points(f, c).collect();
            }
            for (draw, item) in view.draws.iter().zip(&view.items) {
                if let Item::Marker(_) = item {
                    if let Some(px) = cameras[c].project(draw.position.as_dvec3()) {
                        overlay.reprojected.push((px, draw.colour));
                    }
                }
            }
        }
        if let Some(item) = self.selection {
            let (views, position) = self.selection_geometry(item);
            add_selection(cameras, &mut overlays, &views, position);
        }
        overlays
    }

    /// The status line of the current frame (tests read it).
    pub fn frame_status_text(&self) -> String {
        let f = self.playback.frame;
        let Some(session) = &self.session else { return "No take open".into() };
        match &session.run {
            Some(run) if run.imported && f < run.stats.len() => {
                format!("Frame {f}: {}/{} present (imported C3D)", run.stats[f].identified, run.trajectories.marker_count())
            }
            Some(run) if f < run.stats.len() => {
                let status = run.status.get(f).copied().unwrap_or(FrameStatus::Missing);
                format!(
                    "Frame {}: {}/{} identified, {}",
                    run.trajectories.first_frame + f,
                    run.stats[f].identified,
                    run.trajectories.marker_count(),
                    status.as_str()
                )
            }
            _ => format!("Frame {f}: not reconstructed yet"),
        }
    }

    /// Pending binocular decisions (no verdict yet), most doubtful first.
    fn pending_binocular(&self) -> Vec<usize> {
        let Some(run) = self.session.as_ref().and_then(|s| s.run.as_ref()) else { return Vec::new() };
        run.decisions
            .iter()
            .enumerate()
            .filter(|(_, d)| is_binocular(d) && self.decisions.verdict(d.frame, &d.marker, d.kind).is_none())
            .map(|(i, _)| i)
            .collect()
    }

    fn apply(&mut self, command: Command, ctx: &egui::Context) {
        let count = self.frame_count();
        match command {
            Command::OpenTake
            | Command::OpenC3d
            | Command::OpenProject
            | Command::LoadSubject
            | Command::SaveSubject
            | Command::ExportCsv
            | Command::ExportBvh
            | Command::ExportGlb
            | Command::ExportC3d => self.ask_path(command),
            Command::SaveProject => self.save_project(),
            Command::Undo => self.undo_or_redo(false),
            Command::Redo => self.undo_or_redo(true),
            Command::PlayPause => {
                // Play starts over from the in frame when the frame is outside in/out or at its end.
                let range = self.transport.play_range(count);
                if !self.playback.playing && (!range.contains(self.playback.frame) || self.playback.frame >= range.end) {
                    self.playback.set_frame(range.start, count);
                }
                self.playback.playing = !self.playback.playing && count > 0;
            }
            Command::ZoomIn | Command::ZoomOut => self.transport.zoom_step(command == Command::ZoomIn, self.playback.frame, count),
            Command::MarkIn => self.transport.mark_in(self.playback.frame, count),
            Command::MarkOut => self.transport.mark_out(self.playback.frame, count),
            Command::ClearInOut => self.transport.in_out = None,
            Command::ToggleLoop => self.transport.looping = !self.transport.looping,
            Command::SpeedUp | Command::SpeedDown => self.transport.change_speed(command == Command::SpeedUp),
            Command::StepForward => self.playback.set_frame(self.playback.frame + 1, count),
            Command::StepBackward => self.playback.set_frame(self.playback.frame.saturating_sub(1), count),
            Command::FirstFrame => self.playback.set_frame(0, count),
            Command::LastFrame => self.playback.set_frame(count.saturating_sub(1), count),
            Command::NextReview => {
                let next = self.session.as_ref().and_then(|s| s.run.as_ref()).and_then(|run| self.review.next(run));
                match next {
                    Some(key) => self.review_action(ReviewAction::Show(key)),
                    None => self.info("Nothing left to review"),
                }
            }
            Command::FrameAll => self.frame_all_pending = true,
            Command::LabelMarkers => self.open_label_dialog(),
            Command::AutoLabel => self.auto_label(),
            Command::ConfirmBinocular => self.binocular_dialog = Some(0),
            Command::RunTracking => self.start_tracking(),
            Command::RunCapture => self.start_capture(),
            Command::RunCalibration => self.start_calibration(),
            Command::CancelJob => {
                if let Some(job) = &self.job {
                    job.progress.cancel();
                }
            }
        }
        ctx.request_repaint();
    }

    /// Do what the review asked: show an episode (its most doubtful frame, its marker selected
    /// and framed), or record verdicts as one undoable step and show the episode that followed.
    pub fn review_action(&mut self, action: ReviewAction) {
        let Some(run) = self.session.as_ref().and_then(|s| s.run.as_ref()) else { return };
        match action {
            ReviewAction::Show(key) => {
                let Some(episode) = self.review.find(run, &key) else { return };
                let first = run.trajectories.first_frame;
                let f = episode.peak_frame.saturating_sub(first);
                self.playback.set_frame(f, run.trajectories.frame_count());
                let marker = run.trajectories.marker_index(&episode.marker);
                self.selection = marker.map(Item::Marker);
                // Frame the marker where it is at that frame, else nearest in the episode.
                let position = marker.and_then(|m| {
                    let near = (episode.first_frame..=episode.last_frame).map(|g| g.saturating_sub(first));
                    std::iter::once(f).chain(near).find_map(|g| run.trajectories.get(g, m)).map(|s| s.position.as_vec3())
                });
                match position {
                    Some(p) => self.eye.frame_all(p - glam::Vec3::splat(REVIEW_FRAME_MM), p + glam::Vec3::splat(REVIEW_FRAME_MM)),
                    None => self.frame_all_pending = true,
                }
                self.review.show(key);
            }
            ReviewAction::Apply { verdicts, what } => {
                // The episode after the settled one (in the order shown) is shown next.
                let next = self.review.next(run).filter(|k| Some(k) != self.review.current.as_ref());
                let before = self.decisions.clone();
                self.history.edit(&mut self.decisions, &what, |d| {
                    for v in verdicts {
                        d.set_verdict(v);
                    }
                });
                self.after_decisions_changed(&before);
                self.info(format!("Decision recorded: {what}"));
                self.review.current = None;
                if let Some(key) = next {
                    self.review_action(ReviewAction::Show(key));
                }
            }
        }
    }

    /// Undo (`redo`: false) or redo one step: decisions, or a result a run had replaced.
    fn undo_or_redo(&mut self, redo: bool) {
        if self.job.is_some() {
            return self.error("a job is running: cancel it or wait before undoing");
        }
        let before = self.decisions.clone();
        let restores_result = self.history.next_restores_result(redo);
        let mut result = ResultState { raw_run: self.session.as_mut().and_then(|s| s.raw_run.take()), subject: self.subject.clone() };
        let done =
            if redo { self.history.redo(&mut self.decisions, &mut result) } else { self.history.undo(&mut self.decisions, &mut result) };
        if let Some(session) = &mut self.session {
            match result.raw_run {
                Some(raw) if restores_result => session.set_run(raw, &self.decisions),
                Some(raw) => session.raw_run = Some(raw),
                None => {
                    session.raw_run = None;
                    session.run = None;
                }
            }
        }
        if restores_result {
            self.subject = result.subject;
            self.opinion = None;
        }
        match (done, redo) {
            (Some(what), false) => self.info(format!("Undid: {what}")),
            (Some(what), true) => self.info(format!("Redid: {what}")),
            (None, false) => return self.info("Nothing to undo"),
            (None, true) => return self.info("Nothing to redo"),
        }
        self.after_decisions_changed(&before);
    }

    /// Turn the Edit panel's request into an edit, try it on the shown run, and record it (an
    /// undo step) only when it applies; the shown run is re-derived with it.
    pub fn apply_edit_request(&mut self, request: EditRequest) {
        let Some(run) = self.session.as_ref().and_then(|s| s.run.as_ref()) else {
            return self.error("nothing to edit: run tracking first");
        };
        let edit = match build_edit(request, &self.edit_panel, run) {
            Ok(edit) => edit,
            Err(e) => return self.error(format!("{}: {e}", request.label())),
        };
        let mut probe = run.trajectories.clone();
        let skeleton = run.skeleton.as_deref().map(|k| skelcap_engine::edit::SkeletonMotion { subject: &k.subject, poses: &k.poses });
        let what = edit.describe();
        let outcome = match skelcap_engine::edit::apply_edit(&mut probe, &edit, &skelcap_engine::edit::EditContext { skeleton }) {
            Ok(outcome) => outcome,
            Err(e) => return self.error(format!("{what}: {e}")),
        };
        let before = self.decisions.clone();
        self.history.edit(&mut self.decisions, &what, |d| d.edits.push(edit));
        self.after_decisions_changed(&before);
        let result = match request {
            EditRequest::FillSpline | EditRequest::FillPattern | EditRequest::FillRigidBody | EditRequest::FillSkeleton => {
                format!("{} frames filled, {} left unfilled", outcome.filled, outcome.unfilled)
            }
            _ => format!("{} samples changed, {} unlabelled", outcome.changed, outcome.unlabelled.len()),
        };
        self.info(format!("Edit: {what}: {result}"));
    }

    fn after_decisions_changed(&mut self, before: &Decisions) {
        self.dirty = true;
        if before.labels != self.decisions.labels {
            self.labels_stale = true;
        }
        if before.verdicts != self.decisions.verdicts || before.edits != self.decisions.edits {
            if let Some(session) = &mut self.session {
                session.reapply(&self.decisions);
            }
        }
    }

    fn open_label_dialog(&mut self) {
        let Some(session) = &self.session else { return self.error("open a take first") };
        let queue = session.unlabeled_first_frame_points(&self.decisions.labels());
        self.playback.set_frame(0, self.frame_count());
        // The run stays: while the dialog is open frame 0 shows the first-frame points instead
        // (frame_view), and closing it gives the run back untouched.
        self.labels_at_dialog_open = self.decisions.labels.clone();
        self.label_dialog = Some(LabelMarkersDialog::new(queue));
    }

    /// Whether the subject model's markers are the labels (a capture take whose marker names the
    /// model knows, or an unlabeled take with as many markers as the model) rather than joints.
    fn model_applies(&self) -> bool {
        let Some(session) = &self.session else { return false };
        let labels = &self.decisions.labels;
        !self.model_markers.is_empty()
            && if labels.is_empty() {
                session.take.manifest.marker_count == self.model_markers.len()
            } else {
                labels.iter().all(|l| self.model_markers.iter().any(|m| m.marker == l.marker))
            }
    }

    fn available_choices(&self) -> Vec<LabelChoice> {
        if !self.model_applies() {
            return label_choices(&[]);
        }
        label_choices(&self.model_markers).into_iter().filter(|c| !self.decisions.labels.iter().any(|l| l.marker == c.marker)).collect()
    }

    /// The model's suggestion for a first-frame point: the model marker whose earlier label lies
    /// nearest (a take relabelled), else the first choice.
    fn suggestion(&self, point: usize, choices: &[LabelChoice]) -> usize {
        let Some(session) = &self.session else { return 0 };
        let Some(p) = session.first_frame_points.frame(0).get(point) else { return 0 };
        let reference = session.take.labels.iter().filter(|l| (l.position.as_vec3() - p.position).length() < 45.0);
        reference
            .min_by(|a, b| (a.position.as_vec3() - p.position).length().total_cmp(&(b.position.as_vec3() - p.position).length()))
            // By marker name only: another marker of the same joint is no suggestion.
            .and_then(|l| choices.iter().position(|c| c.marker == l.marker))
            .unwrap_or(0)
    }

    fn label_dialog_ui(&mut self, ctx: &egui::Context) {
        let Some(mut dialog) = self.label_dialog.take() else { return };
        let choices = self.available_choices();
        let describe = match (dialog.current(), &self.session) {
            (Some(point), Some(session)) => {
                if dialog.filter.is_empty() && dialog.cursor == 0 {
                    dialog.preselect(self.suggestion(point, &choices));
                }
                self.selection = Some(Item::Point(point));
                match session.first_frame_points.frame(0).get(point) {
                    Some(p) => format!(
                        "at ({:.0}, {:.0}, {:.0}) mm, {} views",
                        p.position.x,
                        p.position.y,
                        p.position.z,
                        session.first_frame_points.views(p).len()
                    ),
                    None => String::new(),
                }
            }
            _ => String::new(),
        };
        let action = label_markers_dialog(ctx, &mut dialog, &choices, &describe);
        match action {
            Some(LabelAction::Accept { point, choice }) => {
                let position =
                    self.session.as_ref().and_then(|s| s.first_frame_points.frame(0).get(point).map(|p| p.position.as_dvec3().to_array()));
                if let Some(position) = position {
                    let marker = unique_marker_name(&choice, &self.decisions.labels);
                    let before = self.decisions.clone();
                    self.history.edit(&mut self.decisions, &format!("label {marker}"), |d| {
                        d.labels.push(LabelDecision { marker: marker.clone(), joint: choice.joint.clone(), position })
                    });
                    self.after_decisions_changed(&before);
                }
                // The point leaves the list of what is unlabelled; the highlight moves on.
                dialog.labelled(point);
                if dialog.current().is_some() {
                    self.label_dialog = Some(dialog);
                } else {
                    self.selection = None;
                    self.finish_labelling();
                }
            }
            Some(LabelAction::Skip) => self.advance_label_dialog(dialog),
            Some(LabelAction::Close) => {
                self.selection = None;
                self.finish_labelling();
            }
            None => self.label_dialog = Some(dialog),
        }
    }

    /// Next point; after the last one the dialog closes and the labels are written.
    fn advance_label_dialog(&mut self, mut dialog: LabelMarkersDialog) {
        dialog.advance();
        if dialog.current().is_some() {
            self.label_dialog = Some(dialog);
        } else {
            self.selection = None;
            self.finish_labelling();
        }
    }

    /// When the dialog changed the labels: write labels.csv into the take (naming it in take.toml
    /// when needed) and, when there is no run yet, track from them (a run there is stays: the
    /// side panel says it predates the labels, and re-running it is the user's call, undoable).
    /// Unchanged labels write and run nothing.
    fn finish_labelling(&mut self) {
        let Some(session) = &self.session else { return };
        if self.decisions.labels.is_empty() || self.decisions.labels == self.labels_at_dialog_open {
            return;
        }
        if session.points_input.is_some() {
            // A file of 3-D points is no take folder: its labels stay decisions of the session.
            return self.info(format!("{} first-frame labels set: Run capture uses them", self.decisions.labels.len()));
        }
        let take = &session.take;
        let mm = take.manifest.units.mm_per_unit();
        let name = take.manifest.labels.clone().unwrap_or_else(|| "labels.csv".into());
        // The labels file, and take.toml when it has to name it, are checked before either is
        // written: a name that leaves the take folder is refused, never written through.
        let manifest_path = take.dir.join("take.toml");
        let checked = take_file(&take.dir, "labels", &name).map_err(anyhow::Error::from).and_then(|path| match take.manifest.labels {
            None => confine_to_take(&take.dir, &manifest_path).map(|()| path),
            Some(_) => Ok(path),
        });
        let path = match checked {
            Ok(path) => path,
            Err(e) => {
                self.error(format!("labels not written: {e}"));
                return self.track_first_labels();
            }
        };
        let text = skelcap_engine::io::labels::to_csv(&self.decisions.labels(), mm);
        let mut result = write_atomically(&path, text.as_bytes()).map_err(|e| e.to_string());
        if result.is_ok() && take.manifest.labels.is_none() {
            result = std::fs::read_to_string(&manifest_path).map_err(|e| format!("{}: {e}", manifest_path.display())).and_then(|text| {
                // A flat manifest takes one more line; one with tables is rewritten whole.
                let updated = if text.lines().any(|l| l.trim_start().starts_with('[')) {
                    let mut manifest = take.manifest.clone();
                    manifest.labels = Some(name.clone());
                    manifest.to_toml()
                } else {
                    format!("{}\nlabels = \"{name}\"\n", text.trim_end())
                };
                write_atomically(&manifest_path, updated.as_bytes()).map_err(|e| e.to_string())
            });
        }
        match result {
            Ok(()) => self.info(format!("Wrote {} ({} labels)", path.display(), self.decisions.labels.len())),
            Err(e) => self.error(format!("labels not written: {e}")),
        }
        self.track_first_labels();
    }

    /// Track from new labels when nothing was run yet (no result to replace).
    fn track_first_labels(&mut self) {
        if self.session.as_ref().is_some_and(|s| s.raw_run.is_none() && s.points_input.is_none()) {
            self.start_tracking();
        }
    }

    fn binocular_dialog_ui(&mut self, ctx: &egui::Context) {
        let Some(cursor) = self.binocular_dialog else { return };
        let pending = self.pending_binocular();
        let cursor = if pending.is_empty() { 0 } else { cursor % pending.len() };
        let candidate_index = pending.get(cursor).copied();
        let mut verdict: Option<(Verdict, String)> = None;
        if let Some(k) = candidate_index {
            self.update_opinion(k);
        }
        let action = {
            let session = self.session.as_ref();
            let run = session.and_then(|s| s.run.as_ref());
            let candidate = match (session, run, candidate_index) {
                (Some(session), Some(run), Some(k)) => {
                    let decision = &run.decisions[k];
                    let f = decision.frame.saturating_sub(run.trajectories.first_frame);
                    let m = run.trajectories.marker_index(&decision.marker);
                    let support = m.and_then(|m| run.support(f, m));
                    let mut views = Vec::new();
                    if let Some(p) = support {
                        let cameras = &session.take.cameras;
                        let supporting: Vec<(usize, DVec2)> = p
                            .views
                            .iter()
                            .filter(|&&(_, i)| (i as usize) < session.take.centroids.len())
                            .map(|&(c, i)| (c as usize, session.take.centroids.point(i as usize)))
                            .collect();
                        let mut overlays = vec![ViewOverlay::default(); cameras.len()];
                        for (c, o) in overlays.iter_mut().enumerate() {
                            o.centroids = session.take.centroids.points(decision.frame, c).collect();
                        }
                        add_selection(cameras, &mut overlays, &supporting, Some(p.position.as_dvec3()));
                        for &(c, _) in supporting.iter().take(2) {
                            views.push((&cameras[c], overlays[c].clone()));
                        }
                    }
                    Some(BinocularCandidate {
                        decision,
                        position: (cursor, pending.len()),
                        rms_px: support.and_then(|p| p.rms_px),
                        views,
                        skeleton_opinion: self.opinion.as_ref().map(|(_, text)| text.clone()).unwrap_or_default(),
                    })
                }
                _ => None,
            };
            if let (Some(c), Some(run)) = (&candidate, run) {
                // Show the candidate in the 3-D view: jump to its frame and select it.
                let f = c.decision.frame.saturating_sub(run.trajectories.first_frame);
                if self.playback.frame != f {
                    self.playback.set_frame(f, run.trajectories.frame_count());
                }
            }
            let action = confirm_binocular_dialog(ctx, candidate.as_ref());
            if let (Some(c), Some(a @ (BinocularAction::Accept | BinocularAction::Reject))) = (&candidate, action) {
                let accepted = a == BinocularAction::Accept;
                verdict = Some((
                    Verdict { frame: c.decision.frame, marker: c.decision.marker.clone(), kind: c.decision.kind, accepted },
                    format!("{} {} at frame {}", if accepted { "accept" } else { "reject" }, c.decision.marker, c.decision.frame),
                ));
            }
            action
        };
        if let (Some(k), Some(run)) = (candidate_index, self.session.as_ref().and_then(|s| s.run.as_ref())) {
            self.selection = run.trajectories.marker_index(&run.decisions[k].marker).map(Item::Marker);
        }
        if let Some((v, what)) = verdict {
            let before = self.decisions.clone();
            self.history.edit(&mut self.decisions, &what, |d| d.set_verdict(v));
            self.after_decisions_changed(&before);
            self.info(format!("Decision recorded: {what}"));
        }
        self.binocular_dialog = match action {
            Some(BinocularAction::Close) => None,
            Some(BinocularAction::Next) => Some(cursor + 1),
            _ => Some(cursor),
        };
    }

    /// Compute the skeleton's opinion of decision `k` of the shown run, unless it is the one
    /// already computed (a fit: once per candidate, not per repaint).
    fn update_opinion(&mut self, k: usize) {
        let Some(run) = self.session.as_ref().and_then(|s| s.run.as_ref()) else { return };
        let Some(decision) = run.decisions.get(k) else { return };
        let key = (decision.frame, decision.marker.clone(), decision.kind);
        if self.opinion.as_ref().is_some_and(|(k, _)| *k == key) {
            return;
        }
        let text = self.skeleton_opinion(run, decision);
        self.opinion = Some((key, text));
    }

    /// What the skeleton says about a binocular candidate, for the user ([`skeleton_opinion`]:
    /// the run's fitted subject, else the loaded or calibrated one).
    fn skeleton_opinion(&self, run: &crate::gui::session::RunResult, decision: &skelcap_engine::tracking::Decision) -> String {
        let Some(session) = &self.session else { return String::new() };
        skeleton_opinion(session, self.subject.as_ref().map(|(_, s)| s.as_ref()), run, decision).text
    }

    fn save_project(&mut self) {
        let (Some(session), Some(path)) = (&self.session, self.project_path.clone()) else {
            return self.error("open a take first");
        };
        let project = self.project_file(session);
        if let Err(e) = self.check_take_write(&path) {
            return self.error(format!("project not saved: {e}"));
        }
        match project.save(&path) {
            Ok(()) => {
                self.dirty = false;
                let _ = std::fs::remove_file(recovery_path(&path));
                self.info(format!("Saved {}", path.display()));
            }
            Err(e) => self.error(format!("project not saved: {e}")),
        }
    }

    /// Refuse a write into the open take that would land outside its folder ([`confine_to_take`]).
    /// A C3D opened on its own is no take: its folder is the user's.
    fn check_take_write(&self, path: &Path) -> anyhow::Result<()> {
        match &self.session {
            Some(session) if !session.take.cameras.is_empty() => confine_to_take(&session.take.dir, path),
            _ => Ok(()),
        }
    }

    fn project_file(&self, session: &Session) -> ProjectFile {
        ProjectFile {
            format_version: PROJECT_FORMAT_VERSION,
            take_dir: session.take.dir.clone(),
            decisions: self.decisions.clone(),
            eye: Some(self.eye),
            frame: self.playback.frame,
        }
    }

    /// Write the recovery file when the project changed and the interval has passed (`now` is the
    /// UI clock, seconds; called every frame).
    pub fn autosave(&mut self, now: f64) {
        if !self.dirty {
            return;
        }
        let last = *self.last_autosave.get_or_insert(now);
        if now - last < AUTOSAVE_SECS {
            return;
        }
        self.last_autosave = Some(now);
        if let (Some(session), Some(path)) = (&self.session, &self.project_path) {
            let recovery = recovery_path(path);
            let saved = self
                .check_take_write(&recovery)
                .and_then(|()| self.project_file(session).save(&recovery).map_err(|e| anyhow::anyhow!("{e}")));
            if let Err(e) = saved {
                let text = format!("autosave failed: {e}");
                self.error(text);
            }
        }
    }

    /// Why `command` (an export) cannot run now, before a file is asked for.
    fn export_refused(&self, command: Command) -> Option<String> {
        let Some(session) = &self.session else { return Some("open a take first".into()) };
        let Some(run) = &session.run else { return Some("nothing to export: run tracking first".into()) };
        (command == Command::ExportCsv && run.imported)
            .then(|| "markers.csv needs each sample's source and identification, which a C3D file does not carry: export C3D or BVH".into())
    }

    /// Write the export `command` names to `path`.
    fn export_to(&mut self, command: Command, path: PathBuf) {
        if let Some(refused) = self.export_refused(command) {
            return self.error(refused);
        }
        let Some(session) = &self.session else { return };
        let Some(run) = &session.run else { return };
        let mm = session.take.manifest.units.mm_per_unit();
        let bytes: anyhow::Result<Vec<u8>> = match command {
            Command::ExportCsv => Ok(run.trajectories.to_csv(mm).into_bytes()),
            // The fitted skeleton's motion when the run has one (capture, calibrate), written by
            // the engine as the commands write motion.bvh; else the joints of the marker groups.
            Command::ExportBvh => match (&run.skeleton, &session.body) {
                (Some(fitted), _) => skelcap_engine::export::bvh::to_bvh(
                    &fitted.subject.skeleton,
                    &fitted.poses,
                    run.trajectories.frame_rate,
                    skelcap_engine::export::bvh::BvhUnits::default(),
                    &skelcap_engine::export::bvh::BvhConfig::default(),
                )
                .map(String::into_bytes)
                .map_err(|e| anyhow::anyhow!("BVH export: {e}")),
                (None, Some(body)) => Ok(crate::gui::export::bvh(body, &run.trajectories).into_bytes()),
                (None, None) => Err(anyhow::anyhow!("no body to export: this take has no marker set segments and no fitted skeleton")),
            },
            Command::ExportGlb => match &run.skeleton {
                Some(fitted) => {
                    crate::gui::export::glb(fitted, run.trajectories.frame_rate).map_err(|e| anyhow::anyhow!("glTF export: {e}"))
                }
                None => Err(anyhow::anyhow!("glTF export needs a fitted skeleton: run capture or calibration first")),
            },
            _ => skelcap_engine::io::c3d::C3dPoints::from_trajectories(&run.trajectories, session.take.manifest.units)
                .to_bytes()
                .map_err(|e| anyhow::anyhow!("C3D export: {e}")),
        };
        let bytes = match bytes {
            Ok(b) => b,
            Err(e) => return self.error(e.to_string()),
        };
        if let Err(e) = self.check_take_write(&path) {
            return self.error(format!("export failed: {e}"));
        }
        match write_atomically(&path, &bytes) {
            Ok(()) => self.info(format!("Exported {}", path.display())),
            Err(e) => self.error(format!("export failed: {e}")),
        }
    }

    /// Ask for the file or folder `command` needs: the native dialog, or when none can be shown,
    /// the in-app chooser (saying why). The answer goes to [`Self::path_chosen`].
    fn ask_path(&mut self, command: Command) {
        let Some(spec) = FileSpec::of(command) else { return };
        if let Some(refused) = self.export_refused(command).filter(|_| spec.kind == ChooserKind::Save && command != Command::SaveSubject) {
            return self.error(refused);
        }
        if command == Command::SaveSubject && self.subject.is_none() {
            return self.error("no subject to save: calibrate or load one first");
        }
        let native = match self.dialogs.unavailable() {
            Some(reason) => Err(reason),
            None => {
                let answer = match spec.kind {
                    ChooserKind::Folder => self.dialogs.pick_folder(spec.title),
                    ChooserKind::Open => self.dialogs.pick_file(spec.title, spec.extensions),
                    ChooserKind::Save => self.dialogs.save_file(spec.title, spec.default_name, spec.extensions),
                };
                match (answer, self.dialogs.unavailable()) {
                    (Some(path), _) => Ok(Some(path)),
                    (None, Some(reason)) => Err(reason),
                    (None, None) => Ok(None),
                }
            }
        };
        match native {
            Ok(Some(path)) => self.path_chosen(command, path),
            Ok(None) => self.info(format!("{} cancelled", command.label())),
            Err(reason) => {
                let folder = self.chooser_folder();
                self.info(format!("{}: {reason}; using the in-app file chooser", command.label()));
                self.chooser = Some((command, InAppChooser::open(spec.kind, spec.title, &folder, spec.default_name, spec.extensions)));
            }
        }
    }

    /// Where the in-app chooser starts: the open take's folder (a C3D's own), else the working one.
    fn chooser_folder(&self) -> PathBuf {
        match &self.session {
            Some(s) if !s.take.dir.as_os_str().is_empty() => std::path::absolute(&s.take.dir).unwrap_or_else(|_| s.take.dir.clone()),
            _ => std::env::current_dir().unwrap_or_default(),
        }
    }

    /// The in-app chooser, while one is open.
    fn chooser_ui(&mut self, ctx: &egui::Context) {
        let Some((command, chooser)) = &mut self.chooser else { return };
        let command = *command;
        match chooser.show(ctx) {
            Some(ChooserAnswer::Chosen(path)) => {
                self.chooser = None;
                self.path_chosen(command, path);
            }
            Some(ChooserAnswer::Cancelled) => {
                self.chooser = None;
                self.info(format!("{} cancelled", command.label()));
            }
            None => {}
        }
    }

    /// Carry out `command` on the file or folder the user chose.
    fn path_chosen(&mut self, command: Command, path: PathBuf) {
        match command {
            Command::OpenTake => self.open_take(&path),
            Command::OpenC3d => self.open_c3d(&path),
            Command::OpenProject => self.open_project(&path),
            Command::LoadSubject => self.load_subject(&path),
            Command::SaveSubject => self.save_subject_to(path),
            Command::ExportC3d | Command::ExportBvh | Command::ExportGlb | Command::ExportCsv => self.export_to(command, path),
            other => self.error(format!("{} takes no file", other.label())),
        }
    }

    fn open_project(&mut self, path: &Path) {
        match ProjectFile::load(path) {
            Ok(project) => {
                self.open_take(&project.take_dir.clone());
                self.decisions = project.decisions;
                self.eye = project.eye.unwrap_or(self.eye);
                self.playback.set_frame(project.frame, self.frame_count());
                self.project_path = Some(path.to_path_buf());
                self.labels_stale = true;
            }
            Err(e) => self.error(e.to_string()),
        }
    }

    fn menu_ui(&mut self, ui: &mut egui::Ui) {
        let button = |ui: &mut egui::Ui, pending: &mut Vec<Command>, command: Command, enabled: bool| {
            let mut b = egui::Button::new(command.label());
            if let Some(s) = command.shortcut() {
                b = b.shortcut_text(ui.ctx().format_shortcut(&s));
            }
            if ui.add_enabled(enabled, b).clicked() {
                pending.push(command);
                ui.close();
            }
        };
        let has_take = self.session.is_some();
        let has_run = self.session.as_ref().is_some_and(|s| s.run.is_some());
        let (can_undo, can_redo, running) = (self.history.can_undo(), self.history.can_redo(), self.job.is_some());
        let (can_capture, can_auto_label) = (self.can_capture(), self.can_auto_label());
        let (can_calibrate, has_subject) = (self.can_calibrate(), self.subject.is_some());
        let pending = &mut self.pending;
        egui::MenuBar::new().ui(ui, |ui| {
            ui.menu_button("File", |ui| {
                button(ui, pending, Command::OpenTake, true);
                button(ui, pending, Command::OpenC3d, true);
                button(ui, pending, Command::OpenProject, true);
                button(ui, pending, Command::SaveProject, has_take);
                ui.separator();
                button(ui, pending, Command::ExportC3d, has_run);
                button(ui, pending, Command::ExportBvh, has_run);
                button(ui, pending, Command::ExportGlb, has_run);
                button(ui, pending, Command::ExportCsv, has_run);
            });
            ui.menu_button("Edit", |ui| {
                button(ui, pending, Command::Undo, can_undo);
                button(ui, pending, Command::Redo, can_redo);
            });
            ui.menu_button("Process", |ui| {
                button(ui, pending, Command::LabelMarkers, has_take);
                button(ui, pending, Command::AutoLabel, can_auto_label);
                button(ui, pending, Command::ConfirmBinocular, has_run);
                button(ui, pending, Command::RunTracking, has_take && !running);
                button(ui, pending, Command::RunCalibration, can_calibrate);
                button(ui, pending, Command::LoadSubject, true);
                button(ui, pending, Command::SaveSubject, has_subject);
                button(ui, pending, Command::RunCapture, can_capture);
                button(ui, pending, Command::CancelJob, running);
                button(ui, pending, Command::NextReview, has_run);
            });
            ui.menu_button("View", |ui| {
                button(ui, pending, Command::FrameAll, has_take);
                ui.checkbox(&mut self.style.show_body, "Body cylinders");
                ui.checkbox(&mut self.style.show_skeleton, "Skeleton");
                ui.checkbox(&mut self.style.show_rays, "Rays to the selection");
                ui.checkbox(&mut self.marker_panels.show_list, "Marker list");
                ui.checkbox(&mut self.marker_panels.show_graphs, "Trajectory graphs");
                ui.radio_value(&mut self.colour_by, ColourBy::Source, "Colour by source");
                ui.radio_value(&mut self.colour_by, ColourBy::Ident, "Colour by ident");
                ui.separator();
                ui.checkbox(&mut self.overlay.names, "Marker names");
                ui.radio_value(&mut self.overlay.trails, Trails::Off, "No trails");
                ui.radio_value(&mut self.overlay.trails, Trails::Selected, "Trail of the selection");
                ui.radio_value(&mut self.overlay.trails, Trails::All, "Trails of all markers");
            });
        });
    }

    fn side_ui(&mut self, ui: &mut egui::Ui) {
        ui.horizontal(|ui| {
            for command in [Command::LabelMarkers, Command::RunTracking, Command::ConfirmBinocular, Command::Undo] {
                if ui.button(command.label()).clicked() {
                    self.pending.push(command);
                }
            }
            let can_auto_label = self.can_auto_label();
            let auto = ui.add_enabled(can_auto_label, egui::Button::new(Command::AutoLabel.label()));
            if auto.on_disabled_hover_text("needs an open take and a loaded subject").clicked() {
                self.pending.push(Command::AutoLabel);
            }
        });
        ui.horizontal(|ui| {
            let can_calibrate = self.can_calibrate();
            if ui.add_enabled(can_calibrate, egui::Button::new(Command::RunCalibration.label())).clicked() {
                self.pending.push(Command::RunCalibration);
            }
            let take_frames = self.session.as_ref().map_or(0, |s| s.take.frame_count());
            let mut whole = self.calibration_frames.is_none();
            ui.checkbox(&mut whole, "all frames");
            if whole {
                self.calibration_frames = None;
            } else {
                let frames = self.calibration_frames.get_or_insert(take_frames.min(600));
                ui.add(egui::DragValue::new(frames).range(1..=take_frames.max(1)).suffix(" first frames"));
            }
        });
        ui.horizontal(|ui| {
            if ui.button(Command::LoadSubject.label()).clicked() {
                self.pending.push(Command::LoadSubject);
            }
            let can_capture = self.can_capture();
            if ui.add_enabled(can_capture, egui::Button::new(Command::RunCapture.label())).clicked() {
                self.pending.push(Command::RunCapture);
            }
            match &self.subject {
                Some((_, subject)) => ui.label(format!("Subject: {}", subject.name)),
                None => ui.weak("No subject: capture needs one"),
            };
        });
        if let Some(job) = &self.job {
            ui.horizontal(|ui| {
                // A fixed share of the width: a bar that takes all of it would push the Cancel
                // button out and grow the panel every frame.
                let width = (ui.available_width() - 110.0).max(60.0);
                let stage = job.progress.stage();
                let text = if stage.is_empty() { format!("{}…", job.name) } else { format!("{}: {stage}…", job.name) };
                ui.add(egui::ProgressBar::new(job.progress.fraction()).desired_width(width).text(text));
                if ui.button(Command::CancelJob.label()).clicked() {
                    self.pending.push(Command::CancelJob);
                }
            });
        }
        if self.labels_stale {
            ui.colored_label(Color32::YELLOW, "Labels changed since the last run: run tracking to update.");
        }
        ui.separator();
        ui.label(self.frame_status_text());
        if let Some(fitted) = self.session.as_ref().and_then(|s| s.run.as_ref()).and_then(|r| r.skeleton.as_ref()) {
            ui.label(format!("Fitted skeleton of {}: {} joints", fitted.subject.name, fitted.joint_names.len()));
        }
        if let Some(item) = self.selection {
            ui.label(self.describe(item));
        }
        ui.separator();
        if let Some(session) = &self.session {
            let loaded = self.subject.as_ref().map(|(_, s)| s.as_ref());
            if let Some(action) = self.review.review_ui(ui, session, loaded, &self.decisions.verdicts) {
                self.pending_review.push(action);
            }
        }
        if let Some(run) = self.session.as_ref().and_then(|s| s.run.as_ref()) {
            let selected = match self.selection {
                Some(Item::Marker(m)) => Some(m),
                _ => None,
            };
            // The graphs' drag selection, else the timeline's in/out.
            let marked = self.selected_range.or(self.transport.in_out);
            egui::CollapsingHeader::new("Edit markers")
                .default_open(true)
                .show(ui, |ui| edit_markers_ui(ui, &mut self.edit_panel, run, selected, marked));
            let curves = self.session.as_ref().map_or(&[][..], |s| s.curves.as_slice());
            let frame = self.playback.frame;
            egui::CollapsingHeader::new("Plots").default_open(false).show(ui, |ui| crate::gui::plots::plots_ui(ui, run, curves, frame));
        }
        self.legend_panel_ui(ui);
        ui.separator();
        egui::ScrollArea::vertical().id_salt("messages").stick_to_bottom(true).show(ui, |ui| {
            for m in self.messages.iter().rev().take(30).rev() {
                if m.error {
                    ui.colored_label(Color32::from_rgb(255, 110, 100), &m.text);
                } else {
                    ui.label(&m.text);
                }
            }
        });
    }

    fn describe(&self, item: Item) -> String {
        let Some(session) = &self.session else { return String::new() };
        match (item, &session.run) {
            (Item::Marker(m), Some(run)) => {
                let f = self.playback.frame;
                let name = run.trajectories.marker_names.get(m).cloned().unwrap_or_default();
                match run.trajectories.get(f, m) {
                    Some(s) => format!(
                        "Selected {name}: {} / {}, {} views, ({:.0}, {:.0}, {:.0}) mm",
                        s.source.as_str(),
                        s.ident.as_str(),
                        s.views,
                        s.position.x,
                        s.position.y,
                        s.position.z
                    ),
                    None => format!("Selected {name}: not identified in this frame"),
                }
            }
            (Item::Point(i), _) => format!("Selected unlabeled point {i}"),
            _ => String::new(),
        }
    }

    /// Run one UI frame (the eframe entry point calls this).
    pub fn ui_frame(&mut self, ui: &mut egui::Ui) {
        let ctx = ui.ctx().clone();
        self.poll_job();
        let now = ctx.input(|i| i.time);
        let dt = self.last_time.map_or(0.0, |t| now - t);
        self.last_time = Some(now);
        let (rate, count) = self.session.as_ref().map_or((0.0, 0), |s| (s.take.manifest.frame_rate, s.frame_count()));
        let frame_before = self.playback.frame;
        let range = self.transport.play_range(count);
        self.playback.tick_within(dt, rate * self.transport.speed(), range, self.transport.looping, count);
        if self.playback.playing || self.job.is_some() {
            ctx.request_repaint();
        }
        // While a dialog is open its plain keys (arrows, Enter, letters) are its own; the
        // modified ones (Ctrl+Z, Ctrl+Shift+Z, ...) still apply.
        let dialog_open =
            self.label_dialog.is_some() || self.binocular_dialog.is_some() || self.confirm.is_some() || self.chooser.is_some();
        self.pending.extend(Command::from_input(&ctx, dialog_open));

        let frame_view = self.frame_view();
        egui::Panel::top("menu").show(ui, |ui| self.menu_ui(ui));
        egui::Panel::bottom("timeline").show(ui, |ui| {
            let status: &[FrameStatus] = self.session.as_ref().and_then(|s| s.run.as_ref()).map_or(&[], |r| r.status.as_slice());
            timeline_ui(ui, &mut self.playback, &mut self.transport, count, status, &mut self.pending);
        });
        egui::Panel::right("side").default_size(360.0).size_range(220.0..=900.0).resizable(true).show(ui, |ui| self.side_ui(ui));
        self.marker_list_panel_ui(ui);
        egui::Panel::bottom("camera views").default_size(230.0).resizable(true).show(ui, |ui| match &self.session {
            Some(s) if !s.take.cameras.is_empty() => camera_views_ui(ui, &s.take.cameras, &self.overlays(&frame_view)),
            Some(_) => {
                empty_views_ui(ui);
            }
            None => {
                ui.label("Open a take (File > Open take…) or start skelcap with a take folder: skelcap open TAKE_DIR");
            }
        });
        self.graphs_panel_ui(ui);

        // The 3-D view last: it takes what the panels left.
        let mut pose = BodyPose::default();
        let has_body = self.session.as_ref().is_some_and(|s| {
            let f = self.playback.frame;
            if let Some(fitted) = s.run.as_ref().and_then(|r| r.skeleton.as_ref()).and_then(|k| k.frames.get(f)) {
                pose.clone_from(fitted);
                return true;
            }
            match (&s.run, &s.body) {
                (Some(run), Some(body)) if f < run.trajectories.frame_count() => {
                    body.pose(run.trajectories.frame(f), &mut pose);
                    true
                }
                _ => false,
            }
        });
        let selected = self.selection.and_then(|item| frame_view.items.iter().position(|i| *i == item));
        let glyphs: &[_] = self.session.as_ref().map_or(&[], |s| s.glyphs.as_slice());
        let mut ray_cameras: Vec<usize> = self.selection_views().iter().map(|&(c, _)| c).collect();
        ray_cameras.sort_unstable();
        ray_cameras.dedup();
        let input = SceneInput {
            cameras: glyphs,
            markers: &frame_view.draws,
            selected,
            ray_cameras: &ray_cameras,
            body: has_body.then_some(&pose),
            style: self.style,
        };
        if self.frame_all_pending {
            if let Some((lo, hi)) = performer_bounds(&input).or_else(|| bounds(&input)) {
                self.eye.frame_all(lo, hi);
            }
            self.frame_all_pending = false;
        }
        let gpu = self.gpu;
        let mut eye = self.eye;
        let (names, trails) = self.overlay_items(&frame_view);
        let (response, rect) = egui::CentralPanel::no_frame()
            .show(ui, |ui| {
                let rect = ui.available_rect_before_wrap();
                let response = viewport_ui(ui, &mut eye, &input, gpu);
                overlay_ui(&ui.painter_at(rect), rect, &eye, &names, &trails);
                (response, rect)
            })
            .inner;
        self.eye = eye;
        self.viewport_rect = Some(rect);
        if let Some(hit) = response.clicked {
            self.selection = hit.and_then(|i| frame_view.items.get(i).copied());
            // Click-to-label: a first-frame point clicked while the labelling dialog is open.
            if let (Some(dialog), Some(Item::Point(p)), 0) = (&mut self.label_dialog, self.selection, self.playback.frame) {
                dialog.clicked(p);
            }
        }

        self.label_dialog_ui(&ctx);
        self.binocular_dialog_ui(&ctx);
        self.confirm_ui(&ctx);
        self.chooser_ui(&ctx);
        for command in std::mem::take(&mut self.pending) {
            self.apply(command, &ctx);
        }
        if let Some(request) = self.edit_panel.take_request() {
            self.apply_edit_request(request);
        }
        for action in std::mem::take(&mut self.pending_review) {
            self.review_action(action);
        }
        if self.playback.frame != frame_before {
            self.transport.follow(self.playback.frame, count);
        }
        self.autosave(now);
    }
}

impl eframe::App for SkelcapApp {
    fn ui(&mut self, ui: &mut egui::Ui, _frame: &mut eframe::Frame) {
        self.ui_frame(ui);
    }
}

/// A write (or read) the application makes at `path`, checked against the take folder `take_dir`
/// (take-format.md: a take's files, and everything written into it, stay inside its folder): a path
/// in the folder must also resolve inside it, every symlink followed ([`confine::resolve`]). A path
/// elsewhere (an export the user sent to another folder) is the user's choice and passes. The
/// error is one line naming the take folder.
fn confine_to_take(take_dir: &Path, path: &Path) -> anyhow::Result<()> {
    let take_dir = if take_dir.as_os_str().is_empty() { Path::new(".") } else { take_dir };
    let absolute = |p: &Path| std::path::absolute(p).map_err(|e| anyhow::anyhow!("{}: {e}", p.display()));
    let (dir, path) = (absolute(take_dir)?, absolute(path)?);
    match path.strip_prefix(&dir) {
        Ok(name) => confine::resolve(&dir, name).map(|_| ()).map_err(|e| anyhow::anyhow!("{}: {e}", take_dir.display())),
        Err(_) => Ok(()),
    }
}

fn unique_marker_name(choice: &LabelChoice, labels: &[LabelDecision]) -> String {
    if !labels.iter().any(|l| l.marker == choice.marker) {
        return choice.marker.clone();
    }
    (2..).map(|k| format!("{}_{k}", choice.marker)).find(|n| !labels.iter().any(|l| &l.marker == n)).unwrap_or_default()
}

//! The outputs of `skelcap track` and `skelcap capture`, written frame by frame as the run makes
//! them (take-format.md, "Takes of any length"), so that a take of any length is processed in
//! memory that does not grow with its length.
//!
//! In: the staging folder ([`StagedOutput`]) and, per frame, what the run made of it (the markers'
//! samples; for a capture the fitted pose and the frame's counts). Out: the files of the command,
//! byte for byte those the whole-run writers produce:
//! - `markers.csv`, `joints.csv`: each frame's rows appended;
//! - `markers.c3d`, `markers.trc`, `motion.bvh`: the header first (the frame count is the
//!   range's, known before the run), then each frame's samples, row or line;
//! - `motion.glb`: each animation channel's keys in a scratch file of the stage
//!   ([`GlbWriter`]), the file assembled at the end;
//! - `report.json`: the per-frame arrays in scratch files of the stage ([`JsonArrayPart`]), the
//!   aggregates as counters; at the end the report is printed with the arrays empty and the parts
//!   spliced in ([`splice`]). The decisions (the review queue) are kept: they are ranked by doubt
//!   over the whole take.
//!
//! Nothing appears in the output folder before [`StagedOutput::commit`]; an error drops the stage.

use std::fs::File;
use std::io::{BufWriter, Write};

use anyhow::Context;
use glam::DVec3;

use skelcap_engine::calibration::subject::Subject;
use skelcap_engine::capture::body_solids::{BodyConfig, BodyShape};
use skelcap_engine::capture::InventoryCounts;
use skelcap_engine::export::bvh::{bvh_header, BvhConfig, BvhMotion, BvhUnits};
use skelcap_engine::export::gltf::{body_solids, GlbWriter, GltfConfig, Rig, Solid};
use skelcap_engine::export::joints_csv;
use skelcap_engine::export::report::{splice, JsonArrayPart, Report, ReportHeader};
use skelcap_engine::io::c3d::{C3dPoints, C3dShape, C3dUnit};
use skelcap_engine::io::output_dir::StagedOutput;
use skelcap_engine::io::take::Units;
use skelcap_engine::io::trajectories::{push_csv_frame, MarkerSample, MARKERS_CSV_HEADER};
use skelcap_engine::io::trc::{self, TrcRows, UpAxis};
use skelcap_engine::skeleton::kinematics::JointFrames;
use skelcap_engine::skeleton::Pose;
use skelcap_engine::tracking::{Decision, FrameStats};

/// A staged scratch file.
type Part = BufWriter<File>;

/// `markers.csv`, `markers.c3d` and (for a capture) `markers.trc`, frame by frame.
pub struct MarkerFiles {
    names: Vec<String>,
    first_frame: usize,
    /// Frames the files are declared to hold, and frames written.
    frame_count: usize,
    written: usize,
    frame_rate: f64,
    units: Units,
    csv: Part,
    c3d: Part,
    c3d_bytes: usize,
    trc: Option<(Part, TrcRows)>,
    /// Reused per frame.
    text: String,
    bytes: Vec<u8>,
    positions: Vec<DVec3>,
}

impl MarkerFiles {
    /// Start the files of `names` over frames `first_frame .. first_frame + frame_count`.
    pub fn new(
        stage: &mut StagedOutput,
        names: Vec<String>,
        (first_frame, frame_count): (usize, usize),
        frame_rate: f64,
        units: Units,
        with_trc: bool,
    ) -> anyhow::Result<Self> {
        let mut csv = stage.create("markers.csv")?;
        csv.write_all(MARKERS_CSV_HEADER.as_bytes())?;
        let shape = C3dShape { labels: &names, first_frame, frame_count, frame_rate, units: Some(C3dUnit::from(units)) };
        let header = shape.header_and_parameters().context("markers.c3d")?;
        let mut c3d = stage.create("markers.c3d")?;
        c3d.write_all(&header)?;
        let trc = if with_trc {
            let no_positions = C3dPoints {
                labels: names.clone(),
                frame_rate,
                first_frame,
                frame_count,
                units: Some(C3dUnit::from(units)),
                positions: Vec::new(),
            };
            let (text, rows) = trc::text_header(&no_positions, "markers.trc", UpAxis::Y).context("markers.trc")?;
            let mut file = stage.create("markers.trc")?;
            file.write_all(text.as_bytes())?;
            Some((file, rows))
        } else {
            None
        };
        Ok(Self {
            names,
            first_frame,
            frame_count,
            written: 0,
            frame_rate,
            units,
            csv,
            c3d,
            c3d_bytes: header.len(),
            trc,
            text: String::new(),
            bytes: Vec::new(),
            positions: Vec::new(),
        })
    }

    fn shape(&self) -> C3dShape<'_> {
        C3dShape {
            labels: &self.names,
            first_frame: self.first_frame,
            frame_count: self.frame_count,
            frame_rate: self.frame_rate,
            units: Some(C3dUnit::from(self.units)),
        }
    }

    /// The next frame's samples, one per marker (None: the marker has none).
    pub fn push<'s>(&mut self, samples: impl IntoIterator<Item = Option<&'s MarkerSample>>) -> anyhow::Result<()> {
        let frame = self.first_frame + self.written;
        self.text.clear();
        self.positions.clear();
        let samples: Vec<Option<&MarkerSample>> = samples.into_iter().collect();
        push_csv_frame(&mut self.text, frame, &self.names, samples.iter().copied(), self.units.mm_per_unit());
        self.csv.write_all(self.text.as_bytes())?;
        self.positions.extend(samples.iter().map(|s| s.map_or(DVec3::NAN, |s| s.position)));
        self.write_positions()
    }

    /// Write the frame whose positions (mm, NaN for a gap) are in `self.positions` into the C3D
    /// and the TRC.
    fn write_positions(&mut self) -> anyhow::Result<()> {
        let mut bytes = std::mem::take(&mut self.bytes);
        bytes.clear();
        self.shape().push_samples(&mut bytes, self.positions.iter().copied());
        self.c3d.write_all(&bytes)?;
        self.c3d_bytes += bytes.len();
        self.bytes = bytes;
        if let Some((file, rows)) = &mut self.trc {
            self.text.clear();
            rows.push_frame(&mut self.text, self.written, &self.positions);
            file.write_all(self.text.as_bytes())?;
        }
        self.written += 1;
        Ok(())
    }

    /// End the files: frames the run did not reach are gaps, the C3D's data section is padded.
    pub fn finish(mut self) -> anyhow::Result<()> {
        while self.written < self.frame_count {
            self.positions.clear();
            self.positions.resize(self.names.len(), DVec3::NAN);
            self.write_positions()?;
        }
        let padding = self.shape().padding(self.c3d_bytes).context("markers.c3d")?;
        self.c3d.write_all(&vec![0u8; padding])?;
        self.csv.flush()?;
        self.c3d.flush()?;
        if let Some((trc, _)) = &mut self.trc {
            trc.flush()?;
        }
        Ok(())
    }
}

/// Per-frame survival counts of a run (the report's `per_frame` and `identified_percent`), kept
/// in staged scratch files, and the sum that gives `identified_percent_overall`.
pub struct SurvivalParts {
    per_frame: JsonArrayPart<Part>,
    identified_percent: JsonArrayPart<Part>,
    /// Markers the percentages count (at least 1).
    markers: usize,
    identified_sum: f64,
    frames: usize,
    /// The last frame's percentage.
    last: Option<f64>,
    /// Whether the elements are written as `serde_json::Value`s (keys sorted, as a report that
    /// went through a `Value` prints them) rather than in field order.
    sorted_keys: bool,
}

impl SurvivalParts {
    pub fn new(stage: &StagedOutput, markers: usize, sorted_keys: bool) -> anyhow::Result<Self> {
        Ok(Self {
            per_frame: JsonArrayPart::new(stage.part("per_frame")?, 1),
            identified_percent: JsonArrayPart::new(stage.part("identified_percent")?, 1),
            markers: markers.max(1),
            identified_sum: 0.0,
            frames: 0,
            last: None,
            sorted_keys,
        })
    }

    /// The next frame's counts.
    pub fn push(&mut self, stats: &FrameStats) -> anyhow::Result<()> {
        let percent = 100.0 * stats.identified as f64 / self.markers as f64;
        if self.sorted_keys {
            self.per_frame.push(&serde_json::to_value(stats)?)?;
        } else {
            self.per_frame.push(stats)?;
        }
        self.identified_percent.push(&percent)?;
        self.identified_sum += percent;
        self.frames += 1;
        self.last = Some(percent);
        Ok(())
    }

    /// The last frame's percentage of markers identified.
    pub fn last_percent(&self) -> Option<f64> {
        self.last
    }

    /// Fill `report` (made with no per-frame counts) with the counters.
    fn complete(&self, report: &mut Report) {
        report.frames = self.frames;
        report.identified_percent_overall = if self.frames == 0 { 0.0 } else { self.identified_sum / self.frames as f64 };
        report.frames_per_second = if report.seconds > 0.0 { self.frames as f64 / report.seconds } else { 0.0 };
    }

    fn into_parts(self) -> [(&'static str, JsonArrayPart<Part>); 2] {
        [("per_frame", self.per_frame), ("identified_percent", self.identified_percent)]
    }
}

/// A run's decisions, the report's review queue, ranked by doubt (then frame, then marker) over
/// the whole take as [`Report::new`] ranks them, in memory that grows by 32 bytes a decision: each
/// decision is appended to a staged scratch file as it comes, only its rank key and place are
/// kept, and at the end they are read back in rank order into the report's `decisions` array.
pub struct DecisionQueue {
    file: Part,
    written: u64,
    keys: Vec<DecisionKey>,
    /// The marker names seen, and each one's id (the keys hold ids).
    names: Vec<String>,
    ids: std::collections::HashMap<String, u32>,
}

/// Where a queued decision is, and what ranks it.
#[derive(Debug, Clone, Copy)]
struct DecisionKey {
    doubt: f64,
    frame: usize,
    marker: u32,
    offset: u64,
    len: u32,
}

impl DecisionQueue {
    pub fn new(stage: &StagedOutput) -> anyhow::Result<Self> {
        Ok(Self { file: stage.part("decisions")?, written: 0, keys: Vec::new(), names: Vec::new(), ids: Default::default() })
    }

    pub fn push(&mut self, decision: &Decision) -> anyhow::Result<()> {
        let line = serde_json::to_vec(decision)?;
        self.file.write_all(&line)?;
        let marker = match self.ids.get(&decision.marker) {
            Some(&id) => id,
            None => {
                let id = self.names.len() as u32;
                self.names.push(decision.marker.clone());
                self.ids.insert(decision.marker.clone(), id);
                id
            }
        };
        self.keys.push(DecisionKey { doubt: decision.doubt, frame: decision.frame, marker, offset: self.written, len: line.len() as u32 });
        self.written += line.len() as u64;
        Ok(())
    }

    /// The decisions in rank order, written into a `decisions` array part (as `Value`s, keys
    /// sorted, when `sorted_keys`).
    fn into_part(self, stage: &StagedOutput, sorted_keys: bool) -> anyhow::Result<JsonArrayPart<Part>> {
        use std::io::{Read, Seek};
        let Self { file, keys, names, .. } = self;
        let mut file = file.into_inner().map_err(|e| e.into_error())?;
        // Ids ranked as their names compare.
        let mut by_name: Vec<u32> = (0..names.len() as u32).collect();
        by_name.sort_by(|&a, &b| names[a as usize].cmp(&names[b as usize]));
        let mut rank = vec![0u32; names.len()];
        for (r, &id) in by_name.iter().enumerate() {
            rank[id as usize] = r as u32;
        }
        let mut keys = keys;
        keys.sort_by(|a, b| {
            b.doubt.total_cmp(&a.doubt).then(a.frame.cmp(&b.frame)).then(rank[a.marker as usize].cmp(&rank[b.marker as usize]))
        });
        let mut part = JsonArrayPart::new(stage.part("decisions_ranked")?, 1);
        let mut line = Vec::new();
        for key in keys {
            line.resize(key.len as usize, 0);
            file.seek(std::io::SeekFrom::Start(key.offset))?;
            file.read_exact(&mut line)?;
            let decision: Decision = serde_json::from_slice(&line)?;
            if sorted_keys {
                part.push(&serde_json::to_value(&decision)?)?;
            } else {
                part.push(&decision)?;
            }
        }
        Ok(part)
    }
}

/// The per-frame processing times of a capture, for the report's latency quantiles, in a fixed
/// number of buckets each `LATENCY_BUCKET_RATIO` wide (so a quantile is an upper bound within
/// 1% of the exact one), the largest exact.
pub struct Latencies {
    counts: Vec<u32>,
    frames: usize,
    max: f64,
}

/// The first bucket's upper end, s, and the ratio of each bucket's ends.
const LATENCY_FLOOR_S: f64 = 1e-7;
const LATENCY_BUCKET_RATIO: f64 = 1.01;
/// Buckets: from 0.1 µs to past 100 s.
const LATENCY_BUCKETS: usize = 2100;

impl Default for Latencies {
    fn default() -> Self {
        Self { counts: vec![0; LATENCY_BUCKETS], frames: 0, max: 0.0 }
    }
}

impl Latencies {
    pub fn push(&mut self, seconds: f64) {
        let bucket =
            if seconds > LATENCY_FLOOR_S { ((seconds / LATENCY_FLOOR_S).ln() / LATENCY_BUCKET_RATIO.ln()).ceil() as usize } else { 0 };
        self.counts[bucket.min(LATENCY_BUCKETS - 1)] += 1;
        self.frames += 1;
        self.max = self.max.max(seconds);
    }

    /// The `q`-quantile (0..1), s: the upper end of the bucket of the frame of rank
    /// round((n − 1) q), as [`skelcap_engine::capture::CaptureRun::latency_quantile`] ranks them;
    /// the largest time itself for q = 1.
    pub fn quantile(&self, q: f64) -> f64 {
        if self.frames == 0 {
            return 0.0;
        }
        let rank = ((self.frames - 1) as f64 * q).round() as usize;
        let mut seen = 0;
        for (b, &count) in self.counts.iter().enumerate() {
            seen += count as usize;
            if seen > rank {
                return (LATENCY_FLOOR_S * LATENCY_BUCKET_RATIO.powi(b as i32)).min(self.max);
            }
        }
        self.max
    }
}

/// Write `report.json` of `track`: `report` made with no per-frame counts, completed by `survival`.
pub fn write_track_report(
    stage: &mut StagedOutput,
    mut report: Report,
    survival: SurvivalParts,
    decisions: DecisionQueue,
) -> anyhow::Result<Report> {
    survival.complete(&mut report);
    let pretty = report.to_json();
    let [per_frame, identified] = survival.into_parts();
    let mut parts = [per_frame, identified, ("decisions", decisions.into_part(stage, false)?)];
    let mut out = stage.create("report.json")?;
    splice(&pretty, &mut parts, &mut out)?;
    out.flush()?;
    Ok(report)
}

/// What a capture made of one frame, for its outputs.
pub struct CapturedFrame<'f> {
    pub samples: &'f [Option<MarkerSample>],
    pub pose: &'f Pose,
    pub stats: &'f FrameStats,
    pub inventory: InventoryCounts,
    /// mm; NaN when nothing was fitted.
    pub fit_rms_mm: f64,
    /// Processing time, s.
    pub seconds: f64,
}

/// What a capture's report says beyond its frames.
pub struct CaptureSummary<'a> {
    pub take: &'a str,
    pub seconds: f64,
    pub warnings: Vec<String>,
    pub config: serde_json::Value,
    /// The skeleton-free baseline, for a take folder.
    pub baseline: Option<Baseline>,
    /// report.json's `auto_label` entry, when the take was labelled automatically.
    pub auto_label: Option<serde_json::Value>,
}

/// The `track` baseline a capture of a take folder compares with (report.json's `baseline`): its
/// per-frame percentages in an anonymous temporary file (it is made before the capture's staging
/// folder exists), and the overall percentage.
pub struct Baseline {
    identified_percent: JsonArrayPart<Part>,
    identified_sum: f64,
    frames: usize,
}

impl Baseline {
    pub fn new() -> anyhow::Result<Self> {
        let file = tempfile::tempfile().context("a temporary file for the baseline's per-frame percentages")?;
        Ok(Self { identified_percent: JsonArrayPart::new(BufWriter::new(file), 2), identified_sum: 0.0, frames: 0 })
    }

    /// The next frame's percentage of markers identified.
    pub fn push(&mut self, percent: f64) -> anyhow::Result<()> {
        self.identified_percent.push(&percent)?;
        self.identified_sum += percent;
        self.frames += 1;
        Ok(())
    }

    pub fn identified_percent_overall(&self) -> f64 {
        if self.frames == 0 {
            0.0
        } else {
            self.identified_sum / self.frames as f64
        }
    }
}

/// Every output of `capture`, frame by frame.
pub struct CaptureOutputs<'s> {
    subject: &'s Subject,
    first_frame: usize,
    frame_rate: f64,
    mm: f64,
    markers: MarkerFiles,
    joints: Part,
    joint_frames: JointFrames,
    bvh: (Part, BvhMotion<'s>),
    glb: GlbWriter<'s, Part>,
    survival: SurvivalParts,
    inventory: JsonArrayPart<Part>,
    inventory_totals: [usize; 5],
    fit_rms_mm: JsonArrayPart<Part>,
    latencies: Latencies,
    decisions: DecisionQueue,
    frames: usize,
    text: String,
}

impl<'s> CaptureOutputs<'s> {
    /// Start the outputs of capturing frames `first_frame .. first_frame + frame_count` with
    /// `subject`; `solids` are the subject's body solids (see [`capture_solids`]).
    pub fn new(
        stage: &mut StagedOutput,
        subject: &'s Subject,
        solids: &'s [Solid],
        (first_frame, frame_count): (usize, usize),
        frame_rate: f64,
        (units, bvh_units): (Units, BvhUnits),
    ) -> anyhow::Result<Self> {
        let names = subject.marker_names();
        let markers = MarkerFiles::new(stage, names.clone(), (first_frame, frame_count), frame_rate, units, true)?;
        let mut joints = stage.create("joints.csv")?;
        joints.write_all(joints_csv::HEADER.as_bytes())?;
        let (header, motion) = bvh_header(&subject.skeleton, frame_count, frame_rate, bvh_units, &BvhConfig::default())?;
        let mut bvh = stage.create("motion.bvh")?;
        bvh.write_all(header.as_bytes())?;
        let rig = Rig { skeleton: &subject.skeleton, solids };
        let glb = GlbWriter::new(rig, frame_rate, &GltfConfig::default(), |channel| {
            stage.part(&format!("glb_channel_{channel}")).map_err(std::io::Error::other)
        })?;
        Ok(Self {
            subject,
            first_frame,
            frame_rate,
            mm: units.mm_per_unit(),
            markers,
            joints,
            joint_frames: JointFrames::default(),
            bvh: (bvh, motion),
            glb,
            survival: SurvivalParts::new(stage, names.len(), true)?,
            inventory: JsonArrayPart::new(stage.part("inventory")?, 1),
            inventory_totals: [0; 5],
            fit_rms_mm: JsonArrayPart::new(stage.part("fit_rms_mm")?, 1),
            latencies: Latencies::default(),
            decisions: DecisionQueue::new(stage)?,
            frames: 0,
            text: String::new(),
        })
    }

    /// The next frame, and its decisions.
    pub fn push(&mut self, frame: CapturedFrame, decisions: impl IntoIterator<Item = Decision>) -> anyhow::Result<()> {
        let k = self.frames;
        self.markers.push(frame.samples.iter().map(Option::as_ref))?;
        self.text.clear();
        joints_csv::push_frame(&mut self.text, &self.subject.skeleton, frame.pose, self.first_frame + k, self.mm, &mut self.joint_frames);
        self.joints.write_all(self.text.as_bytes())?;
        self.text.clear();
        self.bvh.1.push_frame(&mut self.text, k, frame.pose)?;
        self.bvh.0.write_all(self.text.as_bytes())?;
        self.glb.push(Some(frame.pose))?;
        self.survival.push(frame.stats)?;
        let c = frame.inventory;
        for (total, v) in self.inventory_totals.iter_mut().zip([c.binocular, c.tracked, c.joint, c.bound, c.predicted]) {
            *total += v;
        }
        self.inventory.push(&serde_json::to_value(c)?)?;
        let rms = frame.fit_rms_mm;
        self.fit_rms_mm.push(&if rms.is_finite() { rms } else { -1.0 })?;
        self.latencies.push(frame.seconds);
        for decision in decisions {
            self.decisions.push(&decision)?;
        }
        self.frames += 1;
        Ok(())
    }

    /// Write the files' ends and `report.json`; returns the report (without its per-frame
    /// arrays) and the latency's 99th percentile, s.
    pub fn finish(mut self, stage: &mut StagedOutput, summary: CaptureSummary) -> anyhow::Result<(Report, f64)> {
        let names = self.subject.marker_names();
        let marker_count = names.len();
        self.markers.finish()?;
        self.joints.flush()?;
        self.bvh.0.flush()?;
        let mut glb = stage.create("motion.glb")?;
        self.glb.finish(&mut glb)?;
        glb.flush()?;

        let mut report = Report::new(
            ReportHeader {
                command: "capture",
                take: summary.take,
                first_frame: self.first_frame,
                frame_rate: self.frame_rate,
                marker_names: names,
                seconds: summary.seconds,
            },
            Vec::new(),
            Vec::new(),
            summary.warnings,
            summary.config,
        );
        report.inventory = Some(Vec::new());
        self.survival.complete(&mut report);
        let mut value = serde_json::to_value(&report)?;
        let marker_frames = (marker_count * self.frames).max(1) as f64;
        let t = self.inventory_totals;
        value["inventory_percent"] = serde_json::json!({
            "binocular": 100.0 * t[0] as f64 / marker_frames,
            "tracked": 100.0 * t[1] as f64 / marker_frames,
            "joint": 100.0 * t[2] as f64 / marker_frames,
            "bound": 100.0 * t[3] as f64 / marker_frames,
            "predicted": 100.0 * t[4] as f64 / marker_frames,
        });
        value["fit_rms_mm"] = serde_json::json!([]);
        value["latency_ms"] = serde_json::json!({
            "p50": 1e3 * self.latencies.quantile(0.5),
            "p99": 1e3 * self.latencies.quantile(0.99),
            "max": 1e3 * self.latencies.quantile(1.0),
        });
        value["subject"] = serde_json::json!(self.subject.name);
        if let Some(auto) = &summary.auto_label {
            value["auto_label"] = auto.clone();
        }
        if let Some(baseline) = &summary.baseline {
            value["baseline"] = serde_json::json!({
                "command": "track",
                "identified_percent": [],
                "identified_percent_overall": baseline.identified_percent_overall(),
            });
        }
        let pretty = serde_json::to_string_pretty(&value)?;
        let p99 = self.latencies.quantile(0.99);
        let [per_frame, identified] = self.survival.into_parts();
        let decisions = ("decisions", self.decisions.into_part(stage, true)?);
        let mut parts = vec![per_frame, identified, decisions, ("inventory", self.inventory), ("fit_rms_mm", self.fit_rms_mm)];
        if let Some(baseline) = summary.baseline {
            parts.push(("identified_percent", baseline.identified_percent));
        }
        let mut out = stage.create("report.json")?;
        splice(&pretty, &mut parts, &mut out)?;
        out.flush()?;
        Ok((report, p99))
    }
}

/// The body solids of `subject` as `motion.glb` draws them (those of
/// [`skelcap_engine::export::gltf::subject_glb`]).
pub fn capture_solids(subject: &Subject) -> Vec<Solid> {
    body_solids(subject, &BodyShape::new(subject, &BodyConfig::default()))
}

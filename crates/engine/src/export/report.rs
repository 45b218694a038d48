//! `report.json`: what a run did, frame by frame, and every decision a user could have been asked
//! about (take-format.md, "Outputs"; the review queue the GUI shows).
//!
//! In: a run's per-frame statistics and decisions. Out: JSON with at least `frames`, `markers`,
//! `seconds` and per frame the markers each identification step identified, plus the survival
//! curve (the percentage of markers still identified, the paper's Figures 4-5) and the decisions
//! ranked by doubt.

use crate::io::output_dir::PartBuffer;
use crate::tracking::{Decision, FrameStats};

/// The report of one command run.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Report {
    pub skelcap_version: String,
    /// `track`, `calibrate`, `capture`.
    pub command: String,
    pub take: String,
    /// Frames processed.
    pub frames: usize,
    /// Take frame number of the first processed frame.
    pub first_frame: usize,
    pub frame_rate: f64,
    /// Number of labeled markers.
    pub markers: usize,
    pub marker_names: Vec<String>,
    /// Processing wall time, seconds, excluding reading and writing files.
    pub seconds: f64,
    pub frames_per_second: f64,
    /// Per frame: identified markers, by source and by identification step.
    pub per_frame: Vec<FrameStats>,
    /// Per frame: percentage of the labeled markers identified.
    pub identified_percent: Vec<f64>,
    /// Marker-frames identified over all frames, percent.
    pub identified_percent_overall: f64,
    /// Decisions, most doubtful first.
    pub decisions: Vec<Decision>,
    pub warnings: Vec<String>,
    /// The configuration the run used.
    pub config: serde_json::Value,
    /// Per frame, the markers each step of the marker inventory produced (§3.2.2, the paper's
    /// Figure 6): skeleton-based capture only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub inventory: Option<Vec<crate::capture::InventoryCounts>>,
}

/// What a report is about: the command that ran, on which take, over which frames and markers,
/// and how long it took.
#[derive(Debug, Clone)]
pub struct ReportHeader<'a> {
    /// `track`, `capture`, `calibrate`, …
    pub command: &'a str,
    /// The take's name.
    pub take: &'a str,
    pub first_frame: usize,
    /// Frames per second.
    pub frame_rate: f64,
    pub marker_names: Vec<String>,
    /// Processing wall time, excluding reading and writing files.
    pub seconds: f64,
}

impl Report {
    /// Assemble a report; decisions are ranked by doubt (then frame).
    pub fn new(
        header: ReportHeader,
        per_frame: Vec<FrameStats>,
        mut decisions: Vec<Decision>,
        warnings: Vec<String>,
        config: serde_json::Value,
    ) -> Self {
        let ReportHeader { command, take, first_frame, frame_rate, marker_names, seconds } = header;
        let markers = marker_names.len().max(1);
        let identified_percent: Vec<f64> = per_frame.iter().map(|s| 100.0 * s.identified as f64 / markers as f64).collect();
        let frames = per_frame.len();
        let overall = if frames == 0 { 0.0 } else { identified_percent.iter().sum::<f64>() / frames as f64 };
        decisions.sort_by(|a, b| b.doubt.total_cmp(&a.doubt).then(a.frame.cmp(&b.frame)).then(a.marker.cmp(&b.marker)));
        Self {
            skelcap_version: env!("CARGO_PKG_VERSION").to_string(),
            command: command.to_string(),
            take: take.to_string(),
            frames,
            first_frame,
            frame_rate,
            markers: marker_names.len(),
            marker_names,
            seconds,
            frames_per_second: if seconds > 0.0 { frames as f64 / seconds } else { 0.0 },
            per_frame,
            identified_percent,
            identified_percent_overall: overall,
            decisions,
            warnings,
            config,
            inventory: None,
        }
    }

    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).unwrap_or_else(|e| format!("{{\"error\": \"{e}\"}}"))
    }
}

/// A JSON array of a report written element by element into a [`PartBuffer`], laid out as
/// `serde_json`'s pretty printer lays out an array at nesting `depth` (the report's top-level keys
/// are at depth 1), so that a streamed run keeps no per-frame list in memory: the report is
/// printed with the array empty and [`splice`] puts the part in its place.
pub struct JsonArrayPart<B: PartBuffer> {
    buffer: B,
    depth: usize,
    count: usize,
}

impl<B: PartBuffer> JsonArrayPart<B> {
    pub fn new(buffer: B, depth: usize) -> Self {
        Self { buffer, depth, count: 0 }
    }

    /// Append one element.
    pub fn push(&mut self, element: &impl serde::Serialize) -> std::io::Result<()> {
        let text = serde_json::to_string_pretty(element).map_err(std::io::Error::other)?;
        let indent = "  ".repeat(self.depth + 1);
        self.buffer.write_all(if self.count == 0 { b"\n" } else { b",\n" })?;
        self.buffer.write_all(indent.as_bytes())?;
        // A JSON text holds no raw line break but between its tokens: every line of the element
        // moves right by the array's indent.
        self.buffer.write_all(text.replace('\n', &format!("\n{indent}")).as_bytes())?;
        self.count += 1;
        Ok(())
    }
}

/// Write `pretty` (a report printed by `serde_json`'s pretty printer, with each array of `parts`
/// empty) to `out` with each part's array in place of the empty array of its key: `parts` holds
/// (key, part); a part's key is found at its depth's indent, each once, in order of appearance.
pub fn splice<B: PartBuffer>(pretty: &str, parts: &mut [(&str, JsonArrayPart<B>)], out: &mut dyn std::io::Write) -> std::io::Result<()> {
    let mut places: Vec<(usize, usize)> = Vec::new();
    for (k, (key, part)) in parts.iter().enumerate() {
        let needle = format!("\n{}\"{key}\": []", "  ".repeat(part.depth));
        let at = pretty.find(&needle).ok_or_else(|| std::io::Error::other(format!("report: no empty `{key}` to fill")))?;
        places.push((at + needle.len() - 2, k));
    }
    places.sort_unstable();
    let mut written = 0;
    for (at, k) in places {
        out.write_all(&pretty.as_bytes()[written..at])?;
        let part = &mut parts[k].1;
        if part.count == 0 {
            out.write_all(b"[]")?;
        } else {
            out.write_all(b"[")?;
            part.buffer.copy_into(out)?;
            out.write_all(format!("\n{}]", "  ".repeat(part.depth)).as_bytes())?;
        }
        written = at + 2;
    }
    out.write_all(&pretty.as_bytes()[written..])
}

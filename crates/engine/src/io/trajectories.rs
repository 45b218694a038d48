//! Labeled marker trajectories, the product of every command, and `markers.csv`.
//!
//! In: per frame and marker, an optional sample (position in mm, how it was obtained, how its
//! identity was established, how many views support it). Out: `markers.csv` rows
//! `frame,marker,x,y,z,source,ident,views` (take-format.md, "Outputs"), one per labeled marker per
//! frame where the marker has a position, and the reverse reader used by `evaluate` and the GUI.
//! Storage is one frame-major array of `frames x markers` slots.

use std::path::Path;

use glam::DVec3;

use crate::io::error::{read_text, TakeError};

/// How a marker's position was obtained.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Source {
    /// Reconstructed from 3 or more views.
    Trinocular,
    /// Reconstructed from exactly 2 views.
    Binocular,
    /// Moved onto its joint sphere by the marker inventory (§3.2.2 step 4).
    Bound,
    /// Extrapolated from the previous frames, no view supports it (§3.2.2 step 5).
    Predicted,
}

/// How a marker's identity was established.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Ident {
    /// The first-frame labels.
    Label,
    /// The first-frame labels the automatic labelling found (`capture::auto_label`).
    Auto,
    /// 3-D tracking from the previous frame.
    Tracked,
    /// By its distance to its joint (§3.2.2 step 3).
    Joint,
    /// No observation identified.
    Predicted,
}

impl Source {
    pub const ALL: [Source; 4] = [Source::Trinocular, Source::Binocular, Source::Bound, Source::Predicted];
    pub fn as_str(self) -> &'static str {
        match self {
            Source::Trinocular => "trinocular",
            Source::Binocular => "binocular",
            Source::Bound => "bound",
            Source::Predicted => "predicted",
        }
    }
    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|v| v.as_str() == s)
    }
}

impl Ident {
    pub const ALL: [Ident; 5] = [Ident::Label, Ident::Auto, Ident::Tracked, Ident::Joint, Ident::Predicted];
    pub fn as_str(self) -> &'static str {
        match self {
            Ident::Label => "label",
            Ident::Auto => "auto",
            Ident::Tracked => "tracked",
            Ident::Joint => "joint",
            Ident::Predicted => "predicted",
        }
    }
    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|v| v.as_str() == s)
    }
}

/// One marker in one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MarkerSample {
    /// Millimetres.
    pub position: DVec3,
    pub source: Source,
    pub ident: Ident,
    /// Camera views supporting the position (0 for predicted).
    pub views: u8,
}

/// The header line of `markers.csv`.
pub const MARKERS_CSV_HEADER: &str = "frame,marker,x,y,z,source,ident,views\n";

/// Append the `markers.csv` rows of take frame `frame` to `s`: one per marker with a sample
/// (`samples` in the order of `marker_names`), positions divided by `mm_per_unit` (what
/// [`Trajectories::to_csv`] writes for each frame; a streamed run writes them as it goes).
pub fn push_csv_frame<'s>(
    s: &mut String,
    frame: usize,
    marker_names: &[String],
    samples: impl IntoIterator<Item = Option<&'s MarkerSample>>,
    mm_per_unit: f64,
) {
    use std::fmt::Write;
    // A micrometre in either unit.
    let decimals = if mm_per_unit > 1.0 { 6 } else { 3 };
    for (m, sample) in samples.into_iter().enumerate() {
        if let Some(sample) = sample {
            let p = sample.position / mm_per_unit;
            let _ = writeln!(
                s,
                "{},{},{:.*},{:.*},{:.*},{},{},{}",
                frame,
                marker_names[m],
                decimals,
                p.x,
                decimals,
                p.y,
                decimals,
                p.z,
                sample.source.as_str(),
                sample.ident.as_str(),
                sample.views
            );
        }
    }
}

/// Labeled trajectories of `marker_names` over frames `first_frame .. first_frame + frame_count`.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectories {
    pub marker_names: Vec<String>,
    /// Take frame number of the first stored frame (frames keep their take numbering on output).
    pub first_frame: usize,
    /// Frames per second.
    pub frame_rate: f64,
    frame_count: usize,
    samples: Vec<Option<MarkerSample>>,
}

impl Trajectories {
    pub fn new(marker_names: Vec<String>, first_frame: usize, frame_count: usize, frame_rate: f64) -> Self {
        let samples = vec![None; marker_names.len() * frame_count];
        Self { marker_names, first_frame, frame_rate, frame_count, samples }
    }

    pub fn frame_count(&self) -> usize {
        self.frame_count
    }
    pub fn marker_count(&self) -> usize {
        self.marker_names.len()
    }

    /// Sample of `marker` at stored frame index `frame` (0-based from `first_frame`).
    #[inline]
    pub fn get(&self, frame: usize, marker: usize) -> Option<&MarkerSample> {
        self.samples[frame * self.marker_names.len() + marker].as_ref()
    }

    #[inline]
    pub fn set(&mut self, frame: usize, marker: usize, sample: Option<MarkerSample>) {
        let n = self.marker_names.len();
        self.samples[frame * n + marker] = sample;
    }

    /// All samples of one stored frame, indexed by marker.
    pub fn frame(&self, frame: usize) -> &[Option<MarkerSample>] {
        let n = self.marker_names.len();
        &self.samples[frame * n..(frame + 1) * n]
    }

    pub fn marker_index(&self, name: &str) -> Option<usize> {
        self.marker_names.iter().position(|n| n == name)
    }

    /// `markers.csv` text; positions divided by `mm_per_unit`.
    pub fn to_csv(&self, mm_per_unit: f64) -> String {
        let mut s = String::with_capacity(self.samples.len() * 48 + 64);
        s.push_str(MARKERS_CSV_HEADER);
        for f in 0..self.frame_count {
            push_csv_frame(&mut s, self.first_frame + f, &self.marker_names, self.frame(f).iter().map(Option::as_ref), mm_per_unit);
        }
        s
    }

    /// Read `markers.csv` (positions multiplied by `mm_per_unit`). Markers are named in order of
    /// first appearance; the frame span is from the smallest to the largest frame present.
    pub fn read_csv(path: &Path, mm_per_unit: f64, frame_rate: f64) -> Result<Self, TakeError> {
        let text = read_text(path)?;
        let mut lines = text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty());
        let Some((_, header)) = lines.next() else {
            return Err(TakeError::syntax(path, None, "empty file (expected a markers.csv header)"));
        };
        let names: Vec<&str> = header.split(',').map(str::trim).collect();
        let col = |name: &str| names.iter().position(|n| *n == name).ok_or_else(|| TakeError::field(path, Some(1), name, "column missing"));
        let (fc, mc, xc, yc, zc) = (col("frame")?, col("marker")?, col("x")?, col("y")?, col("z")?);
        let (sc, ic, vc) = (col("source")?, col("ident")?, col("views")?);
        let mut rows = Vec::new();
        let mut marker_names: Vec<String> = Vec::new();
        for (index, line) in lines {
            let line_no = Some(index + 1);
            let fields: Vec<&str> = line.split(',').map(str::trim).collect();
            if fields.len() < names.len() {
                return Err(TakeError::syntax(path, line_no, format!("expected {} fields, found {}", names.len(), fields.len())));
            }
            let frame: usize = fields[fc].parse().map_err(|_| TakeError::field(path, line_no, "frame", "not a frame number"))?;
            let coordinate = |c: usize, axis: &str| {
                fields[c]
                    .parse::<f64>()
                    .ok()
                    .filter(|v| v.is_finite())
                    .ok_or_else(|| TakeError::field(path, line_no, axis, format!("`{}` is not a finite coordinate", fields[c])))
            };
            let position = DVec3::new(coordinate(xc, "x")?, coordinate(yc, "y")?, coordinate(zc, "z")?) * mm_per_unit;
            let source = Source::parse(fields[sc])
                .ok_or_else(|| TakeError::field(path, line_no, "source", format!("unknown source `{}`", fields[sc])))?;
            let ident = Ident::parse(fields[ic])
                .ok_or_else(|| TakeError::field(path, line_no, "ident", format!("unknown ident `{}`", fields[ic])))?;
            let views: u8 = fields[vc].parse().map_err(|_| TakeError::field(path, line_no, "views", "not a view count"))?;
            let marker = match marker_names.iter().position(|n| n == fields[mc]) {
                Some(i) => i,
                None => {
                    marker_names.push(fields[mc].to_string());
                    marker_names.len() - 1
                }
            };
            rows.push((frame, marker, MarkerSample { position, source, ident, views }));
        }
        let first = rows.iter().map(|r| r.0).min().unwrap_or(0);
        let last = rows.iter().map(|r| r.0 + 1).max().unwrap_or(0);
        let mut out = Self::new(marker_names, first, last - first, frame_rate);
        for (frame, marker, sample) in rows {
            out.set(frame - first, marker, Some(sample));
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn markers_csv_round_trip() {
        let mut t = Trajectories::new(vec!["A".into(), "B".into()], 10, 3, 120.0);
        t.set(0, 0, Some(MarkerSample { position: DVec3::new(1.0, 2.0, 3.0), source: Source::Trinocular, ident: Ident::Label, views: 4 }));
        t.set(
            2,
            1,
            Some(MarkerSample { position: DVec3::new(-1.5, 2.25, 3.0), source: Source::Predicted, ident: Ident::Predicted, views: 0 }),
        );
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("markers.csv");
        std::fs::write(&path, t.to_csv(1.0)).unwrap();
        let back = Trajectories::read_csv(&path, 1.0, 120.0).unwrap();
        assert_eq!(back.first_frame, 10);
        assert_eq!(back.frame_count(), 3);
        assert_eq!(back, t);
    }
}

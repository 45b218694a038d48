//! TRC files ("Track Row Column", the tab-separated marker trajectories of Motion Analysis Cortex,
//! OpenSim and Pose2Sim): reading their 3-D points, and writing `markers.trc`.
//!
//! In: a TRC file and the axis that points up in it ([`UpAxis`]), or [`C3dPoints`]. Out: the same
//! [`C3dPoints`] the C3D reader gives — marker names, DataRate, the first frame (0-based), the
//! frame count, the file's units, every position in millimetres in skelcap's Z-up world with gaps
//! as NaN — and the text of `markers.trc` (take-format.md, "Additions").
//!
//! The format: line 1 `PathFileType 4 (X/Y/Z) NAME`; line 2 the header names (DataRate,
//! CameraRate, NumFrames, NumMarkers, Units, OrigDataRate, OrigDataStartFrame, OrigNumFrames) and
//! line 3 their values, both split on any run of tabs and spaces (files pad them both ways);
//! line 4 `Frame#`, `Time` and the marker names, each name heading its marker's X, Y and Z columns
//! (its two empty cells are skipped, as OpenSim does, so a name must not be empty); line 5 `X1 Y1
//! Z1 X2 …`; then, after any blank lines, one row per frame, split on single tabs: Frame#, Time and
//! three cells per marker. A sample is missing when its three cells are empty, when it is exactly
//! (0, 0, 0) (how Cortex stores a gap) or when a coordinate is not finite (`NaN`, as OpenSim's
//! writer prints a gap); a sample with some cells empty and others not is an error. Trailing
//! empty cells (the trailing tab most writers add) are ignored. The frame numbers of the rows must
//! be consecutive; the first one, 1-based as in OpenSim's files, gives the first frame. A file
//! whose NumFrames or NumMarkers disagrees with its rows or names, a header line missing, a cell
//! that is not a number, or a row of the wrong length is a one-line error naming the file, the
//! line and the field or column ([`TrcError`]), never a panic.
//!
//! Axes: a TRC file does not say which axis is up. OpenSim's models and Pose2Sim's output are
//! Y-up (X forward, Y up, Z to the right); skelcap's world is Z-up (take-format.md). With
//! [`UpAxis::Y`] a file point (x, y, z) becomes (x, −z, y) in the world: the rotation by +90°
//! about X, so X stays forward, the file's up becomes Z, its right becomes −Y (Y points left) and
//! handedness is kept. [`UpAxis::Z`] keeps the axes. The writer applies the inverse rotation, so
//! `markers.trc` is Y-up as OpenSim expects. The choice is the caller's (`--up y|z`, default y);
//! [`check_up_axis`] only warns when the data disagree with it: a standing, walking or running body
//! is taller than it is wide or deep, so the axis along which the markers of a frame spread the
//! most (the median over the frames) should be the up axis.
//!
//! Units: `mm`, `cm` or `m` in any letter case (scaled to mm); anything else is an error naming
//! line 3 and the field.
//!
//! Our own code: the Python readers we know (trc-data-reader) split the rows on any whitespace,
//! so an empty cell shifts the columns after it; OpenSim's reader keeps empty cells and is the
//! behaviour followed here.
//!
//! Not part of the paper's method: TRC is, like C3D, an exchange format for the labeled markers
//! that the pipeline reads and produces (Herda et al. 2000, Figure 1(b), input and output).

use std::fmt;
use std::path::{Path, PathBuf};

use glam::DVec3;

use crate::io::c3d::{C3dPoints, C3dUnit};

/// The axis that points up in a TRC file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum UpAxis {
    /// Y up, X forward, Z right: OpenSim's and Pose2Sim's convention.
    #[default]
    Y,
    /// Z up, like skelcap's world (and many Cortex and Vicon exports).
    Z,
}

impl UpAxis {
    /// Both axes, in the order the command line lists them.
    pub const ALL: [UpAxis; 2] = [UpAxis::Y, UpAxis::Z];

    /// The name the command line gives the axis (`y`, `z`).
    pub fn as_str(self) -> &'static str {
        match self {
            UpAxis::Y => "y",
            UpAxis::Z => "z",
        }
    }

    /// A point of the file in skelcap's Z-up world: (x, y, z) → (x, −z, y) for a Y-up file (a
    /// rotation by +90° about X), unchanged for a Z-up one.
    pub fn world_from_file(self, p: DVec3) -> DVec3 {
        match self {
            UpAxis::Y => DVec3::new(p.x, -p.z, p.y),
            UpAxis::Z => p,
        }
    }

    /// The inverse of [`UpAxis::world_from_file`]: (x, y, z) → (x, z, −y) for a Y-up file.
    pub fn file_from_world(self, p: DVec3) -> DVec3 {
        match self {
            UpAxis::Y => DVec3::new(p.x, p.z, -p.y),
            UpAxis::Z => p,
        }
    }

    /// The file's axis (`'X'`, `'Y'` or `'Z'`) that world axis `world` (0 = X, 1 = Y, 2 = Z)
    /// comes from.
    fn file_axis_of_world(self, world: usize) -> char {
        match (self, world) {
            (_, 0) => 'X',
            (UpAxis::Y, 1) | (UpAxis::Z, 2) => 'Z',
            _ => 'Y',
        }
    }

    fn file_axis_name(self) -> char {
        match self {
            UpAxis::Y => 'Y',
            UpAxis::Z => 'Z',
        }
    }
}

/// Errors reading or writing a TRC file.
#[derive(Debug, thiserror::Error)]
pub enum TrcError {
    /// The operating system refused to read the file.
    #[error("{}: cannot read: {cause}", path.display())]
    Io { path: PathBuf, cause: std::io::Error },
    /// Line `line` (1-based) of the file is not what a TRC file has there.
    #[error("{}:{line}: {defect}", path.display())]
    Invalid { path: PathBuf, line: usize, defect: TrcDefect },
    /// The points cannot be written as a TRC file.
    #[error("cannot write TRC: {0}")]
    Unwritable(TrcUnwritable),
}

/// What is wrong with one line of a TRC file (in one line, without the file and line number).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrcDefect {
    #[error("the file ends here, before {expected}")]
    EndsEarly { expected: &'static str },
    #[error("expected `PathFileType` (not a TRC file?), found `{found}`")]
    NotTrc { found: String },
    #[error("no `{key}` among the header names (expected DataRate CameraRate NumFrames NumMarkers Units …; a header line missing?)")]
    MissingKey { key: &'static str },
    #[error("{values} header values for the {names} header names of line 2")]
    ValueCount { names: usize, values: usize },
    #[error("field `{field}`: `{text}` is not {expected}")]
    BadField { field: &'static str, text: String, expected: &'static str },
    #[error("field `Units`: `{units}` is not mm, cm or m")]
    UnknownUnits { units: String },
    #[error("expected `Frame#` and `Time` then the marker names, found `{found}`")]
    ColumnHeadings { found: String },
    #[error("{names} marker names, but NumMarkers (line 3) is {declared}")]
    MarkerCount { names: usize, declared: usize },
    #[error("expected the coordinate labels X1 Y1 Z1 …, found a data row (a header line missing?)")]
    DataRowForLabels,
    #[error("{found} coordinate labels (X1 Y1 Z1 …), expected {expected} for {markers} markers")]
    LabelCount { found: usize, expected: usize, markers: usize },
    #[error("coordinate label `{found}` where the {axis} of marker {marker} belongs")]
    LabelAxis { found: String, axis: char, marker: usize },
    #[error("{found} columns, expected {expected} (Frame#, Time and X, Y, Z of {markers} markers)")]
    ColumnCount { found: usize, expected: usize, markers: usize },
    #[error("column 1 (Frame#): `{text}` is not a frame number")]
    NotAFrameNumber { text: String },
    #[error("column 1 (Frame#): frame {found} after frame {previous}; the rows must be consecutive frames")]
    FrameSequence { found: usize, previous: usize },
    #[error("column {column} ({heading}): `{text}` is not a number")]
    NotANumber { column: usize, heading: String, text: String },
    #[error("column {column} ({heading}): empty while other coordinates of `{marker}` are not")]
    PartialSample { column: usize, heading: String, marker: String },
    #[error("field `NumFrames`: {declared}, but the file has {rows} data rows")]
    FrameCount { declared: usize, rows: usize },
}

/// Why points cannot be written as a TRC file.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrcUnwritable {
    #[error("{positions} positions for {frames} frames of {markers} markers")]
    PositionCount { positions: usize, frames: usize, markers: usize },
    #[error("frame rate {rate} is not positive")]
    FrameRate { rate: f64 },
    #[error("marker label {label:?} is empty, has spaces around it, or holds a tab or a line break")]
    Label { label: String },
    #[error("frames {first}.. do not fit the frame numbers")]
    FrameNumbers { first: usize },
}

/// The header names of line 2 that the reader needs.
const DATA_RATE: &str = "DataRate";
const NUM_FRAMES: &str = "NumFrames";
const NUM_MARKERS: &str = "NumMarkers";
const UNITS: &str = "Units";

/// Read the points of a TRC file whose up axis is `up`.
pub fn read(path: &Path, up: UpAxis) -> Result<C3dPoints, TrcError> {
    let bytes = std::fs::read(path).map_err(|cause| TrcError::Io { path: path.to_path_buf(), cause })?;
    // Windows paths in line 1 are sometimes Latin-1: a stray byte must not refuse the file.
    parse(&String::from_utf8_lossy(&bytes), path, up)
}

/// Parse the text of a TRC file whose up axis is `up`; `path` only names the source in errors.
pub fn parse(text: &str, path: &Path, up: UpAxis) -> Result<C3dPoints, TrcError> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let lines: Vec<&str> = text.lines().collect();
    parse_lines(&lines, up).map_err(|(line, defect)| TrcError::Invalid { path: path.to_path_buf(), line, defect })
}

/// A defect and its 1-based line.
type Located = (usize, TrcDefect);

/// Line `n` (1-based) of the header, or the error that the file ends before it.
fn header_line<'a>(lines: &[&'a str], n: usize, expected: &'static str) -> Result<&'a str, Located> {
    lines.get(n - 1).copied().ok_or((n, TrcDefect::EndsEarly { expected }))
}

/// Parse one header value of line 3.
fn header_value<T: std::str::FromStr>(text: &str, field: &'static str, expected: &'static str) -> Result<T, Located> {
    text.parse().map_err(|_| (3, TrcDefect::BadField { field, text: text.to_string(), expected }))
}

fn parse_lines(lines: &[&str], up: UpAxis) -> Result<C3dPoints, Located> {
    let first = header_line(lines, 1, "the header (PathFileType …)")?;
    if !first.trim_start().starts_with("PathFileType") {
        return Err((1, TrcDefect::NotTrc { found: shorten(first.trim()) }));
    }
    let names: Vec<&str> = header_line(lines, 2, "the header names (DataRate …)")?.split_whitespace().collect();
    let values: Vec<&str> = header_line(lines, 3, "the header values")?.split_whitespace().collect();
    let value_of = |key: &'static str| -> Result<&str, Located> {
        let at = names.iter().position(|n| *n == key).ok_or((2, TrcDefect::MissingKey { key }))?;
        Ok(values.get(at).copied().unwrap_or(""))
    };
    // Every key is looked up before the values are counted, so a missing line 2 says so.
    let texts = [value_of(DATA_RATE)?, value_of(NUM_FRAMES)?, value_of(NUM_MARKERS)?, value_of(UNITS)?];
    if values.len() != names.len() {
        return Err((3, TrcDefect::ValueCount { names: names.len(), values: values.len() }));
    }
    let [rate_text, frames_text, markers_text, units_text] = texts;
    let frame_rate: f64 = header_value(rate_text, DATA_RATE, "a positive number")?;
    if !(frame_rate.is_finite() && frame_rate > 0.0) {
        return Err((3, TrcDefect::BadField { field: DATA_RATE, text: rate_text.to_string(), expected: "a positive number" }));
    }
    let frame_count: usize = header_value(frames_text, NUM_FRAMES, "a whole number")?;
    let marker_count: usize = header_value(markers_text, NUM_MARKERS, "a whole number")?;
    let units = C3dUnit::parse(units_text).ok_or_else(|| (3, TrcDefect::UnknownUnits { units: units_text.to_string() }))?;

    // Line 4: Frame#, Time, then each name in the first of its marker's three columns.
    let headings = header_line(lines, 4, "the column headings (Frame# Time and the marker names)")?;
    let mut cells = headings.split('\t').map(str::trim).filter(|c| !c.is_empty());
    let (frame_heading, time_heading) = (cells.next(), cells.next());
    if !(frame_heading.is_some_and(|h| h.eq_ignore_ascii_case("Frame#")) && time_heading.is_some_and(|h| h.eq_ignore_ascii_case("Time"))) {
        return Err((4, TrcDefect::ColumnHeadings { found: shorten(headings.trim()) }));
    }
    let labels: Vec<String> = cells.map(str::to_string).collect();
    if labels.len() != marker_count {
        return Err((4, TrcDefect::MarkerCount { names: labels.len(), declared: marker_count }));
    }

    // Line 5: X1 Y1 Z1 X2 …; only their count and axis letters matter.
    let coordinate_labels: Vec<&str> =
        header_line(lines, 5, "the coordinate labels (X1 Y1 Z1 …)")?.split('\t').map(str::trim).filter(|c| !c.is_empty()).collect();
    if coordinate_labels.first().is_some_and(|c| c.parse::<f64>().is_ok()) {
        return Err((5, TrcDefect::DataRowForLabels));
    }
    let expected = 3 * marker_count;
    if coordinate_labels.len() != expected {
        return Err((5, TrcDefect::LabelCount { found: coordinate_labels.len(), expected, markers: marker_count }));
    }
    for (k, label) in coordinate_labels.iter().enumerate() {
        let axis = ['X', 'Y', 'Z'][k % 3];
        if !label.starts_with([axis, axis.to_ascii_lowercase()]) {
            return Err((5, TrcDefect::LabelAxis { found: label.to_string(), axis, marker: k / 3 + 1 }));
        }
    }

    let mm = units.mm_per_unit();
    let columns = 2 + 3 * marker_count;
    let heading = |column: usize| -> String {
        match column {
            0 => "Frame#".into(),
            1 => "Time".into(),
            c => format!("{}{} of `{}`", ['X', 'Y', 'Z'][(c - 2) % 3], (c - 2) / 3 + 1, labels[(c - 2) / 3]),
        }
    };
    // NumFrames is the file's word until the rows are counted: reserve at most a million samples.
    let mut positions = Vec::with_capacity(frame_count.saturating_mul(marker_count).min(1 << 20));
    let (mut rows, mut first_number, mut previous) = (0usize, None, 0usize);
    for (index, line) in lines.iter().enumerate().skip(5) {
        let n = index + 1;
        if line.trim().is_empty() {
            continue;
        }
        let cells: Vec<&str> = line.split('\t').map(str::trim).collect();
        let used = cells.iter().rposition(|c| !c.is_empty()).map_or(0, |k| k + 1);
        if cells.len() < columns || used > columns {
            let found = if used > columns { used } else { cells.len() };
            return Err((n, TrcDefect::ColumnCount { found, expected: columns, markers: marker_count }));
        }
        let number: usize = cells[0].parse().map_err(|_| (n, TrcDefect::NotAFrameNumber { text: shorten(cells[0]) }))?;
        match first_number {
            None => first_number = Some(number),
            Some(_) if previous.checked_add(1) != Some(number) => return Err((n, TrcDefect::FrameSequence { found: number, previous })),
            Some(_) => {}
        }
        previous = number;
        if cells[1].parse::<f64>().is_err() {
            return Err((n, TrcDefect::NotANumber { column: 2, heading: heading(1), text: shorten(cells[1]) }));
        }
        for m in 0..marker_count {
            let at = 2 + 3 * m;
            let xyz = &cells[at..at + 3];
            if xyz.iter().all(|c| c.is_empty()) {
                positions.push(DVec3::NAN);
                continue;
            }
            let mut p = [0.0; 3];
            for (k, cell) in xyz.iter().enumerate() {
                if cell.is_empty() {
                    return Err((n, TrcDefect::PartialSample { column: at + k + 1, heading: heading(at + k), marker: labels[m].clone() }));
                }
                p[k] = cell
                    .parse()
                    .map_err(|_| (n, TrcDefect::NotANumber { column: at + k + 1, heading: heading(at + k), text: shorten(cell) }))?;
            }
            let p = DVec3::from_array(p);
            let gap = p == DVec3::ZERO || !p.is_finite();
            positions.push(if gap { DVec3::NAN } else { up.world_from_file(p) * mm });
        }
        rows += 1;
    }
    if rows != frame_count {
        return Err((3, TrcDefect::FrameCount { declared: frame_count, rows }));
    }
    Ok(C3dPoints {
        labels,
        frame_rate,
        // Frame numbers are 1-based in OpenSim's files; a file counting from 0 starts at 0 too.
        first_frame: first_number.unwrap_or(0).saturating_sub(1),
        frame_count,
        units: Some(units),
        positions,
    })
}

/// At most 40 characters of `text`, for an error message.
fn shorten(text: &str) -> String {
    match text.char_indices().nth(40) {
        Some((end, _)) => format!("{}…", &text[..end]),
        None => text.to_string(),
    }
}

/// The text of a TRC file holding `points` as OpenSim writes one: the three header lines (line 1
/// names `file_name`), `Frame#`/`Time` and the marker names each followed by three tabs, `X1 Y1
/// Z1 …`, a blank line, then a row per frame, every cell followed by a tab. Coordinates are in
/// `points.units` (mm when `None`) with a micrometre's decimals, rotated into a file whose up axis
/// is `up`; a gap is three empty cells. Frame numbers are 1-based from `points.first_frame` (so
/// OrigDataStartFrame is `first_frame + 1`) and Time counts from 0 at the first row, as OpenSim
/// reads them: t = (Frame# − OrigDataStartFrame) / DataRate.
pub fn to_text(points: &C3dPoints, file_name: &str, up: UpAxis) -> Result<String, TrcError> {
    let (frames, markers) = (points.frame_count, points.labels.len());
    if points.positions.len() != frames * markers {
        return Err(TrcError::Unwritable(TrcUnwritable::PositionCount { positions: points.positions.len(), frames, markers }));
    }
    let (mut s, rows) = text_header(points, file_name, up)?;
    s.reserve(frames * (24 + markers * 30));
    for f in 0..frames {
        rows.push_frame(&mut s, f, points.frame(f));
    }
    Ok(s)
}

/// How [`TrcRows::push_frame`] writes a frame's row.
#[derive(Debug, Clone, Copy)]
pub struct TrcRows {
    /// 1-based frame number of the first row.
    first: usize,
    rate: f64,
    /// Millimetres per file unit, and decimals.
    mm: f64,
    decimals: usize,
    up: UpAxis,
}

/// The header lines of [`to_text`] for `points`' labels, rate, first frame, frame count and unit
/// (its positions are not read), and how to write each frame's row: a streamed run writes the
/// header, then each frame's row as it comes. The same checks as [`to_text`] but the count of
/// positions.
pub fn text_header(points: &C3dPoints, file_name: &str, up: UpAxis) -> Result<(String, TrcRows), TrcError> {
    use std::fmt::Write;
    let (frames, markers) = (points.frame_count, points.labels.len());
    let rate = points.frame_rate;
    if !(rate.is_finite() && rate > 0.0) {
        return Err(TrcError::Unwritable(TrcUnwritable::FrameRate { rate }));
    }
    if let Some(label) = points.labels.iter().find(|l| l.is_empty() || l.trim() != l.as_str() || l.contains(['\t', '\n', '\r'])) {
        return Err(TrcError::Unwritable(TrcUnwritable::Label { label: label.clone() }));
    }
    let units = points.units.unwrap_or(C3dUnit::Millimetres);
    let mm = units.mm_per_unit();
    // A micrometre in any unit: 3 decimals in mm, 4 in cm, 6 in m.
    let decimals = 3 + mm.log10().round() as usize;
    let first = points.first_frame.checked_add(1).filter(|f| f.checked_add(frames).is_some());
    let first = first.ok_or(TrcError::Unwritable(TrcUnwritable::FrameNumbers { first: points.first_frame }))?;

    let mut s = String::with_capacity(64 + markers * 24);
    // Writing into a String cannot fail.
    let _ = writeln!(s, "PathFileType\t4\t(X/Y/Z)\t{file_name}");
    s.push_str("DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames\n");
    let _ = writeln!(s, "{rate:?}\t{rate:?}\t{frames}\t{markers}\t{}\t{rate:?}\t{first}\t{frames}", units.as_str());
    s.push_str("Frame#\tTime\t");
    for label in &points.labels {
        let _ = write!(s, "{label}\t\t\t");
    }
    s.push_str("\n\t\t");
    for m in 1..=markers {
        let _ = write!(s, "X{m}\tY{m}\tZ{m}\t");
    }
    s.push_str("\n\n");
    Ok((s, TrcRows { first, rate, mm, decimals, up }))
}

impl TrcRows {
    /// Append the row of stored frame `f` (0-based from the first), its points `positions` (mm,
    /// world axes; NaN for a gap), to `s`.
    pub fn push_frame(&self, s: &mut String, f: usize, positions: &[DVec3]) {
        use std::fmt::Write;
        let Self { first, rate, mm, decimals, up } = *self;
        let _ = write!(s, "{}\t{}\t", first + f, f as f64 / rate);
        for p in positions {
            if p.is_finite() {
                let q = up.file_from_world(*p) / mm;
                let _ = write!(s, "{:.*}\t{:.*}\t{:.*}\t", decimals, q.x, decimals, q.y, decimals, q.z);
            } else {
                s.push_str("\t\t\t");
            }
        }
        s.push('\n');
    }
}

/// The world axis (0 = X, 1 = Y, 2 = Z) along which the markers spread the most: per frame with
/// at least 3 present markers, the extent (largest minus smallest coordinate) along each axis; the
/// median over those frames; the largest of the three. `None` without such a frame.
pub fn tallest_axis(points: &C3dPoints) -> Option<usize> {
    let mut extents: [Vec<f64>; 3] = Default::default();
    for f in 0..points.frame_count {
        let present: Vec<DVec3> = points.frame(f).iter().copied().filter(|p| p.is_finite()).collect();
        if present.len() < 3 {
            continue;
        }
        let (low, high) = present.iter().fold((DVec3::INFINITY, DVec3::NEG_INFINITY), |(lo, hi), p| (lo.min(*p), hi.max(*p)));
        for (axis, extent) in (high - low).to_array().into_iter().enumerate() {
            extents[axis].push(extent);
        }
    }
    let medians = extents.map(|mut e| {
        e.sort_by(f64::total_cmp);
        e.get(e.len() / 2).copied()
    });
    let medians = [medians[0]?, medians[1]?, medians[2]?];
    (0..3).max_by(|&a, &b| medians[a].total_cmp(&medians[b]))
}

/// The data of a TRC file disagree with the up axis it was read with ([`check_up_axis`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct UpAxisWarning {
    /// The up axis the file was read with.
    pub up: UpAxis,
    /// The file's axis (`'X'`, `'Y'` or `'Z'`) along which the markers spread the most.
    pub tallest: char,
}

impl UpAxisWarning {
    /// The up axis the data suggest, when it is one the reader supports.
    pub fn suggested(&self) -> Option<UpAxis> {
        UpAxis::ALL.into_iter().find(|u| u.file_axis_name() == self.tallest)
    }
}

impl fmt::Display for UpAxisWarning {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "read as {}-up, but the markers spread the most along the file's {} axis (median over the frames): the file may be {}-up",
            self.up.file_axis_name(),
            self.tallest,
            self.tallest
        )
    }
}

/// A warning when `points`, read from a TRC file as `up`-up, spread the most along another axis
/// than the world's Z ([`tallest_axis`]): a body that stands, walks or runs is taller than it is
/// wide or deep, so such data were probably read with the wrong up axis. `None` when they agree
/// or no frame has 3 markers.
pub fn check_up_axis(points: &C3dPoints, up: UpAxis) -> Option<UpAxisWarning> {
    let tallest = tallest_axis(points)?;
    (tallest != 2).then(|| UpAxisWarning { up, tallest: up.file_axis_of_world(tallest) })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two markers over three frames, padded the ways real files are: spaces and double tabs in
    /// line 3, trailing tabs, a blank line before the data; marker B missing in frame 2 (empty
    /// cells) and frame 3 (0, 0, 0).
    const SMALL: &str = "PathFileType\t4\t(X/Y/Z)\tsmall.trc\n\
DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames\n\
  100.0\t\t  100.0\t\t    3\t\t     2\t\t mm\t  100.0\t      1\t    3\n\
Frame#\tTime\tA\t\t\tB\t\t\t\n\
\t\tX1\tY1\tZ1\tX2\tY2\tZ2\t\n\
\n\
1\t0.000\t1.0\t2.0\t3.0\t10.0\t20.0\t30.0\t\n\
2\t0.010\t1.5\t2.5\t3.5\t\t\t\t\n\
3\t0.020\t-1\t1000\t-2.25\t0\t0.0\t0.000\t\n";

    fn parse_small(text: &str) -> Result<C3dPoints, TrcError> {
        parse(text, Path::new("d/small.trc"), UpAxis::Y)
    }

    fn error_of(text: &str) -> String {
        let e = parse_small(text).unwrap_err();
        assert!(matches!(e, TrcError::Invalid { .. }), "{e:?}");
        e.to_string()
    }

    #[test]
    fn a_small_file_reads_with_gaps_units_and_the_y_up_rotation() {
        let p = parse_small(SMALL).unwrap();
        assert_eq!(p.labels, ["A", "B"]);
        assert_eq!((p.frame_rate, p.first_frame, p.frame_count, p.units), (100.0, 0, 3, Some(C3dUnit::Millimetres)));
        // (x, y, z) in the Y-up file is (x, -z, y) in the Z-up world.
        assert_eq!(p.position(0, 0), Some(DVec3::new(1.0, -3.0, 2.0)));
        assert_eq!(p.position(0, 1), Some(DVec3::new(10.0, -30.0, 20.0)));
        assert_eq!(p.position(1, 1), None, "empty cells");
        assert_eq!(p.position(2, 1), None, "0, 0, 0");
        assert_eq!(p.position(2, 0), Some(DVec3::new(-1.0, 2.25, 1000.0)));
        let z_up = parse(SMALL, Path::new("small.trc"), UpAxis::Z).unwrap();
        assert_eq!(z_up.position(2, 0), Some(DVec3::new(-1.0, 1000.0, -2.25)));
    }

    #[test]
    fn the_up_rotation_is_proper_and_inverted_by_the_writer() {
        let (x, y, z) = (UpAxis::Y.world_from_file(DVec3::X), UpAxis::Y.world_from_file(DVec3::Y), UpAxis::Y.world_from_file(DVec3::Z));
        assert_eq!((x, y, z), (DVec3::X, DVec3::Z, DVec3::NEG_Y), "forward stays, up becomes Z, right becomes -Y");
        assert_eq!(x.cross(y), z, "right-handed");
        let p = DVec3::new(1.0, -2.0, 3.5);
        for up in UpAxis::ALL {
            assert_eq!(up.file_from_world(up.world_from_file(p)), p);
        }
    }

    #[test]
    fn units_scale_to_millimetres_and_an_unknown_one_names_line_3() {
        for (unit, scale, parsed) in [("m", 1000.0, C3dUnit::Metres), ("CM", 10.0, C3dUnit::Centimetres), ("Mm", 1.0, C3dUnit::Millimetres)]
        {
            let p = parse_small(&SMALL.replace(" mm\t", &format!("{unit}\t"))).unwrap();
            assert_eq!(p.units, Some(parsed));
            assert_eq!(p.position(0, 0), Some(DVec3::new(1.0, -3.0, 2.0) * scale));
        }
        assert_eq!(error_of(&SMALL.replace(" mm\t", "in\t")), "d/small.trc:3: field `Units`: `in` is not mm, cm or m");
    }

    #[test]
    fn frame_numbers_give_the_first_frame_and_must_follow_each_other() {
        let from_11 = SMALL.replace("\n1\t0.000", "\n11\t0.000").replace("\n2\t0.010", "\n12\t0.010").replace("\n3\t0.020", "\n13\t0.020");
        assert_eq!(parse_small(&from_11).unwrap().first_frame, 10);
        let from_0 = SMALL.replace("\n1\t0.000", "\n0\t0.000").replace("\n2\t0.010", "\n1\t0.010").replace("\n3\t0.020", "\n2\t0.020");
        assert_eq!(parse_small(&from_0).unwrap().first_frame, 0);
        assert_eq!(
            error_of(&SMALL.replace("\n3\t0.020", "\n4\t0.020")),
            "d/small.trc:9: column 1 (Frame#): frame 4 after frame 2; the rows must be consecutive frames"
        );
    }

    #[test]
    fn every_malformed_file_is_one_error_naming_the_file_line_and_field_or_column() {
        let cases: Vec<(String, &str)> = vec![
            (String::new(), "d/small.trc:1: the file ends here, before the header (PathFileType …)"),
            (SMALL.replace("PathFileType", "Path"), "d/small.trc:1: expected `PathFileType` (not a TRC file?), found `Path\t4\t(X/Y/Z)\tsmall.trc`"),
            (SMALL.lines().take(4).collect::<Vec<_>>().join("\n"), "d/small.trc:5: the file ends here, before the coordinate labels (X1 Y1 Z1 …)"),
            // Line 2 missing: the values stand where the names belong.
            (
                SMALL.replacen("DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames\n", "", 1),
                "d/small.trc:2: no `DataRate` among the header names (expected DataRate CameraRate NumFrames NumMarkers Units …; a header line missing?)",
            ),
            (SMALL.replace("\t      1\t", "\t"), "d/small.trc:3: 7 header values for the 8 header names of line 2"),
            (SMALL.replace("100.0\t\t  100.0", "fast\t\t  100.0"), "d/small.trc:3: field `DataRate`: `fast` is not a positive number"),
            (SMALL.replace("100.0\t\t  100.0", "0\t\t  100.0"), "d/small.trc:3: field `DataRate`: `0` is not a positive number"),
            (SMALL.replace("    3\t\t", "    3.5\t\t"), "d/small.trc:3: field `NumFrames`: `3.5` is not a whole number"),
            (SMALL.replace("    3\t\t", "    4\t\t"), "d/small.trc:3: field `NumFrames`: 4, but the file has 3 data rows"),
            (SMALL.replace("     2\t\t", "     3\t\t"), "d/small.trc:4: 2 marker names, but NumMarkers (line 3) is 3"),
            (SMALL.replace("Frame#\tTime\tA", "Time\tA"), "d/small.trc:4: expected `Frame#` and `Time` then the marker names, found `Time\tA\t\t\tB`"),
            (SMALL.replace("\tB\t\t\t\n", "\t\t\t\t\n"), "d/small.trc:4: 1 marker names, but NumMarkers (line 3) is 2"),
            // Line 5 missing: the first data row stands where the labels belong.
            (SMALL.replace("\t\tX1\tY1\tZ1\tX2\tY2\tZ2\t\n\n", ""), "d/small.trc:5: expected the coordinate labels X1 Y1 Z1 …, found a data row (a header line missing?)"),
            (SMALL.replace("\tZ2\t", "\t"), "d/small.trc:5: 5 coordinate labels (X1 Y1 Z1 …), expected 6 for 2 markers"),
            (SMALL.replace("Y2", "R2"), "d/small.trc:5: coordinate label `R2` where the Y of marker 2 belongs"),
            (SMALL.replace("\t10.0\t20.0\t30.0\t\n", "\t10.0\t20.0\n"), "d/small.trc:7: 7 columns, expected 8 (Frame#, Time and X, Y, Z of 2 markers)"),
            // With the trailing tab, the short row reads as a sample without its Z.
            (SMALL.replace("\t10.0\t20.0\t30.0\t", "\t10.0\t20.0\t"), "d/small.trc:7: column 8 (Z2 of `B`): empty while other coordinates of `B` are not"),
            (SMALL.replace("\t30.0\t", "\t30.0\t40.0\t"), "d/small.trc:7: 9 columns, expected 8 (Frame#, Time and X, Y, Z of 2 markers)"),
            (SMALL.replace("\t20.0\t", "\t2O.0\t"), "d/small.trc:7: column 7 (Y2 of `B`): `2O.0` is not a number"),
            (SMALL.replace("0.010", "t"), "d/small.trc:8: column 2 (Time): `t` is not a number"),
            (SMALL.replace("\n2\t0.010", "\nx\t0.010"), "d/small.trc:8: column 1 (Frame#): `x` is not a frame number"),
            (SMALL.replace("\t1.5\t2.5\t", "\t1.5\t\t"), "d/small.trc:8: column 4 (Y1 of `A`): empty while other coordinates of `A` are not"),
        ];
        for (text, expected) in cases {
            assert!(parse_small(&text).is_err(), "no error, expected {expected}");
            let e = error_of(&text);
            assert_eq!(e, expected);
            assert!(!e.contains('\n'), "{e}");
        }
        // Damage anywhere gives an error or a file, never a panic.
        for cut in 0..SMALL.len() {
            if SMALL.is_char_boundary(cut) {
                let _ = parse_small(&SMALL[..cut]);
            }
        }
    }

    /// Random damage to a valid file must give `Ok` or `Err`, never a panic.
    #[test]
    fn damaged_files_never_panic() {
        use rand::{Rng, SeedableRng};
        let pieces = ["\t", "\n", "\r\n", " ", "0", "9", "-", ".", "e", "x", "NaN", "", "18446744073709551615", "99999999"];
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let bytes: Vec<char> = SMALL.chars().collect();
        let mut read = 0;
        for _ in 0..3000 {
            let mut damaged: Vec<String> = bytes.iter().map(|c| c.to_string()).collect();
            for _ in 0..rng.random_range(1..4) {
                let at = rng.random_range(0..damaged.len());
                damaged[at] = pieces[rng.random_range(0..pieces.len())].to_string();
            }
            read += parse_small(&damaged.concat()).is_ok() as usize;
        }
        // Damage to a digit of a coordinate, or a space in padding, still reads.
        assert!(read > 100, "only {read} of 3000 damaged files read");
    }

    #[test]
    fn crlf_line_ends_a_byte_order_mark_and_no_blank_line_before_the_data_are_read() {
        let text = format!("\u{feff}{}", SMALL.replace("\t\n\n1\t", "\t\n1\t").replace('\n', "\r\n"));
        let p = parse_small(&text).unwrap();
        assert_eq!((p.frame_count, p.position(0, 0)), (3, Some(DVec3::new(1.0, -3.0, 2.0))));
    }

    #[test]
    fn written_text_reads_back_within_print_precision() {
        let mut positions = Vec::new();
        for f in 0..4 {
            positions.push(DVec3::new(100.0 + f as f64 * 1.2345678, -250.000_4, 1700.5));
            positions.push(if f == 2 { DVec3::NAN } else { DVec3::new(-0.123_456_7, 1e-4, 980.0 - f as f64) });
        }
        for units in [C3dUnit::Millimetres, C3dUnit::Centimetres, C3dUnit::Metres] {
            for up in UpAxis::ALL {
                let points = C3dPoints {
                    labels: vec!["R.ASIS".into(), "Top Head".into()],
                    frame_rate: 120.0,
                    first_frame: 7,
                    frame_count: 4,
                    units: Some(units),
                    positions: positions.clone(),
                };
                let text = to_text(&points, "markers.trc", up).unwrap();
                let back = parse(&text, Path::new("markers.trc"), up).unwrap();
                assert_eq!((&back.labels, back.frame_rate, back.first_frame, back.frame_count), (&points.labels, 120.0, 7, 4));
                assert_eq!(back.units, Some(units));
                for (a, b) in points.positions.iter().zip(&back.positions) {
                    if a.is_finite() {
                        // Half a micrometre: the printed decimals.
                        assert!((*a - *b).abs().max_element() <= 5e-4 + 1e-9, "{a} vs {b} ({units:?}, {up:?})");
                    } else {
                        assert!(b.is_nan());
                    }
                }
            }
        }
    }

    #[test]
    fn the_writer_lays_out_the_file_as_opensim_does() {
        let points = C3dPoints {
            labels: vec!["A".into(), "B".into()],
            frame_rate: 60.0,
            first_frame: 0,
            frame_count: 2,
            units: Some(C3dUnit::Millimetres),
            positions: vec![DVec3::new(1.0, 2.0, 3.0), DVec3::NAN, DVec3::new(4.0, 5.0, 6.0), DVec3::new(-1.0, -2.0, -3.0)],
        };
        let text = to_text(&points, "markers.trc", UpAxis::Y).unwrap();
        let expected = "PathFileType\t4\t(X/Y/Z)\tmarkers.trc\n\
DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames\n\
60.0\t60.0\t2\t2\tmm\t60.0\t1\t2\n\
Frame#\tTime\tA\t\t\tB\t\t\t\n\
\t\tX1\tY1\tZ1\tX2\tY2\tZ2\t\n\
\n\
1\t0\t1.000\t3.000\t-2.000\t\t\t\t\n\
2\t0.016666666666666666\t4.000\t6.000\t-5.000\t-1.000\t-3.000\t2.000\t\n";
        assert_eq!(text, expected);
    }

    #[test]
    fn unwritable_points_are_refused() {
        let mut points = C3dPoints {
            labels: vec!["A".into()],
            frame_rate: 0.0,
            first_frame: 0,
            frame_count: 1,
            units: None,
            positions: vec![DVec3::ZERO],
        };
        assert_eq!(to_text(&points, "m.trc", UpAxis::Y).unwrap_err().to_string(), "cannot write TRC: frame rate 0 is not positive");
        points.frame_rate = 100.0;
        points.labels[0] = "A\tB".into();
        assert!(matches!(to_text(&points, "m.trc", UpAxis::Y), Err(TrcError::Unwritable(TrcUnwritable::Label { .. }))));
        points.labels[0] = "A".into();
        points.first_frame = usize::MAX;
        assert!(matches!(to_text(&points, "m.trc", UpAxis::Y), Err(TrcError::Unwritable(TrcUnwritable::FrameNumbers { .. }))));
        points.first_frame = 0;
        points.frame_count = 2;
        assert!(matches!(to_text(&points, "m.trc", UpAxis::Y), Err(TrcError::Unwritable(TrcUnwritable::PositionCount { .. }))));
    }

    #[test]
    fn the_tallest_axis_flags_a_file_read_with_the_wrong_up_axis() {
        // A 1.7 m tall, 0.4 m wide, 0.25 m deep figure standing in a Y-up file.
        let file_points = [DVec3::new(0.0, 1700.0, 0.0), DVec3::new(250.0, 900.0, 200.0), DVec3::new(0.0, 50.0, -200.0)];
        let read_as = |up: UpAxis| C3dPoints {
            labels: vec!["head".into(), "hip".into(), "foot".into()],
            frame_rate: 100.0,
            first_frame: 0,
            frame_count: 1,
            units: None,
            positions: file_points.iter().map(|p| up.world_from_file(*p)).collect(),
        };
        assert_eq!(tallest_axis(&read_as(UpAxis::Y)), Some(2));
        assert_eq!(check_up_axis(&read_as(UpAxis::Y), UpAxis::Y), None);
        // The same file read as Z-up: the body lies along the world's Y, which is the file's Y.
        let warning = check_up_axis(&read_as(UpAxis::Z), UpAxis::Z).unwrap();
        assert_eq!((warning.tallest, warning.suggested()), ('Y', Some(UpAxis::Y)));
        assert_eq!(
            warning.to_string(),
            "read as Z-up, but the markers spread the most along the file's Y axis (median over the frames): the file may be Y-up"
        );
        let empty = C3dPoints { frame_count: 0, positions: vec![], ..read_as(UpAxis::Y) };
        assert_eq!(tallest_axis(&empty), None);
    }
}

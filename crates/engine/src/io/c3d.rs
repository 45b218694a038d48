//! C3D files: reading the 3-D points of any C3D file, and writing `markers.c3d`.
//!
//! In: a C3D file (Intel, DEC or SGI/MIPS byte order, integer or float samples), or labeled
//! [`Trajectories`]. Out: [`C3dPoints`] — labels without their subject prefix, POINT:RATE, the first
//! frame (0-based), the frame count, the file's units and every position in millimetres with gaps
//! as NaN — and `markers.c3d` (take-format.md, "Outputs"), of any length: past 65,535 frames with
//! `POINT:LONG_FRAMES` and the TRIAL frame fields, as Vicon writes it ([`C3dShape`] checks a
//! take against the format's limits before the work that produces it).
//!
//! Frame numbers: a take whose last frame number (1-based) fits the header's 16-bit word is
//! written with header words 4 and 5 giving its first and last frame and POINT:FRAMES its count (a
//! 16-bit integer up to 32767, a float beyond). A longer take is written as Vicon and py-c3d write
//! it, and as c3d.org's "Maintaining C3D frame count compatibility" asks: the header's last frame
//! saturates at 65535, POINT:FRAMES holds min(count, 65535) as an unsigned 16-bit word (ezc3d
//! writes the same bits), POINT:LONG_FRAMES (a float) the count once it reaches 65535, and
//! TRIAL:ACTUAL_START_FIELD / ACTUAL_END_FIELD the first and last frame numbers as 32-bit values
//! in two 16-bit words, low word first. py-c3d counts the frames from the TRIAL fields, ezc3d
//! from the data once the header saturates (so the data section is then not padded to a whole
//! block: ezc3d would read the padding as frames), our reader from the largest count the file
//! gives.
//!
//! The format: a 512-byte header block; a parameter section (a chain of groups and typed
//! parameters, each giving the offset of the next); a data section with, per frame, x, y, z and a
//! residual word per point (16-bit integers times POINT:SCALE, or 32-bit floats when the scale is
//! negative), then the frame's analog samples, which we skip. A sample is a gap when its residual
//! word is negative (the C3D convention, what ezc3d and py-c3d use), when its coordinates are
//! exactly (0, 0, 0) (some systems store gaps that way, with a non-negative residual), or when a
//! coordinate is not finite. Every read is bounds-checked: a malformed file gives a one-line error
//! naming the file and the defect, never a panic.
//!
//! Both directions are our own code rather than the `c3dio` crate: c3dio 0.8 rejects parameters
//! with a zero dimension (an empty list, in every Vicon Nexus file), files without POINT:UNITS and
//! integer-typed ANALOG:OFFSET it does not expect; it reads float residual bytes of 128 and more as
//! gaps, and its float writer stores a residual of -1 as +255, so it cannot write a gap.
//!
//! Not part of the paper's method: C3D is the exchange format for the labeled markers that the
//! pipeline produces (Herda et al. 2000, Figure 1(b), output).

use std::ops::Range;
use std::path::{Path, PathBuf};

use glam::DVec3;

use crate::io::take::Units;
use crate::io::trajectories::Trajectories;

/// Errors reading or writing a C3D file.
#[derive(Debug, thiserror::Error)]
pub enum C3dError {
    /// The file is not a C3D file we can read, or its contents are inconsistent.
    #[error("{}: {defect}", path.display())]
    Invalid { path: PathBuf, defect: C3dDefect },
    /// The operating system refused to read or write the file.
    #[error("{}: {action}: {cause}", path.display())]
    Io { path: PathBuf, action: &'static str, cause: std::io::Error },
    /// The points cannot be stored as a C3D file (too many frames, a bad rate, ...).
    #[error("cannot write C3D: {message}")]
    Unwritable { message: String },
    /// [`C3dError::Unwritable`] when writing the file at `path`.
    #[error("{}: cannot write C3D: {message}", path.display())]
    UnwritableFile { path: PathBuf, message: String },
}

/// What is wrong with a file that is not a C3D file we can read (in one line, without the file).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum C3dDefect {
    #[error("{length} bytes, too short for a C3D header")]
    TooShort { length: usize },
    #[error("header puts the parameter section at block {block} (not a C3D file?)")]
    ParameterBlock { block: usize },
    #[error("the parameter section (block {block}) lies past the end of the file")]
    ParametersPastEnd { block: usize },
    #[error("unknown processor type {byte} in the parameter section (not a C3D file?)")]
    UnknownProcessor { byte: u8 },
    #[error("header puts the data section at block {block}")]
    DataBlock { block: usize },
    #[error("the file ends at byte {length}, before its data section (block {block})")]
    EndsBeforeData { length: usize, block: usize },
    /// An entry of the parameter section (at byte `at`) breaks the chain.
    #[error("malformed parameter section: entry at byte {at} {entry}")]
    ParameterEntry { at: usize, entry: EntryDefect },
    #[error("POINT:USED is {used} but the header says {header} points per frame")]
    PointCountMismatch { used: usize, header: usize },
    #[error("header's last frame {last} is before its first frame {first}")]
    LastFrameBeforeFirst { first: usize, last: usize },
    #[error("POINT:SCALE {scale} is not a number")]
    ScaleNotANumber { scale: f32 },
    #[error("POINT:UNITS \"{units}\" is not mm, cm or m")]
    UnknownUnits { units: String },
    #[error("frame {frame} lies past the end of the file")]
    FramePastEnd { frame: usize },
}

/// How an entry of the parameter section breaks its chain; `parameter` is GROUP:NAME when the
/// group came first, else NAME.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EntryDefect {
    #[error("runs past the end of the file")]
    PastEndOfFile,
    #[error("has no valid name")]
    NoValidName,
    #[error("(group {group}) runs past its entry")]
    GroupPastEntry { group: String },
    #[error("({parameter}) runs past the end of the file")]
    ParameterPastEndOfFile { parameter: String },
    #[error("({parameter}) has unknown data type {kind}")]
    UnknownDataType { parameter: String, kind: i8 },
    #[error("({parameter}): its data runs past the next entry")]
    DataPastNextEntry { parameter: String },
    #[error("({parameter}): its data runs past the parameter section")]
    DataPastSection { parameter: String },
}

fn unwritable(message: impl Into<String>) -> C3dError {
    C3dError::Unwritable { message: message.into() }
}

/// The 3-D points of a C3D file, frame-major, in millimetres; a gap is a NaN position.
#[derive(Debug, Clone, PartialEq)]
pub struct C3dPoints {
    /// Point labels with any subject prefix (`Male:`) removed.
    pub labels: Vec<String>,
    /// POINT:RATE, frames per second.
    pub frame_rate: f64,
    /// The file's first frame number (0-based).
    pub first_frame: usize,
    pub frame_count: usize,
    /// The file's POINT:UNITS; `None` when the file gives none (no POINT:UNITS, or an empty
    /// one), which means mm. Positions are converted to millimetres.
    pub units: Option<C3dUnit>,
    /// `positions[frame * labels.len() + point]`, mm, NaN where the point is missing.
    pub positions: Vec<DVec3>,
}

/// How a file marks the samples that [`C3dPoints`] holds as gaps, counted the ways other readers
/// count them, so that tests can compare with ezc3d and py-c3d.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct GapCounts {
    /// Samples with a negative residual word or a non-finite value: the samples ezc3d and py-c3d
    /// report as invalid.
    pub invalid: usize,
    /// Valid samples (by the above) exactly at (0, 0, 0): gaps by our rule only.
    pub zero_with_residual: usize,
    /// Samples at exactly (0, 0, 0) or non-finite, whatever the residual: py-c3d's "(0,0,0)" figure
    /// (it sets non-finite samples to zero).
    pub zero_or_non_finite: usize,
}

/// A length unit of C3D's POINT:UNITS. The files in ../shared/data write "mm" (padded with
/// spaces or NULs, which the reader trims) or "m", or no unit at all.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum C3dUnit {
    Millimetres,
    Centimetres,
    Metres,
}

impl C3dUnit {
    /// The unit a trimmed POINT:UNITS value names, in any letter case; `None` for one we do not
    /// know.
    pub fn parse(text: &str) -> Option<Self> {
        match text.to_ascii_lowercase().as_str() {
            "mm" => Some(C3dUnit::Millimetres),
            "cm" => Some(C3dUnit::Centimetres),
            "m" => Some(C3dUnit::Metres),
            _ => None,
        }
    }

    /// The POINT:UNITS value written for the unit.
    pub fn as_str(self) -> &'static str {
        match self {
            C3dUnit::Millimetres => "mm",
            C3dUnit::Centimetres => "cm",
            C3dUnit::Metres => "m",
        }
    }

    /// Millimetres per unit.
    pub fn mm_per_unit(self) -> f64 {
        match self {
            C3dUnit::Millimetres => 1.0,
            C3dUnit::Centimetres => 10.0,
            C3dUnit::Metres => 1000.0,
        }
    }
}

impl From<Units> for C3dUnit {
    fn from(units: Units) -> Self {
        match units {
            Units::Millimetres => C3dUnit::Millimetres,
            Units::Metres => C3dUnit::Metres,
        }
    }
}

impl C3dPoints {
    /// Read the points of a C3D file.
    pub fn read(path: &Path) -> Result<Self, C3dError> {
        Self::read_with_gap_counts(path).map(|(points, _)| points)
    }

    /// Read the points of a C3D file, and how its gaps were marked.
    pub fn read_with_gap_counts(path: &Path) -> Result<(Self, GapCounts), C3dError> {
        let bytes = std::fs::read(path).map_err(|cause| C3dError::Io { path: path.to_path_buf(), action: "cannot read", cause })?;
        Self::from_bytes(&bytes, path)
    }

    /// Parse the bytes of a C3D file; `path` only names the source in errors.
    pub fn from_bytes(bytes: &[u8], path: &Path) -> Result<(Self, GapCounts), C3dError> {
        parse(bytes).map_err(|defect| C3dError::Invalid { path: path.to_path_buf(), defect })
    }

    /// Convert labeled trajectories for `markers.c3d`: every marker, in order, with a gap where it
    /// has no sample; written in `units` (the take's unit).
    pub fn from_trajectories(trajectories: &Trajectories, units: Units) -> Self {
        let (frame_count, marker_count) = (trajectories.frame_count(), trajectories.marker_count());
        let mut positions = Vec::with_capacity(frame_count * marker_count);
        for frame in 0..frame_count {
            positions.extend(trajectories.frame(frame).iter().map(|s| s.map_or(DVec3::NAN, |s| s.position)));
        }
        Self {
            labels: trajectories.marker_names.clone(),
            frame_rate: trajectories.frame_rate,
            first_frame: trajectories.first_frame,
            frame_count,
            units: Some(units.into()),
            positions,
        }
    }

    pub fn point_count(&self) -> usize {
        self.labels.len()
    }

    /// Index of the point labeled `label` (after prefix removal).
    pub fn point_index(&self, label: &str) -> Option<usize> {
        self.labels.iter().position(|l| l == label)
    }

    /// Position (mm) of `point` in stored frame `frame` (0-based from `first_frame`); `None` for a
    /// gap or an index out of range.
    pub fn position(&self, frame: usize, point: usize) -> Option<DVec3> {
        if frame >= self.frame_count || point >= self.labels.len() {
            return None;
        }
        self.positions.get(frame * self.labels.len() + point).copied().filter(|p| p.is_finite())
    }

    /// All points of one stored frame (NaN for gaps); empty when `frame` is out of range.
    pub fn frame(&self, frame: usize) -> &[DVec3] {
        let n = self.labels.len();
        self.positions.get(frame * n..(frame + 1) * n).unwrap_or(&[])
    }

    /// A copy holding stored frames `frames` (clamped to the frames present), renumbered so that
    /// `first_frame` is the first kept frame's number.
    pub fn slice_frames(&self, frames: Range<usize>) -> Self {
        let end = frames.end.min(self.frame_count);
        let start = frames.start.min(end);
        let n = self.labels.len();
        Self {
            labels: self.labels.clone(),
            frame_rate: self.frame_rate,
            first_frame: self.first_frame + start,
            frame_count: end - start,
            units: self.units,
            positions: self.positions.get(start * n..end * n).unwrap_or(&[]).to_vec(),
        }
    }

    /// A copy holding only the points at `indices`, in that order; `None` if an index is out of
    /// range.
    pub fn select_points(&self, indices: &[usize]) -> Option<Self> {
        let labels = indices.iter().map(|&i| self.labels.get(i).cloned()).collect::<Option<Vec<_>>>()?;
        let mut positions = Vec::with_capacity(self.frame_count * indices.len());
        for frame in 0..self.frame_count {
            let row = self.frame(frame);
            positions.extend(indices.iter().map(|&i| row.get(i).copied().unwrap_or(DVec3::NAN)));
        }
        Some(Self { labels, positions, ..*self })
    }

    /// Write a float C3D file (see [`C3dPoints::to_bytes`]).
    pub fn write(&self, path: &Path) -> Result<(), C3dError> {
        let bytes = self.to_bytes().map_err(|error| match error {
            C3dError::Unwritable { message } => C3dError::UnwritableFile { path: path.to_path_buf(), message },
            other => other,
        })?;
        std::fs::write(path, bytes).map_err(|cause| C3dError::Io { path: path.to_path_buf(), action: "cannot write", cause })
    }

    /// The bytes of a float C3D file (Intel byte order) holding these points in `units` (mm when
    /// `None`): the header and parameters of [`C3dShape::header_and_parameters`], then for each
    /// sample x, y, z and a residual: 0 for a present sample (no residual is known), (0, 0, 0)
    /// with residual -1 for a gap.
    pub fn to_bytes(&self) -> Result<Vec<u8>, C3dError> {
        let point_count = self.labels.len();
        if self.positions.len() != self.frame_count * point_count {
            return Err(unwritable(format!("{} positions for {} frames of {point_count} points", self.positions.len(), self.frame_count)));
        }
        let shape = self.shape();
        let mut bytes = shape.header_and_parameters()?;
        bytes.reserve(self.positions.len() * 16 + BLOCK);
        shape.push_samples(&mut bytes, self.positions.iter().copied());
        let padding = shape.padding(bytes.len())?;
        bytes.resize(bytes.len() + padding, 0);
        Ok(bytes)
    }

    /// What the file's header and parameters describe, without the samples.
    pub fn shape(&self) -> C3dShape<'_> {
        C3dShape {
            labels: &self.labels,
            first_frame: self.first_frame,
            frame_count: self.frame_count,
            frame_rate: self.frame_rate,
            units: self.units,
        }
    }
}

/// The shape of a C3D file to be written: everything but the samples. A command checks it with
/// [`C3dShape::check_writable`] before its work starts, so that a take the format cannot hold is
/// refused before, not after, minutes of tracking; [`C3dPoints::to_bytes`] writes through the
/// same code, so the check and the writer cannot disagree.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct C3dShape<'a> {
    /// Point labels, in order.
    pub labels: &'a [String],
    /// First frame (0-based).
    pub first_frame: usize,
    pub frame_count: usize,
    /// Frames per second.
    pub frame_rate: f64,
    /// The unit of the samples (mm when `None`).
    pub units: Option<C3dUnit>,
}

impl C3dShape<'_> {
    /// Append the data-section bytes of `positions` (mm; NaN for a gap) to `bytes`: x, y, z and a
    /// residual per sample, in this shape's unit. A file is [`Self::header_and_parameters`], the
    /// samples of every frame in order, then [`Self::padding`] zeros: [`C3dPoints::to_bytes`]
    /// writes it so in memory, a streamed run frame by frame.
    pub fn push_samples(&self, bytes: &mut Vec<u8>, positions: impl IntoIterator<Item = DVec3>) {
        let scale = self.units.unwrap_or(C3dUnit::Millimetres).mm_per_unit();
        for p in positions {
            let (xyz, residual) = if p.is_finite() { ((p / scale).as_vec3(), 0.0f32) } else { (glam::Vec3::ZERO, -1.0) };
            for v in [xyz.x, xyz.y, xyz.z, residual] {
                bytes.extend_from_slice(&v.to_le_bytes());
            }
        }
    }

    /// The zeros that end a file of `written` bytes (header, parameters and every sample): the
    /// data section ends in a whole block, except past the header's 16-bit frame numbers (ezc3d
    /// then reads frames up to the end of the file, padding included).
    pub fn padding(&self, written: usize) -> Result<usize, C3dError> {
        Ok(if FrameNumbering::of(self.first_frame, self.frame_count)?.long.is_none() {
            written.div_ceil(BLOCK) * BLOCK - written
        } else {
            0
        })
    }

    /// `Ok` when a C3D file of this shape can be written; else the limit it breaks
    /// ([`C3dError::Unwritable`]).
    pub fn check_writable(&self) -> Result<(), C3dError> {
        self.header_and_parameters().map(|_| ())
    }

    /// The header block and the parameter section (POINT:USED/LABELS/RATE/UNITS/FRAMES/
    /// SCALE(-1)/DATA_START, ANALOG:USED 0, MANUFACTURER; for a long take POINT:LONG_FRAMES and
    /// TRIAL:ACTUAL_START_FIELD/ACTUAL_END_FIELD, as the module doc says), padded to blocks: the
    /// data section follows.
    ///
    /// The limits of the format: at most [`MAX_POINTS`] points, labels of ASCII of at most 255
    /// characters, a parameter section of at most 255 blocks (about 500 labels of 255
    /// characters), a positive frame rate, a first frame number that fits the header's 16 bits,
    /// and at most [`MAX_LONG_FRAMES`] frames.
    pub fn header_and_parameters(&self) -> Result<Vec<u8>, C3dError> {
        let point_count = self.labels.len();
        if point_count > MAX_POINTS {
            return Err(unwritable(format!("{point_count} points, more than C3D's {MAX_POINTS}")));
        }
        let points_word = point_count as i16;
        let numbering = FrameNumbering::of(self.first_frame, self.frame_count)?;
        if !(self.frame_rate.is_finite() && self.frame_rate > 0.0) {
            return Err(unwritable(format!("frame rate {} is not positive", self.frame_rate)));
        }
        let units = self.units.unwrap_or(C3dUnit::Millimetres);
        if let Some(label) = self.labels.iter().find(|l| !l.is_ascii() || l.len() > 255) {
            return Err(unwritable(format!("label {label:?} is not ASCII of at most 255 characters")));
        }

        let mut parameters = parameter_section(self, points_word, &numbering, units.as_str())?;
        let data_start = 2 + parameters.len() / BLOCK;
        let data_start_word = i16::try_from(data_start).map_err(|_| unwritable("parameter section too large"))?;
        parameters.patch_i16("POINT", "DATA_START", data_start_word);

        let mut bytes = vec![0u8; BLOCK];
        bytes[0] = 2; // parameter section starts in block 2
        bytes[1] = 0x50; // C3D key
        put_u16(&mut bytes, 2, points_word as u16);
        put_u16(&mut bytes, 4, 0); // analog samples per frame
        put_u16(&mut bytes, 6, numbering.header_first);
        put_u16(&mut bytes, 8, numbering.header_last);
        put_u16(&mut bytes, 10, 0); // maximum interpolation gap: we interpolate nothing
        bytes[12..16].copy_from_slice(&POINT_SCALE.to_le_bytes());
        put_u16(&mut bytes, 16, data_start as u16);
        put_u16(&mut bytes, 18, 0); // analog samples per channel per frame
        bytes[20..24].copy_from_slice(&(self.frame_rate as f32).to_le_bytes());
        put_u16(&mut bytes, 298, 12345); // key: event labels are 4 characters
        bytes.extend_from_slice(&parameters.bytes);
        Ok(bytes)
    }
}

/// Most points a C3D file holds: POINT:USED is a signed 16-bit integer.
pub const MAX_POINTS: usize = i16::MAX as usize;

/// Most frames a C3D file of ours holds: POINT:LONG_FRAMES is a 32-bit float, exact for every
/// integer up to 2^24 (38 hours at 120 Hz).
pub const MAX_LONG_FRAMES: usize = 1 << 24;

/// How the frames of a take are numbered in the header and the parameters.
///
/// A take whose last frame number (1-based) fits the header's 16-bit word is written as before:
/// header words 4 and 5 give the first and last frame, POINT:FRAMES the count (a 16-bit integer up
/// to 32767, a float beyond). A longer one is written as Vicon and py-c3d write it, and as
/// c3d.org's "Maintaining C3D frame count compatibility" asks: the header's last frame saturates at
/// 65535, POINT:FRAMES holds min(count, 65535) as an unsigned 16-bit word (ezc3d writes the same
/// bits), POINT:LONG_FRAMES (a float) the count when the count reaches 65535, and
/// TRIAL:ACTUAL_START_FIELD / ACTUAL_END_FIELD the first and last frame numbers as 32-bit values
/// in two 16-bit words (low word first). py-c3d counts frames from the TRIAL fields, ezc3d from
/// the data once the header saturates, our reader from the largest count the file gives.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct FrameNumbering {
    header_first: u16,
    header_last: u16,
    /// `Some((first, last))`, 1-based, for a take past the header's 16 bits.
    long: Option<(u32, u32)>,
    frame_count: usize,
}

impl FrameNumbering {
    fn of(first_frame: usize, frame_count: usize) -> Result<Self, C3dError> {
        // Header frame numbers are 16-bit and 1-based.
        let Some(header_first) = first_frame.checked_add(1).and_then(|f| u16::try_from(f).ok()) else {
            return Err(unwritable(format!("first frame {first_frame} does not fit C3D's 16-bit header (at most 65534)")));
        };
        if frame_count > MAX_LONG_FRAMES {
            return Err(unwritable(format!("{frame_count} frames, more than the {MAX_LONG_FRAMES} C3D's POINT:LONG_FRAMES can count")));
        }
        let last = first_frame + frame_count;
        Ok(match u16::try_from(last) {
            Ok(header_last) => Self { header_first, header_last, long: None, frame_count },
            // Both fit: first < 65535 and last <= first + 2^24.
            Err(_) => Self { header_first, header_last: u16::MAX, long: Some((first_frame as u32 + 1, last as u32)), frame_count },
        })
    }
}

/// A C3D block, the unit of the header, parameter and data sections.
const BLOCK: usize = 512;
/// POINT:SCALE for float data: negative says "float"; its magnitude scales the residual byte.
const POINT_SCALE: f32 = -1.0;
/// Labels per POINT:LABELS parameter (a dimension is one byte); more go to LABELS2, LABELS3, ...
const LABELS_PER_PARAMETER: usize = 255;

fn put_u16(bytes: &mut [u8], at: usize, value: u16) {
    bytes[at..at + 2].copy_from_slice(&value.to_le_bytes());
}

/// Byte order and float format of a C3D file, from the processor byte of its parameter section.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Processor {
    Intel,
    Dec,
    Mips,
}

impl Processor {
    fn from_byte(byte: u8) -> Option<Self> {
        match byte {
            84 => Some(Self::Intel),
            85 => Some(Self::Dec),
            86 => Some(Self::Mips),
            _ => None,
        }
    }
}

/// A C3D file's bytes, read with bounds checks in the file's byte order.
#[derive(Clone, Copy)]
struct Bytes<'a> {
    bytes: &'a [u8],
    processor: Processor,
}

impl<'a> Bytes<'a> {
    fn slice(&self, at: usize, len: usize) -> Option<&'a [u8]> {
        self.bytes.get(at..at.checked_add(len)?)
    }
    fn u8(&self, at: usize) -> Option<u8> {
        self.bytes.get(at).copied()
    }
    fn u16(&self, at: usize) -> Option<u16> {
        let b: [u8; 2] = self.slice(at, 2)?.try_into().ok()?;
        Some(if self.processor == Processor::Mips { u16::from_be_bytes(b) } else { u16::from_le_bytes(b) })
    }
    fn i16(&self, at: usize) -> Option<i16> {
        self.u16(at).map(|v| v as i16)
    }
    fn f32(&self, at: usize) -> Option<f32> {
        let b: [u8; 4] = self.slice(at, 4)?.try_into().ok()?;
        Some(match self.processor {
            Processor::Intel => f32::from_le_bytes(b),
            Processor::Mips => f32::from_be_bytes(b),
            // VAX F-float: the two 16-bit halves swapped relative to IEEE little-endian, and a
            // mantissa of 0.1f instead of 1.f with an exponent bias one larger: a factor of 4.
            Processor::Dec => f32::from_le_bytes([b[2], b[3], b[0], b[1]]) / 4.0,
        })
    }
}

/// One parameter of the parameter section: its type (-1 char, 1 byte, 2 int16, 4 float),
/// dimensions and where its data lies in the file.
struct Parameter {
    group_id: u8,
    name: String,
    kind: i8,
    dimensions: Vec<usize>,
    data: Range<usize>,
}

/// The parsed parameter section.
struct Parameters<'a> {
    bytes: Bytes<'a>,
    /// (group id, upper-case name)
    groups: Vec<(u8, String)>,
    parameters: Vec<Parameter>,
}

impl<'a> Parameters<'a> {
    /// Parse the chain of groups and parameters in `bytes[start..end]`. Every entry's contents must
    /// lie before the next entry and inside the section, and every name must be printable ASCII;
    /// a chain that breaks these (it points into the middle of other data) is an error.
    fn parse(bytes: Bytes<'a>, start: usize, end: usize) -> Result<Self, C3dDefect> {
        let mut out = Self { bytes, groups: Vec::new(), parameters: Vec::new() };
        let broken = |at: usize, entry: EntryDefect| C3dDefect::ParameterEntry { at, entry };
        let mut at = start + 4; // after the section's own 4-byte header
        while at + 2 <= end {
            let (Some(name_len), Some(id)) = (bytes.u8(at), bytes.u8(at + 1)) else { break };
            let (name_len, id) = ((name_len as i8).unsigned_abs() as usize, id as i8);
            if name_len == 0 || id == 0 {
                break; // the end marker
            }
            let offset_at = at + 2 + name_len;
            let (Some(name), Some(offset)) = (bytes.slice(at + 2, name_len), bytes.u16(offset_at)) else {
                return Err(broken(at, EntryDefect::PastEndOfFile));
            };
            // Qualisys writes names with spaces; anything else unprintable means a broken chain.
            if !name.iter().all(|&b| b.is_ascii_graphic() || b == b' ') {
                return Err(broken(at, EntryDefect::NoValidName));
            }
            let name = String::from_utf8_lossy(name).to_ascii_uppercase();
            // The offset counts from the offset field; 0 marks the last entry. So does an offset
            // past the section (SGI sample files store the last one in the wrong byte order); the
            // entry's contents must still fit.
            let next = offset_at + offset as usize;
            let last = offset == 0 || next > end;
            let entry_end = if last { end } else { next };
            let body = offset_at + 2;
            if id < 0 {
                let description_end = bytes.u8(body).map(|len| body + 1 + len as usize);
                if description_end.is_none_or(|e| e > entry_end) {
                    return Err(broken(at, EntryDefect::GroupPastEntry { group: name }));
                }
                out.groups.push((id.unsigned_abs(), name));
            } else {
                // Name the parameter GROUP:NAME in errors when its group came first.
                let name_in_errors = match out.groups.iter().find(|(g, _)| *g == id as u8) {
                    Some((_, group)) => format!("{group}:{name}"),
                    None => name.clone(),
                };
                let (Some(kind), Some(dimension_count)) = (bytes.u8(body), bytes.u8(body + 1)) else {
                    return Err(broken(at, EntryDefect::ParameterPastEndOfFile { parameter: name_in_errors }));
                };
                let kind = kind as i8;
                let element_size = match kind {
                    -1 | 1 => 1,
                    2 => 2,
                    4 => 4,
                    _ => return Err(broken(at, EntryDefect::UnknownDataType { parameter: name_in_errors, kind })),
                };
                let dimensions: Vec<usize> = bytes
                    .slice(body + 2, dimension_count as usize)
                    .ok_or_else(|| broken(at, EntryDefect::ParameterPastEndOfFile { parameter: name_in_errors.clone() }))?
                    .iter()
                    .map(|&d| d as usize)
                    .collect();
                let data_start = body + 2 + dimensions.len();
                let data_len = dimensions.iter().try_fold(element_size, |n: usize, &d| n.checked_mul(d));
                let data = data_len.and_then(|n| Some(data_start..data_start.checked_add(n)?));
                let Some(data) = data.filter(|d| d.end <= entry_end) else {
                    let parameter = name_in_errors;
                    let entry =
                        if last { EntryDefect::DataPastSection { parameter } } else { EntryDefect::DataPastNextEntry { parameter } };
                    return Err(broken(at, entry));
                };
                out.parameters.push(Parameter { group_id: id as u8, name, kind, dimensions, data });
            }
            if last {
                break;
            }
            at = entry_end;
        }
        Ok(out)
    }

    fn find(&self, group: &str, name: &str) -> Option<&Parameter> {
        let id = self.groups.iter().find(|(_, g)| g == group)?.0;
        self.parameters.iter().find(|p| p.group_id == id && p.name == name)
    }

    /// First value of a count parameter: an int16 read as unsigned (counts above 32767 are stored
    /// that way), a byte, or a float.
    fn count(&self, group: &str, name: &str) -> Option<usize> {
        let p = self.find(group, name)?;
        match p.kind {
            1 if !p.data.is_empty() => self.bytes.u8(p.data.start).map(usize::from),
            2 if p.data.len() >= 2 => self.bytes.u16(p.data.start).map(usize::from),
            4 if p.data.len() >= 4 => self.bytes.f32(p.data.start).filter(|v| v.is_finite() && *v >= 0.0).map(|v| v.round() as usize),
            _ => None,
        }
    }

    /// First value of a float parameter (an int16 is accepted).
    fn float(&self, group: &str, name: &str) -> Option<f32> {
        let p = self.find(group, name)?;
        match p.kind {
            4 if p.data.len() >= 4 => self.bytes.f32(p.data.start),
            2 if p.data.len() >= 2 => self.bytes.i16(p.data.start).map(f32::from),
            _ => None,
        }
    }

    /// All int16 values of a parameter.
    fn integers(&self, group: &str, name: &str) -> Option<Vec<u16>> {
        let p = self.find(group, name).filter(|p| p.kind == 2)?;
        p.data.clone().step_by(2).map(|at| self.bytes.u16(at)).collect()
    }

    /// A character parameter as strings: the first dimension is the string length, the others
    /// count the strings. Trailing spaces and NULs are trimmed.
    fn strings(&self, group: &str, name: &str) -> Option<Vec<String>> {
        let p = self.find(group, name).filter(|p| p.kind == -1)?;
        let text = self.bytes.slice(p.data.start, p.data.len())?;
        let width = p.dimensions.first().copied().unwrap_or(text.len());
        if width == 0 {
            return Some(Vec::new());
        }
        let trim = |s: &[u8]| s.iter().map(|&b| b as char).collect::<String>().trim_end_matches([' ', '\0']).trim_start().to_string();
        Some(text.chunks(width).map(trim).collect())
    }
}

/// Parse a whole C3D file; `Err` is the defect.
fn parse(file: &[u8]) -> Result<(C3dPoints, GapCounts), C3dDefect> {
    let Some(header) = file.get(..BLOCK) else {
        return Err(C3dDefect::TooShort { length: file.len() });
    };
    let parameter_block = header[0] as usize;
    if parameter_block < 2 {
        return Err(C3dDefect::ParameterBlock { block: parameter_block });
    }
    let section = (parameter_block - 1) * BLOCK;
    let Some(processor_byte) = file.get(section + 3).copied() else {
        return Err(C3dDefect::ParametersPastEnd { block: parameter_block });
    };
    let processor = Processor::from_byte(processor_byte).ok_or(C3dDefect::UnknownProcessor { byte: processor_byte })?;
    let bytes = Bytes { bytes: file, processor };
    // The header block is present, so these reads cannot fail.
    let word = |at: usize| bytes.u16(at).unwrap_or(0) as usize;
    // Word 3 counts the analog samples of all channels stored after each frame's points.
    let (header_points, analog_samples_per_frame, first, last, data_block) = (word(2), word(4), word(6), word(8), word(16));
    let header_scale = bytes.f32(12).unwrap_or(0.0);
    let header_rate = bytes.f32(20).unwrap_or(0.0);
    if data_block < 2 || data_block == parameter_block {
        return Err(C3dDefect::DataBlock { block: data_block });
    }
    let data_start = (data_block - 1) * BLOCK;
    if file.len() < data_start {
        return Err(C3dDefect::EndsBeforeData { length: file.len(), block: data_block });
    }
    // Parameters end where the data begin (not where the section's own block count says: some
    // writers get that count wrong).
    let section_end = if data_block > parameter_block { data_start } else { file.len() };
    let parameters = Parameters::parse(bytes, section, section_end)?;

    let point_count = header_points;
    if let Some(used) = parameters.count("POINT", "USED") {
        if used != point_count {
            return Err(C3dDefect::PointCountMismatch { used, header: point_count });
        }
    }
    if last + 1 < first {
        return Err(C3dDefect::LastFrameBeforeFirst { first, last });
    }
    let mut frame_count = last + 1 - first;
    if last == u16::MAX as usize {
        // The 16-bit header saturates; longer files say their length elsewhere.
        let trial_field =
            |name| parameters.integers("TRIAL", name).filter(|v| v.len() == 2).map(|v| v[0] as usize + ((v[1] as usize) << 16));
        let trial = trial_field("ACTUAL_START_FIELD").zip(trial_field("ACTUAL_END_FIELD")).map(|(s, e)| (e + 1).saturating_sub(s));
        let long = parameters.count("POINT", "LONG_FRAMES");
        let frames = parameters.count("POINT", "FRAMES");
        frame_count = [Some(frame_count), trial, long, frames].into_iter().flatten().max().unwrap_or(frame_count);
    }
    let scale = parameters.float("POINT", "SCALE").unwrap_or(header_scale);
    if !scale.is_finite() {
        return Err(C3dDefect::ScaleNotANumber { scale });
    }
    let is_float = scale < 0.0;
    let word_size = if is_float { 4 } else { 2 };
    let frame_bytes = (4 * point_count + analog_samples_per_frame) * word_size;
    // A data section shorter than announced gives the whole frames it holds, as ezc3d and py-c3d
    // read it (ezc3d's Optotrak.c3d announces 1149 frames and holds 29).
    if let Some(frames_held) = file.len().saturating_sub(data_start).checked_div(frame_bytes) {
        frame_count = frame_count.min(frames_held);
    }

    // Optotrak writes one unit per point ([4, 54] characters); the first one stands for all.
    let units = match parameters.strings("POINT", "UNITS").and_then(|u| u.into_iter().next()).unwrap_or_default() {
        text if text.is_empty() => None,
        text => Some(C3dUnit::parse(&text).ok_or(C3dDefect::UnknownUnits { units: text })?),
    };
    let mm = units.map_or(1.0, C3dUnit::mm_per_unit);
    let mut gaps = GapCounts::default();
    let mut positions = Vec::with_capacity(frame_count * point_count);
    let scale = f64::from(scale.abs());
    // One loop over samples, so that a file with no points but a huge frame count costs nothing.
    for index in 0..frame_count * point_count {
        let (frame, point) = (index / point_count, index % point_count);
        let at = data_start + frame * frame_bytes + point * 4 * word_size;
        let sample = if is_float {
            let v = |i: usize| bytes.f32(at + 4 * i).map(f64::from);
            v(0).zip(v(1)).zip(v(2)).zip(v(3)).map(|(((x, y), z), w)| (DVec3::new(x, y, z), w))
        } else {
            let v = |i: usize| bytes.i16(at + 2 * i).map(f64::from);
            v(0).zip(v(1)).zip(v(2)).zip(v(3)).map(|(((x, y), z), w)| (DVec3::new(x, y, z) * scale, w))
        };
        let Some((raw, residual_word)) = sample else {
            return Err(C3dDefect::FramePastEnd { frame });
        };
        let zero = raw == DVec3::ZERO;
        let non_finite = !raw.is_finite() || !residual_word.is_finite();
        let invalid = residual_word < 0.0 || non_finite;
        gaps.invalid += invalid as usize;
        gaps.zero_with_residual += (zero && !invalid) as usize;
        gaps.zero_or_non_finite += (zero || non_finite) as usize;
        let gap = invalid || zero;
        positions.push(if gap { DVec3::NAN } else { raw * mm });
    }
    let points = C3dPoints {
        labels: labels(&parameters, point_count),
        frame_rate: f64::from(parameters.float("POINT", "RATE").unwrap_or(header_rate)),
        // The header word is 1-based; frames are numbered from 0 here, as ezc3d does.
        first_frame: first.saturating_sub(1),
        frame_count,
        units,
        positions,
    };
    Ok((points, gaps))
}

/// Point labels: POINT:LABELS then LABELS2, LABELS3, ... (files with more than 255 points), cut or
/// padded (`point<n>`, 1-based) to the number of points, subject prefixes (`Name:`) removed.
fn labels(parameters: &Parameters, point_count: usize) -> Vec<String> {
    let mut labels = parameters.strings("POINT", "LABELS").unwrap_or_default();
    for n in 2.. {
        if labels.len() >= point_count {
            break;
        }
        let Some(more) = parameters.strings("POINT", &format!("LABELS{n}")) else { break };
        labels.extend(more);
    }
    labels.truncate(point_count);
    let named = labels.len();
    labels.extend((named..point_count).map(|i| format!("point{}", i + 1)));
    labels
        .into_iter()
        .map(|l| match l.split_once(':') {
            Some((_, name)) => name.to_string(),
            None => l,
        })
        .collect()
}

/// A parameter section being built: groups and parameters, each entry's "offset to next" filled in
/// as it is written, the last one 0 (the end).
struct ParameterSection {
    bytes: Vec<u8>,
    /// Position of the last entry's offset field.
    last_offset: Option<usize>,
    /// (group id, name, position of the data) of integer parameters to patch later.
    patches: Vec<(i8, String, usize)>,
    groups: Vec<(String, i8)>,
}

impl ParameterSection {
    fn new() -> Self {
        // Reserved, key 0x50, block count (set in `finish`), processor 84 = Intel.
        Self { bytes: vec![1, 0x50, 0, 0x54], last_offset: None, patches: Vec::new(), groups: Vec::new() }
    }

    fn entry_start(&mut self, name: &str, id: i8) {
        if let Some(at) = self.last_offset {
            let offset = (self.bytes.len() - at) as u16;
            self.bytes[at..at + 2].copy_from_slice(&offset.to_le_bytes());
        }
        self.bytes.push(name.len() as u8);
        self.bytes.push(id as u8);
        self.bytes.extend_from_slice(name.as_bytes());
        self.last_offset = Some(self.bytes.len());
        self.bytes.extend_from_slice(&[0, 0]);
    }

    fn group(&mut self, name: &str, description: &str) -> i8 {
        let id = self.groups.len() as i8 + 1;
        self.groups.push((name.to_string(), id));
        self.entry_start(name, -id);
        self.bytes.push(description.len() as u8);
        self.bytes.extend_from_slice(description.as_bytes());
        id
    }

    /// `kind`: -1 char, 2 integer, 4 float; `data` already encoded.
    fn parameter(&mut self, group: i8, name: &str, kind: i8, dimensions: &[u8], data: &[u8], description: &str) {
        self.entry_start(name, group);
        self.bytes.push(kind as u8);
        self.bytes.push(dimensions.len() as u8);
        self.bytes.extend_from_slice(dimensions);
        if kind == 2 {
            self.patches.push((group, name.to_string(), self.bytes.len()));
        }
        self.bytes.extend_from_slice(data);
        self.bytes.push(description.len() as u8);
        self.bytes.extend_from_slice(description.as_bytes());
    }

    fn integer(&mut self, group: i8, name: &str, value: i16, description: &str) {
        self.parameter(group, name, 2, &[], &value.to_le_bytes(), description);
    }

    /// A 32-bit value as two 16-bit integers, the low word first (TRIAL's frame fields).
    fn words(&mut self, group: i8, name: &str, value: u32, description: &str) {
        let mut data = (value as u16).to_le_bytes().to_vec();
        data.extend_from_slice(&((value >> 16) as u16).to_le_bytes());
        self.parameter(group, name, 2, &[2], &data, description);
    }

    fn float(&mut self, group: i8, name: &str, value: f32, description: &str) {
        self.parameter(group, name, 4, &[], &value.to_le_bytes(), description);
    }

    fn text(&mut self, group: i8, name: &str, value: &str, description: &str) {
        self.parameter(group, name, -1, &[value.len() as u8], value.as_bytes(), description);
    }

    /// A 2-D character parameter: `strings` padded with spaces to the longest.
    fn strings(&mut self, group: i8, name: &str, strings: &[String], description: &str) {
        let width = strings.iter().map(String::len).max().unwrap_or(0).max(1);
        let mut data = Vec::with_capacity(width * strings.len());
        for s in strings {
            data.extend_from_slice(s.as_bytes());
            data.resize(data.len() + width - s.len(), b' ');
        }
        self.parameter(group, name, -1, &[width as u8, strings.len() as u8], &data, description);
    }

    /// Overwrite the value of integer parameter `group_name:name`.
    fn patch_i16(&mut self, group_name: &str, name: &str, value: i16) {
        let Some(&(_, id)) = self.groups.iter().find(|(g, _)| g == group_name) else { return };
        if let Some(&(_, _, at)) = self.patches.iter().find(|(g, n, _)| *g == id && n == name) {
            self.bytes[at..at + 2].copy_from_slice(&value.to_le_bytes());
        }
    }

    /// Pad to whole blocks and record the block count.
    fn finish(mut self) -> Result<Self, C3dError> {
        self.bytes.resize(self.bytes.len().div_ceil(BLOCK) * BLOCK, 0);
        self.bytes[2] = u8::try_from(self.bytes.len() / BLOCK).map_err(|_| unwritable("more than 255 parameter blocks"))?;
        Ok(self)
    }

    fn len(&self) -> usize {
        self.bytes.len()
    }
}

fn parameter_section(shape: &C3dShape, points_word: i16, numbering: &FrameNumbering, units: &str) -> Result<ParameterSection, C3dError> {
    let mut s = ParameterSection::new();
    let point = s.group("POINT", "3-D point parameters");
    s.integer(point, "USED", points_word, "number of points per frame");
    let frame_count = numbering.frame_count;
    if numbering.long.is_some() {
        // Saturated at 65535 as an unsigned word, as py-c3d and ezc3d write it.
        let frames = frame_count.min(u16::MAX as usize) as u16;
        s.integer(point, "FRAMES", frames as i16, "number of frames (65535: see LONG_FRAMES)");
        if frame_count >= u16::MAX as usize {
            s.float(point, "LONG_FRAMES", frame_count as f32, "number of frames");
        }
    } else {
        // FRAMES is an integer up to 32767 frames, a float beyond (as the C3D manual allows).
        match i16::try_from(frame_count) {
            Ok(frames) => s.integer(point, "FRAMES", frames, "number of frames"),
            Err(_) => s.float(point, "FRAMES", frame_count as f32, "number of frames"),
        }
    }
    s.float(point, "SCALE", POINT_SCALE, "negative: float data");
    s.float(point, "RATE", shape.frame_rate as f32, "frames per second");
    s.integer(point, "DATA_START", 0, "first block of the data section"); // patched by the caller
    s.text(point, "UNITS", units, "length unit");
    for (i, chunk) in shape.labels.chunks(LABELS_PER_PARAMETER).enumerate() {
        let name = if i == 0 { "LABELS".to_string() } else { format!("LABELS{}", i + 1) };
        s.strings(point, &name, chunk, "point labels");
    }
    if shape.labels.is_empty() {
        s.strings(point, "LABELS", &[], "point labels");
    }
    let analog = s.group("ANALOG", "analog channels");
    s.integer(analog, "USED", 0, "number of analog channels");
    s.float(analog, "RATE", 0.0, "analog samples per second");
    if let Some((first, last)) = numbering.long {
        let trial = s.group("TRIAL", "the frames of the take");
        s.words(trial, "ACTUAL_START_FIELD", first, "first frame (low, high word)");
        s.words(trial, "ACTUAL_END_FIELD", last, "last frame (low, high word)");
    }
    let manufacturer = s.group("MANUFACTURER", "software that wrote this file");
    s.text(manufacturer, "COMPANY", "skelcap", "");
    s.text(manufacturer, "SOFTWARE", "skelcap", "");
    s.text(manufacturer, "VERSION_LABEL", env!("CARGO_PKG_VERSION"), "");
    s.finish()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::trajectories::{Ident, MarkerSample, Source};

    fn sample(x: f64, y: f64, z: f64) -> Option<MarkerSample> {
        Some(MarkerSample { position: DVec3::new(x, y, z), source: Source::Trinocular, ident: Ident::Tracked, views: 3 })
    }

    #[test]
    fn written_file_reads_back_with_gaps_and_units() {
        let mut t = Trajectories::new(vec!["LFHD".into(), "RFHD".into(), "C7".into()], 7, 4, 120.0);
        t.set(0, 0, sample(1.5, -2.25, 1000.0));
        t.set(0, 2, sample(-300.125, 40.0, 1500.5));
        t.set(3, 1, sample(10.0, 20.0, 30.0));
        let dir = tempfile::tempdir().unwrap();
        for units in [Units::Millimetres, Units::Metres] {
            let path = dir.path().join(format!("markers-{}.c3d", units.as_str()));
            C3dPoints::from_trajectories(&t, units).write(&path).unwrap();
            let (back, gaps) = C3dPoints::read_with_gap_counts(&path).unwrap();
            assert_eq!(back.labels, t.marker_names);
            assert_eq!((back.first_frame, back.frame_count, back.frame_rate), (7, 4, 120.0));
            assert_eq!(back.units, Some(C3dUnit::from(units)));
            // 12 slots, 3 present: 9 gaps, each written as (0, 0, 0) with residual -1.
            assert_eq!(gaps, GapCounts { invalid: 9, zero_with_residual: 0, zero_or_non_finite: 9 });
            let p = back.position(0, 2).unwrap();
            // One f32 step at 1.5 m is 1.2e-4 mm (1.2e-7 m in a metre file).
            assert!((p - DVec3::new(-300.125, 40.0, 1500.5)).length() < 1e-3, "{p}");
            assert!((back.position(3, 1).unwrap() - DVec3::new(10.0, 20.0, 30.0)).length() < 1e-3);
            assert_eq!(back.position(1, 0), None);
        }
    }

    #[test]
    fn slicing_and_selecting_renumber() {
        let mut t = Trajectories::new(vec!["A".into(), "B".into()], 10, 5, 50.0);
        for f in 0..5 {
            t.set(f, 0, sample(f as f64, 0.0, 1.0));
            t.set(f, 1, sample(0.0, f as f64, 2.0));
        }
        let c = C3dPoints::from_trajectories(&t, Units::Millimetres);
        let s = c.slice_frames(1..3);
        assert_eq!((s.first_frame, s.frame_count), (11, 2));
        assert_eq!(s.position(0, 0), Some(DVec3::new(1.0, 0.0, 1.0)));
        assert_eq!(c.slice_frames(4..99).frame_count, 1);
        let b = c.select_points(&[1]).unwrap();
        assert_eq!(b.labels, vec!["B".to_string()]);
        assert_eq!(b.position(4, 0), Some(DVec3::new(0.0, 4.0, 2.0)));
        assert!(c.select_points(&[2]).is_none());
    }

    #[test]
    fn unwritable_points_give_errors() {
        let mut c = C3dPoints::from_trajectories(&Trajectories::new(vec!["A".into()], 0, 1, 100.0), Units::Millimetres);
        c.first_frame = 70_000;
        assert!(matches!(c.to_bytes(), Err(C3dError::Unwritable { .. })));
        c.first_frame = 0;
        c.frame_rate = 0.0;
        let dir = tempfile::tempdir().unwrap();
        let err = c.write(&dir.path().join("x.c3d")).unwrap_err().to_string();
        assert!(err.contains("x.c3d") && err.contains("frame rate"), "{err}");
    }

    /// Every limit of the format is found from the shape alone, before any sample exists.
    #[test]
    fn the_shape_alone_finds_every_limit() {
        let names = |n: usize, len: usize| (0..n).map(|i| format!("{i:0len$}")).collect::<Vec<_>>();
        let ok = names(40, 4);
        let shape = C3dShape { labels: &ok, first_frame: 0, frame_count: 100_000, frame_rate: 120.0, units: None };
        assert!(shape.check_writable().is_ok());
        let too_many = names(MAX_POINTS + 1, 5);
        let long_labels = names(600, 255);
        let accented = vec!["Épaule".to_string()];
        let cases: [(C3dShape, &str); 7] = [
            (C3dShape { labels: &too_many, ..shape }, "32768 points, more than C3D's 32767"),
            (C3dShape { labels: &long_labels, ..shape }, "more than 255 parameter blocks"),
            (C3dShape { labels: &accented, ..shape }, "label \"Épaule\" is not ASCII of at most 255 characters"),
            (C3dShape { frame_count: MAX_LONG_FRAMES + 1, ..shape }, "16777217 frames, more than the 16777216"),
            (C3dShape { first_frame: 65_535, frame_count: 1, ..shape }, "first frame 65535 does not fit C3D's 16-bit header"),
            (C3dShape { frame_rate: 0.0, ..shape }, "frame rate 0 is not positive"),
            (C3dShape { frame_rate: f64::NAN, ..shape }, "frame rate NaN is not positive"),
        ];
        for (shape, expected) in cases {
            let e = shape.check_writable().unwrap_err().to_string();
            assert!(e.starts_with("cannot write C3D: ") && e.contains(expected), "{e}");
        }
        // The largest first frame the header numbers, with a long take after it.
        assert!(C3dShape { first_frame: 65_534, ..shape }.check_writable().is_ok());
    }

    /// Past 65,535 frames: the header saturates, POINT:LONG_FRAMES and the TRIAL fields count.
    #[test]
    fn a_long_take_is_numbered_by_long_frames_and_trial_fields() {
        let mut t = Trajectories::new(vec!["A".into()], 2, 70_000, 100.0);
        t.set(69_999, 0, sample(1.0, 2.0, 3.0));
        let bytes = C3dPoints::from_trajectories(&t, Units::Millimetres).to_bytes().unwrap();
        assert_eq!(u16::from_le_bytes([bytes[6], bytes[7]]), 3);
        assert_eq!(u16::from_le_bytes([bytes[8], bytes[9]]), u16::MAX);
        // A parameter's entry starts with its name's length, its group's id and its name.
        let bytes_after = |group: u8, name: &[u8], skip: usize, len: usize| {
            let entry = [&[name.len() as u8, group][..], name].concat();
            let at = bytes.windows(entry.len()).position(|w| w == entry).unwrap() + entry.len() + skip;
            bytes[at..at + len].to_vec()
        };
        // Offset (2), type, dimension count [, dimensions], data.
        assert_eq!(bytes_after(1, b"LONG_FRAMES", 4, 4), 70_000f32.to_le_bytes());
        assert_eq!(bytes_after(1, b"FRAMES", 4, 2), [0xff, 0xff], "POINT:FRAMES saturated");
        assert_eq!(bytes_after(3, b"ACTUAL_START_FIELD", 5, 4), [3, 0, 0, 0]);
        assert_eq!(bytes_after(3, b"ACTUAL_END_FIELD", 5, 4), [0x72, 0x11, 1, 0], "70002 = 0x11172");
        let (back, _) = C3dPoints::from_bytes(&bytes, Path::new("long.c3d")).unwrap();
        assert_eq!((back.first_frame, back.frame_count), (2, 70_000));
        assert_eq!(back.position(69_999, 0), Some(DVec3::new(1.0, 2.0, 3.0)));
        // The data section is not padded: ezc3d would read the padding as frames.
        assert_eq!((bytes.len() - 16 * 70_000) % BLOCK, 0);
    }

    #[test]
    fn garbage_and_truncated_files_are_errors() {
        let dir = tempfile::tempdir().unwrap();
        let garbage = dir.path().join("garbage.c3d");
        std::fs::write(&garbage, vec![2u8; 3000]).unwrap(); // parameter block 2, processor byte 2
        let err = C3dPoints::read(&garbage).unwrap_err().to_string();
        assert!(err.starts_with(&garbage.display().to_string()) && !err.contains('\n'), "{err}");
        assert!(err.contains("not a C3D file"), "{err}");

        let mut t = Trajectories::new(vec!["A".into(), "B".into()], 0, 3, 100.0);
        t.set(0, 0, sample(1.0, 2.0, 3.0));
        let bytes = C3dPoints::from_trajectories(&t, Units::Millimetres).to_bytes().unwrap();
        // Header, then one parameter block, then data from byte 1024.
        assert_eq!(bytes.len(), 1536);
        for len in [0, 100, 515, 600] {
            assert!(C3dPoints::from_bytes(&bytes[..len], Path::new("cut.c3d")).is_err(), "cut at {len}");
        }
        // Cut inside the data: the whole frames left (a frame is 2 x 16 bytes), as ezc3d reads it.
        let (cut, _) = C3dPoints::from_bytes(&bytes[..1024 + 70], Path::new("cut.c3d")).unwrap();
        assert_eq!(cut.frame_count, 2);

        // A parameter whose offset to the next entry is shorter than its data: the chain is broken.
        let mut broken = bytes.clone();
        let at = 512 + 4 + 2 + "POINT".len(); // POINT group's offset field
        broken[at] = 1;
        let err = C3dPoints::from_bytes(&broken, Path::new("broken.c3d")).unwrap_err().to_string();
        assert!(err.starts_with("broken.c3d: malformed parameter section"), "{err}");
    }

    /// POINT:UNITS is read in any letter case; a unit we do not know is an error naming the file
    /// and the parameter, and a file without one is in mm.
    #[test]
    fn units_are_read_by_name_and_an_unknown_one_is_refused() {
        let mut t = Trajectories::new(vec!["A".into()], 0, 1, 100.0);
        t.set(0, 0, sample(1.0, 2.0, 3.0));
        let bytes = C3dPoints::from_trajectories(&t, Units::Metres).to_bytes().unwrap();
        let name = bytes.windows(5).position(|w| w == b"UNITS").unwrap();
        // Name, offset to the next entry, type, one dimension of 1: the unit's one character.
        let unit = name + 5 + 2 + 3;
        assert_eq!(&bytes[unit - 1..=unit], [1, b'm']);
        let with_unit = |byte: u8| {
            let mut b = bytes.clone();
            b[unit] = byte;
            C3dPoints::from_bytes(&b, Path::new("d/u.c3d")).map(|(p, _)| p)
        };
        let upper = with_unit(b'M').unwrap();
        assert_eq!(upper.units, Some(C3dUnit::Metres));
        assert!(upper.positions[0].distance(DVec3::new(1.0, 2.0, 3.0)) < 1e-6, "{}", upper.positions[0]);
        let unknown = with_unit(b'x').unwrap_err();
        assert_eq!(unknown.to_string(), "d/u.c3d: POINT:UNITS \"x\" is not mm, cm or m");
        assert!(matches!(unknown, C3dError::Invalid { defect: C3dDefect::UnknownUnits { units }, .. } if units == "x"));
        let blank = with_unit(b' ').unwrap();
        assert_eq!(blank.units, None);
        assert_eq!(blank.positions[0], DVec3::new(0.001, 0.002, 0.003).as_vec3().as_dvec3());
    }

    /// Random damage to a valid file must give `Ok` or `Err`, never a panic or a huge allocation.
    #[test]
    fn damaged_files_never_panic() {
        use rand::{Rng, SeedableRng};
        let mut t = Trajectories::new((0..5).map(|i| format!("M{i}")).collect(), 3, 20, 100.0);
        for f in 0..20 {
            for m in 0..5 {
                if (f + m) % 4 != 0 {
                    t.set(f, m, sample(f as f64, m as f64, 1000.0));
                }
            }
        }
        let bytes = C3dPoints::from_trajectories(&t, Units::Metres).to_bytes().unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let mut read = 0;
        for _ in 0..3000 {
            let mut damaged = bytes.clone();
            for _ in 0..rng.random_range(1..6) {
                // Mostly the header and parameter section, where damage changes the structure.
                let at = rng.random_range(0..1100.min(damaged.len()));
                damaged[at] = rng.random();
            }
            let len = if rng.random_bool(0.2) { rng.random_range(0..damaged.len()) } else { damaged.len() };
            read += C3dPoints::from_bytes(&damaged[..len], Path::new("damaged.c3d")).is_ok() as usize;
        }
        // Many damages hit unused bytes; the file must still read then.
        assert!(read > 300, "only {read} of 3000 damaged files read");
    }
}

//! `centroids.csv`: the unlabeled 2-D blob centroids every camera reports in every frame (§3, the
//! paper's Figure 2(b)), including ghosts, merged blobs and noise.
//!
//! In: `frame,camera,x,y` rows in any order (extra columns ignored). Out: one columnar store,
//! [`Centroids`], with the points of (frame, camera) contiguous: `x[start..end]`, `y[start..end]`
//! where `start..end = cell(frame, camera)`. Rows are bucketed with a counting sort, so reading is
//! one pass to parse plus one pass to place, with no per-point allocation.

use std::path::Path;

use glam::DVec2;

use crate::io::error::TakeError;

/// Every camera's centroids for every frame, columnar.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Centroids {
    camera_count: usize,
    /// `cell_start[frame * camera_count + camera]`; one extra entry at the end.
    cell_start: Vec<u32>,
    x: Vec<f64>,
    y: Vec<f64>,
}

impl Centroids {
    /// Build from rows (frame, camera, x, y) in any order.
    pub fn from_rows(camera_count: usize, frames: &[u32], cameras: &[u16], xs: &[f64], ys: &[f64]) -> Self {
        let frame_count = frames.iter().map(|&f| f as usize + 1).max().unwrap_or(0);
        let cells = frame_count * camera_count;
        let mut cell_start = vec![0u32; cells + 1];
        for (&f, &c) in frames.iter().zip(cameras) {
            cell_start[f as usize * camera_count + c as usize + 1] += 1;
        }
        for i in 0..cells {
            cell_start[i + 1] += cell_start[i];
        }
        let mut cursor = cell_start.clone();
        let mut x = vec![0.0; xs.len()];
        let mut y = vec![0.0; ys.len()];
        for i in 0..frames.len() {
            let cell = frames[i] as usize * camera_count + cameras[i] as usize;
            let at = cursor[cell] as usize;
            cursor[cell] += 1;
            x[at] = xs[i];
            y[at] = ys[i];
        }
        Self { camera_count, cell_start, x, y }
    }

    /// An empty store for `camera_count` cameras with room for `points` centroids, to be filled
    /// cell by cell (frame by frame, camera by camera) with [`Self::push_cell`].
    pub fn with_capacity(camera_count: usize, points: usize) -> Self {
        Self { camera_count, cell_start: vec![0], x: Vec::with_capacity(points), y: Vec::with_capacity(points) }
    }

    /// Append the points of the next (frame, camera) cell; cells must be pushed in frame-major order.
    pub fn push_cell(&mut self, points: impl IntoIterator<Item = DVec2>) {
        for p in points {
            self.x.push(p.x);
            self.y.push(p.y);
        }
        self.cell_start.push(self.x.len() as u32);
    }

    pub fn camera_count(&self) -> usize {
        self.camera_count
    }

    pub fn frame_count(&self) -> usize {
        // `saturating_sub`: the default store (no cameras) has no end entry either.
        self.cell_start.len().saturating_sub(1).checked_div(self.camera_count).unwrap_or(0)
    }

    /// Total number of centroids.
    pub fn len(&self) -> usize {
        self.x.len()
    }

    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }

    /// Index range of (frame, camera) into [`Self::xs`] / [`Self::ys`]; empty past the last frame.
    #[inline]
    pub fn cell(&self, frame: usize, camera: usize) -> std::ops::Range<usize> {
        let i = frame * self.camera_count + camera;
        if i + 1 >= self.cell_start.len() {
            return 0..0;
        }
        self.cell_start[i] as usize..self.cell_start[i + 1] as usize
    }

    /// All x coordinates (pixels, distorted, as the sensor reports them).
    pub fn xs(&self) -> &[f64] {
        &self.x
    }
    pub fn ys(&self) -> &[f64] {
        &self.y
    }

    /// Centroid `i` as a point.
    #[inline]
    pub fn point(&self, i: usize) -> DVec2 {
        DVec2::new(self.x[i], self.y[i])
    }

    /// The points of (frame, camera).
    pub fn points(&self, frame: usize, camera: usize) -> impl Iterator<Item = DVec2> + '_ {
        self.cell(frame, camera).map(|i| self.point(i))
    }

    /// Frames `range` only, renumbered from 0.
    pub fn slice_frames(&self, range: std::ops::Range<usize>) -> Self {
        let first = range.start * self.camera_count;
        let last = (range.end * self.camera_count).min(self.cell_start.len() - 1);
        let base = self.cell_start[first];
        let cell_start: Vec<u32> = self.cell_start[first..=last].iter().map(|s| s - base).collect();
        let (a, b) = (self.cell_start[first] as usize, self.cell_start[last] as usize);
        Self { camera_count: self.camera_count, cell_start, x: self.x[a..b].to_vec(), y: self.y[a..b].to_vec() }
    }

    /// A store with the same cells whose points are `map(camera, point)` (e.g. undistorted).
    pub fn map_points(&self, mut map: impl FnMut(usize, DVec2) -> DVec2) -> Self {
        let mut out = self.clone();
        for frame in 0..self.frame_count() {
            for camera in 0..self.camera_count {
                for i in self.cell(frame, camera) {
                    let p = map(camera, self.point(i));
                    out.x[i] = p.x;
                    out.y[i] = p.y;
                }
            }
        }
        out
    }

    /// A store with the same frame and camera numbering that holds only the cells of `frames`,
    /// their points mapped by `map(camera, point)`; every other cell is empty. (Tracking a range of
    /// a long take then undistorts and copies only that range.)
    pub fn map_frames(&self, frames: std::ops::Range<usize>, mut map: impl FnMut(usize, DVec2) -> DVec2) -> Self {
        if self.cell_start.is_empty() {
            return self.clone();
        }
        let cells = self.cell_start.len() - 1;
        let first = (frames.start * self.camera_count).min(cells);
        let last = (frames.end * self.camera_count).clamp(first, cells);
        let (a, b) = (self.cell_start[first], self.cell_start[last]);
        let cell_start = self.cell_start.iter().map(|&s| s.clamp(a, b) - a).collect();
        let (mut x, mut y) = (Vec::with_capacity((b - a) as usize), Vec::with_capacity((b - a) as usize));
        for cell in first..last {
            let camera = cell % self.camera_count;
            for i in self.cell_start[cell] as usize..self.cell_start[cell + 1] as usize {
                let p = map(camera, self.point(i));
                x.push(p.x);
                y.push(p.y);
            }
        }
        Self { camera_count: self.camera_count, cell_start, x, y }
    }

    /// Index range of all cameras' points in `frame` (cells are frame-major, so it is contiguous).
    #[inline]
    pub fn frame_range(&self, frame: usize) -> std::ops::Range<usize> {
        let first = frame * self.camera_count;
        if first + self.camera_count >= self.cell_start.len() {
            return 0..0;
        }
        self.cell_start[first] as usize..self.cell_start[first + self.camera_count] as usize
    }

    /// Read `centroids.csv`; `camera_count` bounds the camera column.
    pub fn read_csv(path: &Path, camera_count: usize) -> Result<Self, TakeError> {
        let bytes = std::fs::read(path).map_err(|e| TakeError::io(path, e))?;
        Self::parse_csv(path, &bytes, camera_count)
    }

    /// Parse the bytes of a `centroids.csv`.
    pub fn parse_csv(path: &Path, bytes: &[u8], camera_count: usize) -> Result<Self, TakeError> {
        let text = std::str::from_utf8(bytes).map_err(|e| {
            let line = bytes[..e.valid_up_to()].iter().filter(|&&b| b == b'\n').count() + 1;
            TakeError::syntax(path, Some(line), "not UTF-8 text")
        })?;
        let mut lines = text.split('\n').enumerate();
        let header = loop {
            match lines.next() {
                Some((_, l)) if l.trim().is_empty() => continue,
                Some((_, l)) => break l.trim_end_matches('\r'),
                None => return Err(TakeError::syntax(path, None, "empty file (expected a header frame,camera,x,y)")),
            }
        };
        let columns = Columns::of_header(path, header)?;
        let estimate = bytes.len() / 24;
        let (mut frames, mut cameras) = (Vec::with_capacity(estimate), Vec::with_capacity(estimate));
        let (mut xs, mut ys) = (Vec::with_capacity(estimate), Vec::with_capacity(estimate));
        for (index, line) in lines {
            let Some(row) = columns.row(path, index + 1, line.as_bytes(), camera_count)? else { continue };
            frames.push(row.frame);
            cameras.push(row.camera);
            xs.push(row.x);
            ys.push(row.y);
        }
        Ok(Self::from_rows(camera_count, &frames, &cameras, &xs, &ys))
    }

    /// Write as `centroids.csv` text.
    pub fn to_csv(&self) -> String {
        use std::fmt::Write;
        let mut s = String::with_capacity(self.len() * 24 + 32);
        s.push_str("frame,camera,x,y\n");
        for frame in 0..self.frame_count() {
            for camera in 0..self.camera_count {
                for i in self.cell(frame, camera) {
                    let _ = writeln!(s, "{frame},{camera},{:.4},{:.4}", self.x[i], self.y[i]);
                }
            }
        }
        s
    }
}

/// One row of `centroids.csv`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Row {
    pub(crate) frame: u32,
    pub(crate) camera: u16,
    pub(crate) x: f64,
    pub(crate) y: f64,
}

/// Where the four needed columns of `centroids.csv` are, from its header: what both the whole-file
/// reader and the frame-by-frame one ([`crate::io::centroid_stream`]) parse rows with, so that
/// they accept and refuse the same rows with the same messages.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Columns {
    frame: usize,
    camera: usize,
    x: usize,
    y: usize,
    /// Fields in the header.
    width: usize,
    /// One past the last needed column.
    needed: usize,
}

/// Most fields a row is split into (the needed columns must lie within them).
const MAX_FIELDS: usize = 16;

impl Columns {
    /// The columns of the header line `header` (without its line end).
    pub(crate) fn of_header(path: &Path, header: &str) -> Result<Self, TakeError> {
        let names: Vec<&str> = header.split(',').map(str::trim).collect();
        let column = |name: &str| {
            names
                .iter()
                .position(|n| *n == name)
                .ok_or_else(|| TakeError::field(path, Some(1), name, format!("column missing from header `{header}`")))
        };
        let (frame, camera, x, y) = (column("frame")?, column("camera")?, column("x")?, column("y")?);
        let needed = frame.max(camera).max(x).max(y) + 1;
        if needed > MAX_FIELDS {
            return Err(TakeError::syntax(path, Some(1), format!("the needed columns lie beyond column {MAX_FIELDS}")));
        }
        Ok(Self { frame, camera, x, y, width: names.len(), needed })
    }

    /// Parse line `line_no` (1-based) `line` (its `\n` removed; a `\r` is stripped here): `None`
    /// for an empty line. A byte-level scan: the row is split at commas once, and only the four
    /// needed columns are parsed.
    #[inline]
    pub(crate) fn row(&self, path: &Path, line_no: usize, line: &[u8], camera_count: usize) -> Result<Option<Row>, TakeError> {
        let line = line.strip_suffix(b"\r").unwrap_or(line);
        if line.is_empty() {
            return Ok(None);
        }
        let needed = self.needed;
        let mut fields: [&[u8]; MAX_FIELDS] = [&[]; MAX_FIELDS];
        let mut count = 0;
        let mut field_start = 0;
        for (i, &b) in line.iter().enumerate() {
            if b == b',' {
                if count < needed {
                    fields[count] = &line[field_start..i];
                }
                count += 1;
                field_start = i + 1;
            }
        }
        if count < needed {
            fields[count] = &line[field_start..];
        }
        count += 1;
        let line_no = Some(line_no);
        if count < needed {
            return Err(TakeError::syntax(path, line_no, format!("expected {} fields, found {count}", self.width)));
        }
        let shown = |f: &[u8]| String::from_utf8_lossy(f).into_owned();
        let (fc, cc, xc, yc) = (self.frame, self.camera, self.x, self.y);
        let frame = parse_index(fields[fc]).filter(|&v| v <= u32::MAX as u64).ok_or_else(|| {
            TakeError::field(path, line_no, "frame", format!("`{}` is not a frame number (0, 1, 2, ...)", shown(fields[fc])))
        })? as u32;
        let camera = parse_index(fields[cc])
            .filter(|&v| v <= u16::MAX as u64)
            .ok_or_else(|| TakeError::field(path, line_no, "camera", format!("`{}` is not a camera index", shown(fields[cc]))))?
            as u16;
        if camera as usize >= camera_count {
            return Err(TakeError::field(
                path,
                line_no,
                "camera",
                format!("camera {camera} is not in the calibration ({camera_count} cameras: 0..{})", camera_count.saturating_sub(1)),
            ));
        }
        let x = parse_coordinate(fields[xc])
            .ok_or_else(|| TakeError::field(path, line_no, "x", format!("`{}` is not a finite pixel coordinate", shown(fields[xc]))))?;
        let y = parse_coordinate(fields[yc])
            .ok_or_else(|| TakeError::field(path, line_no, "y", format!("`{}` is not a finite pixel coordinate", shown(fields[yc]))))?;
        Ok(Some(Row { frame, camera, x, y }))
    }
}

/// A non-negative decimal integer (surrounding spaces allowed).
fn parse_index(field: &[u8]) -> Option<u64> {
    let field = field.trim_ascii();
    if field.is_empty() || field.len() > 19 {
        return None;
    }
    let mut v: u64 = 0;
    for &b in field {
        if !b.is_ascii_digit() {
            return None;
        }
        v = v * 10 + (b - b'0') as u64;
    }
    Some(v)
}

/// A finite decimal number. Plain `[-]digits[.digits]` whose digits form an integer below 2^53
/// takes the exact fast path (integer mantissa and power of ten both exactly representable, so
/// one division rounds correctly: Clinger 1990); anything else goes to the standard parser.
fn parse_coordinate(field: &[u8]) -> Option<f64> {
    let field = field.trim_ascii();
    let (negative, digits) = match field.first() {
        Some(b'-') => (true, &field[1..]),
        Some(b'+') => (false, &field[1..]),
        _ => (false, field),
    };
    let n = digits.len();
    let mut mantissa: u64 = 0;
    let mut i = 0;
    while i < n && digits[i].is_ascii_digit() {
        mantissa = mantissa.wrapping_mul(10).wrapping_add((digits[i] - b'0') as u64);
        i += 1;
    }
    let integer_digits = i;
    let mut fraction_digits = 0;
    if i < n && digits[i] == b'.' {
        i += 1;
        let start = i;
        while i < n && digits[i].is_ascii_digit() {
            mantissa = mantissa.wrapping_mul(10).wrapping_add((digits[i] - b'0') as u64);
            i += 1;
        }
        fraction_digits = i - start;
    }
    let total_digits = integer_digits + fraction_digits;
    if i == n && total_digits > 0 && total_digits <= 19 && fraction_digits <= 22 && mantissa <= 1 << 53 {
        const POW10: [f64; 23] = [
            1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11, 1e12, 1e13, 1e14, 1e15, 1e16, 1e17, 1e18, 1e19, 1e20, 1e21, 1e22,
        ];
        let v = mantissa as f64 / POW10[fraction_digits];
        return Some(if negative { -v } else { v });
    }
    let v: f64 = std::str::from_utf8(field).ok()?.parse().ok()?;
    v.is_finite().then_some(v)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_in_any_order_are_bucketed_by_frame_and_camera() {
        let csv = "frame,camera,x,y,extra\n1,0,5,6,a\n0,1,3,4,b\n0,0,1,2,c\n\n1,0,7,8,d\n";
        let c = Centroids::parse_csv(Path::new("c.csv"), csv.as_bytes(), 2).unwrap();
        assert_eq!(c.frame_count(), 2);
        assert_eq!(c.points(0, 0).collect::<Vec<_>>(), vec![DVec2::new(1.0, 2.0)]);
        assert_eq!(c.points(0, 1).collect::<Vec<_>>(), vec![DVec2::new(3.0, 4.0)]);
        assert_eq!(c.points(1, 0).count(), 2);
        assert_eq!(c.points(1, 1).count(), 0);
        assert_eq!(c.points(7, 1).count(), 0);
        let again = Centroids::parse_csv(Path::new("c.csv"), c.to_csv().as_bytes(), 2).unwrap();
        assert_eq!(again, c);
        let tail = c.slice_frames(1..2);
        assert_eq!(tail.frame_count(), 1);
        assert_eq!(tail.points(0, 0).count(), 2);
    }

    #[test]
    fn map_frames_keeps_numbering_and_empties_other_frames() {
        let mut c = Centroids::with_capacity(2, 8);
        for f in 0..4 {
            c.push_cell((0..f + 1).map(|k| DVec2::new(f as f64, k as f64)));
            c.push_cell([DVec2::new(10.0 + f as f64, 0.0)]);
        }
        let m = c.map_frames(1..3, |camera, p| p + DVec2::new(camera as f64 * 100.0, 0.5));
        assert_eq!(m.frame_count(), 4);
        assert_eq!(m.len(), 2 + 1 + 3 + 1);
        assert_eq!(m.points(0, 0).count(), 0);
        assert_eq!(m.points(3, 1).count(), 0);
        assert_eq!(m.points(1, 0).collect::<Vec<_>>(), vec![DVec2::new(1.0, 0.5), DVec2::new(1.0, 1.5)]);
        assert_eq!(m.points(2, 1).collect::<Vec<_>>(), vec![DVec2::new(112.0, 0.5)]);
        assert_eq!(m.frame_range(2), 3..7);
        // Ranges past the end are clipped.
        assert_eq!(c.map_frames(3..9, |_, p| p).len(), 5);
        assert!(c.map_frames(7..9, |_, p| p).is_empty());
    }

    #[test]
    fn fast_decimal_parsing_agrees_with_the_standard_parser() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for _ in 0..20000 {
            let v: f64 = rng.random_range(-5000.0..5000.0);
            for text in [format!("{v:.4}"), format!("{v}"), format!("{v:.0}"), format!("{v:e}"), format!(" {v:.2} ")] {
                assert_eq!(parse_coordinate(text.as_bytes()), text.trim().parse::<f64>().ok(), "{text}");
            }
        }
        for bad in ["", "-", ".", "1.2.3", "nan", "inf", "1e999", "0x10", "1,5"] {
            assert_eq!(parse_coordinate(bad.as_bytes()), None, "{bad}");
        }
        assert_eq!(parse_index(b" 12 "), Some(12));
        assert_eq!(parse_index(b"-1"), None);
        assert_eq!(parse_index(b"1.0"), None);
    }

    #[test]
    fn malformed_rows_name_line_and_field() {
        let cases = [
            ("frame,camera,x\n0,0,1\n", "c.csv:1: field `y`: column missing from header `frame,camera,x`"),
            ("frame,camera,x,y\n0,0,1,2\n-1,0,1,2\n", "c.csv:3: field `frame`: `-1` is not a frame number (0, 1, 2, ...)"),
            ("frame,camera,x,y\n0,5,1,2\n", "c.csv:2: field `camera`: camera 5 is not in the calibration (2 cameras: 0..1)"),
            ("frame,camera,x,y\n0,0,NaN,2\n", "c.csv:2: field `x`: `NaN` is not a finite pixel coordinate"),
            ("frame,camera,x,y\n0,0,1\n", "c.csv:2: expected 4 fields, found 3"),
            ("", "c.csv: empty file (expected a header frame,camera,x,y)"),
        ];
        for (csv, message) in cases {
            let e = Centroids::parse_csv(Path::new("c.csv"), csv.as_bytes(), 2).unwrap_err();
            assert_eq!(e.to_string(), message);
        }
    }
}

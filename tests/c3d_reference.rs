//! Our C3D reader against the reference values of two independent readers (ezc3d 1.7.2 and
//! py-c3d 0.6.0) for every file in `../shared/data/EXPECTED_VALUES.md`, parsed at run time so the
//! test follows the file; our writer by round trips and by opening its files with py-c3d and ezc3d.
//!
//! Gap rules differ: ezc3d and py-c3d count a sample as invalid when its residual is negative (or,
//! in py-c3d, not finite); we also count samples at exactly (0, 0, 0). Such samples add nothing to
//! a sum of coordinates, so the reference sums apply to ours unchanged; the gap fractions are
//! compared through [`GapCounts`], which counts samples the references' way.

#[path = "common/c3d_support.rs"]
mod c3d_support;

use std::path::PathBuf;

use c3d_support::{read_with, PythonReader};
use glam::DVec3;
use skelcap_engine::io::c3d::{C3dPoints, C3dUnit, GapCounts};
use skelcap_engine::io::take::Units;
use skelcap_engine::io::trajectories::{Ident, MarkerSample, Source, Trajectories};

#[path = "common/shared_data.rs"]
mod shared_data;

fn data_dir() -> Option<PathBuf> {
    shared_data::shared_data("EXPECTED_VALUES.md").map(|p| p.parent().unwrap().to_path_buf())
}

/// MIPS (SGI) files, which ezc3d cannot read, and their Intel twins holding the same data.
const MIPS_TWINS: [(&str, &str); 4] = [
    ("c3d/c3d_org/sample_01/Eb015si.c3d", "c3d/c3d_org/sample_01/Eb015pi.c3d"),
    ("c3d/c3d_org/sample_01/Eb015sr.c3d", "c3d/c3d_org/sample_01/Eb015pr.c3d"),
    ("c3d/c3d_org/sample_02/sgi_int.c3d", "c3d/c3d_org/sample_02/pc_int.c3d"),
    ("c3d/c3d_org/sample_02/sgi_real.c3d", "c3d/c3d_org/sample_02/pc_real.c3d"),
];

/// Figures the table lacks for files that ezc3d rejects (Dance.c3d: "OFFSET parameter is not an
/// INT") or reads without parameters (phasespace_sample.c3d declares 0 parameter blocks, so ezc3d
/// reports 0 points; py-c3d reads the points from the header). Computed with py-c3d 0.6.0:
/// `c3d.Reader(f).read_frames()`, valid = residual >= 0, sum in float64.
/// (file, points, rate, first frame 0-based, units, sum of valid x+y+z, point 0 of frame 0)
type Supplement = (&'static str, usize, f64, usize, &'static str, f64, [f64; 3]);
const PY_C3D_SUPPLEMENT: [Supplement; 2] = [
    ("c3d/c3d_org/sample_13/Dance.c3d", 40, 65.053345, 0, "mm", 11214400.07769831, [1721.5464, -358.52509, -195.99844]),
    ("c3d/c3d_org/sample_20/phasespace_sample.c3d", 40, 30.0, 0, "", 20018576.65451309, [160.52087, -135.20828, 1296.6802]),
];

/// For the files py-c3d rejects, the samples ezc3d 1.7.2 reports valid at exactly (0, 0, 0):
/// `(~isnan(xyz).any(0) & (xyz == 0).all(0)).sum()` on `c["data"]["points"][:3]`.
const EZC3D_VALID_ZEROS: [(&str, usize); 3] = [
    ("c3d/c3d_org/sample_33/bigparlove.c3d", 646),
    ("c3d/c3d_org/sample_34/Xsens_Basketball.c3d", 0),
    ("c3d/c3d_org/sample_37/ART-Human_real.c3d", 0),
];

/// Point 0 of frame 0 in the table: `None`, `(nan, nan, nan)` or `(x, y, z)`.
#[derive(Debug, Clone, Copy, PartialEq)]
enum FirstPoint {
    NoPoints,
    Gap,
    At(DVec3),
}

/// What one table row (with its supplements) says we must read.
#[derive(Debug, Clone)]
struct Expected {
    markers: usize,
    frames: usize,
    rate: f64,
    /// The table rounds rates to 2 decimals; supplements are exact to f32 printing.
    rate_tolerance: f64,
    first_frame: usize,
    units: String,
    /// Sum of valid x + y + z, file units.
    sum: f64,
    first_point: FirstPoint,
    /// The table prints 3 decimals.
    first_point_tolerance: f64,
    /// ezc3d's / py-c3d's invalid fraction (4 decimals).
    invalid_fraction: Option<f64>,
    /// py-c3d's "(0,0,0) frac" (4 decimals).
    zero_or_non_finite_fraction: Option<f64>,
    /// ezc3d's count of valid samples at (0, 0, 0), where py-c3d has no figure.
    valid_zeros: Option<usize>,
}

#[derive(Debug, Clone)]
struct Row {
    file: String,
    ezc3d_ok: bool,
    py_c3d_ok: bool,
    cells: Vec<String>,
}

/// The rows of EXPECTED_VALUES.md's table, cells found by column title.
struct Table {
    columns: Vec<String>,
    rows: Vec<Row>,
}

impl Table {
    fn parse(text: &str) -> Table {
        let split = |line: &str| -> Vec<String> {
            let inner = line.trim().trim_start_matches('|').trim_end_matches('|');
            inner.split('|').map(|c| c.trim().to_string()).collect()
        };
        let mut lines = text.lines().skip_while(|l| !l.starts_with("| file |"));
        let columns = split(lines.next().expect("the table's header row"));
        let rows = lines
            .filter(|l| l.starts_with("| c3d/"))
            .map(|l| {
                let cells = split(l);
                assert_eq!(cells.len(), columns.len(), "row has {} cells: {l}", cells.len());
                Row { file: cells[0].clone(), ezc3d_ok: cells[1] == "ok", py_c3d_ok: cells[columns.len() - 4] == "ok", cells }
            })
            .collect();
        Table { columns, rows }
    }

    fn cell<'a>(&self, row: &'a Row, title_prefix: &str) -> &'a str {
        let i = self.columns.iter().position(|c| c.starts_with(title_prefix)).unwrap_or_else(|| panic!("no column {title_prefix}"));
        &row.cells[i]
    }

    fn number(&self, row: &Row, title_prefix: &str) -> f64 {
        let cell = self.cell(row, title_prefix);
        cell.parse().unwrap_or_else(|_| panic!("{}: column {title_prefix}: `{cell}` is not a number", row.file))
    }

    fn row(&self, file: &str) -> &Row {
        self.rows.iter().find(|r| r.file == file).unwrap_or_else(|| panic!("{file} not in the table"))
    }

    /// The values ezc3d reports in `row`, or `None` when it failed.
    fn ezc3d_values(&self, row: &Row) -> Option<Expected> {
        if !row.ezc3d_ok {
            return None;
        }
        let first_point = match self.cell(row, "point[0] frame[0]") {
            "None" => FirstPoint::NoPoints,
            s if s.contains("nan") => FirstPoint::Gap,
            s => {
                let v: Vec<f64> = s.trim_matches(['(', ')']).split(',').map(|c| c.trim().parse().expect("coordinate")).collect();
                FirstPoint::At(DVec3::new(v[0], v[1], v[2]))
            }
        };
        Some(Expected {
            markers: self.number(row, "markers") as usize,
            frames: self.number(row, "frames") as usize,
            rate: self.number(row, "rate"),
            rate_tolerance: 0.005,
            first_frame: self.number(row, "header first frame") as usize,
            units: self.cell(row, "units").to_string(),
            sum: self.number(row, "sum of non-NaN"),
            first_point,
            first_point_tolerance: 0.0005,
            invalid_fraction: Some(self.number(row, "NaN frac")),
            zero_or_non_finite_fraction: None,
            valid_zeros: None,
        })
    }

    /// Everything the table and the supplements above say about `row`'s file.
    fn expected(&self, row: &Row) -> Expected {
        let file = row.file.as_str();
        let mut expected = if let Some(&(_, twin)) = MIPS_TWINS.iter().find(|(f, _)| *f == file) {
            self.ezc3d_values(self.row(twin)).unwrap_or_else(|| panic!("ezc3d values for {twin}"))
        } else if let Some(&(_, markers, rate, first_frame, units, sum, p)) = PY_C3D_SUPPLEMENT.iter().find(|s| s.0 == file) {
            Expected {
                markers,
                frames: self.number(row, "py-c3d frames") as usize,
                rate,
                rate_tolerance: 1e-4,
                first_frame,
                units: units.to_string(),
                sum,
                first_point: FirstPoint::At(DVec3::from_array(p)),
                first_point_tolerance: 1e-3,
                invalid_fraction: None,
                zero_or_non_finite_fraction: None,
                valid_zeros: None,
            }
        } else {
            self.ezc3d_values(row).unwrap_or_else(|| panic!("{file}: ezc3d failed and no other reference is known"))
        };
        if row.py_c3d_ok {
            assert_eq!(self.number(row, "py-c3d frames") as usize, expected.frames, "{file}: the references disagree on frames");
            expected.invalid_fraction = Some(self.number(row, "resid<0 frac"));
            expected.zero_or_non_finite_fraction = Some(self.number(row, "(0,0,0) frac"));
        } else {
            let zeros = EZC3D_VALID_ZEROS.iter().find(|z| z.0 == file);
            expected.valid_zeros = Some(zeros.unwrap_or_else(|| panic!("{file}: py-c3d failed; add its ezc3d zero count")).1);
        }
        expected
    }
}

fn mm_per_unit(units: &str) -> f64 {
    if units == "m" {
        1000.0
    } else {
        1.0
    }
}

/// Compare what we read with `expected`; returns the mismatches.
fn mismatches(points: &C3dPoints, gaps: &GapCounts, e: &Expected) -> Vec<String> {
    let mut bad = Vec::new();
    let mut check = |ok: bool, what: String| {
        if !ok {
            bad.push(what);
        }
    };
    let n = points.positions.len();
    let fraction = |count: usize| if n == 0 { 0.0 } else { count as f64 / n as f64 };
    check(points.point_count() == e.markers, format!("markers {} != {}", points.point_count(), e.markers));
    check(points.frame_count == e.frames, format!("frames {} != {}", points.frame_count, e.frames));
    check((points.frame_rate - e.rate).abs() <= e.rate_tolerance, format!("rate {} != {}", points.frame_rate, e.rate));
    check(points.first_frame == e.first_frame, format!("first frame {} != {}", points.first_frame, e.first_frame));
    // No unit (none in the file) is an empty cell in the table.
    let units = points.units.map_or("", C3dUnit::as_str);
    check(units == e.units, format!("units {units:?} != {:?}", e.units));
    let unit = mm_per_unit(units);
    let sum: f64 = points.positions.iter().filter(|p| p.is_finite()).map(|p| (p.x + p.y + p.z) / unit).sum();
    check((sum - e.sum).abs() <= 1e-6 * e.sum.abs().max(1.0), format!("sum {sum:.7e} != {:.7e}", e.sum));
    match e.first_point {
        FirstPoint::NoPoints => check(points.positions.is_empty(), "expected no points".into()),
        FirstPoint::Gap => check(points.position(0, 0).is_none(), format!("point 0 frame 0 {:?}, expected a gap", points.position(0, 0))),
        FirstPoint::At(p) => {
            let ours = points.position(0, 0).map(|q| q / unit);
            let close = ours.is_some_and(|q| (q - p).abs().max_element() <= e.first_point_tolerance);
            check(close, format!("point 0 frame 0 {ours:?} != {p}"));
        }
    }
    // Fractions are printed with 4 decimals.
    let near = |ours: f64, theirs: f64| (ours - theirs).abs() <= 0.00005 + 1e-12;
    if let Some(f) = e.invalid_fraction {
        check(near(fraction(gaps.invalid), f), format!("invalid fraction {:.5} != {f}", fraction(gaps.invalid)));
    }
    if let Some(f) = e.zero_or_non_finite_fraction {
        let ours = fraction(gaps.zero_or_non_finite);
        check(near(ours, f), format!("(0,0,0)-or-non-finite fraction {ours:.5} != {f}"));
    }
    if let Some(z) = e.valid_zeros {
        check(gaps.zero_with_residual == z, format!("valid (0,0,0) samples {} != {z}", gaps.zero_with_residual));
    }
    // Our gaps are exactly the references' invalid samples plus the valid ones at (0, 0, 0).
    let nan = points.positions.iter().filter(|p| !p.is_finite()).count();
    check(nan == gaps.invalid + gaps.zero_with_residual, format!("{nan} NaN positions != {gaps:?}"));
    bad
}

#[test]
fn every_reference_file_reads_as_the_reference_readers_read_it() {
    let Some(data) = data_dir() else { return };
    let table = Table::parse(&std::fs::read_to_string(data.join("EXPECTED_VALUES.md")).unwrap());
    assert!(table.rows.len() >= 36, "only {} rows parsed", table.rows.len());
    let mut failures = Vec::new();
    let (mut read, mut rejected) = (0, 0);
    for row in &table.rows {
        let path = data.join(&row.file);
        let result = C3dPoints::read_with_gap_counts(&path);
        if !row.ezc3d_ok && !row.py_c3d_ok {
            // Both references reject it: so must we, in one line naming the file.
            match result {
                Ok(_) => failures.push(format!("{}: read, but both reference readers reject it", row.file)),
                Err(e) => {
                    let message = e.to_string();
                    assert!(message.starts_with(&path.display().to_string()) && !message.contains('\n'), "{message}");
                    eprintln!("rejected as expected: {message}");
                    rejected += 1;
                }
            }
            continue;
        }
        let expected = table.expected(row);
        match result {
            Err(e) => failures.push(format!("{}: {e}", row.file)),
            Ok((points, gaps)) => {
                failures.extend(mismatches(&points, &gaps, &expected).into_iter().map(|m| format!("{}: {m}", row.file)));
                read += 1;
            }
        }
    }
    // The MIPS files hold the same samples as their Intel twins.
    for (mips, intel) in MIPS_TWINS {
        let (a, b) = (C3dPoints::read(&data.join(mips)).unwrap(), C3dPoints::read(&data.join(intel)).unwrap());
        assert_eq!((&a.labels, a.frame_count, a.frame_rate, a.first_frame), (&b.labels, b.frame_count, b.frame_rate, b.first_frame));
        let worst = a.positions.iter().zip(&b.positions).map(|(p, q)| match (p.is_finite(), q.is_finite()) {
            (true, true) => (*p - *q).abs().max_element(),
            (false, false) => 0.0,
            _ => f64::INFINITY,
        });
        let worst = worst.fold(0.0, f64::max);
        // Float files decode to the same f32; DEC-free integer twins identically.
        assert!(worst <= 1e-3, "{mips} differs from {intel} by {worst} mm");
    }
    assert!(failures.is_empty(), "{} mismatches:\n{}", failures.len(), failures.join("\n"));
    eprintln!("{read} files match the references, {rejected} rejected as both references do");
    assert_eq!(read + rejected, table.rows.len());
}

/// Largest coordinate difference between two readings, requiring identical gaps.
fn worst_difference(a: &C3dPoints, b: &C3dPoints) -> f64 {
    assert_eq!(a.positions.len(), b.positions.len());
    a.positions
        .iter()
        .zip(&b.positions)
        .map(|(p, q)| {
            assert_eq!(p.is_finite(), q.is_finite(), "gap pattern differs");
            if p.is_finite() {
                (*p - *q).abs().max_element()
            } else {
                0.0
            }
        })
        .fold(0.0, f64::max)
}

#[test]
fn round_trip_keeps_points_within_float_precision() {
    let Some(data) = data_dir() else { return };
    let dir = tempfile::tempdir().unwrap();
    // (file, frames kept, largest allowed difference in mm)
    let cases = [
        // Float mm data survives exactly: we write the same f32 we read.
        ("c3d/cmu/135_02.c3d", 0..100, 0.0),
        // Metres: mm and back cost at most one f32 step, 1.2e-7 m at 1.4 m.
        ("c3d/c3d_org/sample_00/IST_Static_Pose.c3d", 0..120, 2e-4),
        // With gaps (16% of samples) and a first frame of 62.
        ("c3d/c3d_org/sample_00/Vicon_pyCGM2_CGM24_Walking01.c3d", 10..110, 0.0),
    ];
    for (file, frames, tolerance) in cases {
        let original = C3dPoints::read(&data.join(file)).unwrap().slice_frames(frames.clone());
        assert_eq!(original.frame_count, frames.len());
        let path = dir.path().join("copy.c3d");
        original.write(&path).unwrap();
        let (back, gaps) = C3dPoints::read_with_gap_counts(&path).unwrap();
        assert_eq!(back.labels, original.labels, "{file}");
        assert_eq!(
            (back.frame_count, back.first_frame, back.frame_rate),
            (original.frame_count, original.first_frame, original.frame_rate)
        );
        assert_eq!(back.units, original.units);
        let worst = worst_difference(&original, &back);
        assert!(worst <= tolerance, "{file}: round trip moved a point by {worst} mm");
        // Every gap is written as (0, 0, 0) with residual -1.
        let nan = original.positions.iter().filter(|p| !p.is_finite()).count();
        assert_eq!(gaps, GapCounts { invalid: nan, zero_with_residual: 0, zero_or_non_finite: nan }, "{file}");
    }
}

/// A markers.c3d as a command writes it: 12 markers over 240 frames from frame 5, with gaps.
fn synthetic_trajectories() -> Trajectories {
    let names = ["LFHD", "RFHD", "LBHD", "RBHD", "C7", "T10", "CLAV", "STRN", "LSHO", "RSHO", "LELB", "RELB"];
    let mut t = Trajectories::new(names.iter().map(|s| s.to_string()).collect(), 5, 240, 120.0);
    for f in 0..240 {
        for m in 0..names.len() {
            if (f * 7 + m * 3) % 11 == 0 {
                continue; // a gap
            }
            let phase = f as f64 / 120.0 + m as f64 * 0.37;
            let position = DVec3::new(800.0 * phase.sin() - 123.456, 650.25 * phase.cos() + 7.0, 1000.0 + 37.1 * m as f64 + 3.3 * phase);
            t.set(f, m, Some(MarkerSample { position, source: Source::Trinocular, ident: Ident::Tracked, views: 4 }));
        }
    }
    t
}

/// Check a file written from `t` in `units` with an independent reader.
fn check_written_file_with(reader: PythonReader) {
    let t = synthetic_trajectories();
    let dir = tempfile::tempdir().unwrap();
    for units in [Units::Millimetres, Units::Metres] {
        let points = C3dPoints::from_trajectories(&t, units);
        let path = dir.path().join("markers.c3d");
        points.write(&path).unwrap();
        let Some(report) = read_with(reader, &path) else { return };
        let gaps = points.positions.iter().filter(|p| !p.is_finite()).count();
        assert!(gaps > 200, "the synthetic take has gaps ({gaps})");
        assert_eq!(report.points, 12);
        assert_eq!(report.frames, 240);
        assert_eq!(report.rate, 120.0);
        assert_eq!(report.first_frame, 5);
        assert_eq!(report.labels, t.marker_names);
        assert_eq!(report.units, units.as_str());
        assert_eq!(report.invalid, gaps);
        // The coordinates as written (f32 in file units), summed in f64 like the reader does.
        let mm = units.mm_per_unit();
        let written: f64 = points.positions.iter().filter(|p| p.is_finite()).map(|p| (*p / mm).as_vec3().as_dvec3().element_sum()).sum();
        let difference_mm = (report.sum - written).abs() * mm;
        assert!(difference_mm <= 0.01, "{}: checksum off by {difference_mm} mm", reader.module());
        eprintln!("{} reads markers.c3d in {}: checksum within {difference_mm:.2e} mm", reader.module(), units.as_str());
    }
}

#[test]
fn markers_c3d_opens_in_py_c3d() {
    check_written_file_with(PythonReader::PyC3d);
}

#[test]
fn markers_c3d_opens_in_ezc3d() {
    check_written_file_with(PythonReader::Ezc3d);
}

/// A take past C3D's 16-bit frame numbers: 3 markers over `frames` frames from `first_frame`,
/// every coordinate exact in f32 and different in every frame, with gaps.
fn long_trajectories(first_frame: usize, frames: usize) -> Trajectories {
    let mut t = Trajectories::new(vec!["LASI".into(), "RASI".into(), "C7".into()], first_frame, frames, 120.0);
    for f in 0..frames {
        for m in 0..3 {
            if (f + 5 * m) % 13 == 0 || (f + 1 == frames && m == 1) {
                continue;
            }
            let position = DVec3::new(f as f64 * 0.25, 100.0 * m as f64 + (f % 1000) as f64, 1000.5 + m as f64 - (f % 7) as f64);
            t.set(f, m, Some(MarkerSample { position, source: Source::Trinocular, ident: Ident::Tracked, views: 3 }));
        }
    }
    t
}

/// The long takes: 70,007 frames from frame 5 (LONG_FRAMES, and a last block of padding), and
/// 10,000 frames from frame 60,000 (a count that fits 16 bits, a last frame number that does not).
const LONG_TAKES: [(usize, usize); 2] = [(5, 70_007), (60_000, 10_000)];

/// Our writer's long files, read back by ezc3d, py-c3d and our reader: the exact frame count,
/// first frame, gaps, checksum and every sample of the last frame.
fn check_long_take_with(reader: Option<PythonReader>) {
    let dir = tempfile::tempdir().unwrap();
    for (first_frame, frames) in LONG_TAKES {
        let t = long_trajectories(first_frame, frames);
        let points = C3dPoints::from_trajectories(&t, Units::Millimetres);
        let path = dir.path().join(format!("long-{first_frame}.c3d"));
        points.write(&path).unwrap();
        let gaps = points.positions.iter().filter(|p| !p.is_finite()).count();
        let written: f64 = points.positions.iter().filter(|p| p.is_finite()).map(|p| p.element_sum()).sum();
        let last: Vec<Option<[f64; 3]>> = points.frame(frames - 1).iter().map(|p| p.is_finite().then(|| p.to_array())).collect();
        assert!(last.iter().any(Option::is_none) && last.iter().any(Option::is_some), "the last frame has a gap and samples");
        let name = match reader {
            Some(reader) => {
                let Some(report) = read_with(reader, &path) else { return };
                assert_eq!((report.frames, report.first_frame, report.points), (frames, first_frame, 3), "{}", reader.module());
                assert_eq!(report.invalid, gaps, "{}", reader.module());
                assert_eq!(report.sum, written, "{}: the sum of every coordinate", reader.module());
                assert_eq!(report.last_frame, last, "{}: the last frame", reader.module());
                reader.module()
            }
            None => {
                let (back, counts) = C3dPoints::read_with_gap_counts(&path).unwrap();
                assert_eq!((back.frame_count, back.first_frame, back.labels.clone()), (frames, first_frame, t.marker_names.clone()));
                assert_eq!(counts.invalid, gaps);
                assert_eq!(back.positions.len(), points.positions.len());
                let same = back.positions.iter().zip(&points.positions).all(|(a, b)| a == b || (!a.is_finite() && !b.is_finite()));
                assert!(same, "our reader gives back every sample exactly");
                "skelcap"
            }
        };
        eprintln!(
            "{name} reads the {frames}-frame C3D from frame {first_frame}: {frames} frames, {gaps} gaps, checksum {written} and the last frame exact"
        );
    }
}

#[test]
fn a_long_take_reads_back_in_ezc3d() {
    check_long_take_with(Some(PythonReader::Ezc3d));
}

#[test]
fn a_long_take_reads_back_in_py_c3d() {
    check_long_take_with(Some(PythonReader::PyC3d));
}

#[test]
fn a_long_take_reads_back_in_our_reader() {
    check_long_take_with(None);
}

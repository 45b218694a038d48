//! `centroids.csv` read frame by frame, so that a take of any length is processed in memory that
//! does not grow with its length (take-format.md, "Takes of any length").
//!
//! In: the file's path and the calibration's camera count. Out: [`CentroidFile::scan`] checks every
//! row with the whole-file reader's rules and messages ([`crate::io::centroids::Centroids::read_csv`];
//! a bad file is refused before any work starts) and counts the frames, holding one line at a
//! time; [`CentroidFile::frames`] then yields the frames of a range one at a time, each as a
//! one-frame [`Centroids`] store (its frame 0, cells in camera order, rows of a cell in file
//! order, exactly as the whole-file reader buckets them).
//!
//! Algorithm: rows are read line by line through a buffered reader. When the file lists its frames
//! in ascending order (as every recorder and `skelcap simulate` write it), a frame is complete when
//! a row of a later frame appears, so only the frame being read is held. Rows may come in any order
//! (take-format.md): a file whose frames are not ascending is read whole once and its frames are
//! then handed out one by one, so it works too, in memory that grows with its length.

use std::io::BufRead;
use std::ops::Range;
use std::path::{Path, PathBuf};

use crate::io::centroids::{Centroids, Columns, Row};
use crate::io::error::TakeError;

/// A checked `centroids.csv`, to be read frame by frame.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CentroidFile {
    path: PathBuf,
    camera_count: usize,
    frame_count: usize,
    /// Whether the rows' frame numbers never decrease (then frames are read one at a time).
    ascending: bool,
}

/// The lines of a file, one at a time: (0-based line index, the line without its `\n`).
struct Lines {
    path: PathBuf,
    reader: std::io::BufReader<std::fs::File>,
    buffer: Vec<u8>,
    index: usize,
}

impl Lines {
    fn open(path: &Path) -> Result<Self, TakeError> {
        let file = std::fs::File::open(path).map_err(|e| TakeError::io(path, e))?;
        Ok(Self { path: path.to_path_buf(), reader: std::io::BufReader::with_capacity(1 << 16, file), buffer: Vec::new(), index: 0 })
    }

    /// The next line, or `None` at the end of the file.
    fn next_line(&mut self) -> Result<Option<(usize, &[u8])>, TakeError> {
        self.buffer.clear();
        let read = self.reader.read_until(b'\n', &mut self.buffer).map_err(|e| TakeError::io(&self.path, e))?;
        if read == 0 {
            return Ok(None);
        }
        let index = self.index;
        self.index += 1;
        let line = self.buffer.strip_suffix(b"\n").unwrap_or(&self.buffer);
        Ok(Some((index, line)))
    }
}

/// Read up to the header (the first line that is not blank) and parse it: the outer error is a
/// line that is not UTF-8 (or the file cannot be read), the inner one a header that is no header.
fn header(lines: &mut Lines, path: &Path) -> Result<Result<Columns, TakeError>, TakeError> {
    loop {
        let Some((index, line)) = lines.next_line()? else {
            return Ok(Err(TakeError::syntax(path, None, "empty file (expected a header frame,camera,x,y)")));
        };
        let text = std::str::from_utf8(line).map_err(|_| TakeError::syntax(path, Some(index + 1), "not UTF-8 text"))?;
        if text.trim().is_empty() {
            continue;
        }
        return Ok(Columns::of_header(path, text.trim_end_matches('\r')));
    }
}

impl CentroidFile {
    /// Check every row of `path` (the whole-file reader's checks and messages: a file that is not
    /// UTF-8 is refused at its first bad line before any row error is reported) and count its
    /// frames; `camera_count` bounds the camera column.
    pub fn scan(path: &Path, camera_count: usize) -> Result<Self, TakeError> {
        let mut lines = Lines::open(path)?;
        let (mut frame_count, mut last, mut ascending) = (0usize, 0u32, true);
        // The first error past UTF-8 (the header's or a row's) is reported only when the whole
        // file is UTF-8, as the whole-file reader checks that first.
        let (columns, mut first_error) = match header(&mut lines, path)? {
            Ok(columns) => (Some(columns), None),
            Err(e) => (None, Some(e)),
        };
        while let Some((index, line)) = lines.next_line()? {
            if std::str::from_utf8(line).is_err() {
                return Err(TakeError::syntax(path, Some(index + 1), "not UTF-8 text"));
            }
            let Some(columns) = columns.as_ref().filter(|_| first_error.is_none()) else { continue };
            match columns.row(path, index + 1, line, camera_count) {
                Ok(Some(row)) => {
                    ascending &= row.frame >= last;
                    last = row.frame;
                    frame_count = frame_count.max(row.frame as usize + 1);
                }
                Ok(None) => {}
                Err(e) => first_error = Some(e),
            }
        }
        match first_error {
            Some(e) => Err(e),
            None => Ok(Self { path: path.to_path_buf(), camera_count, frame_count, ascending }),
        }
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn camera_count(&self) -> usize {
        self.camera_count
    }

    /// Frames of the take: one past the largest frame number of a row.
    pub fn frame_count(&self) -> usize {
        self.frame_count
    }

    /// Whether the frames are read one at a time (the rows' frames ascend), rather than the whole
    /// file at once.
    pub fn is_streamed(&self) -> bool {
        self.ascending
    }

    /// The frames `range` (clipped to the take), in order, each as (frame number, a one-frame
    /// store).
    pub fn frames(&self, range: Range<usize>) -> Result<CentroidFrames, TakeError> {
        let end = range.end.min(self.frame_count);
        let source = if self.ascending {
            let mut lines = Lines::open(&self.path)?;
            let columns = header(&mut lines, &self.path)??;
            Source::Ascending { lines, columns, pending: None, done: false }
        } else {
            Source::Whole(Centroids::read_csv(&self.path, self.camera_count)?)
        };
        Ok(CentroidFrames { file: self.clone(), source, next: range.start.min(end), end, rows: Vec::new() })
    }
}

/// Where [`CentroidFrames`] takes its rows from.
enum Source {
    /// Frames in ascending order, read as they come; `pending` is the first row of a later frame.
    Ascending { lines: Lines, columns: Columns, pending: Option<Row>, done: bool },
    /// A file whose frames are not in order, read whole.
    Whole(Centroids),
}

/// The frames of a range of a [`CentroidFile`], one at a time.
pub struct CentroidFrames {
    file: CentroidFile,
    source: Source,
    /// The next frame to hand out, and one past the last.
    next: usize,
    end: usize,
    /// The rows of the frame being gathered.
    rows: Vec<Row>,
}

impl CentroidFrames {
    /// Gather the rows of frame `frame` into `self.rows` (ascending source).
    fn gather(&mut self, frame: usize) -> Result<(), TakeError> {
        self.rows.clear();
        let Source::Ascending { lines, columns, pending, done } = &mut self.source else { return Ok(()) };
        loop {
            if let Some(row) = *pending {
                match (row.frame as usize).cmp(&frame) {
                    std::cmp::Ordering::Greater => return Ok(()),
                    std::cmp::Ordering::Equal => self.rows.push(row),
                    std::cmp::Ordering::Less => {}
                }
                *pending = None;
            }
            if *done {
                return Ok(());
            }
            match lines.next_line()? {
                None => *done = true,
                Some((index, line)) => *pending = columns.row(&self.file.path, index + 1, line, self.file.camera_count)?,
            }
        }
    }

    fn frame_store(&mut self, frame: usize) -> Result<Centroids, TakeError> {
        let cameras = self.file.camera_count;
        if let Source::Whole(all) = &self.source {
            return Ok(all.slice_frames(frame..frame + 1));
        }
        self.gather(frame)?;
        let mut store = Centroids::with_capacity(cameras, self.rows.len());
        for camera in 0..cameras {
            store.push_cell(self.rows.iter().filter(|r| r.camera as usize == camera).map(|r| glam::DVec2::new(r.x, r.y)));
        }
        Ok(store)
    }
}

impl Iterator for CentroidFrames {
    type Item = Result<(usize, Centroids), TakeError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.next >= self.end {
            return None;
        }
        let frame = self.next;
        self.next += 1;
        Some(self.frame_store(frame).map(|store| (frame, store)))
    }

    fn size_hint(&self) -> (usize, Option<usize>) {
        let left = self.end - self.next;
        (left, Some(left))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(dir: &Path, text: &str) -> PathBuf {
        let path = dir.join("centroids.csv");
        std::fs::write(&path, text).unwrap();
        path
    }

    #[test]
    fn frames_read_one_at_a_time_equal_the_whole_file_in_either_row_order() {
        let dir = tempfile::tempdir().unwrap();
        let ascending = "frame,camera,x,y\n0,1,3,4\n0,0,1,2\n0,1,5,6\n\n2,0,7,8\r\n2,1,9,10\n3,0,11,12\n";
        let shuffled = "frame,camera,x,y\n2,0,7,8\n0,1,3,4\n3,0,11,12\n0,0,1,2\n2,1,9,10\n0,1,5,6\n";
        for (text, streamed) in [(ascending, true), (shuffled, false)] {
            let path = write(dir.path(), text);
            let whole = Centroids::read_csv(&path, 2).unwrap();
            let file = CentroidFile::scan(&path, 2).unwrap();
            assert_eq!((file.frame_count(), file.is_streamed()), (4, streamed));
            let frames: Vec<(usize, Centroids)> = file.frames(0..4).unwrap().map(Result::unwrap).collect();
            assert_eq!(frames.iter().map(|(f, _)| *f).collect::<Vec<_>>(), vec![0, 1, 2, 3]);
            for (f, store) in &frames {
                for c in 0..2 {
                    assert_eq!(store.points(0, c).collect::<Vec<_>>(), whole.points(*f, c).collect::<Vec<_>>(), "frame {f} camera {c}");
                }
            }
            let tail: Vec<usize> = file.frames(2..9).unwrap().map(|r| r.unwrap().0).collect();
            assert_eq!(tail, vec![2, 3]);
        }
    }

    #[test]
    fn the_scan_refuses_what_the_whole_file_reader_refuses_with_its_message() {
        let dir = tempfile::tempdir().unwrap();
        let cases: [&[u8]; 6] = [
            b"frame,camera,x\n0,0,1\n",
            b"frame,camera,x\n0,0,\xfe\n",
            b"frame,camera,x,y\n0,0,1,2\n-1,0,1,2\n",
            b"frame,camera,x,y\n0,5,1,2\n0,0,NaN,2\n",
            b"frame,camera,x,y\n0,0,NaN,2\n1,0,\xff,2\n",
            b"",
        ];
        for bytes in cases {
            let path = dir.path().join("c.csv");
            std::fs::write(&path, bytes).unwrap();
            let whole = Centroids::read_csv(&path, 2).unwrap_err().to_string();
            assert_eq!(CentroidFile::scan(&path, 2).unwrap_err().to_string(), whole);
        }
    }
}

//! Writing output files so that a failure never leaves anything half-written.
//!
//! In: the files a command produces, by name. Out: the files in the output folder. Every file is
//! first written into a hidden staging folder inside the output folder and renamed into place only
//! when the command has produced all of them ([`StagedOutput::commit`]); if the command fails (or
//! panics) before that, dropping the stage removes it. Single files outside the output folder (a
//! subject file, a saved project) go through [`write_atomically`].

use std::path::{Path, PathBuf};

/// Errors while writing outputs.
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    #[error("{}: cannot write: {cause}", path.display())]
    Io { path: PathBuf, cause: std::io::Error },
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> OutputError + '_ {
    move |cause| OutputError::Io { path: path.to_path_buf(), cause }
}

/// A set of output files being prepared for one folder.
pub struct StagedOutput {
    out_dir: PathBuf,
    stage: PathBuf,
    files: Vec<String>,
    committed: bool,
    /// Whether `new` created the output folder (then a stage dropped uncommitted removes it too,
    /// when it is empty: a failed command leaves no trace).
    created_out_dir: bool,
}

impl StagedOutput {
    /// Start staging outputs for `out_dir` (created if missing).
    pub fn new(out_dir: &Path) -> Result<Self, OutputError> {
        let created_out_dir = !out_dir.exists();
        std::fs::create_dir_all(out_dir).map_err(io(out_dir))?;
        let stage = out_dir.join(format!(".skelcap-staging-{}", std::process::id()));
        if stage.exists() {
            let _ = std::fs::remove_dir_all(&stage);
        }
        std::fs::create_dir(&stage).map_err(io(&stage))?;
        Ok(Self { out_dir: out_dir.to_path_buf(), stage, files: Vec::new(), committed: false, created_out_dir })
    }

    /// Stage one file's bytes under `name` (a plain file name or relative path).
    pub fn write(&mut self, name: &str, bytes: &[u8]) -> Result<(), OutputError> {
        let path = self.stage.join(name);
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent).map_err(io(parent))?;
        }
        std::fs::write(&path, bytes).map_err(io(&path))?;
        self.files.push(name.to_string());
        Ok(())
    }

    /// Create the staged file `name`, to be written as the command goes (a streamed run appends
    /// each frame's rows); it is committed with the others.
    pub fn create(&mut self, name: &str) -> Result<std::io::BufWriter<std::fs::File>, OutputError> {
        let path = self.stage.join(name);
        let file = std::fs::File::create(&path).map_err(io(&path))?;
        self.files.push(name.to_string());
        Ok(std::io::BufWriter::with_capacity(1 << 16, file))
    }

    /// A scratch file `name` in the staging folder, readable after writing (a part of an output
    /// assembled at the end, [`PartBuffer`]); never committed, removed with the stage.
    pub fn part(&self, name: &str) -> Result<std::io::BufWriter<std::fs::File>, OutputError> {
        let dir = self.stage.join(".parts");
        std::fs::create_dir_all(&dir).map_err(io(&dir))?;
        let path = dir.join(name);
        let file = std::fs::OpenOptions::new().read(true).write(true).create(true).truncate(true).open(&path).map_err(io(&path))?;
        Ok(std::io::BufWriter::with_capacity(1 << 13, file))
    }

    /// Path a file will have in the staging folder (for writers that want a path, e.g. C3D).
    pub fn staging_path(&mut self, name: &str) -> PathBuf {
        self.files.push(name.to_string());
        self.stage.join(name)
    }

    /// Move every staged file into the output folder.
    pub fn commit(mut self) -> Result<Vec<PathBuf>, OutputError> {
        let mut placed = Vec::new();
        for name in &self.files {
            let from = self.stage.join(name);
            let to = self.out_dir.join(name);
            if let Some(parent) = to.parent() {
                std::fs::create_dir_all(parent).map_err(io(parent))?;
            }
            std::fs::rename(&from, &to).map_err(io(&to))?;
            placed.push(to);
        }
        self.committed = true;
        let _ = std::fs::remove_dir_all(&self.stage);
        Ok(placed)
    }
}

impl Drop for StagedOutput {
    fn drop(&mut self) {
        if !self.committed {
            let _ = std::fs::remove_dir_all(&self.stage);
            if self.created_out_dir {
                // Fails, leaving it, unless it is empty.
                let _ = std::fs::remove_dir(&self.out_dir);
            }
        }
    }
}

/// Where a streamed writer keeps a part of a file until the file is assembled (a GLB's animation
/// channel, a report's per-frame array): in memory (`Vec<u8>`) or in a file of the staging folder
/// ([`StagedOutput::part`]), so that a take of any length is written in bounded memory.
pub trait PartBuffer: std::io::Write {
    /// Copy everything written so far into `out`.
    fn copy_into(&mut self, out: &mut dyn std::io::Write) -> std::io::Result<()>;
}

impl PartBuffer for Vec<u8> {
    fn copy_into(&mut self, out: &mut dyn std::io::Write) -> std::io::Result<()> {
        out.write_all(self)
    }
}

impl PartBuffer for std::io::BufWriter<std::fs::File> {
    fn copy_into(&mut self, out: &mut dyn std::io::Write) -> std::io::Result<()> {
        use std::io::{Seek, Write};
        self.flush()?;
        let file = self.get_mut();
        file.seek(std::io::SeekFrom::Start(0))?;
        std::io::copy(file, out)?;
        Ok(())
    }
}

/// Write one file atomically: to a temporary name beside it, then rename.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> Result<(), OutputError> {
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(io(parent))?;
    }
    let file_name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let tmp = path.with_file_name(format!(".{file_name}.tmp-{}", std::process::id()));
    std::fs::write(&tmp, bytes).map_err(io(&tmp))?;
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        io(path)(e)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nothing_appears_until_commit_and_a_dropped_stage_leaves_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("out");
        {
            let mut stage = StagedOutput::new(&out).unwrap();
            stage.write("a.csv", b"x").unwrap();
            assert!(!out.join("a.csv").exists());
        }
        assert!(!out.exists(), "the output folder the stage created is removed with it");
        std::fs::create_dir(&out).unwrap();
        drop(StagedOutput::new(&out).unwrap());
        assert_eq!(std::fs::read_dir(&out).unwrap().count(), 0);
        let mut stage = StagedOutput::new(&out).unwrap();
        stage.write("a.csv", b"x").unwrap();
        stage.write("sub/b.csv", b"y").unwrap();
        stage.commit().unwrap();
        assert_eq!(std::fs::read(out.join("sub/b.csv")).unwrap(), b"y");
        assert_eq!(std::fs::read_dir(&out).unwrap().count(), 2);
        write_atomically(&dir.path().join("s.json"), b"{}").unwrap();
        assert_eq!(std::fs::read(dir.path().join("s.json")).unwrap(), b"{}");
    }
}

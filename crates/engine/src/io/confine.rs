//! Keeping a take's files inside its folder (take-format.md: "A take's files stay inside its
//! folder").
//!
//! In: a take folder and a path relative to it (a name from `take.toml`, or a file the application
//! writes into the take). Out: the path to read or write, or an [`Escape`] saying why the name
//! leaves the folder.
//!
//! Algorithm: the text is checked first ([`check_name`]: no absolute path, no `..` that climbs
//! above the folder); then the location is resolved on disk ([`resolve`]), following every symlink:
//! an existing file is canonicalised, a file that does not exist yet is placed under its nearest
//! existing ancestor (a dangling symlink under its target), and the result must lie under the
//! canonical take folder. Reading and writing happen only after this check, so a refused name is
//! never opened and nothing outside is read or written.

use std::io;
use std::path::{Component, Path, PathBuf};

/// Symlinks followed while placing a file that does not exist yet, as Linux's `MAXSYMLINKS`.
const MAX_SYMLINKS: usize = 40;

/// Why a path named inside a take leaves its folder. The message is one line: names and paths
/// are quoted with their escapes, so a newline in a name cannot break it.
#[derive(Debug, thiserror::Error)]
pub enum Escape {
    #[error("{name:?} is an absolute path; a take's files stay inside its folder")]
    Absolute { name: PathBuf },
    #[error("{name:?} leaves the take folder (`..`)")]
    ParentDir { name: PathBuf },
    #[error("{name:?} resolves to {resolved:?}, outside the take folder (a symlink)")]
    Outside { name: PathBuf, resolved: PathBuf },
    #[error("{name:?} cannot be resolved inside the take folder: {cause}")]
    Unresolved { name: PathBuf, cause: io::Error },
}

/// Check a name's text: relative, and no `..` climbing above the folder (`data/../x.csv` stays
/// inside). What the text cannot show (a symlink) is [`resolve`]'s part.
pub fn check_name(name: &Path) -> Result<(), Escape> {
    let mut depth = 0usize;
    for component in name.components() {
        match component {
            Component::Prefix(_) | Component::RootDir => return Err(Escape::Absolute { name: name.to_path_buf() }),
            Component::ParentDir => match depth.checked_sub(1) {
                Some(d) => depth = d,
                None => return Err(Escape::ParentDir { name: name.to_path_buf() }),
            },
            Component::CurDir => {}
            Component::Normal(_) => depth += 1,
        }
    }
    Ok(())
}

/// The path of `name` in the take folder `dir`, once it is certain to stay inside: the text passes
/// [`check_name`] and its location on disk, every symlink followed, is under the canonical folder.
/// The file itself need not exist (a file about to be written).
pub fn resolve(dir: &Path, name: &Path) -> Result<PathBuf, Escape> {
    check_name(name)?;
    let unresolved = |cause| Escape::Unresolved { name: name.to_path_buf(), cause };
    let dir = if dir.as_os_str().is_empty() { Path::new(".") } else { dir };
    let root = std::fs::canonicalize(dir).map_err(unresolved)?;
    let path = dir.join(name);
    let resolved = location(&path, 0).map_err(unresolved)?;
    if !resolved.starts_with(&root) {
        return Err(Escape::Outside { name: name.to_path_buf(), resolved });
    }
    Ok(path)
}

/// Where `path` is on disk with every symlink followed, also for a file that does not exist yet:
/// its nearest existing ancestor canonicalised, then the rest of the path, a dangling symlink
/// replaced by its target. `links` counts the symlinks followed so far.
fn location(path: &Path, links: usize) -> io::Result<PathBuf> {
    let missing = match std::fs::canonicalize(path) {
        Ok(resolved) => return Ok(resolved),
        Err(e) if e.kind() == io::ErrorKind::NotFound => e,
        Err(e) => return Err(e),
    };
    if std::fs::symlink_metadata(path).is_ok_and(|m| m.file_type().is_symlink()) {
        if links >= MAX_SYMLINKS {
            return Err(missing);
        }
        // A relative target is relative to the link's folder; joining an absolute one replaces it.
        let target = std::fs::read_link(path)?;
        return location(&path.parent().unwrap_or(Path::new(".")).join(target), links + 1);
    }
    let parent = match path.parent() {
        Some(p) if p.as_os_str().is_empty() => Path::new("."),
        Some(p) => p,
        None => return Err(missing),
    };
    match path.components().next_back() {
        Some(Component::Normal(file)) => Ok(location(parent, links)?.join(file)),
        Some(Component::CurDir) => location(parent, links),
        Some(Component::ParentDir) => {
            let above = location(parent, links)?;
            Ok(above.parent().map(Path::to_path_buf).unwrap_or(above))
        }
        _ => Err(missing),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_text_may_not_be_absolute_or_climb_out() {
        for ok in ["centroids.csv", "data/centroids.csv", "./a.csv", "data/../a.csv"] {
            assert!(check_name(Path::new(ok)).is_ok(), "{ok}");
        }
        assert!(matches!(check_name(Path::new("/etc/hostname")), Err(Escape::Absolute { .. })));
        for bad in ["..", "../outside.csv", "data/../../outside.csv", "./../x"] {
            assert!(matches!(check_name(Path::new(bad)), Err(Escape::ParentDir { .. })), "{bad}");
        }
        let e = check_name(Path::new("../a\nb.csv")).unwrap_err().to_string();
        assert_eq!(e, "\"../a\\nb.csv\" leaves the take folder (`..`)");
    }

    #[cfg(unix)]
    #[test]
    fn symlinks_are_followed_for_existing_and_future_files() {
        use std::os::unix::fs::symlink;
        let root = tempfile::tempdir().unwrap();
        let take = root.path().join("take");
        let outside = root.path().join("outside");
        std::fs::create_dir_all(take.join("data")).unwrap();
        std::fs::create_dir_all(&outside).unwrap();
        std::fs::write(outside.join("o.csv"), "secret").unwrap();
        std::fs::write(take.join("data/c.csv"), "x").unwrap();
        symlink(outside.join("o.csv"), take.join("file_out.csv")).unwrap();
        symlink(&outside, take.join("dir_out")).unwrap();
        symlink(outside.join("missing.csv"), take.join("dangling_out.csv")).unwrap();
        symlink("data/c.csv", take.join("file_in.csv")).unwrap();
        symlink("data/new.csv", take.join("dangling_in.csv")).unwrap();

        for ok in ["data/c.csv", "file_in.csv", "dangling_in.csv", "new.csv", "new/sub/x.csv", "new/../x.csv"] {
            assert_eq!(resolve(&take, Path::new(ok)).unwrap(), take.join(ok), "{ok}");
        }
        for bad in ["file_out.csv", "dir_out/o.csv", "dir_out/new.csv", "dangling_out.csv", "data/../dir_out/x.csv"] {
            match resolve(&take, Path::new(bad)) {
                Err(Escape::Outside { resolved, .. }) => assert!(resolved.starts_with(outside.canonicalize().unwrap()), "{bad}"),
                other => panic!("{bad}: {other:?}"),
            }
        }
        let e = resolve(&take, Path::new("file_out.csv")).unwrap_err().to_string();
        assert!(e.starts_with("\"file_out.csv\" resolves to \"") && e.ends_with("o.csv\", outside the take folder (a symlink)"), "{e}");
        assert!(!e.contains("secret"));
    }
}

//! Files of 3-D points as the commands read them: a C3D file, or a TRC file with the axis that
//! is up in it (`--up y|z`, default y: OpenSim and Pose2Sim write Y-up). Both come back as the
//! engine's [`C3dPoints`] in millimetres in the Z-up world, with the warnings to show the user.

use std::path::Path;

use skelcap_engine::io::c3d::C3dPoints;
use skelcap_engine::io::trc::{self, UpAxis};

/// `--up`: the axis that points up in a TRC file ([`UpAxis`]), by its name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum UpArg {
    #[value(name = "y")]
    Y,
    #[value(name = "z")]
    Z,
}

impl From<UpArg> for UpAxis {
    fn from(up: UpArg) -> Self {
        match up {
            UpArg::Y => UpAxis::Y,
            UpArg::Z => UpAxis::Z,
        }
    }
}

/// The format of a file of 3-D points.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PointsFormat {
    C3d,
    Trc,
}

impl PointsFormat {
    /// The format a file's extension names (`.c3d`, `.trc`, any letter case).
    pub fn of(path: &Path) -> Option<Self> {
        let extension = path.extension()?.to_str()?;
        if extension.eq_ignore_ascii_case("c3d") {
            Some(Self::C3d)
        } else if extension.eq_ignore_ascii_case("trc") {
            Some(Self::Trc)
        } else {
            None
        }
    }
}

/// Read a file of 3-D points in `format`; `up` (for a TRC file only, default Y) is its up axis.
/// Returns the points and warnings, each naming the file: for a TRC file whose markers spread the
/// most along another axis than the up axis ([`trc::check_up_axis`]).
pub fn read_points(path: &Path, format: PointsFormat, up: Option<UpArg>) -> anyhow::Result<(C3dPoints, Vec<String>)> {
    match format {
        PointsFormat::C3d => {
            if up.is_some() {
                anyhow::bail!("--up applies to a TRC file only; {} is a C3D file (C3D is Z-up)", path.display());
            }
            Ok((C3dPoints::read(path)?, Vec::new()))
        }
        PointsFormat::Trc => {
            let up = up.map_or(UpAxis::default(), UpAxis::from);
            let points = trc::read(path, up)?;
            let warnings = trc::check_up_axis(&points, up)
                .map(|w| {
                    let hint = w.suggested().map(|s| format!("; give --up {} if it is", s.as_str())).unwrap_or_default();
                    format!("{}: {w}{hint}", path.display())
                })
                .into_iter()
                .collect();
            Ok((points, warnings))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::ValueEnum;

    /// The command line names the up axes as the engine does.
    #[test]
    fn the_command_line_names_are_the_library_names() {
        for &up in UpArg::value_variants() {
            assert_eq!(up.to_possible_value().map(|v| v.get_name().to_string()).as_deref(), Some(UpAxis::from(up).as_str()));
        }
        assert_eq!(UpArg::value_variants().len(), UpAxis::ALL.len());
    }

    #[test]
    fn the_extension_names_the_format() {
        assert_eq!(PointsFormat::of(Path::new("a/walk.TRC")), Some(PointsFormat::Trc));
        assert_eq!(PointsFormat::of(Path::new("walk.c3d")), Some(PointsFormat::C3d));
        assert_eq!(PointsFormat::of(Path::new("take_dir")), None);
    }
}

//! `skelcap track` (in progress).

#[derive(Debug, clap::Args)]
pub struct TrackArgs {}

pub fn run(_args: &TrackArgs) -> anyhow::Result<()> {
    anyhow::bail!("track: not built yet")
}

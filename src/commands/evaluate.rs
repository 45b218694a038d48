//! `skelcap evaluate` (in progress).

#[derive(Debug, clap::Args)]
pub struct EvaluateArgs {}

pub fn run(_args: &EvaluateArgs) -> anyhow::Result<()> {
    anyhow::bail!("evaluate: not built yet")
}

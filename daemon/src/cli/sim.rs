//! Work in progress: replaced by the issue that delivers it.

/// Arguments.
#[derive(clap::Args, Debug)]
pub struct SimArgs {}

/// Runs the subcommand.
pub fn run(_args: SimArgs) -> anyhow::Result<()> {
    anyhow::bail!("not implemented yet")
}

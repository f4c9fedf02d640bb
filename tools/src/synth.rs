//! `tpcn-tools synth`: deterministic synthetic traffic scenes (docs/DATA.md, "Synthetic scenes").

/// Arguments of `tpcn-tools synth`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Number of scenes.
    #[arg(long)]
    pub scenes: usize,
    /// Random seed (same seed, same file).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output dataset file.
    #[arg(long)]
    pub out: std::path::PathBuf,
}

/// Run the subcommand.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("synth: not implemented yet")
}

//! `tpcn-tools import`: real data (Argoverse 1 CSV, Argoverse 2 scenario + map) into the dataset format.

/// Arguments of `tpcn-tools import`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Source format.
    #[arg(value_parser = ["av1", "av2"])]
    pub format: String,
    /// Input: a file or a directory.
    #[arg(long = "in")]
    pub input: std::path::PathBuf,
    /// Output dataset file.
    #[arg(long)]
    pub out: std::path::PathBuf,
}

/// Run the subcommand.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("import: not implemented yet")
}

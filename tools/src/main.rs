use clap::{Parser, Subcommand};

/// tpcn-tools: data import, synthetic scenes, model conversion, evaluation and benchmarks for tpcn.
#[derive(Parser)]
#[command(name = "tpcn-tools", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Generate synthetic traffic scenes with road maps.
    Synth(tpcn_tools::synth::Args),
    /// Import real data (Argoverse 1 CSV, Argoverse 2 scenarios) into the dataset format.
    Import(tpcn_tools::import::Args),
    /// Argoverse metrics (minADE, minFDE, miss rate at K = 1 and 6) of a model or a baseline on a dataset.
    Eval(tpcn_tools::eval::Args),
    /// Forecast one scene: print, print as JSON, or plot the forecasts.
    Predict(tpcn_tools::predict::Args),
    /// Convert exported safetensors weights into a model blob for the core (docs/FORMAT.md).
    Convert(tpcn_tools::convert::Args),
    /// Latency, throughput, MACs and memory of the core engine on a dataset (docs/PERFORMANCE.md).
    Bench(tpcn_tools::bench::Args),
    /// Print a summary of a dataset file (scenes, instances, points by kind).
    Info {
        /// Dataset file (.tpcnd).
        file: std::path::PathBuf,
    },
}

fn main() {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Synth(a) => tpcn_tools::synth::run(a),
        Command::Import(a) => tpcn_tools::import::run(a),
        Command::Eval(a) => tpcn_tools::eval::run(a),
        Command::Predict(a) => tpcn_tools::predict::run(a),
        Command::Convert(a) => tpcn_tools::convert::run(a),
        Command::Bench(a) => tpcn_tools::bench::run(a),
        Command::Info { file } => info(&file),
    };
    if let Err(e) = result {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}

fn info(file: &std::path::Path) -> anyhow::Result<()> {
    let ds = tpcn_tools::dataset::read(file)?;
    let mut kinds = [0usize; 3];
    let mut points = [0usize; 3];
    for scene in &ds.scenes {
        for inst in &scene.instances {
            kinds[inst.kind as usize] += 1;
            points[inst.kind as usize] += inst.points.len();
        }
    }
    println!("{}: {} scenes", file.display(), ds.scenes.len());
    for (k, name) in ["target", "agent", "lane"].iter().enumerate() {
        println!("  {name:<6} instances {:>8}  points {:>10}", kinds[k], points[k]);
    }
    Ok(())
}

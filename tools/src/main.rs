use clap::{Parser, Subcommand};

// Worked examples at the end of each `--help`, run from the repository root (docs/TOOLS.md shows their output).
const EX_TOP: &str = "\
Examples (from the repository root; `tpcn-tools` is `cargo run --release -p tpcn-tools --`):
  tpcn-tools predict --model models/default.tpcn --scene tests/fixtures/av1/3463.csv --plot forecast.png
  tpcn-tools inspect models/default.tpcn
  tpcn-tools eval --model models/default.tpcn --data tests/fixtures/av1_val.tpcnd

Exit codes: 0 success, 1 error (one line on stderr naming the file), 2 usage error. docs/TOOLS.md has every command.";
const EX_SYNTH: &str = "\
Example:
  tpcn-tools synth --scenes 100 --seed 7 --out synth.tpcnd
  tpcn-tools info synth.tpcnd";
const EX_IMPORT: &str = "\
Examples:
  tpcn-tools import av1 --in tests/fixtures/av1/3463.csv --in tests/fixtures/av1/3553.csv --out av1_val.tpcnd
  tpcn-tools import av1 --in tests/fixtures/av1 --out av1_all.tpcnd
  tpcn-tools import av2 --in tests/fixtures/av2/0a0a2bb7-c4f4-44cd-958a-9ee15cb34aca --out av2.tpcnd";
const EX_EVAL: &str = "\
Examples:
  tpcn-tools eval --model models/default.tpcn --data tests/fixtures/av1_val.tpcnd --plot-dir eval-plots --plot-n 1
  tpcn-tools eval --baseline cv --data tests/fixtures/av1_val.tpcnd --json";
const EX_PREDICT: &str = "\
Examples:
  tpcn-tools predict --model models/default.tpcn --scene tests/fixtures/av1/3463.csv --plot forecast.png
  tpcn-tools predict --model models/default.tpcn --scene tests/fixtures/av1_val.tpcnd --index 1 --json";
const EX_CONVERT: &str = "\
Examples (int8 needs calibration scenes: import some training data first):
  tpcn-tools convert --weights models/av1-agents.safetensors --out av1-f32.tpcn --precision f32
  tpcn-tools import av1 --in tests/fixtures/av1/1554.csv --out calib.tpcnd
  tpcn-tools convert --weights models/av1-agents.safetensors --out av1-int8.tpcn --precision int8 --calib calib.tpcnd
  tpcn-tools inspect av1-int8.tpcn";
const EX_BENCH: &str = "\
Example:
  tpcn-tools bench --model models/default.tpcn --data tests/fixtures/av1_val.tpcnd --clock cpu --passes 20";
const EX_INSPECT: &str = "\
Examples:
  tpcn-tools inspect models/default.tpcn
  tpcn-tools inspect models/default.tpcn --json

A blob the core rejects (bad checksum, truncated, bad tensor) is still shown as far as it can be read; the command
then fails with the reason (exit code 1).";
const EX_INFO: &str = "\
Example:
  tpcn-tools info tests/fixtures/av1_val.tpcnd";

/// tpcn-tools: data import, synthetic scenes, model conversion, evaluation and benchmarks for tpcn.
#[derive(Parser)]
#[command(name = "tpcn-tools", version, about, after_help = EX_TOP)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Generate synthetic traffic scenes with road maps.
    #[command(after_help = EX_SYNTH)]
    Synth(tpcn_tools::synth::Args),
    /// Import real data (Argoverse 1 CSV, Argoverse 2 scenarios) into the dataset format.
    #[command(after_help = EX_IMPORT)]
    Import(tpcn_tools::import::Args),
    /// Argoverse metrics (minADE, minFDE, miss rate at K = 1 and 6) of a model or a baseline on a dataset.
    #[command(after_help = EX_EVAL)]
    Eval(tpcn_tools::eval::Args),
    /// Forecast one scene: print, print as JSON, or plot the forecasts.
    #[command(after_help = EX_PREDICT)]
    Predict(tpcn_tools::predict::Args),
    /// Convert exported safetensors weights into a model blob for the core (docs/FORMAT.md).
    #[command(after_help = EX_CONVERT)]
    Convert(tpcn_tools::convert::Args),
    /// Latency, throughput, MACs and memory of the core engine on a dataset (docs/PERFORMANCE.md).
    #[command(after_help = EX_BENCH)]
    Bench(tpcn_tools::bench::Args),
    /// Everything about a model blob: format, precision, config, tensors and scales, checksum, engine memory, MACs.
    #[command(after_help = EX_INSPECT)]
    Inspect(tpcn_tools::inspect::Args),
    /// Print a summary of a dataset file (scenes, instances, points by kind); for a model blob see `inspect`.
    #[command(after_help = EX_INFO)]
    Info {
        /// Dataset file (.tpcnd).
        file: std::path::PathBuf,
    },
}

/// Exit codes (docs/TOOLS.md): 0 success, 1 an error in a file, the data or the model (one line on stderr naming
/// the file), 2 a usage error (clap), 101 an internal error (a bug: one line on stderr, please report it).
const EXIT_ERROR: i32 = 1;

fn main() {
    // A panic is a bug; say so in one line, without a backtrace dump (the exit code stays Rust's 101).
    std::panic::set_hook(Box::new(|info| {
        let msg = info
            .payload()
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| info.payload().downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "unknown panic".into());
        // The reader of our output went away (`tpcn-tools ... | head`): nothing is wrong, stop quietly.
        if msg.starts_with("failed printing to stdout") && msg.contains("Broken pipe") {
            std::process::exit(0);
        }
        let at = info.location().map(|l| format!(" at {}:{}", l.file(), l.line())).unwrap_or_default();
        eprintln!("error: internal error (a bug in tpcn-tools, please report it): {msg}{at}");
    }));
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Synth(a) => tpcn_tools::synth::run(a),
        Command::Import(a) => tpcn_tools::import::run(a),
        Command::Eval(a) => tpcn_tools::eval::run(a),
        Command::Predict(a) => tpcn_tools::predict::run(a),
        Command::Convert(a) => tpcn_tools::convert::run(a),
        Command::Bench(a) => tpcn_tools::bench::run(a),
        Command::Inspect(a) => tpcn_tools::inspect::run(a),
        Command::Info { file } => info(&file),
    };
    if let Err(e) = result {
        eprintln!("error: {e:#}");
        std::process::exit(EXIT_ERROR);
    }
}

fn info(file: &std::path::Path) -> anyhow::Result<()> {
    use std::io::Read;
    let mut magic = [0u8; 8];
    if std::fs::File::open(file).and_then(|mut f| f.read_exact(&mut magic)).is_ok() && magic == tpcn::blob::MAGIC {
        anyhow::bail!("{}: a model blob, not a dataset file: `tpcn-tools inspect` describes models", file.display());
    }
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

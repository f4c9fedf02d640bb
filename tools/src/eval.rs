//! `tpcn-tools eval`: Argoverse metrics of a model (or the constant-velocity baseline) on a dataset file or a
//! directory of Argoverse 1 CSV files (docs/EVAL.md).

use std::io::IsTerminal;
use std::path::{Path, PathBuf};

use crate::dataset::{self, Scene};
use crate::import::{self, av1::Split};
use crate::metrics::{self, Accumulator, Metrics};
use crate::predict::{Baseline, Forecaster};

/// Arguments of `tpcn-tools eval`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Model file (`.tpcn`, from `tpcn-tools convert`).
    #[arg(long, required_unless_present = "baseline", conflicts_with = "baseline")]
    pub model: Option<PathBuf>,
    /// Evaluate a baseline instead of a model: `cv` = constant velocity (docs/EVAL.md).
    #[arg(long, value_enum)]
    pub baseline: Option<Baseline>,
    /// A dataset file (`.tpcnd`) or a directory of Argoverse 1 `<n>.csv` files.
    #[arg(long)]
    pub data: PathBuf,
    /// For a CSV directory: which files, by numeric name (train = all but the last 500, val = the last 500).
    #[arg(long, value_enum, default_value_t = Split::All)]
    pub split: Split,
    /// Print exactly one JSON object instead of the table.
    #[arg(long)]
    pub json: bool,
}

/// The scenes to evaluate and how many files a CSV import skipped.
pub struct Data {
    /// The scenes.
    pub scenes: Vec<Scene>,
    /// CSV files of the split that were not imported (0 for a dataset file).
    pub skipped: usize,
}

/// Load a dataset file, or import the `split` of a directory of Argoverse 1 CSV files. Files the importer skips are
/// reported on stderr.
pub fn load(path: &Path, split: Split) -> anyhow::Result<Data> {
    if path.is_dir() {
        let (ds, report) = import::import_av1(&[path.to_path_buf()], Some(split)).map_err(flat)?;
        let skipped = report.as_ref().map_or(0, |r| r.skipped.len());
        if let Some(r) = report.filter(|r| !r.skipped.is_empty() || !r.warnings.is_empty()) {
            eprintln!("warning: {}", r.summary(5));
        }
        return Ok(Data { scenes: ds.scenes, skipped });
    }
    if split != Split::All {
        anyhow::bail!(
            "{}: --split {} applies to a directory of CSV files; a dataset file is evaluated whole",
            path.display(),
            split.name()
        );
    }
    Ok(Data { scenes: dataset::read(path).map_err(flat)?.scenes, skipped: 0 })
}

/// One line for an error whose message already names its cause (the dataset and import errors carry their I/O
/// cause both in the message and as `source`; `{:#}` would print it twice).
pub(crate) fn flat(e: impl std::fmt::Display) -> anyhow::Error {
    anyhow::anyhow!("{e}")
}

/// Forecast every scene and compute the metrics. `progress` is called after each scene.
///
/// Errors name the file (`label`), the scene index and id, and what is wrong.
pub fn evaluate(
    fc: &mut Forecaster,
    scenes: &[Scene],
    label: &str,
    mut progress: impl FnMut(),
) -> anyhow::Result<Metrics> {
    let mut acc = Accumulator::default();
    for (si, scene) in scenes.iter().enumerate() {
        let at = || format!("{label}: scene {si} (id {})", scene.id);
        let target = scene.target().ok_or_else(|| anyhow::anyhow!("{}: no single target", at()))?;
        let forecast = fc.forecast(scene).map_err(|e| anyhow::anyhow!("{}: {e}", at()))?;
        let t = forecast.target().ok_or_else(|| anyhow::anyhow!("{}: the forecast has no target", at()))?;
        let modes: Vec<&[[f64; 2]]> = t.modes.iter().map(|m| m.trajectory.as_slice()).collect();
        let m = metrics::scene_metrics(&modes, target).map_err(|e| anyhow::anyhow!("{}: {e}", at()))?;
        acc.add(&m);
        progress();
    }
    acc.finish().ok_or_else(|| anyhow::anyhow!("{label}: no scene to evaluate"))
}

/// The JSON output of `eval`.
#[derive(serde::Serialize)]
struct JsonOut {
    #[serde(flatten)]
    metrics: Metrics,
    model: String,
    data: String,
    split: &'static str,
    precision: &'static str,
    skipped_files: usize,
}

/// Run the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    let mut fc = Forecaster::open(args.model.as_deref(), args.baseline)?;
    let data = load(&args.data, args.split)?;
    let label = args.data.display().to_string();
    let bar = (!args.json && std::io::stderr().is_terminal()).then(|| {
        let b = indicatif::ProgressBar::new(data.scenes.len() as u64);
        if let Ok(style) = indicatif::ProgressStyle::with_template("eval {bar:40} {pos}/{len} scenes ({eta})") {
            b.set_style(style);
        }
        b
    });
    let result = evaluate(&mut fc, &data.scenes, &label, || {
        if let Some(b) = &bar {
            b.inc(1);
        }
    });
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    let m = result?;
    if args.json {
        let out = JsonOut {
            metrics: m,
            model: fc.name(),
            data: label,
            split: args.split.name(),
            precision: fc.precision(),
            skipped_files: data.skipped,
        };
        println!("{}", serde_json::to_string(&out)?);
        return Ok(());
    }
    println!("model      {}", fc.name());
    println!(
        "data       {label}{}",
        if args.data.is_dir() { format!(" (split {})", args.split.name()) } else { String::new() }
    );
    println!("precision  {}", fc.precision());
    println!(
        "scenes     {}{}",
        m.scenes,
        if data.skipped > 0 { format!(" ({} files skipped)", data.skipped) } else { String::new() }
    );
    println!("{:<8} {:>10} {:>10}", "", "K=1", "K=6");
    println!("{:<8} {:>10.4} {:>10.4}", "minADE", m.min_ade1, m.min_ade6);
    println!("{:<8} {:>10.4} {:>10.4}", "minFDE", m.min_fde1, m.min_fde6);
    println!("{:<8} {:>10.4} {:>10.4}", "MR", m.mr1, m.mr6);
    Ok(())
}

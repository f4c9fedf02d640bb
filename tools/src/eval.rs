//! `tpcn-tools eval`: Argoverse metrics of a model (or the constant-velocity baseline) on a dataset file or a
//! directory of Argoverse 1 CSV files (docs/EVAL.md).

use std::path::{Path, PathBuf};

use crate::dataset::{self, Scene};
use crate::error::flat;
use crate::import::{self, av1::Split};
use crate::metrics::{self, Accumulator, Metrics};
use crate::predict::{Baseline, Forecaster};
use crate::reliability::{Calibration, Reliability};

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
    /// Draw the best, median and worst scenes by the target's minFDE6 into this directory (created if missing) as
    /// `best_<rank>_scene<id>.png`, `median_<rank>_scene<id>.png`, `worst_<rank>_scene<id>.png`.
    #[arg(long)]
    pub plot_dir: Option<PathBuf>,
    /// With `--plot-dir`: how many scenes of each group (best, median, worst).
    #[arg(long, default_value_t = 3, requires = "plot_dir", value_parser = clap::value_parser!(u64).range(1..=1000))]
    pub plot_n: u64,
    /// Also measure stability: move every observed input coordinate by uniform noise of +-MM millimetres and report
    /// how far the target's forecast moves (docs/EVAL.md, "Stability").
    #[arg(long, value_name = "MM")]
    pub jitter: Option<f64>,
    /// With `--jitter`: perturbed forecasts per scene.
    #[arg(long, default_value_t = 8, requires = "jitter", value_parser = clap::value_parser!(u64).range(1..=1000))]
    pub draws: u64,
    /// With `--jitter`: measure on the first N scenes only (0: all).
    #[arg(long, default_value_t = 0, requires = "jitter")]
    pub jitter_scenes: usize,
    /// With `--jitter`: seed of the noise.
    #[arg(long, default_value_t = 0, requires = "jitter")]
    pub seed: u64,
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

/// The result of [`evaluate`].
#[derive(Debug, Clone, PartialEq)]
pub struct Evaluation {
    /// The dataset-level metrics.
    pub metrics: Metrics,
    /// The target's minFDE6 of each scene, in scene order, m.
    pub min_fde6: Vec<f64>,
    /// How often the top-ranked mode is the best, and the calibration of the mode probabilities
    /// ([`crate::reliability`]).
    pub calibration: Calibration,
    /// Agents not forecast, summed over the scenes: every point of theirs outside the crop (docs/ENGINE.md).
    pub agents_not_forecast: usize,
}

/// Forecast every scene and compute the metrics. `progress` is called after each scene.
///
/// Errors name the file (`label`), the scene index and id, and what is wrong.
pub fn evaluate(
    fc: &mut Forecaster,
    scenes: &[Scene],
    label: &str,
    mut progress: impl FnMut(),
) -> anyhow::Result<Evaluation> {
    let mut acc = Accumulator::default();
    let mut rel = Reliability::default();
    let mut min_fde6 = Vec::with_capacity(scenes.len());
    let mut agents_not_forecast = 0;
    for (si, scene) in scenes.iter().enumerate() {
        let at = || format!("{label}: scene {si} (id {})", scene.id);
        let target = scene.target().ok_or_else(|| anyhow::anyhow!("{}: no single target", at()))?;
        let forecast = fc.forecast(scene).map_err(|e| anyhow::anyhow!("{}: {e}", at()))?;
        let t = forecast.target().ok_or_else(|| anyhow::anyhow!("{}: the forecast has no target", at()))?;
        let in_scene = scene.instances.iter().filter(|i| i.kind != dataset::Kind::Lane).count();
        agents_not_forecast += in_scene.saturating_sub(forecast.agents.len());
        let modes: Vec<&[[f64; 2]]> = t.modes.iter().map(|m| m.trajectory.as_slice()).collect();
        let m = metrics::scene_metrics(&modes, target).map_err(|e| anyhow::anyhow!("{}: {e}", at()))?;
        acc.add(&m);
        let prob: Vec<f32> = t.modes.iter().map(|x| x.probability.unwrap_or(0.0) as f32).collect();
        let fde: Vec<f64> = m.modes.iter().map(|e| e.fde).collect();
        rel.add(&prob, &fde);
        min_fde6.push(m.at[1].min_fde);
        progress();
    }
    let metrics = acc.finish().ok_or_else(|| anyhow::anyhow!("{label}: no scene to evaluate"))?;
    let calibration = rel.finish().ok_or_else(|| anyhow::anyhow!("{label}: no scene to evaluate"))?;
    Ok(Evaluation { metrics, min_fde6, calibration, agents_not_forecast })
}

/// One picture of `eval --plot-dir`.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Plot {
    /// `best`, `median` or `worst`.
    pub group: &'static str,
    /// 1-based rank within the group: best 1 is the lowest minFDE6, worst 1 the highest, median 1..N in
    /// ascending order around the middle.
    pub rank: usize,
    /// Index of the scene in the data.
    pub index: usize,
    /// The scene's id.
    pub scene_id: i64,
    /// The target's minFDE6, m.
    pub min_fde6: f64,
    /// The PNG file written.
    pub file: String,
}

/// Which scenes `--plot-dir` draws: the `n` best, `n` median and `n` worst by `min_fde6` (ascending, ties by
/// index), as (group, rank, scene index). With fewer than `3 n` scenes the groups overlap; every group still has
/// `min(n, scenes)` entries.
pub fn plot_selection(min_fde6: &[f64], n: usize) -> Vec<(&'static str, usize, usize)> {
    let mut order: Vec<usize> = (0..min_fde6.len()).collect();
    order.sort_by(|&a, &b| min_fde6[a].total_cmp(&min_fde6[b]).then(a.cmp(&b)));
    let len = order.len();
    let n = n.min(len);
    let mid = (len - n) / 2;
    let mut out = Vec::with_capacity(3 * n);
    out.extend(order.iter().take(n).enumerate().map(|(r, &i)| ("best", r + 1, i)));
    out.extend(order.iter().skip(mid).take(n).enumerate().map(|(r, &i)| ("median", r + 1, i)));
    out.extend(order.iter().rev().take(n).enumerate().map(|(r, &i)| ("worst", r + 1, i)));
    out
}

/// Draw the selected scenes ([`plot_selection`]) into `dir` (created if missing).
fn plots(fc: &mut Forecaster, scenes: &[Scene], ev: &Evaluation, dir: &Path, n: usize) -> anyhow::Result<Vec<Plot>> {
    std::fs::create_dir_all(dir).map_err(|e| anyhow::anyhow!("{}: cannot create the directory: {e}", dir.display()))?;
    let mut out = Vec::new();
    for (group, rank, index) in plot_selection(&ev.min_fde6, n) {
        let scene = &scenes[index];
        let file = dir.join(format!("{group}_{rank}_scene{}.png", scene.id));
        // `evaluate` forecast every scene already; the same forecaster gives the same forecast again
        let forecast = fc.forecast(scene).map_err(|e| anyhow::anyhow!("scene {index} (id {}): {e}", scene.id))?;
        crate::plot::draw(&file, scene, &forecast)?;
        out.push(Plot {
            group,
            rank,
            index,
            scene_id: scene.id,
            min_fde6: ev.min_fde6[index],
            file: file.display().to_string(),
        });
    }
    Ok(out)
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
    /// Agents not forecast (outside the crop), summed over the scenes.
    agents_not_forecast: usize,
    /// The top mode's hit rate and the probabilities' calibration (`ece` null without mode scores).
    calibration: Calibration,
    /// The pictures of `--plot-dir` (absent without it).
    #[serde(skip_serializing_if = "Option::is_none")]
    plots: Option<Vec<Plot>>,
    /// `--jitter` (absent without it).
    #[serde(skip_serializing_if = "Option::is_none")]
    stability: Option<crate::jitter::Stability>,
}

/// Run the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    crate::progress::set_quiet(args.json);
    let mut fc = Forecaster::open(args.model.as_deref(), args.baseline)?;
    let data = load(&args.data, args.split)?;
    let label = args.data.display().to_string();
    let bar = crate::progress::bar(data.scenes.len() as u64, "eval", "scenes", args.json);
    let result = evaluate(&mut fc, &data.scenes, &label, || bar.inc(1));
    bar.finish_and_clear();
    let ev = result?;
    let plots = match &args.plot_dir {
        Some(dir) => Some(plots(&mut fc, &data.scenes, &ev, dir, args.plot_n as usize)?),
        None => None,
    };
    let stability = match args.jitter {
        Some(mm) if !(mm.is_finite() && mm >= 0.0) => anyhow::bail!("--jitter {mm}: not a finite size >= 0 mm"),
        Some(mm) => {
            let n = if args.jitter_scenes == 0 { data.scenes.len() } else { args.jitter_scenes.min(data.scenes.len()) };
            let bar = crate::progress::bar(n as u64, "jitter", "scenes", args.json);
            let r =
                crate::jitter::measure(&mut fc, &data.scenes[..n], mm, args.draws as usize, args.seed, || bar.inc(1));
            bar.finish_and_clear();
            Some(r.map_err(|e| anyhow::anyhow!("{label}: {e}"))?)
        }
        None => None,
    };
    let m = ev.metrics;
    if args.json {
        let out = JsonOut {
            metrics: m,
            model: fc.name(),
            data: label,
            split: args.split.name(),
            precision: fc.precision(),
            skipped_files: data.skipped,
            agents_not_forecast: ev.agents_not_forecast,
            calibration: ev.calibration.clone(),
            plots,
            stability,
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
    let c = &ev.calibration;
    match c.ece {
        Some(e) => println!(
            "ranking    top mode is the best of the K in {:.1} % of scenes; probabilities: ECE {e:.4} ({} bins)",
            100.0 * c.top_is_best,
            c.bins.len()
        ),
        None => println!(
            "ranking    top mode is the best of the K in {:.1} % of scenes; no probabilities",
            100.0 * c.top_is_best
        ),
    }
    if let Some(s) = &stability {
        println!(
            "jitter     +-{} mm, {} scenes x {} draws: top-mode endpoint moves {:.3} m mean, {:.3} m p99; mode set \
             (Hausdorff) {:.3} m mean, {:.3} m p99; top mode changes in {:.2} % of draws",
            s.mm,
            s.scenes,
            s.draws,
            s.top_move_mean,
            s.top_move_p99,
            s.set_move_mean,
            s.set_move_p99,
            100.0 * s.top_change
        );
    }
    for p in plots.iter().flatten() {
        println!(
            "wrote {} ({} {}: scene {} (id {}), minFDE6 {:.3} m)",
            p.file, p.group, p.rank, p.index, p.scene_id, p.min_fde6
        );
    }
    Ok(())
}

//! `tpcn-tools predict`: forecast one scene with a model (or the constant-velocity baseline), print the best mode of
//! every forecast agent, or everything as JSON, and optionally draw it ([`crate::plot`]).
//!
//! [`Forecaster`] is the one place that turns a scene into forecasts; `eval` uses it too.

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use crate::dataset::{self, Kind, Scene, HISTORY, HORIZON};
use crate::error::flat;
pub use crate::forecast::{AgentForecast, Mode, SceneForecast};
use crate::metrics;

/// Arguments of `tpcn-tools predict`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Model file (`.tpcn`, from `tpcn-tools convert`).
    #[arg(long, required_unless_present = "baseline", conflicts_with = "baseline")]
    pub model: Option<PathBuf>,
    /// Forecast with a baseline instead of a model: `cv` = constant velocity (docs/EVAL.md).
    #[arg(long, value_enum)]
    pub baseline: Option<Baseline>,
    /// The scene: a dataset file (`.tpcnd`), an Argoverse 1 CSV file or an Argoverse 2 scenario folder.
    #[arg(long)]
    pub scene: PathBuf,
    /// Which scene of a dataset file (0-based).
    #[arg(long, default_value_t = 0)]
    pub index: usize,
    /// Draw the scene and the forecasts into this PNG file.
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// Print one JSON object with every agent, mode, trajectory, displacement and probability.
    #[arg(long)]
    pub json: bool,
}

/// A forecaster that needs no model.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Baseline {
    /// Constant velocity: the mean velocity over the last 5 observed frames, extrapolated (one mode).
    Cv,
}

/// The engine and the scene buffer of the model path. Both are large (docs/ENGINE.md) and `const`-constructible,
/// so they live in statics (`.bss`), never on the stack; one forecast runs at a time.
pub(crate) static ENGINE: Mutex<tpcn::Engine> = Mutex::new(tpcn::Engine::new());
static SCENE: Mutex<tpcn::Scene> = Mutex::new(tpcn::Scene::new());

/// Something that forecasts scenes.
pub enum Forecaster {
    /// The constant-velocity baseline ([`metrics::constant_velocity`]) for the target and every agent.
    ConstantVelocity,
    /// A model blob run by the core engine ([`tpcn::Engine`]).
    Model {
        /// The model file.
        path: PathBuf,
        /// The validated model. Its bytes are leaked: one model per process, alive until it exits.
        model: Box<tpcn::Model<'static>>,
    },
}

impl Forecaster {
    /// Open the model file, or take the baseline (exactly one of them is given; clap enforces it).
    ///
    /// The model is validated ([`tpcn::Model::from_bytes`]) and checked against the engine's capacities here, so
    /// a bad file fails before any scene is read.
    pub fn open(model: Option<&Path>, baseline: Option<Baseline>) -> anyhow::Result<Forecaster> {
        match (model, baseline) {
            (None, Some(Baseline::Cv)) => Ok(Forecaster::ConstantVelocity),
            (Some(path), None) => {
                let bytes = std::fs::read(path).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                let model = tpcn::Model::from_bytes(bytes).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
                ENGINE
                    .lock()
                    .unwrap_or_else(|e| e.into_inner())
                    .check(&model)
                    .map_err(|e| anyhow::anyhow!("{}: the model does not fit the engine: {e}", path.display()))?;
                Ok(Forecaster::Model { path: path.to_path_buf(), model: Box::new(model) })
            }
            _ => anyhow::bail!("give exactly one of --model and --baseline"),
        }
    }

    /// What forecasts: `cv` or the model file.
    pub fn name(&self) -> String {
        match self {
            Forecaster::ConstantVelocity => "cv".into(),
            Forecaster::Model { path, .. } => path.display().to_string(),
        }
    }

    /// The arithmetic the forecasts are computed in: `f64` for the baseline; for a model the storage of its
    /// weight matrices (`f32` or `f16`; activations are f32, docs/MODEL.md).
    pub fn precision(&self) -> &'static str {
        match self {
            Forecaster::ConstantVelocity => "f64",
            Forecaster::Model { model, .. } => match model.head.fc1.weight.dtype() {
                tpcn::kernels::DType::F32 => "f32",
                tpcn::kernels::DType::F16 => "f16",
                tpcn::kernels::DType::I8 | tpcn::kernels::DType::I32 => "int8",
            },
        }
    }

    /// Forecast one scene. The error says what is wrong with it (the caller adds file and scene).
    pub fn forecast(&mut self, scene: &Scene) -> Result<SceneForecast, String> {
        match self {
            Forecaster::ConstantVelocity => {
                let mut agents = Vec::new();
                // Target first, then the other agents in scene order (the engine's output order).
                let order = scene
                    .instances
                    .iter()
                    .enumerate()
                    .filter(|(_, i)| i.kind == Kind::Target)
                    .chain(scene.instances.iter().enumerate().filter(|(_, i)| i.kind == Kind::Agent));
                for (ii, inst) in order {
                    let trajectory =
                        metrics::constant_velocity(&inst.points).map_err(|e| format!("instance {ii}: {e}"))?;
                    agents.push(AgentForecast {
                        instance: ii,
                        track: inst.track,
                        kind: inst.kind,
                        modes: vec![Mode { trajectory, displacement: None, probability: None }],
                    });
                }
                Ok(SceneForecast { agents })
            }
            Forecaster::Model { model, .. } => {
                let mut engine = ENGINE.lock().unwrap_or_else(|e| e.into_inner());
                let mut core = SCENE.lock().unwrap_or_else(|e| e.into_inner());
                scene.load_into(&mut *core).map_err(|e| e.to_string())?;
                let scores = model.config().mode_scores;
                let pred = engine.predict(model, &core).map_err(|e| e.to_string())?;
                let agents = pred
                    .agents
                    .iter()
                    .map(|a| AgentForecast {
                        instance: a.instance as usize,
                        track: a.track,
                        kind: core.instances().get(a.instance as usize).map_or(Kind::Agent, |i| i.kind.into()),
                        modes: a
                            .world()
                            .iter()
                            .zip(a.disp())
                            .zip(a.prob())
                            .map(|((w, &d), &p)| Mode {
                                trajectory: w.to_vec(),
                                displacement: Some(f64::from(d)),
                                probability: scores.then_some(f64::from(p)),
                            })
                            .collect(),
                    })
                    .collect();
                Ok(SceneForecast { agents })
            }
        }
    }
}

/// Read the scene to forecast: scene `index` of a dataset file, an Argoverse 1 CSV file (`*.csv`), or an
/// Argoverse 2 scenario folder (a directory).
pub fn load_scene(path: &Path, index: usize) -> anyhow::Result<Scene> {
    load_scene_ids(path, index).map(|(s, _)| s)
}

/// [`load_scene`], with the original `TRACK_ID` of each track number for an Argoverse 1 CSV file (of any name;
/// the scene id is the file's number, or 0 for a name that is not one).
pub fn load_scene_ids(path: &Path, index: usize) -> anyhow::Result<(Scene, Option<Vec<String>>)> {
    if path.is_file() && path.extension().is_some_and(|e| e.eq_ignore_ascii_case("csv")) {
        let (scene, ids) = crate::import::av1::read_any_name(path).map_err(flat)?;
        if index != 0 {
            anyhow::bail!("{}: --index {index} is out of range: the CSV file has 1 scene(s)", path.display());
        }
        return Ok((scene, Some(ids)));
    }
    let (mut scenes, what) = if path.is_dir() {
        (crate::import::import_av2(&[path.to_path_buf()]).map_err(flat)?.scenes, "scenario folder")
    } else {
        (dataset::read(path).map_err(flat)?.scenes, "dataset")
    };
    if index >= scenes.len() {
        anyhow::bail!("{}: --index {index} is out of range: the {what} has {} scene(s)", path.display(), scenes.len());
    }
    Ok((scenes.swap_remove(index), None))
}

/// One agent of the JSON output.
#[derive(serde::Serialize)]
struct JsonAgent<'a> {
    #[serde(flatten)]
    forecast: &'a AgentForecast,
    /// The original `TRACK_ID` of an Argoverse 1 CSV file (`track` is its number in the file: the order of
    /// first appearance); absent for other scenes.
    #[serde(skip_serializing_if = "Option::is_none")]
    track_id: Option<&'a str>,
    /// Ground-truth future (frame, x, y) where the scene has it.
    ground_truth: Vec<(i32, f64, f64)>,
}

/// The JSON output of `predict`.
#[derive(serde::Serialize)]
struct JsonOut<'a> {
    model: String,
    precision: &'static str,
    file: String,
    index: usize,
    scene_id: i64,
    scene_name: &'a str,
    /// Frames of the trajectory points.
    frames: [i32; 2],
    agents: Vec<JsonAgent<'a>>,
    /// Agents of the scene not forecast: every point of theirs outside the crop (docs/ENGINE.md).
    agents_not_forecast: usize,
}

/// Run the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    let (scene, ids) = load_scene_ids(&args.scene, args.index)?;
    let id_of = |track: i64| ids.as_ref().and_then(|v| usize::try_from(track).ok().and_then(|t| v.get(t)));
    let mut fc = Forecaster::open(args.model.as_deref(), args.baseline)?;
    let forecast = fc
        .forecast(&scene)
        .map_err(|e| anyhow::anyhow!("{}: scene {} (id {}): {e}", args.scene.display(), args.index, scene.id))?;
    if let Some(png) = &args.plot {
        crate::plot::draw(png, &scene, &forecast).map_err(|e| anyhow::anyhow!("--plot {e}"))?;
    }
    let not_forecast = scene.instances.iter().filter(|i| i.kind != Kind::Lane).count() - forecast.agents.len();
    if args.json {
        let out = JsonOut {
            model: fc.name(),
            precision: fc.precision(),
            file: args.scene.display().to_string(),
            index: args.index,
            scene_id: scene.id,
            scene_name: &scene.name,
            frames: [HISTORY, HISTORY + HORIZON - 1],
            agents: forecast
                .agents
                .iter()
                .map(|a| JsonAgent {
                    forecast: a,
                    track_id: id_of(a.track).map(String::as_str),
                    ground_truth: scene
                        .instances
                        .get(a.instance)
                        .map(|i| i.future.iter().map(|p| (p.frame, p.x, p.y)).collect())
                        .unwrap_or_default(),
                })
                .collect(),
            agents_not_forecast: not_forecast,
        };
        let json = serde_json::to_string(&out)?;
        writeln!(std::io::stdout().lock(), "{json}")
            .map_err(|e| anyhow::anyhow!("stdout: cannot write the JSON: {e}"))?;
        return Ok(());
    }
    println!(
        "{} scene {} (id {}{}): {} agents forecast by {}, {not_forecast} not (outside the crop)",
        args.scene.display(),
        args.index,
        scene.id,
        if scene.name.is_empty() { String::new() } else { format!(", {}", scene.name) },
        forecast.agents.len(),
        fc.name()
    );
    // an AV1 CSV's TRACK_IDs are 36 characters
    let w = ids.as_ref().map_or(10, |v| v.iter().map(String::len).max().unwrap_or(10).max(10));
    println!(
        "{:>w$}  {:<6}  {:>14}  {:>14}  {:>12}  {:>7}",
        "track", "kind", "end x (m)", "end y (m)", "displ. (m)", "prob."
    );
    for a in &forecast.agents {
        let Some(best) = a.modes.first() else { continue };
        let end = best.trajectory.last().copied().unwrap_or([f64::NAN, f64::NAN]);
        let disp = best.displacement.map(|d| format!("{d:.3}")).unwrap_or_else(|| "-".into());
        let prob = best.probability.map(|p| format!("{p:.3}")).unwrap_or_else(|| "-".into());
        let kind = if a.kind == Kind::Target { "target" } else { "agent" };
        let track = id_of(a.track).cloned().unwrap_or_else(|| a.track.to_string());
        println!("{track:>w$}  {kind:<6}  {:>14.3}  {:>14.3}  {disp:>12}  {prob:>7}", end[0], end[1]);
    }
    if let Some(png) = &args.plot {
        eprintln!("wrote {}", png.display());
    }
    Ok(())
}

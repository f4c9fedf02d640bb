//! Parity of the Rust core with the PyTorch reference: every golden file under `tests/golden/` (written by
//! `tools/reference/golden.py`, layout in `tests/golden/README.md`) is replayed through `tpcn-tools convert` and
//! `tpcn::Engine`, and every stored value is compared: preprocessing exactly (positions, instance indices, key
//! frames, origin, rotation, crop count, forecast agents, anchors), features, every block's spatial and temporal
//! output, the head's history input (`head_history`), `disp`, the mode probabilities (`mode_scores`), local and
//! world trajectories within MODEL.md's tolerance (1e-4 relative, or 1e-3 m). The same
//! with f16 weights is measured and bounded. Run with `--nocapture` for the per-block error table.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use safetensors::tensor::Dtype;
use safetensors::SafeTensors;
use tpcn::blob::Precision;
use tpcn::{Engine, Kind, Model, Observer, Point, Scene, Tap};
use tpcn_tools::dataset;

static ENGINE: Mutex<Engine> = Mutex::new(Engine::new());
static SCENE: Mutex<Scene> = Mutex::new(Scene::new());

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

struct Golden<'a>(SafeTensors<'a>);
impl Golden<'_> {
    fn raw(&self, name: &str) -> (Vec<usize>, Dtype, Vec<u8>) {
        let t = self.0.tensor(name).unwrap_or_else(|_| panic!("golden lacks {name}"));
        (t.shape().to_vec(), t.dtype(), t.data().to_vec())
    }
    fn f32(&self, name: &str) -> (Vec<usize>, Vec<f32>) {
        let (s, d, b) = self.raw(name);
        assert_eq!(d, Dtype::F32, "{name}");
        (s, b.chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().unwrap())).collect())
    }
    fn f64(&self, name: &str) -> Vec<f64> {
        let (_, d, b) = self.raw(name);
        assert_eq!(d, Dtype::F64, "{name}");
        b.chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().unwrap())).collect()
    }
    fn int(&self, name: &str) -> Vec<i64> {
        let (_, d, b) = self.raw(name);
        match d {
            Dtype::I32 => b.chunks_exact(4).map(|c| i32::from_le_bytes(c.try_into().unwrap()) as i64).collect(),
            Dtype::I64 => b.chunks_exact(8).map(|c| i64::from_le_bytes(c.try_into().unwrap())).collect(),
            other => panic!("{name}: {other:?}"),
        }
    }
}

#[derive(Default)]
struct Collect(HashMap<Tap, BTreeMap<usize, Vec<f32>>>);
impl Observer for Collect {
    fn row(&mut self, tap: Tap, index: usize, values: &[f32]) {
        if matches!(tap, Tap::Input | Tap::Spatial(_) | Tap::Temporal(_) | Tap::HeadHistory) {
            self.0.entry(tap).or_default().insert(index, values.to_vec());
        }
    }
}

/// Max absolute error and max error relative to max(|expected|, 1) (the MODEL.md tolerance reads `rel <= 1e-4`).
#[derive(Default, Clone, Copy, Debug)]
struct Err2 {
    abs: f64,
    rel: f64,
}
impl Err2 {
    fn add(&mut self, got: f64, want: f64) {
        let d = (got - want).abs();
        self.abs = self.abs.max(d);
        self.rel = self.rel.max(d / want.abs().max(1.0));
    }
}

fn to_kind(k: dataset::Kind) -> Kind {
    match k {
        dataset::Kind::Target => Kind::Target,
        dataset::Kind::Agent => Kind::Agent,
        dataset::Kind::Lane => Kind::Lane,
    }
}

/// Errors per quantity name, over all scenes of one golden file.
type Report = BTreeMap<String, Err2>;

/// The report and the scenes whose preprocessing differs from the golden file (a stale golden file, written
/// before its fixture changed, shows up here too: `tools/reference/golden.py` regenerates it).
fn replay(golden_path: &Path, precision: Precision) -> Option<(Report, Vec<String>)> {
    let gbytes = std::fs::read(golden_path).unwrap();
    let g = Golden(SafeTensors::deserialize(&gbytes).unwrap());
    let (_, meta) = SafeTensors::read_metadata(&gbytes).unwrap();
    let meta = meta.metadata().clone().unwrap();
    let weights = repo().join(&meta["weights"]);
    let scenes: Vec<serde_json::Value> = serde_json::from_str(&meta["scenes"]).unwrap();
    let wbytes = std::fs::read(&weights).unwrap_or_else(|e| panic!("{}: {e}", weights.display()));
    let blob = tpcn_tools::convert::convert_bytes(&wbytes, precision).unwrap();
    let model = Model::from_bytes(&blob).unwrap();
    let cfg = *model.config();
    let (c, k, t) = (cfg.width, cfg.modes, 30);
    let mut rep = Report::new();
    let mut engine = ENGINE.lock().unwrap_or_else(|e| e.into_inner());
    let mut scene = SCENE.lock().unwrap_or_else(|e| e.into_inner());
    let mut datasets: HashMap<String, dataset::Dataset> = HashMap::new();
    let (mut failures, mut compared) = (Vec::new(), 0usize);
    for (n, sc) in scenes.iter().enumerate() {
        let fixture = sc["fixture"].as_str().unwrap().to_string();
        let index = sc["index"].as_u64().unwrap() as usize;
        let path = repo().join(&fixture);
        if !path.exists() {
            println!("{}: fixture {fixture} absent, skipping scene {n}", golden_path.display());
            continue;
        }
        let ds = datasets.entry(fixture.clone()).or_insert_with(|| dataset::read(&path).unwrap());
        let src = &ds.scenes[index];
        scene.clear();
        for inst in &src.instances {
            let pts: Vec<Point> = inst.points.iter().map(|p| Point::new(p.x, p.y, p.frame)).collect();
            scene.add(to_kind(inst.kind), inst.track, &pts).unwrap();
        }
        let mut obs = Collect::default();
        let p = engine.predict_observed(&model, &scene, &mut obs).unwrap();
        let agents = p.agents.to_vec();
        let counters = p.counters;
        let frame = p.frame;
        let ctx = format!("{} scene {n} ({fixture}#{index})", golden_path.display());

        // preprocessing: exact; a mismatch is recorded and the scene's other values are not compared
        let (pos, ins, kt) = engine.points();
        let (gs, gpos) = g.f32(&format!("s{n}.positions"));
        let gins = g.int(&format!("s{n}.instance"));
        let gkt = g.int(&format!("s{n}.key_frame"));
        let gai = g.int(&format!("s{n}.agent_instance"));
        let (_, ganchor) = g.f32(&format!("s{n}.anchor"));
        let checks = [
            ("points after the crop", gs[0] == pos.len(), format!("{} vs golden {}", pos.len(), gs[0])),
            ("positions", pos.iter().flatten().copied().collect::<Vec<f32>>() == gpos, String::new()),
            ("instance", ins.iter().map(|&v| v as i64).collect::<Vec<_>>() == gins, String::new()),
            ("key frame", kt.iter().map(|&v| v as i64).collect::<Vec<_>>() == gkt, String::new()),
            ("origin", g.f64(&format!("s{n}.origin")) == frame.origin, String::new()),
            ("rotation", g.f64(&format!("s{n}.rotation")) == [frame.c, frame.s], String::new()),
            (
                "n_cropped",
                g.int(&format!("s{n}.n_cropped")) == [counters.points_cropped as i64],
                format!("{} vs golden {:?}", counters.points_cropped, g.int(&format!("s{n}.n_cropped"))),
            ),
            ("forecast agents", agents.iter().map(|a| a.index as i64).collect::<Vec<_>>() == gai, String::new()),
            ("anchors", agents.iter().flat_map(|a| a.anchor).collect::<Vec<_>>() == ganchor, String::new()),
        ];
        if let Some((what, _, detail)) = checks.iter().find(|c| !c.1) {
            failures.push(format!("{ctx}: {what} differ {detail}"));
            continue;
        }
        compared += 1;

        let (_, gfeat) = g.f32(&format!("s{n}.features"));
        let e = rep.entry("features".into()).or_default();
        for (i, row) in gfeat.chunks_exact(8).enumerate() {
            for (a, b) in obs.0[&Tap::Input][&i].iter().zip(row) {
                e.add(*a as f64, *b as f64);
            }
        }
        let rows = g.int(&format!("s{n}.rows"));
        for b in 0..4u8 {
            for (name, tap) in [("spatial", Tap::Spatial(b)), ("temporal", Tap::Temporal(b))] {
                let (gsh, gv) = g.f32(&format!("s{n}.block{b}.{name}"));
                assert_eq!(gsh, [rows.len(), c], "{ctx}: block{b}.{name}");
                let e = rep.entry(format!("block{b}.{name}")).or_default();
                for (m, &r) in rows.iter().enumerate() {
                    let got = &obs.0[&tap][&(r as usize)];
                    for (a, w) in got.iter().zip(&gv[m * c..(m + 1) * c]) {
                        e.add(*a as f64, *w as f64);
                    }
                }
            }
        }
        let gprob = g.0.tensor(&format!("s{n}.prob")).is_ok().then(|| g.f32(&format!("s{n}.prob")).1);
        let ghist = g.0.tensor(&format!("s{n}.history")).is_ok().then(|| g.f32(&format!("s{n}.history")));
        let hist_rows = obs.0.get(&Tap::HeadHistory);
        match (&ghist, hist_rows) {
            (Some((gsh, gv)), Some(rows)) => {
                assert_eq!(gsh[0], agents.len(), "{ctx}: history rows");
                let e = rep.entry("head history input".into()).or_default();
                for (a, w) in gv.chunks_exact(gsh[1]).enumerate() {
                    for (x, y) in rows[&a].iter().zip(w) {
                        e.add(*x as f64, *y as f64);
                    }
                }
            }
            (None, None) => {}
            (gh, _) => panic!("{ctx}: golden history {} but the core's {}", gh.is_some(), hist_rows.is_some()),
        }
        let (_, gdisp) = g.f32(&format!("s{n}.disp"));
        let (_, gloc) = g.f32(&format!("s{n}.traj_local"));
        let gwor = g.f64(&format!("s{n}.traj_world"));
        for (a, fc) in agents.iter().enumerate() {
            let e = rep.entry("disp".into()).or_default();
            for m in 0..k {
                e.add(fc.disp[m] as f64, gdisp[a * k + m] as f64);
            }
            match &gprob {
                Some(gp) => {
                    let e = rep.entry("prob".into()).or_default();
                    for m in 0..k {
                        e.add(fc.prob[m] as f64, gp[a * k + m] as f64);
                    }
                }
                None => assert!(fc.prob().iter().all(|&p| p == 0.0), "{ctx}: probabilities without mode_scores"),
            }
            for m in 0..k {
                let base = (a * k + m) * t * 2;
                for s in 0..t {
                    rep.entry("traj_local (m)".into())
                        .or_default()
                        .add(fc.local[m][s][0] as f64, gloc[base + 2 * s] as f64);
                    rep.entry("traj_local (m)".into())
                        .or_default()
                        .add(fc.local[m][s][1] as f64, gloc[base + 2 * s + 1] as f64);
                    rep.entry("traj_world (m)".into()).or_default().add(fc.world[m][s][0], gwor[base + 2 * s]);
                    rep.entry("traj_world (m)".into()).or_default().add(fc.world[m][s][1], gwor[base + 2 * s + 1]);
                }
            }
        }
    }
    println!("{}: {compared} scenes compared", golden_path.display());
    Some((rep, failures))
}

/// The golden files: `tests/golden/*.safetensors`, or those in `$TPCN_GOLDEN_DIR` (to check freshly generated ones).
fn goldens() -> Vec<PathBuf> {
    let dir = std::env::var_os("TPCN_GOLDEN_DIR").map_or_else(|| repo().join("tests/golden"), PathBuf::from);
    let mut v: Vec<PathBuf> = std::fs::read_dir(&dir)
        .map(|d| {
            d.filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.extension().is_some_and(|x| x == "safetensors"))
                .collect()
        })
        .unwrap_or_default();
    v.sort();
    v
}

fn print(title: &str, rep: &Report) {
    println!("{title}");
    for (k, e) in rep {
        println!("  {k:<20} max abs {:.3e}  max rel {:.3e}", e.abs, e.rel);
    }
}

#[test]
fn f32_weights_match_pytorch() {
    let files = goldens();
    assert!(!files.is_empty(), "no golden file under tests/golden");
    for f in files {
        let (rep, failures) = replay(&f, Precision::F32).unwrap();
        print(&format!("{} (f32 weights)", f.display()), &rep);
        assert!(failures.is_empty(), "preprocessing differs from the golden file:\n{}", failures.join("\n"));
        for (k, e) in &rep {
            let tol = if k.ends_with("(m)") { 1e-3 } else { 1e-4 };
            let v = if k.ends_with("(m)") { e.abs } else { e.rel };
            assert!(v <= tol, "{}: {k}: {e:?} beyond {tol}", f.display());
        }
    }
}

#[test]
fn f16_weights_error_is_bounded() {
    for f in goldens() {
        let (rep, _) = replay(&f, Precision::F16).unwrap();
        print(&format!("{} (f16 weights, against the f32 PyTorch values)", f.display()), &rep);
        // f16 keeps 11 significant bits (relative weight error <= 2^-12); the error grows with the weights' size
        // and the depth. Measured worst block / trajectory difference from the f32 reference: the weights of
        // d92b510 7.1e-3 (synthetic, block2.spatial) / 3.3e-2 m; the retrained weights of session 2 1.1e-2
        // (av1-agents, block3.temporal, values below 1 so relative = absolute) / 3.3e-2 m; session 3's synthetic
        // model (trained without position noise, more sensitive to weight error, docs/ACCURACY.md) 6.8e-2 m. The
        // bounds are about twice the worst seen: a real f16 regression (a wrong rounding, a lost scale) is orders of
        // magnitude larger.
        for (k, e) in &rep {
            if k.starts_with("block") {
                assert!(e.rel < 2e-2, "{}: f16 {k}: {e:?}", f.display());
            }
        }
        let w = rep["traj_world (m)"].abs;
        assert!(w < 0.14, "{}: f16 trajectories {w} m from f32", f.display());
    }
}

/// Release-build timing on synthetic scenes with maps (`cargo test --release -p tpcn-tools --test core_parity --
/// --ignored --nocapture`): points per scene and milliseconds per forecast.
#[test]
#[ignore]
fn predict_timing() {
    let wbytes = std::fs::read(repo().join("models/av1-agents.safetensors")).unwrap();
    let blob = tpcn_tools::convert::convert_bytes(&wbytes, Precision::F32).unwrap();
    let model = Model::from_bytes(&blob).unwrap();
    let mut engine = ENGINE.lock().unwrap_or_else(|e| e.into_inner());
    let mut scene = SCENE.lock().unwrap_or_else(|e| e.into_inner());
    let (mut pts, mut secs, mut n) = (0usize, 0.0f64, 0usize);
    for i in 0..20u64 {
        let src = tpcn_tools::synth::scene(1, i).unwrap();
        scene.clear();
        for inst in &src.instances {
            let p: Vec<Point> = inst.points.iter().map(|p| Point::new(p.x, p.y, p.frame)).collect();
            scene.add(to_kind(inst.kind), inst.track, &p).unwrap();
        }
        let t0 = std::time::Instant::now();
        let p = engine.predict(&model, &scene).unwrap();
        secs += t0.elapsed().as_secs_f64();
        pts += p.counters.points_used;
        n += 1;
    }
    println!(
        "{n} synthetic scenes: {:.0} points on average, {:.2} ms per forecast",
        pts as f64 / n as f64,
        secs * 1e3 / n as f64
    );
}

//! `tpcn-tools eval` and `tpcn-tools predict`, run as the binary: hand-computed baseline metrics, the JSON outputs,
//! the plot, and the one-line errors.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::Value;
use tpcn_tools::dataset::{self, Dataset, Instance, Kind, Point, Scene};

const BIN: &str = env!("CARGO_BIN_EXE_tpcn-tools");

fn run(args: &[&str]) -> Output {
    Command::new(BIN).args(args).output().expect("the binary runs")
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn json(o: &Output) -> Value {
    assert!(o.status.success(), "exit {:?}, stderr: {}", o.status, stderr(o));
    let text = stdout(o);
    assert_eq!(text.trim_end().lines().count(), 1, "exactly one line of JSON: {text}");
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{e}: {text}"))
}

fn pt(x: f64, y: f64, frame: i32) -> Point {
    Point { x, y, frame }
}

fn agent(kind: Kind, track: i64, points: Vec<Point>, future: Vec<Point>) -> Instance {
    Instance { kind, track, points, future }
}

/// Four scenes whose constant-velocity errors are known by hand (docs/EVAL.md, `cv`):
/// - id 10: straight line at 1 m/frame, future continues: every error 0.
/// - id 11: 2 m/frame along x, then the target stops at (38, 5): errors 2 (t - 19), ADE 31, FDE 60 (a miss).
/// - id 12: frames 5, 6 and 15..19 (14 missing), 2 m/frame along y from frame 15: v = 8 / 4 = 2; the future runs
///   parallel 1.5 m to the side: ADE = FDE = 1.5.
/// - id 13: a target seen only at frame 19 (v = 0) standing still, last future point 2.0 m away: ADE 2/30,
///   FDE exactly 2.0 (not a miss).
///
/// Other agents and lanes are present and must not change the target's metrics.
fn hand_dataset() -> Dataset {
    let lane = agent(Kind::Lane, 100, vec![pt(-10.0, -1.0, 0), pt(60.0, -1.0, 0)], vec![]);
    let other = agent(Kind::Agent, 7, (10..20).map(|t| pt(5.0, t as f64, t)).collect(), vec![pt(5.0, 20.0, 20)]);
    let s10 = Scene {
        id: 10,
        name: "line".into(),
        instances: vec![
            other.clone(),
            agent(
                Kind::Target,
                1,
                (0..20).map(|t| pt(t as f64, 0.0, t)).collect(),
                (20..50).map(|t| pt(t as f64, 0.0, t)).collect(),
            ),
            lane.clone(),
        ],
    };
    let s11 = Scene {
        id: 11,
        name: "stops".into(),
        instances: vec![
            agent(
                Kind::Target,
                2,
                (0..20).map(|t| pt(2.0 * t as f64, 5.0, t)).collect(),
                (20..50).map(|t| pt(38.0, 5.0, t)).collect(),
            ),
            lane,
        ],
    };
    let mut obs12 = vec![pt(-50.0, -50.0, 5), pt(-40.0, -40.0, 6)];
    obs12.extend((15..20).map(|t| pt(3.0, 2.0 * (t - 15) as f64, t)));
    let s12 = Scene {
        id: 12,
        name: String::new(),
        instances: vec![agent(
            Kind::Target,
            3,
            obs12,
            (20..50).map(|t| pt(4.5, 8.0 + 2.0 * (t - 19) as f64, t)).collect(),
        )],
    };
    let s13 = Scene {
        id: 13,
        name: "still".into(),
        instances: vec![
            other,
            agent(
                Kind::Target,
                4,
                vec![pt(7.0, -7.0, 19)],
                (20..50).map(|t| pt(7.0, if t == 49 { -5.0 } else { -7.0 }, t)).collect(),
            ),
        ],
    };
    Dataset { scenes: vec![s10, s11, s12, s13], source: "tools/tests/eval.rs".into() }
}

fn write_hand(dir: &Path) -> PathBuf {
    let p = dir.join("hand.tpcnd");
    dataset::write(&p, &hand_dataset()).unwrap();
    p
}

fn num(v: &Value, key: &str) -> f64 {
    v.get(key).and_then(Value::as_f64).unwrap_or_else(|| panic!("numeric key {key} in {v}"))
}

#[test]
fn cv_eval_matches_hand_computed_metrics() {
    let dir = tempfile::tempdir().unwrap();
    let data = write_hand(dir.path());
    let v = json(&run(&["eval", "--baseline", "cv", "--data", data.to_str().unwrap(), "--json"]));
    for k in ["scenes", "minADE1", "minFDE1", "MR1", "minADE6", "minFDE6", "MR6", "model", "data", "precision"] {
        assert!(v.get(k).is_some(), "key {k} in {v}");
    }
    assert_eq!(v["scenes"], 4);
    assert_eq!(v["model"], "cv");
    let ade = (0.0 + 31.0 + 1.5 + 2.0 / 30.0) / 4.0;
    let fde = (0.0 + 60.0 + 1.5 + 2.0) / 4.0;
    for k in ["1", "6"] {
        // One mode: K = 6 equals K = 1.
        assert!((num(&v, &format!("minADE{k}")) - ade).abs() < 1e-12, "{v}");
        assert!((num(&v, &format!("minFDE{k}")) - fde).abs() < 1e-12, "{v}");
        assert_eq!(num(&v, &format!("MR{k}")), 0.25, "only scene 11 misses; scene 13 is at exactly 2.0 m");
    }
}

#[test]
fn eval_table_shows_the_values() {
    let dir = tempfile::tempdir().unwrap();
    let data = write_hand(dir.path());
    let o = run(&["eval", "--baseline", "cv", "--data", data.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = stdout(&o);
    let row = |name: &str| -> Vec<String> {
        let line = text.lines().find(|l| l.split_whitespace().next() == Some(name)).unwrap_or_else(|| panic!("{text}"));
        line.split_whitespace().skip(1).map(str::to_string).collect()
    };
    assert_eq!(row("scenes"), ["4"]);
    assert_eq!(row("minFDE"), ["15.8750", "15.8750"]);
    assert_eq!(row("MR"), ["0.2500", "0.2500"]);
}

/// Metrics computed here from `predict --json` output (trajectories and ground truth), independently of
/// `tpcn_tools::metrics`: `[minADE1, minFDE1, MR1, minADE6, minFDE6, MR6]`.
fn metrics_from_predictions(preds: &[Value]) -> [f64; 6] {
    let mut sums = [0.0; 6];
    for p in preds {
        let target = p["agents"].as_array().unwrap().iter().find(|a| a["kind"] == "target").expect("target");
        let gt: Vec<(f64, f64)> = target["ground_truth"]
            .as_array()
            .unwrap()
            .iter()
            .enumerate()
            .map(|(k, g)| {
                assert_eq!(g[0].as_i64(), Some(20 + k as i64), "ground truth frames 20..49");
                (g[1].as_f64().unwrap(), g[2].as_f64().unwrap())
            })
            .collect();
        assert_eq!(gt.len(), 30);
        let errs: Vec<(f64, f64)> = target["modes"]
            .as_array()
            .unwrap()
            .iter()
            .map(|m| {
                let d: Vec<f64> = m["trajectory"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .zip(&gt)
                    .map(|(q, g)| {
                        ((q[0].as_f64().unwrap() - g.0).powi(2) + (q[1].as_f64().unwrap() - g.1).powi(2)).sqrt()
                    })
                    .collect();
                assert_eq!(d.len(), 30);
                (d.iter().sum::<f64>() / 30.0, d[29])
            })
            .collect();
        for (slot, k) in [(0, 1), (3, 6)] {
            let mut best = errs[0];
            for e in errs.iter().take(k).skip(1) {
                if e.1 < best.1 {
                    best = *e;
                }
            }
            sums[slot] += best.0;
            sums[slot + 1] += best.1;
            sums[slot + 2] += if best.1 > 2.0 { 1.0 } else { 0.0 };
        }
    }
    sums.map(|s| s / preds.len() as f64)
}

fn assert_metrics_eq(v: &Value, m: [f64; 6]) {
    let keys = ["minADE1", "minFDE1", "MR1", "minADE6", "minFDE6", "MR6"];
    for (k, want) in keys.iter().zip(m) {
        assert!((num(v, k) - want).abs() <= 1e-9 * want.abs().max(1.0), "{k}: eval {} vs predict {want}", v[k]);
    }
}

#[test]
fn eval_agrees_with_metrics_computed_from_predict_json() {
    let dir = tempfile::tempdir().unwrap();
    let data = write_hand(dir.path());
    let d = data.to_str().unwrap();
    let preds: Vec<Value> = (0..4)
        .map(|i| json(&run(&["predict", "--baseline", "cv", "--scene", d, "--index", &i.to_string(), "--json"])))
        .collect();
    // Spot values: scene 11's forecast ends at 38 + 2 * 30 = 98; scene 12 moves at 2 m/frame along y.
    let t11 = &preds[1]["agents"][0];
    assert_eq!((t11["kind"].as_str(), t11["track"].as_i64()), (Some("target"), Some(2)));
    assert_eq!(t11["modes"][0]["trajectory"][29], serde_json::json!([98.0, 5.0]));
    assert_eq!(t11["modes"][0]["displacement"], Value::Null);
    assert_eq!(t11["modes"][0]["probability"], Value::Null, "a baseline predicts no probability");
    assert_eq!(preds[2]["agents"][0]["modes"][0]["trajectory"][0], serde_json::json!([3.0, 10.0]));
    // The target comes first, then the other agents (lanes are not forecast).
    let kinds: Vec<&str> = preds[0]["agents"].as_array().unwrap().iter().map(|a| a["kind"].as_str().unwrap()).collect();
    assert_eq!(kinds, ["target", "agent"]);
    let v = json(&run(&["eval", "--baseline", "cv", "--data", d, "--json"]));
    assert_metrics_eq(&v, metrics_from_predictions(&preds));
}

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn fixture_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures/av1")
}

#[test]
fn eval_on_a_csv_directory_agrees_with_predict_on_each_file() {
    let src = fixture_dir();
    let dir = tempfile::tempdir().unwrap();
    let mut files: Vec<PathBuf> = std::fs::read_dir(&src)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "csv"))
        .collect();
    files.sort();
    assert!(!files.is_empty(), "fixtures in {}", src.display());
    for f in &files {
        std::fs::copy(f, dir.path().join(f.file_name().unwrap())).unwrap();
    }
    let preds: Vec<Value> = files
        .iter()
        .map(|f| json(&run(&["predict", "--baseline", "cv", "--scene", f.to_str().unwrap(), "--json"])))
        .collect();
    let v = json(&run(&["eval", "--baseline", "cv", "--data", dir.path().to_str().unwrap(), "--json"]));
    assert_eq!(v["scenes"].as_u64(), Some(files.len() as u64));
    assert_eq!(v["split"], "all");
    assert_metrics_eq(&v, metrics_from_predictions(&preds));
}

#[test]
fn predict_prints_best_endpoints_and_plots_a_png() {
    let dir = tempfile::tempdir().unwrap();
    let data = write_hand(dir.path());
    let png = dir.path().join("scene.png");
    let o = run(&[
        "predict",
        "--baseline",
        "cv",
        "--scene",
        data.to_str().unwrap(),
        "--index",
        "1",
        "--plot",
        png.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = stdout(&o);
    let line = text.lines().find(|l| l.contains("target")).unwrap_or_else(|| panic!("{text}"));
    let cols: Vec<&str> = line.split_whitespace().collect();
    assert_eq!(cols, ["2", "target", "98.000", "5.000", "-", "-"], "no displacement, no probability");
    assert!(text.lines().any(|l| l.split_whitespace().last() == Some("prob.")), "{text}");
    let bytes = std::fs::read(&png).unwrap();
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
    let dim = |at: usize| u32::from_be_bytes(bytes[at..at + 4].try_into().unwrap());
    assert_eq!((dim(16), dim(20)), (800, 800), "IHDR width and height");
}

fn one_line_error(o: &Output) -> String {
    assert_eq!(o.status.code(), Some(1), "stdout {} stderr {}", stdout(o), stderr(o));
    let e = stderr(o);
    assert_eq!(e.trim_end().lines().count(), 1, "one line: {e}");
    assert!(stdout(o).is_empty());
    e.trim_end().to_string()
}

#[test]
fn missing_and_corrupt_files_give_one_line_errors() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("none.tpcnd");
    let m = missing.to_str().unwrap();
    let e = one_line_error(&run(&["eval", "--baseline", "cv", "--data", m]));
    assert_eq!(e, format!("error: {m}: No such file or directory (os error 2)"));
    let e = one_line_error(&run(&["predict", "--baseline", "cv", "--scene", m]));
    assert_eq!(e, format!("error: {m}: No such file or directory (os error 2)"));

    let corrupt = dir.path().join("corrupt.tpcnd");
    std::fs::write(&corrupt, b"this is not a dataset").unwrap();
    let c = corrupt.to_str().unwrap();
    let e = one_line_error(&run(&["eval", "--baseline", "cv", "--data", c]));
    assert!(e.starts_with(&format!("error: {c}: not a safetensors file: ")), "{e}");
}

#[test]
fn scene_faults_name_file_scene_and_id() {
    let dir = tempfile::tempdir().unwrap();
    let mut ds = hand_dataset();
    // Scene 2 (id 12): the target loses future frame 35.
    ds.scenes[2].instances[0].future.remove(15);
    let p = dir.path().join("partial.tpcnd");
    dataset::write(&p, &ds).unwrap();
    let s = p.to_str().unwrap();
    let e = one_line_error(&run(&["eval", "--baseline", "cv", "--data", s, "--json"]));
    assert_eq!(e, format!("error: {s}: scene 2 (id 12): target has 29 of 30 future frames (frame 35 missing)"));
    let e = one_line_error(&run(&["predict", "--baseline", "cv", "--scene", s, "--index", "4"]));
    assert_eq!(e, format!("error: {s}: --index 4 is out of range: the dataset has 4 scene(s)"));
    let e = one_line_error(&run(&["eval", "--baseline", "cv", "--data", s, "--split", "val"]));
    assert_eq!(
        e,
        format!("error: {s}: --split val applies to a directory of CSV files; a dataset file is evaluated whole")
    );
}

#[test]
fn usage_errors_exit_2() {
    for args in [
        &["eval", "--data", "x.tpcnd"][..],
        &["eval", "--baseline", "cv"],
        &["eval", "--baseline", "cv", "--model", "m.tpcn", "--data", "x.tpcnd"],
        &["eval", "--baseline", "nope", "--data", "x.tpcnd"],
        &["predict", "--scene", "x.tpcnd"],
    ] {
        let o = run(args);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
    }
}

/// A model blob from random weights (default config), made by the `convert` subcommand from a safetensors export.
fn random_model(dir: &Path, seed: u64) -> PathBuf {
    let cfg = tpcn::Config::default();
    let w = tpcn_tools::convert::random_weights(&cfg, seed);
    let st = dir.join("random.safetensors");
    std::fs::write(&st, tpcn_tools::convert::to_safetensors(&cfg, &w).unwrap()).unwrap();
    let blob = dir.join("random.tpcn");
    let o = run(&["convert", "--weights", st.to_str().unwrap(), "--out", blob.to_str().unwrap()]);
    assert!(o.status.success(), "convert: {}", stderr(&o));
    blob
}

#[test]
fn model_eval_runs_end_to_end_and_agrees_with_predict() {
    let dir = tempfile::tempdir().unwrap();
    let data = write_hand(dir.path());
    let model = random_model(dir.path(), 11);
    let (d, m) = (data.to_str().unwrap(), model.to_str().unwrap());
    let v = json(&run(&["eval", "--model", m, "--data", d, "--json"]));
    assert_eq!(v["scenes"], 4);
    assert_eq!(v["model"], m);
    assert_eq!(v["precision"], "f32");
    assert!(num(&v, "minFDE6") <= num(&v, "minFDE1") && num(&v, "MR6") <= num(&v, "MR1"), "{v}");
    let preds: Vec<Value> = (0..4)
        .map(|i| json(&run(&["predict", "--model", m, "--scene", d, "--index", &i.to_string(), "--json"])))
        .collect();
    for p in &preds {
        for a in p["agents"].as_array().unwrap() {
            let modes = a["modes"].as_array().unwrap();
            assert_eq!(modes.len(), 6, "K = 6 modes per agent");
            let disp: Vec<f64> =
                modes.iter().map(|m| m["displacement"].as_f64().expect("a model predicts it")).collect();
            assert!(disp.windows(2).all(|w| w[0] <= w[1]), "modes ranked by displacement: {disp:?}");
            // the default config has no mode scores: no probabilities
            assert!(modes.iter().all(|m| m["probability"] == Value::Null), "{modes:?}");
            for md in modes {
                let t = md["trajectory"].as_array().unwrap();
                assert_eq!(t.len(), 30);
                assert!(t.iter().all(|q| q[0].as_f64().is_some_and(f64::is_finite) && q[1].as_f64().is_some()));
            }
        }
        assert_eq!(p["agents"][0]["kind"], "target");
    }
    assert_metrics_eq(&v, metrics_from_predictions(&preds));
}

/// A model with mode scores: `predict --json` gives every mode's `probability`, the core's
/// [`tpcn::AgentForecast::prob`] exactly (in the order of the displacements), summing to 1; the table shows the
/// best mode's.
#[test]
fn predict_gives_the_mode_probabilities_of_a_model_with_scores() {
    static ENGINE: std::sync::Mutex<tpcn::Engine> = std::sync::Mutex::new(tpcn::Engine::new());
    static SCENE: std::sync::Mutex<tpcn::Scene> = std::sync::Mutex::new(tpcn::Scene::new());
    let dir = tempfile::tempdir().unwrap();
    let data = write_hand(dir.path());
    let cfg = tpcn::Config { version: 2, mode_scores: true, head_history: true, ..tpcn::Config::default() };
    let w = tpcn_tools::convert::random_weights(&cfg, 21);
    let bytes = tpcn_tools::convert::to_blob(&cfg, &w, tpcn::blob::Precision::F32).unwrap();
    let model_path = dir.path().join("scores.tpcn");
    std::fs::write(&model_path, &bytes).unwrap();
    let model = tpcn::Model::from_bytes(&bytes).unwrap();
    let (d, m) = (data.to_str().unwrap(), model_path.to_str().unwrap());
    let scenes = dataset::read(&data).unwrap().scenes;
    let mut engine = ENGINE.lock().unwrap();
    let mut core = SCENE.lock().unwrap();
    for (i, scene) in scenes.iter().enumerate() {
        let p = json(&run(&["predict", "--model", m, "--scene", d, "--index", &i.to_string(), "--json"]));
        scene.load_into(&mut *core).unwrap();
        let want = engine.predict(&model, &core).unwrap();
        let agents = p["agents"].as_array().unwrap();
        assert_eq!(agents.len(), want.agents.len());
        for (a, w) in agents.iter().zip(want.agents) {
            assert_eq!(a["track"].as_i64(), Some(w.track));
            let modes = a["modes"].as_array().unwrap();
            // the f32 values, exactly (serde_json's parser may be 1 ulp off in f64, never in f32)
            let f32_bits = |key: &str| -> Vec<u32> {
                modes.iter().map(|m| (m[key].as_f64().unwrap_or_else(|| panic!("{key}")) as f32).to_bits()).collect()
            };
            let bits = |v: &[f32]| v.iter().map(|q| q.to_bits()).collect::<Vec<_>>();
            assert_eq!(f32_bits("probability"), bits(w.prob()), "scene {i} track {}", w.track);
            assert_eq!(f32_bits("displacement"), bits(w.disp()), "scene {i} track {}", w.track);
            let prob: Vec<f64> = modes.iter().map(|m| m["probability"].as_f64().unwrap()).collect();
            let sum: f64 = prob.iter().sum();
            assert!(prob.iter().all(|&q| q > 0.0 && q <= 1.0) && (sum - 1.0).abs() < 1e-5, "{prob:?}");
        }
        if i == 1 {
            let o = run(&["predict", "--model", m, "--scene", d, "--index", "1"]);
            let text = stdout(&o);
            let line = text.lines().find(|l| l.contains("target")).unwrap_or_else(|| panic!("{text}"));
            let cols: Vec<&str> = line.split_whitespace().collect();
            assert_eq!(cols.last().copied(), Some(format!("{:.3}", want.agents[0].prob()[0]).as_str()), "{line}");
        }
    }
}

#[test]
fn model_faults_are_one_line_errors() {
    let dir = tempfile::tempdir().unwrap();
    let data = write_hand(dir.path());
    let d = data.to_str().unwrap();
    let missing = dir.path().join("none.tpcn");
    let e = one_line_error(&run(&["eval", "--model", missing.to_str().unwrap(), "--data", d]));
    assert_eq!(e, format!("error: {}: No such file or directory (os error 2)", missing.display()));
    // A blob with one flipped byte in its data fails its checksum: the message names the file.
    let model = random_model(dir.path(), 3);
    let mut bytes = std::fs::read(&model).unwrap();
    let at = bytes.len() - 100;
    bytes[at] ^= 0x40;
    let bad = dir.path().join("bad.tpcn");
    std::fs::write(&bad, &bytes).unwrap();
    let e = one_line_error(&run(&["eval", "--model", bad.to_str().unwrap(), "--data", d]));
    assert!(e.starts_with(&format!("error: {}: ", bad.display())), "{e}");
    let e = one_line_error(&run(&["predict", "--model", bad.to_str().unwrap(), "--scene", d]));
    assert!(e.starts_with(&format!("error: {}: ", bad.display())), "{e}");
}

#[test]
fn a_scene_the_engine_cannot_take_is_an_error_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let mut ds = hand_dataset();
    // Scene 1 (id 11): a lane of 9000 points does not fit the scene buffer (8192 points).
    ds.scenes[1].instances[1].points = (0..9000).map(|k| pt(k as f64 * 0.01, -1.0, 0)).collect();
    let p = dir.path().join("big.tpcnd");
    dataset::write(&p, &ds).unwrap();
    let model = random_model(dir.path(), 5);
    let e = one_line_error(&run(&["eval", "--model", model.to_str().unwrap(), "--data", p.to_str().unwrap()]));
    assert!(e.starts_with(&format!("error: {}: scene 1 (id 11): instance 1 ", p.display())), "{e}");
    // The baseline needs no engine and evaluates the same file.
    let v = json(&run(&["eval", "--baseline", "cv", "--data", p.to_str().unwrap(), "--json"]));
    assert_eq!(v["scenes"], 4);
}

#[test]
fn predict_reads_an_av2_scenario_folder_like_its_imported_dataset() {
    let fx = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures");
    let id = "0a0a2bb7-c4f4-44cd-958a-9ee15cb34aca";
    let folder = fx.join("av2").join(id);
    let file = fx.join(format!("av2_{id}.tpcnd"));
    let a = json(&run(&["predict", "--baseline", "cv", "--scene", folder.to_str().unwrap(), "--json"]));
    let b = json(&run(&["predict", "--baseline", "cv", "--scene", file.to_str().unwrap(), "--json"]));
    assert_eq!(a["scene_name"], id);
    assert_eq!(a["agents"], b["agents"], "the folder and its import give the same forecasts");
    // The AV2 focal track has its 30 future frames: the metrics of this one scene can be computed.
    let t = &a["agents"][0];
    assert_eq!(t["kind"], "target");
    assert_eq!(t["ground_truth"].as_array().map(Vec::len), Some(30));
    let m = metrics_from_predictions(std::slice::from_ref(&a));
    let v = json(&run(&["eval", "--baseline", "cv", "--data", file.to_str().unwrap(), "--json"]));
    assert_metrics_eq(&v, m);
}

#[test]
fn a_split_without_files_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    for f in std::fs::read_dir(fixture_dir()).unwrap() {
        let f = f.unwrap().path();
        std::fs::copy(&f, dir.path().join(f.file_name().unwrap())).unwrap();
    }
    // 3 files: fewer than the 500 of a validation split, so all are validation and none is training.
    let d = dir.path().to_str().unwrap();
    let v = json(&run(&["eval", "--baseline", "cv", "--data", d, "--split", "val", "--json"]));
    assert_eq!((v["scenes"].as_u64(), v["split"].as_str()), (Some(3), Some("val")));
    let o = run(&["eval", "--baseline", "cv", "--data", d, "--split", "train"]);
    assert_eq!(o.status.code(), Some(1));
    let e = stderr(&o);
    assert_eq!(e.trim_end().lines().last(), Some(format!("error: {d}: no scene to evaluate").as_str()), "{e}");
}

#[test]
fn jitter_zero_moves_nothing_and_cv_moves_within_its_hand_bound() {
    let dir = tempfile::tempdir().unwrap();
    let data = write_hand(dir.path());
    let d = data.to_str().unwrap();
    let v = json(&run(&["eval", "--baseline", "cv", "--data", d, "--json", "--jitter", "0", "--draws", "3"]));
    let s = &v["stability"];
    assert_eq!((s["scenes"].as_u64(), s["draws"].as_u64()), (Some(4), Some(3)), "{v}");
    for k in ["top_move_mean", "top_move_p99", "set_move_mean", "set_move_p99", "top_change"] {
        assert_eq!(num(s, k), 0.0, "{k} in {s}");
    }
    // CV's endpoint is p19 + 30 (p19 - p14) / 5 = 7 p19 - 6 p14 (scene 12: p19 + 30 (p19 - p6) / 13; scene 13:
    // p19): each coordinate moves by at most 13 x 1 mm, the endpoint by at most 13 sqrt(2) mm. One mode: the set move
    // is the top move and the top mode never changes.
    let v = json(&run(&["eval", "--baseline", "cv", "--data", d, "--json", "--jitter", "1", "--draws", "50"]));
    let s = &v["stability"];
    let bound = 13.0 * 2f64.sqrt() * 1e-3;
    assert!(num(s, "top_move_mean") > 0.0 && num(s, "top_move_p99") <= bound, "{s}");
    assert!(num(s, "top_move_p99") > 0.5 * 1e-3, "{s}");
    assert_eq!(num(s, "set_move_mean"), num(s, "top_move_mean"), "{s}");
    assert_eq!(num(s, "top_change"), 0.0, "{s}");
    // seeded: the same run gives the same numbers, another seed other numbers
    let again = json(&run(&["eval", "--baseline", "cv", "--data", d, "--json", "--jitter", "1", "--draws", "50"]));
    assert_eq!(again["stability"], v["stability"]);
    let other = json(&run(&[
        "eval",
        "--baseline",
        "cv",
        "--data",
        d,
        "--json",
        "--jitter",
        "1",
        "--draws",
        "50",
        "--seed",
        "7",
    ]));
    assert_ne!(other["stability"], v["stability"]);
}

#[test]
fn jitter_on_the_shipped_model_reports_finite_moves() {
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/..");
    let model = format!("{root}/models/default.tpcn");
    let data = format!("{root}/tests/fixtures/av1_val.tpcnd");
    let v = json(&run(&[
        "eval",
        "--model",
        &model,
        "--data",
        &data,
        "--json",
        "--jitter",
        "1",
        "--draws",
        "2",
        "--jitter-scenes",
        "3",
    ]));
    let s = &v["stability"];
    // the fixture holds 2 scenes: --jitter-scenes 3 is clamped to them
    assert_eq!((v["scenes"].as_u64(), s["scenes"].as_u64(), s["draws"].as_u64()), (Some(2), Some(2), Some(2)), "{v}");
    for k in ["top_move_mean", "top_move_p99", "set_move_mean", "set_move_p99"] {
        let x = num(s, k);
        assert!((0.0..100.0).contains(&x), "{k} in {s}");
    }
    let t = num(s, "top_change");
    assert!((0.0..=1.0).contains(&t), "{s}");
    let bad = run(&["eval", "--baseline", "cv", "--data", &data, "--jitter=-1"]);
    assert!(!bad.status.success() && stderr(&bad).contains("--jitter -1"), "{}", stderr(&bad));
}

/// `eval`'s `calibration` (top-is-best, ECE) of the shipped model against the same quantities computed here from
/// `predict --json` of every scene (probabilities, trajectories, ground truth), independently of
/// `tpcn_tools::reliability`: ten equal-width bins, a probability of 1 in the last.
#[test]
fn eval_calibration_agrees_with_predict_json() {
    let data = repo().join("tests/fixtures/av1_val.tpcnd");
    let d = data.to_str().unwrap();
    let model = repo().join("models/default.tpcn");
    let m = model.to_str().unwrap();
    let ev = json(&run(&["eval", "--model", m, "--data", d, "--json"]));
    let n = ev["scenes"].as_u64().unwrap() as usize;
    let (mut top, mut bins) = (0usize, [(0usize, 0.0f64, 0usize); 10]);
    for i in 0..n {
        let p = json(&run(&["predict", "--model", m, "--scene", d, "--index", &i.to_string(), "--json"]));
        let target = p["agents"].as_array().unwrap().iter().find(|a| a["kind"] == "target").unwrap();
        let gt = target["ground_truth"].as_array().unwrap().last().unwrap().clone();
        let (gx, gy) = (gt[1].as_f64().unwrap(), gt[2].as_f64().unwrap());
        let modes = target["modes"].as_array().unwrap();
        let fde: Vec<f64> = modes
            .iter()
            .map(|md| {
                let e = md["trajectory"].as_array().unwrap().last().unwrap();
                (e[0].as_f64().unwrap() - gx).hypot(e[1].as_f64().unwrap() - gy)
            })
            .collect();
        let best = (0..fde.len()).fold(0, |b, k| if fde[k] < fde[b] { k } else { b });
        top += usize::from(best == 0);
        for (k, md) in modes.iter().enumerate() {
            // compared in f32: the probability is the core's f32 printed as JSON
            let pr = md["probability"].as_f64().unwrap() as f32 as f64;
            let b = ((pr * 10.0) as usize).min(9);
            bins[b].0 += 1;
            bins[b].1 += pr;
            bins[b].2 += usize::from(k == best);
        }
    }
    let total: usize = bins.iter().map(|b| b.0).sum();
    let ece: f64 = bins
        .iter()
        .filter(|b| b.0 > 0)
        .map(|&(c, s, h)| c as f64 / total as f64 * (s / c as f64 - h as f64 / c as f64).abs())
        .sum();
    let c = &ev["calibration"];
    assert_eq!(c["scenes"].as_u64(), Some(n as u64));
    assert!((num(c, "top_is_best") - top as f64 / n as f64).abs() < 1e-12, "{c}");
    assert!((num(c, "ece") - ece).abs() < 1e-6, "eval {} vs {ece}", c["ece"]);
    assert_eq!(c["bins"].as_array().unwrap().len(), bins.iter().filter(|b| b.0 > 0).count());
    // the pooled-head baseline has no probabilities: no ECE, but a top-is-best rate
    let cv = json(&run(&["eval", "--baseline", "cv", "--data", d, "--json"]));
    assert!(cv["calibration"]["ece"].is_null() && cv["calibration"]["top_is_best"].is_number(), "{cv}");
}

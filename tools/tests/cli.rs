//! The command line as a user meets it, run as the built binary: `inspect` on the shipped model and on a corrupted
//! copy, `eval --plot-dir`, exit codes, one-line errors, and every worked example at the end of a `--help`.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::Value;

const BIN: &str = env!("CARGO_BIN_EXE_tpcn-tools");

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn run_in(dir: &Path, args: &[&str]) -> Output {
    Command::new(BIN).args(args).current_dir(dir).output().expect("the binary runs")
}

fn run(args: &[&str]) -> Output {
    run_in(&root(), args)
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn json(o: &Output) -> Value {
    let text = stdout(o);
    assert_eq!(text.trim_end().lines().count(), 1, "exactly one line of JSON: {text}");
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{e}: {text}"))
}

fn u32_at(b: &[u8], o: usize) -> u32 {
    u32::from_le_bytes(b[o..o + 4].try_into().unwrap())
}

/// The one line an error prints: `error: ...`, nothing else on stderr.
fn error_line(o: &Output) -> String {
    let e = stderr(o);
    let lines: Vec<&str> = e.lines().collect();
    assert_eq!(lines.len(), 1, "one line on stderr: {e}");
    assert!(lines[0].starts_with("error: "), "{e}");
    assert!(!e.contains("panicked") && !e.contains("RUST_BACKTRACE") && !e.contains(" {"), "no panic or Debug: {e}");
    lines[0].to_string()
}

/// MACs per point of MODEL.md section 7 as the engine counts them (docs/PERFORMANCE.md, "MAC count"), from the
/// config words read straight from the blob: the point layer's feature part `C Cin`, voxel -> point `C (C + 2)`,
/// fusion `2 C C`, MIL `Cm C + (L - 1) 2 Cm Cm`, temporal output `4 Cm C`, per block (`Cin` = 8, then C).
fn macs_per_point(c: u64, cm: u64, l: u64) -> u64 {
    (0..4)
        .map(|b| {
            let cin = if b == 0 { 8 } else { c };
            c * cin + c * (c + 2) + 2 * c * c + cm * c + (l - 1) * 2 * cm * cm + 4 * cm * c
        })
        .sum()
}

#[test]
fn inspect_reports_the_shipped_model() {
    let blob = std::fs::read(root().join("models/default.tpcn")).unwrap();
    let o = run(&["inspect", "models/default.tpcn", "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let r = json(&o);
    assert_eq!(r["precision"], "int8");
    assert_eq!(r["checksum"], "OK");
    assert_eq!(r["validation"], "OK");
    // version 4: the head switches and act_bits in the header (docs/FORMAT.md), read at offsets 8, 156 too
    assert_eq!(r["format_version"], 4);
    assert_eq!(u32_at(&blob, 8), 4);
    assert_eq!(r["act_bits"], 12);
    assert_eq!(u32_at(&blob, 156), 12);
    assert_eq!(r["file_bytes"].as_u64(), Some(blob.len() as u64));
    // The config, read independently at the offsets of docs/FORMAT.md.
    let cfg = &r["config"];
    for (key, off) in
        [("width", 40), ("bottleneck", 44), ("temporal", 48), ("head", 52), ("nsample", 56), ("modes", 60)]
    {
        assert_eq!(cfg[key].as_u64(), Some(u64::from(u32_at(&blob, off))), "{key}");
    }
    // the head switches at 148 and 152: the shipped model has both
    for (key, off) in [("head_history", 148), ("mode_scores", 152)] {
        assert_eq!(cfg[key].as_u64(), Some(u64::from(u32_at(&blob, off))), "{key}");
        assert_eq!(u32_at(&blob, off), 1, "{key}");
    }
    let l = u32_at(&blob, 112) as usize;
    assert_eq!(cfg["intervals"].as_array().unwrap().len(), l);
    assert_eq!(cfg["blocks"], 4);
    // MODEL.md section 6: per block 8 layers (weight + bias) and L MIL layers (weight + bias); the head 5 layers
    // (fc1, fc2, traj, disp, score).
    assert_eq!(l, 5, "the shipped model has 5 intervals");
    let expected_tensors = 4 * (2 * 8 + 2 * l) + 2 * 5;
    assert_eq!(expected_tensors, 114);
    assert_eq!(r["tensor_count"].as_u64(), Some(expected_tensors as u64));
    let tensors = r["tensors"].as_array().unwrap();
    assert_eq!(tensors.len(), expected_tensors);
    // int8 weights carry per-channel scales (one per output row; the conv's middle dimension), biases are int32.
    for t in tensors {
        let name = t["name"].as_str().unwrap();
        if name.ends_with(".weight") {
            assert_eq!(t["dtype"], "int8", "{name}");
            let shape: Vec<u64> = t["shape"].as_array().unwrap().iter().map(|v| v.as_u64().unwrap()).collect();
            let channels = if shape.len() == 3 { shape[1] } else { shape[0] };
            assert_eq!(t["scales"]["channels"].as_u64(), Some(channels), "{name}");
            assert_eq!(t["bytes"].as_u64(), Some(shape.iter().product::<u64>()), "{name}");
            assert!(t["scales"]["w_min"].as_f64().unwrap() > 0.0, "{name}");
        } else {
            assert_eq!(t["dtype"], "int32", "{name}");
            assert!(t.get("scales").is_none(), "{name}");
        }
    }
    let fc1 = tensors.iter().find(|t| t["name"] == "head.fc1.weight").unwrap();
    let (c, h) = (u64::from(u32_at(&blob, 40)), u64::from(u32_at(&blob, 52)));
    // MODEL.md section 6: fc1 reads the pooled feature and, with head_history, 3 values per observed frame
    let history = u64::from(u32_at(&blob, 68));
    assert_eq!(fc1["shape"], serde_json::json!([h, c + 3 * history]));
    // Engine memory: size_of the core's engines.
    let engines = r["engines"].as_array().unwrap();
    assert_eq!(engines.len(), 2);
    assert_eq!(engines[0]["memory_bytes"].as_u64(), Some(<tpcn::Engine>::MEMORY_BYTES as u64));
    assert_eq!(engines[1]["memory_bytes"].as_u64(), Some(<tpcn::Int8Engine>::MEMORY_BYTES as u64));
    assert!(engines.iter().all(|e| e["refuses"].is_null()), "{engines:?}");
    // MACs per point by the section 7 formula (136,192 for the default widths).
    let cm = u64::from(u32_at(&blob, 48));
    assert_eq!(r["macs"]["per_point"].as_u64(), Some(macs_per_point(c, cm, l as u64)));
    assert_eq!(r["macs"]["per_neighbour"].as_u64(), Some(4 * 2 * c));

    // The text form says the same.
    let o = run(&["inspect", "models/default.tpcn"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = stdout(&o);
    assert!(text.contains("precision       int8"), "{text}");
    assert!(text.contains(&format!("checksum        OK (CRC-32 {:#010x})", u32_at(&blob, 16))), "{text}");
    assert!(text.contains("tensors         114 "), "{text}");
    assert!(text.contains("head.traj.weight"), "{text}");
    assert!(stderr(&o).is_empty(), "{}", stderr(&o));
}

#[test]
fn inspect_of_a_corrupted_copy_shows_it_and_fails_on_the_checksum() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("flipped.tpcn");
    let mut blob = std::fs::read(root().join("models/default.tpcn")).unwrap();
    let at = blob.len() / 2;
    blob[at] ^= 0x40;
    std::fs::write(&path, &blob).unwrap();
    let p = path.to_str().unwrap();
    let o = run(&["inspect", p]);
    assert_eq!(o.status.code(), Some(1));
    let line = error_line(&o);
    assert!(line.contains(p) && line.contains("checksum"), "{line}");
    let text = stdout(&o);
    assert!(text.contains("checksum        MISMATCH: stored"), "{text}");
    assert!(text.contains("tensors         114 "), "what can be read is still printed: {text}");
    assert_eq!(text.lines().filter(|l| l.contains(" blocks.") || l.contains(" head.")).count(), 114);

    let o = run(&["inspect", p, "--json"]);
    assert_eq!(o.status.code(), Some(1));
    let r = json(&o);
    assert_ne!(r["crc_stored"], r["crc_computed"]);
    assert!(r["validation"].as_str().unwrap().contains("checksum"), "{r}");
    assert!(error_line(&o).contains("checksum"));
}

/// minFDE6 of the target of scene `index`, from `predict --json` (its modes and its ground truth).
fn min_fde6(index: usize) -> (i64, f64) {
    let o = run(&[
        "predict",
        "--model",
        "models/default.tpcn",
        "--scene",
        "tests/fixtures/av1_val.tpcnd",
        "--index",
        &index.to_string(),
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let r = json(&o);
    let t = r["agents"].as_array().unwrap().iter().find(|a| a["kind"] == "target").unwrap();
    let gt = t["ground_truth"].as_array().unwrap().last().unwrap().as_array().unwrap();
    assert_eq!(gt[0], 49, "the last future frame");
    let (gx, gy) = (gt[1].as_f64().unwrap(), gt[2].as_f64().unwrap());
    let fde = t["modes"]
        .as_array()
        .unwrap()
        .iter()
        .take(6)
        .map(|m| {
            let end = m["trajectory"].as_array().unwrap().last().unwrap();
            (end[0].as_f64().unwrap() - gx).hypot(end[1].as_f64().unwrap() - gy)
        })
        .fold(f64::INFINITY, f64::min);
    (r["scene_id"].as_i64().unwrap(), fde)
}

/// Width and height from a PNG's signature and IHDR chunk.
fn png_size(path: &Path) -> (u32, u32) {
    let b = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert_eq!(&b[..8], b"\x89PNG\r\n\x1a\n", "{}: PNG signature", path.display());
    assert_eq!(&b[12..16], b"IHDR", "{}", path.display());
    let be = |o: usize| u32::from_be_bytes(b[o..o + 4].try_into().unwrap());
    (be(16), be(20))
}

#[test]
fn eval_plot_dir_draws_best_median_and_worst() {
    // The two scenes' minFDE6, computed here from predict's trajectories.
    let (a, b) = (min_fde6(0), min_fde6(1));
    assert_ne!(a.1, b.1);
    let (best, worst) = if a.1 < b.1 { (a, b) } else { (b, a) };
    let dir = tempfile::tempdir().unwrap();
    let plots = dir.path().join("plots");
    let pd = plots.to_str().unwrap();
    let args = ["eval", "--model", "models/default.tpcn", "--data", "tests/fixtures/av1_val.tpcnd", "--plot-dir", pd];
    let o = run(&[&args[..], &["--plot-n", "1", "--json"]].concat());
    assert!(o.status.success(), "{}", stderr(&o));
    let r = json(&o);
    // Two scenes, one of each group: the median of two (sorted ascending, index (2 - 1) / 2 = 0) is the best.
    let expect = [("best", best), ("median", best), ("worst", worst)];
    let listed = r["plots"].as_array().unwrap();
    assert_eq!(listed.len(), 3);
    let mut names = Vec::new();
    for ((group, (id, fde)), p) in expect.iter().zip(listed) {
        let name = format!("{group}_1_scene{id}.png");
        assert_eq!(p["group"], *group);
        assert_eq!(p["scene_id"].as_i64(), Some(*id));
        assert!((p["min_fde6"].as_f64().unwrap() - fde).abs() < 1e-9, "{p} vs {fde}");
        assert_eq!(p["file"].as_str(), Some(plots.join(&name).to_str().unwrap()));
        assert_eq!(png_size(&plots.join(&name)), (800, 800), "{name}");
        names.push(name);
    }
    let mut on_disk: Vec<String> =
        std::fs::read_dir(&plots).unwrap().map(|e| e.unwrap().file_name().into_string().unwrap()).collect();
    on_disk.sort();
    names.sort();
    assert_eq!(on_disk, names);
    // The metrics are the mean of the per-scene values.
    assert!((r["minFDE6"].as_f64().unwrap() - (a.1 + b.1) / 2.0).abs() < 1e-9, "{r}");

    // The text form says which files it wrote; the default is 3 per group (all scenes, overlapping).
    let o = run(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = stdout(&o);
    assert_eq!(text.lines().filter(|l| l.starts_with("wrote ")).count(), 6, "{text}");
    assert!(text.contains(&format!("worst_2_scene{}.png", best.0)), "{text}");
}

#[test]
fn usage_errors_exit_2_and_runtime_errors_exit_1_naming_the_file() {
    for args in [&["inspect"][..], &["eval", "--bogus"], &["frobnicate"], &["predict", "--scene", "x.csv"]] {
        let o = run(args);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
        assert!(stderr(&o).starts_with("error: "), "{args:?}: {}", stderr(&o));
    }
    let o = run(&["eval", "--plot-n", "2", "--baseline", "cv", "--data", "tests/fixtures/av1_val.tpcnd"]);
    assert_eq!(o.status.code(), Some(2), "--plot-n needs --plot-dir: {}", stderr(&o));

    let missing = "no/such/model.tpcn";
    for args in [
        &["inspect", missing][..],
        &["predict", "--model", missing, "--scene", "tests/fixtures/av1/3463.csv"],
        &["eval", "--model", missing, "--data", "tests/fixtures/av1_val.tpcnd"],
        &["bench", "--model", missing, "--data", "tests/fixtures/av1_val.tpcnd"],
    ] {
        let o = run(args);
        assert_eq!(o.status.code(), Some(1), "{args:?}");
        let line = error_line(&o);
        assert!(line.contains(missing), "{args:?}: {line}");
    }
    let o = run(&["info", "no/such/data.tpcnd"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(error_line(&o).contains("no/such/data.tpcnd"));
    // An empty split names the directory; the import summary and warning come before the error line.
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("x.tpcnd");
    let o = run(&["import", "av1", "--in", "tests/fixtures/av1", "--split", "train", "--out", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    let e = stderr(&o);
    let last = e.lines().last().unwrap();
    assert!(last.starts_with("error: tests/fixtures/av1: --split train selects no file"), "{e}");
    assert!(!out.exists());
    let o = run(&["info", "models/default.tpcn"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(error_line(&o).contains("models/default.tpcn: a model blob, not a dataset file"));
    let o = run(&["inspect", "tests/fixtures/av1_val.tpcnd"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(error_line(&o).contains("not a model blob"));
}

/// The worked examples at the end of `--help`: every line that starts with `tpcn-tools ` after an `Example` heading.
fn examples(help: &str) -> Vec<Vec<String>> {
    let at = help.find("Example").unwrap_or(help.len());
    help[at..]
        .lines()
        .filter_map(|l| l.trim().strip_prefix("tpcn-tools "))
        .map(|l| l.split_whitespace().map(str::to_string).collect())
        .collect()
}

/// Every subcommand's `--help` ends with examples, and each example runs (exit 0) as written, in order, in a
/// scratch directory: the repository's files (`models/`, `tests/`) are linked into it, outputs land in it.
#[cfg(unix)]
#[test]
fn every_help_ends_with_examples_that_run() {
    let scratch = tempfile::tempdir().unwrap();
    for d in ["models", "tests"] {
        std::os::unix::fs::symlink(root().join(d), scratch.path().join(d)).unwrap();
    }
    let top = run(&["--help"]);
    assert!(top.status.success());
    let top = stdout(&top);
    assert!(top.contains("Exit codes: 0 success, 1 error"), "{top}");
    let mut ran = 0;
    for sub in ["synth", "import", "eval", "predict", "convert", "bench", "inspect", "info"] {
        assert!(top.contains(&format!("  {sub} ")), "{sub} listed: {top}");
        let o = run(&[sub, "--help"]);
        assert!(o.status.success(), "{sub} --help");
        let help = stdout(&o);
        let ex = examples(&help);
        assert!(!ex.is_empty(), "{sub} --help has an example: {help}");
        for args in ex {
            assert!(args.first().is_some_and(|a| a == sub || sub == "synth" || sub == "convert"), "{sub}: {args:?}");
            let args: Vec<&str> = args.iter().map(String::as_str).collect();
            let o = run_in(scratch.path(), &args);
            assert!(o.status.success(), "`tpcn-tools {}` from `{sub} --help` fails: {}", args.join(" "), stderr(&o));
            ran += 1;
        }
    }
    assert!(ran >= 14, "{ran} examples ran");
    assert_eq!(png_size(&scratch.path().join("forecast.png")), (800, 800));
    assert!(scratch.path().join("av1-int8.tpcn").is_file());
}

//! `tpcn-tools predict` as a user meets it (issue #20, item 7): the CSV's own TRACK_IDs in the table and the JSON,
//! any CSV file name, one-line errors for outputs that cannot be written, the README's output file git-ignored.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::Value;

const BIN: &str = env!("CARGO_BIN_EXE_tpcn-tools");
const MODEL: &str = "models/default.tpcn";
const CSV: &str = "tests/fixtures/av1/3463.csv";

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn run(args: &[&str]) -> Output {
    Command::new(BIN).args(args).current_dir(root()).output().expect("the binary runs")
}

fn json(o: &Output) -> Value {
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&o.stdout).expect("one JSON object")
}

/// The CSV read here, independently of the importer: TRACK_IDs in order of first appearance, the AGENT's, and the
/// tracks with a row at one of the AGENT's first 20 timestamps (the observed ones).
fn csv_tracks(path: &Path) -> (Vec<String>, String, BTreeSet<String>) {
    let text = std::fs::read_to_string(path).unwrap();
    let rows: Vec<Vec<&str>> = text.lines().skip(1).map(|l| l.split(',').collect()).collect();
    let mut order: Vec<String> = Vec::new();
    for r in &rows {
        if !order.iter().any(|t| t == r[1]) {
            order.push(r[1].to_string());
        }
    }
    let agent = rows.iter().find(|r| r[2] == "AGENT").unwrap()[1].to_string();
    let mut stamps: Vec<f64> = rows.iter().filter(|r| r[2] == "AGENT").map(|r| r[0].parse().unwrap()).collect();
    stamps.sort_by(f64::total_cmp);
    let observed = rows
        .iter()
        .filter(|r| stamps[..20].contains(&r[0].parse::<f64>().unwrap()))
        .map(|r| r[1].to_string())
        .collect();
    (order, agent, observed)
}

#[test]
fn the_table_and_the_json_show_the_csvs_track_ids() {
    let (order, agent, observed) = csv_tracks(&root().join(CSV));
    let v = json(&run(&["predict", "--model", MODEL, "--scene", CSV, "--json"]));
    let agents = v["agents"].as_array().unwrap();
    assert_eq!(agents[0]["track_id"], agent.as_str(), "the target is the CSV's AGENT");
    for a in agents {
        let id = a["track_id"].as_str().expect("every agent has its TRACK_ID");
        // `track` is the TRACK_ID's number: its order of first appearance in the file
        assert_eq!(order[a["track"].as_u64().unwrap() as usize], id);
    }
    // every observed track is forecast or counted as not forecast
    let n = agents.len() as u64 + v["agents_not_forecast"].as_u64().unwrap();
    assert_eq!(n, observed.len() as u64);
    // the table: one row per forecast agent, each starting with its TRACK_ID, the target's first
    let o = run(&["predict", "--model", MODEL, "--scene", CSV]);
    assert_eq!(o.status.code(), Some(0));
    let text = String::from_utf8(o.stdout).unwrap();
    let rows: Vec<&str> = text.lines().skip(2).collect();
    assert_eq!(rows.len(), agents.len(), "{text}");
    for (row, a) in rows.iter().zip(agents) {
        assert_eq!(row.split_whitespace().next(), a["track_id"].as_str(), "{text}");
    }
    assert!(rows[0].split_whitespace().nth(1) == Some("target"), "{text}");
}

#[test]
fn any_csv_file_name_is_accepted() {
    let want = json(&run(&["predict", "--model", MODEL, "--scene", CSV, "--json"]));
    assert_eq!(want["scene_id"], 3463);
    let dir = tempfile::tempdir().unwrap();
    for name in ["scene.csv", "my log 2026-12-17.csv", "3463.v2.csv"] {
        let path = dir.path().join(name);
        std::fs::copy(root().join(CSV), &path).unwrap();
        let got = json(&run(&["predict", "--model", MODEL, "--scene", path.to_str().unwrap(), "--json"]));
        assert_eq!(got["scene_id"], 0, "{name}: a name that is not a number gives scene id 0");
        assert_eq!(got["scene_name"], name);
        assert_eq!(got["agents"], want["agents"], "{name}: the same forecast");
    }
}

/// stderr is exactly one `error: ` line with no Debug dump or panic.
fn one_line_error(o: &Output) -> String {
    assert_eq!(o.status.code(), Some(1));
    let e = String::from_utf8_lossy(&o.stderr).into_owned();
    let lines: Vec<&str> = e.lines().collect();
    assert_eq!(lines.len(), 1, "one line: {e}");
    assert!(lines[0].starts_with("error: "), "{e}");
    assert!(!e.contains("panicked") && !e.contains(" {") && !e.contains("Os "), "no panic or Debug: {e}");
    lines[0].to_string()
}

#[test]
fn an_output_that_cannot_be_written_is_a_one_line_error_naming_it() {
    let bad = "no/such/dir/forecast.png";
    let line = one_line_error(&run(&["predict", "--model", MODEL, "--scene", CSV, "--plot", bad]));
    assert!(line.starts_with(&format!("error: --plot {bad}: cannot write: ")), "{line}");
    assert!(line.contains("No such file or directory"), "{line}");
    // a directory is not a file either
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().to_str().unwrap();
    let line = one_line_error(&run(&["predict", "--model", MODEL, "--scene", CSV, "--plot", d]));
    assert!(line.starts_with(&format!("error: --plot {d}: cannot write: ")), "{line}");
    // the JSON on a full device (Linux's /dev/full)
    if let Ok(full) = std::fs::OpenOptions::new().write(true).open("/dev/full") {
        let o = Command::new(BIN)
            .args(["predict", "--model", MODEL, "--scene", CSV, "--json"])
            .current_dir(root())
            .stdout(full)
            .output()
            .unwrap();
        let line = one_line_error(&o);
        assert!(line.starts_with("error: stdout: cannot write the JSON: "), "{line}");
    }
}

#[test]
fn the_readmes_output_file_is_git_ignored() {
    let readme = std::fs::read_to_string(root().join("README.md")).unwrap();
    let first = readme.lines().find(|l| l.starts_with("cargo run") && l.contains(" predict ")).unwrap();
    let out = first.split_whitespace().skip_while(|w| *w != "--plot").nth(1).expect("the command has --plot FILE");
    let ignore = std::fs::read_to_string(root().join(".gitignore")).unwrap();
    assert!(ignore.lines().any(|l| l == out || l == format!("/{out}")), "{out} is not in .gitignore");
}

#[test]
fn eval_counts_the_agents_predict_does_not_forecast() {
    // eval --json's agents_not_forecast is the sum of predict's over the dataset's scenes
    let data = "tests/fixtures/av1_val.tpcnd";
    let per_scene: u64 = ["0", "1"]
        .iter()
        .map(|i| {
            let v = json(&run(&["predict", "--model", MODEL, "--scene", data, "--index", i, "--json"]));
            v["agents_not_forecast"].as_u64().unwrap()
        })
        .sum();
    let v = json(&run(&["eval", "--model", MODEL, "--data", data, "--json"]));
    assert_eq!(v["scenes"], 2);
    assert_eq!(v["agents_not_forecast"].as_u64(), Some(per_scene));
    assert!(per_scene > 0, "3463.csv has an agent outside the crop");
}

//! `tpcn-tools import`: Argoverse 1 CSV and Argoverse 2 scenario importers, checked against the fixture files
//! under `tests/fixtures/` (values read from the CSV / parquet / JSON by hand or by an independent parse here),
//! malformed inputs, and, where `../shared` exists, the full shared AV1 set.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use tpcn_tools::dataset::{self, Instance, Kind, Point, Scene};
use tpcn_tools::import::{self, av1, av2};

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures")
}

fn av1_fixture(name: &str) -> PathBuf {
    fixtures().join("av1").join(name)
}

const AV2_ID: &str = "0a0a2bb7-c4f4-44cd-958a-9ee15cb34aca";

fn av2_fixture() -> PathBuf {
    fixtures().join("av2").join(AV2_ID)
}

fn shared() -> Option<PathBuf> {
    let p = std::env::var_os("TPCN_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared"));
    p.is_dir().then_some(p)
}

fn by_track(scene: &Scene, track: i64) -> &Instance {
    scene.instances.iter().find(|i| i.track == track && i.kind != Kind::Lane).expect("track present")
}

fn pt(x: f64, y: f64, frame: i32) -> Point {
    Point { x, y, frame }
}

// ---------------------------------------------------------------- AV1: values read by hand from the fixtures

#[test]
fn av1_target_points_are_the_agent_rows_by_timestamp_rank() {
    let s = av1::read_file(&av1_fixture("3553.csv")).unwrap();
    assert_eq!((s.id, s.name.as_str()), (3553, "3553.csv"));
    // Tracks in order of first appearance: AV (0), AGENT ...029589 (1), OTHERS 029607, 029690, 029648, 029696.
    assert_eq!(s.instances.len(), 6);
    assert_eq!(s.instances.iter().map(|i| i.track).collect::<Vec<_>>(), vec![0, 1, 2, 3, 4, 5]);
    let t = s.target().unwrap();
    assert_eq!(t.track, 1);
    assert_eq!(s.instances[0].kind, Kind::Agent, "the AV is an agent");
    assert_eq!((t.points.len(), t.future.len()), (20, 30));
    // Line 101: the AGENT row at the 20th distinct timestamp (315976721.0199119).
    assert_eq!(t.points[19], pt(3399.294785556253, 1822.92050001896, 19));
    // Line 106: the 21st timestamp, the first future frame; line 221: the 50th.
    assert_eq!(t.future[0], pt(3400.3519834735607, 1823.971709881716, 20));
    assert_eq!(t.future[29], pt(3432.9934748065057, 1853.899269585049, 49));
}

#[test]
fn av1_track_appearing_mid_window_has_its_frames() {
    let s = av1::read_file(&av1_fixture("3553.csv")).unwrap();
    // Track ...029696 is the 6th track seen; it has rows at the 11th..30th AGENT timestamps (frames 10..29),
    // first on line 55.
    let a = by_track(&s, 5);
    assert_eq!(a.kind, Kind::Agent);
    assert_eq!(a.points.iter().map(|p| p.frame).collect::<Vec<_>>(), (10..20).collect::<Vec<_>>());
    assert_eq!(a.future.iter().map(|p| p.frame).collect::<Vec<_>>(), (20..30).collect::<Vec<_>>());
    assert_eq!(a.points[0], pt(3292.0297182365694, 1795.9772873836207, 10));
}

#[test]
fn av1_future_only_tracks_are_counted_not_written() {
    let (s, stats) = av1::read_file_stats(&av1_fixture("1554.csv")).unwrap();
    // 7 tracks; ...078389 (frames 30..34), ...078391 and ...078390 (35..37) have no observed row.
    assert_eq!(stats, av1::FileStats { future_only_tracks: 3, snapped_rows: 0 });
    assert_eq!(s.instances.iter().map(|i| i.track).collect::<Vec<_>>(), vec![0, 1, 2, 3]);
    assert_eq!(s.target().unwrap().track, 2);
    // ...078386 enters at frame 18 and stays to the end.
    let late = by_track(&s, 3);
    assert_eq!(late.points.iter().map(|p| p.frame).collect::<Vec<_>>(), vec![18, 19]);
    assert_eq!(late.future.len(), 30);
}

/// An independent reading of a fixture with the `csv` crate: every row becomes exactly one point of its track, at
/// the rank of its timestamp among the AGENT's, and nothing else is in the scene.
fn check_against_csv(path: &Path) {
    let scene = av1::read_file(path).unwrap();
    let mut rd = csv::Reader::from_path(path).unwrap();
    let rows: Vec<csv::StringRecord> = rd.records().map(|r| r.unwrap()).collect();
    let mut agent_ts: Vec<f64> = rows.iter().filter(|r| &r[2] == "AGENT").map(|r| r[0].parse().unwrap()).collect();
    agent_ts.sort_by(f64::total_cmp);
    agent_ts.dedup();
    assert_eq!(agent_ts.len(), 50);
    let mut order: Vec<String> = Vec::new();
    let mut expect: HashMap<usize, (String, Vec<Point>)> = HashMap::new();
    for r in &rows {
        let k = match order.iter().position(|t| t == &r[1]) {
            Some(k) => k,
            None => {
                order.push(r[1].to_string());
                order.len() - 1
            }
        };
        let ts: f64 = r[0].parse().unwrap();
        let frame = agent_ts.iter().position(|&a| a == ts).unwrap() as i32;
        let e = expect.entry(k).or_insert_with(|| (r[2].to_string(), Vec::new()));
        e.1.push(pt(r[3].parse().unwrap(), r[4].parse().unwrap(), frame));
    }
    let mut written = 0;
    for (k, (ty, mut pts)) in expect {
        pts.sort_by_key(|p| p.frame);
        let (obs, fut): (Vec<Point>, Vec<Point>) = pts.into_iter().partition(|p| p.frame < 20);
        let inst = scene.instances.iter().find(|i| i.track == k as i64);
        if obs.is_empty() {
            assert!(inst.is_none(), "{}: future-only track {k} written", path.display());
            continue;
        }
        written += 1;
        let inst = inst.unwrap();
        assert_eq!(inst.kind, if ty == "AGENT" { Kind::Target } else { Kind::Agent });
        assert_eq!(inst.points, obs, "{}: track {k}", path.display());
        assert_eq!(inst.future, fut, "{}: track {k}", path.display());
    }
    assert_eq!(scene.instances.len(), written);
}

#[test]
fn av1_fixtures_agree_with_an_independent_csv_reading() {
    for f in ["3463.csv", "3553.csv", "1554.csv"] {
        check_against_csv(&av1_fixture(f));
    }
}

#[test]
fn av1_committed_val_fixture_is_reproduced_byte_for_byte() {
    let inputs = vec![av1_fixture("3463.csv"), av1_fixture("3553.csv")];
    let (ds, report) = import::import_av1(&inputs, None).unwrap();
    assert!(report.is_none());
    assert_eq!(ds.source, "tpcn-tools import av1 --in 3463.csv --in 3553.csv");
    let bytes = dataset::to_bytes(&ds).unwrap();
    let committed = std::fs::read(fixtures().join("av1_val.tpcnd")).unwrap();
    assert!(bytes == committed, "re-import differs from tests/fixtures/av1_val.tpcnd");
    let back = dataset::read(&fixtures().join("av1_val.tpcnd")).unwrap();
    assert_eq!(back.scenes.iter().map(|s| s.id).collect::<Vec<_>>(), vec![3463, 3553]);
}

// ---------------------------------------------------------------- AV1: malformed input

/// A valid file: the AGENT (`a`) at timestamps 10.0, 10.1, ..., 14.9, the AV (`v`) at the first 3.
fn good_csv() -> Vec<String> {
    let mut l = vec![av1::HEADER.to_string()];
    for k in 0..50 {
        let ts = format!("{}.{}", 10 + k / 10, k % 10);
        l.push(format!("{ts},a,AGENT,{}.5,-2,PIT", 100 + k));
        if k < 3 {
            l.push(format!("{ts},v,AV,{k},0,PIT"));
        }
    }
    l
}

fn write_csv(dir: &Path, name: &str, lines: &[String]) -> PathBuf {
    let p = dir.join(name);
    let text = if lines.is_empty() { String::new() } else { lines.join("\n") + "\n" };
    std::fs::write(&p, text).unwrap();
    p
}

/// Import `lines` as `<dir>/<name>` and return the error message, which must name the file and `line`.
fn error_at(name: &str, lines: &[String], line: Option<usize>) -> String {
    let dir = tempfile::tempdir().unwrap();
    let p = write_csv(dir.path(), name, lines);
    let e = av1::read_file(&p).expect_err("malformed input accepted").to_string();
    let want = match line {
        Some(l) => format!("{}:{l}: ", p.display()),
        None => format!("{}: ", p.display()),
    };
    assert!(e.starts_with(&want), "`{e}` does not start with `{want}`");
    e
}

#[test]
fn av1_good_csv_imports() {
    let dir = tempfile::tempdir().unwrap();
    let s = av1::read_file(&write_csv(dir.path(), "17.csv", &good_csv())).unwrap();
    assert_eq!(s.id, 17);
    assert_eq!(s.instances.len(), 2);
    assert_eq!(s.instances[0].points[19], pt(119.5, -2.0, 19));
    assert_eq!(s.instances[1].points, vec![pt(0.0, 0.0, 0), pt(1.0, 0.0, 1), pt(2.0, 0.0, 2)]);
}

#[test]
fn av1_wrong_header() {
    let mut l = good_csv();
    l[0] = "TIMESTAMP,TRACK_ID,OBJECT_TYPE,X,Y".into();
    assert!(error_at("1.csv", &l, Some(1)).contains("header"));
    assert!(error_at("2.csv", &[], None).contains("empty file"));
}

#[test]
fn av1_missing_and_extra_columns() {
    let mut l = good_csv();
    l[4] = "10.2,a,AGENT,102.5,-2".into();
    assert!(error_at("3.csv", &l, Some(5)).contains("5 fields, expected 6"));
    let mut l = good_csv();
    l[7] = l[7].clone() + ",x";
    assert!(error_at("3.csv", &l, Some(8)).contains("7 fields"));
    let mut l = good_csv();
    l[2] = "10,,AV,0,0,PIT".into();
    assert!(error_at("3.csv", &l, Some(3)).contains("empty TRACK_ID"));
}

#[test]
fn av1_bad_and_non_finite_numbers() {
    let mut l = good_csv();
    l[10] = l[10].replace("-2,", "-2x,");
    assert!(error_at("4.csv", &l, Some(11)).contains("Y `-2x` is not a number"));
    let mut l = good_csv();
    assert_eq!(l[12], "10.8,a,AGENT,108.5,-2,PIT");
    l[12] = ",a,AGENT,108.5,-2,PIT".into();
    assert!(error_at("4.csv", &l, Some(13)).contains("TIMESTAMP `` is not a number"));
    for bad in ["inf", "NaN", "-infinity"] {
        let mut l = good_csv();
        l[20] = format!("{bad},a,AGENT,1,1,PIT");
        assert!(error_at("5.csv", &l, Some(21)).contains("TIMESTAMP"));
        let mut l = good_csv();
        l[20] = l[20].replace(",-2,", &format!(",{bad},"));
        let e = error_at("5.csv", &l, Some(21));
        assert!(e.contains("is not finite"), "{e}");
    }
}

#[test]
fn av1_agent_faults() {
    // No AGENT at all: a whole-file fault.
    let l: Vec<String> = good_csv().into_iter().filter(|r| !r.contains("AGENT")).collect();
    assert!(error_at("6.csv", &l, None).contains("no AGENT track"));
    // A second AGENT track: named at its first row.
    let mut l = good_csv();
    l.insert(9, "10.5,b,AGENT,0,0,PIT".into());
    let e = error_at("7.csv", &l, Some(10));
    assert!(e.contains("second AGENT track `b`") && e.contains("line 2"), "{e}");
    // 49 timestamps: named at the AGENT's first row (line 2).
    let mut l = good_csv();
    l.pop();
    assert!(error_at("8.csv", &l, Some(2)).contains("49 distinct timestamps, expected 50"));
    // 51 timestamps.
    let mut l = good_csv();
    l.push("15.0,a,AGENT,1,1,PIT".into());
    assert!(error_at("8.csv", &l, Some(2)).contains("51 distinct timestamps"));
}

#[test]
fn av1_duplicate_track_timestamp() {
    let mut l = good_csv();
    l.push("10.1,v,AV,7,7,PIT".into());
    let n = l.len();
    let e = error_at("9.csv", &l, Some(n));
    assert!(e.contains("already has a row at frame 1") && e.contains("on line 5"), "{e}");
}

#[test]
fn av1_off_grid_timestamp_is_snapped_within_tolerance_only() {
    // 10.1004 is 0.4 ms from the AGENT's 10.1: snapped to frame 1, counted.
    let mut l = good_csv();
    l.push("10.1004,w,OTHERS,5,5,PIT".into());
    let dir = tempfile::tempdir().unwrap();
    let (s, stats) = av1::read_file_stats(&write_csv(dir.path(), "10.csv", &l)).unwrap();
    assert_eq!(stats.snapped_rows, 1);
    assert_eq!(by_track(&s, 2).points, vec![pt(5.0, 5.0, 1)]);
    // 10.15 lies between two timestamps, 50 ms from each: an error naming the line.
    let mut l = good_csv();
    l.push("10.15,w,OTHERS,5,5,PIT".into());
    let n = l.len();
    assert!(error_at("11.csv", &l, Some(n)).contains("not one of the AGENT's 50 timestamps"));
    // Before the first timestamp.
    let mut l = good_csv();
    l.insert(1, "9.0,w,OTHERS,5,5,PIT".into());
    error_at("11.csv", &l, Some(2));
}

#[test]
fn av1_object_type_and_city_faults() {
    let mut l = good_csv();
    assert_eq!(l[4], "10.1,v,AV,1,0,PIT");
    l[4] = l[4].replace("AV", "CAR");
    assert!(error_at("12.csv", &l, Some(5)).contains("OBJECT_TYPE `CAR`"));
    let mut l = good_csv();
    l[6] = l[6].replace("AV", "OTHERS");
    let e = error_at("12.csv", &l, Some(7));
    assert!(e.contains("track `v` is OTHERS here but AV on line 3"), "{e}");
    let mut l = good_csv();
    l[30] = l[30].replace("PIT", "MIA");
    assert!(error_at("13.csv", &l, Some(31)).contains("CITY_NAME `MIA` after `PIT`"));
}

#[test]
fn av1_encoding() {
    // Invalid UTF-8 on line 4 is named; a leading byte-order mark is accepted.
    let dir = tempfile::tempdir().unwrap();
    let mut bytes = good_csv().join("\n").into_bytes();
    let at = good_csv()[..3].iter().map(|l| l.len() + 1).sum::<usize>() + 2;
    bytes[at] = 0xff;
    let p = dir.path().join("14.csv");
    std::fs::write(&p, &bytes).unwrap();
    let e = av1::read_file(&p).unwrap_err().to_string();
    assert!(e.starts_with(&format!("{}:4: not UTF-8", p.display())), "{e}");
    let p = dir.path().join("15.csv");
    std::fs::write(&p, format!("\u{feff}{}", good_csv().join("\n"))).unwrap();
    assert_eq!(av1::read_file(&p).unwrap().instances.len(), 2);
}

#[test]
fn av1_file_name_must_be_a_number() {
    let e = error_at("scene.csv", &good_csv(), None);
    assert!(e.contains("not `<number>.csv`"), "{e}");
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(200))]
    /// Truncating a real file anywhere or overwriting one byte never panics; a result that is Ok still holds a
    /// valid scene.
    #[test]
    fn av1_damaged_input_never_panics(cut in 0usize..40_000, at in 0usize..40_000, byte in 0u8..128) {
        let text = std::fs::read_to_string(av1_fixture("3463.csv")).unwrap();
        let mut b = text.into_bytes();
        let at = at % b.len();
        b[at] = byte;
        b.truncate(cut.min(b.len()));
        let text = String::from_utf8_lossy(&b);
        if let Ok((s, _)) = av1::parse("x.csv", 1, "x.csv", &text) {
            proptest::prop_assert!(dataset::validate_scene(&s).is_ok());
        }
    }
}

// ---------------------------------------------------------------- AV1: directories and the split

#[test]
fn av1_directory_split_is_by_numeric_name_and_reports_skips() {
    let dir = tempfile::tempdir().unwrap();
    // 502 files named 1..=502 (numeric order differs from the lexicographic one), file 2 broken, plus a CSV
    // without a numeric name and a non-CSV file.
    for n in 1..=502 {
        let mut l = good_csv();
        if n == 2 {
            l[3] = "x".into();
        }
        write_csv(dir.path(), &format!("{n}.csv"), &l);
    }
    write_csv(dir.path(), "notes.csv", &good_csv());
    std::fs::write(dir.path().join("README"), "not data").unwrap();

    let (train, r) = av1::read_dir(dir.path(), av1::Split::Train).unwrap();
    assert_eq!(train.iter().map(|s| s.id).collect::<Vec<_>>(), vec![1]);
    assert_eq!((r.files_in_dir, r.selected, r.imported), (502, 2, 1));
    assert_eq!(r.skipped.len(), 2);
    assert_eq!(r.skipped[0].path, dir.path().join("notes.csv"));
    assert_eq!(r.skipped[0].reason, "file name is not a number");
    assert_eq!(r.skipped[1].path, dir.path().join("2.csv"));
    assert_eq!(r.skipped[1].reason, "missing or extra columns");
    assert!(r.skipped[1].message.contains("2.csv:4: 1 fields"), "{}", r.skipped[1].message);
    assert_eq!(r.warnings.len(), 1, "502 files, not 3000: a warning");
    let summary = r.summary(5);
    assert!(summary.contains("1 of 2 selected files imported, 2 skipped"), "{summary}");
    assert!(summary.contains("skipped (missing or extra columns): 1"), "{summary}");

    let (val, r) = av1::read_dir(dir.path(), av1::Split::Val).unwrap();
    assert_eq!(val.iter().map(|s| s.id).collect::<Vec<_>>(), (3..=502).collect::<Vec<i64>>());
    assert_eq!((r.selected, r.imported), (500, 500));
    let (all, _) = av1::read_dir(dir.path(), av1::Split::All).unwrap();
    assert_eq!(all.len(), 501);
}

#[test]
fn av1_directory_import_of_the_fixtures() {
    // 3 files: fewer than 500, so all are "val" (with a warning) and train is empty.
    let (val, r) = av1::read_dir(&fixtures().join("av1"), av1::Split::Val).unwrap();
    assert_eq!(val.iter().map(|s| s.id).collect::<Vec<_>>(), vec![1554, 3463, 3553]);
    assert_eq!((r.imported, r.future_only_tracks), (3, 3));
    assert_eq!(r.warnings.len(), 1);
    let (train, _) = av1::read_dir(&fixtures().join("av1"), av1::Split::Train).unwrap();
    assert!(train.is_empty());
    // A directory among several inputs, and --split with files, are refused.
    let e = import::import_av1(&[fixtures().join("av1"), av1_fixture("3463.csv")], None).unwrap_err();
    assert!(e.to_string().contains("must be the only --in"), "{e}");
    let e = import::import_av1(&[av1_fixture("3463.csv")], Some(av1::Split::Val)).unwrap_err();
    assert!(e.to_string().contains("--split applies to a directory"), "{e}");
}

#[test]
fn av1_full_shared_set_splits_2500_500() {
    let Some(shared) = shared() else {
        println!("skipped: shared data not found");
        return;
    };
    let tar = shared.join("data/argoverse1/sequences.tar.xz");
    if !tar.is_file() {
        println!("skipped: shared data not found ({} missing)", tar.display());
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let st = std::process::Command::new("tar").arg("-xJf").arg(&tar).arg("-C").arg(dir.path()).status().unwrap();
    assert!(st.success(), "tar -xJf {} failed", tar.display());
    let mut numbers: Vec<i64> = std::fs::read_dir(dir.path())
        .unwrap()
        .filter_map(|e| e.unwrap().file_name().to_str()?.strip_suffix(".csv")?.parse().ok())
        .collect();
    numbers.sort();
    assert_eq!(numbers.len(), 3000);
    let t0 = std::time::Instant::now();
    let (train, rt) = av1::read_dir(dir.path(), av1::Split::Train).unwrap();
    let (val, rv) = av1::read_dir(dir.path(), av1::Split::Val).unwrap();
    println!("imported 3000 files in {:.2} s", t0.elapsed().as_secs_f64());
    assert!(rt.skipped.is_empty() && rv.skipped.is_empty(), "{}\n{}", rt.summary(10), rv.summary(10));
    assert!(rt.warnings.is_empty() && rv.warnings.is_empty());
    assert_eq!((train.len(), val.len()), (2500, 500));
    assert_eq!(train.iter().map(|s| s.id).collect::<Vec<_>>(), numbers[..2500]);
    assert_eq!(val.iter().map(|s| s.id).collect::<Vec<_>>(), numbers[2500..]);
    assert!(train.iter().chain(&val).all(|s| dataset::validate_scene(s).is_ok()));
    // The two val fixtures are among the val scenes, imported identically.
    for f in ["3463.csv", "3553.csv"] {
        let s = av1::read_file(&av1_fixture(f)).unwrap();
        assert_eq!(val.iter().find(|v| v.id == s.id), Some(&s));
    }
}

// ---------------------------------------------------------------- AV2

fn av2_scene() -> Scene {
    av2::read_scenario(&av2_fixture(), 0).unwrap().0
}

fn map_json() -> serde_json::Value {
    let p = av2_fixture().join(format!("log_map_archive_{AV2_ID}.json"));
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

#[test]
fn av2_frames_are_timesteps_30_to_79() {
    let s = av2_scene();
    assert_eq!((s.id, s.name.as_str()), (0, AV2_ID));
    // Values read with pyarrow from the parquet: the focal track 89320 is the 10th track seen (id 9).
    let t = s.target().unwrap();
    assert_eq!(t.track, 9);
    assert_eq!((t.points.len(), t.future.len()), (20, 30));
    assert_eq!(t.points[0], pt(1955.1482188748503, 640.2795705958357, 0)); // timestep 30
    assert_eq!(t.points[19], pt(1949.3979618477363, 635.8674057084376, 19)); // timestep 49
    assert_eq!(t.future[0], pt(1949.1011314210966, 635.581911504812, 20)); // timestep 50
    assert_eq!(t.future[29], pt(1939.7868553584278, 627.4169330098516, 49)); // timestep 79
                                                                             // Track 89356 (id 20) appears at timestep 43 and is seen up to 79 (37 rows in the window).
    let a = by_track(&s, 20);
    assert_eq!(a.points[0], pt(1950.224484820044, 654.320066852224, 13));
    assert_eq!((a.points.len(), a.future.len()), (7, 30));
    // 21 tracks have a row at timesteps 30..49: the target and 20 agents (pedestrians, cyclists, ... included).
    assert_eq!(s.instances.iter().filter(|i| i.kind == Kind::Agent).count(), 20);
}

#[test]
fn av2_one_lane_per_segment_with_av2_centerlines() {
    let s = av2_scene();
    let map = map_json();
    let segs = map["lane_segments"].as_object().unwrap();
    let lanes: Vec<&Instance> = s.instances.iter().filter(|i| i.kind == Kind::Lane).collect();
    assert_eq!(lanes.len(), segs.len());
    assert_eq!(lanes.len(), 53);
    let mut ids: Vec<i64> = segs.keys().map(|k| k.parse().unwrap()).collect();
    ids.sort();
    assert_eq!(lanes.iter().map(|l| l.track).collect::<Vec<_>>(), ids);
    assert!(lanes.iter().all(|l| l.points.len() == 10 && l.points.iter().all(|p| p.frame == 0)));
    // Lanes come after every agent.
    let first_lane = s.instances.iter().position(|i| i.kind == Kind::Lane).unwrap();
    assert!(s.instances[first_lane..].iter().all(|i| i.kind == Kind::Lane));

    // Segment 199252800: both boundaries are straight 2-point lines, so the resampled points are k/9 of the way
    // along each and the centerline point is their average.
    let seg = &segs["199252800"];
    let b = |side: &str, k: usize, c: &str| seg[side][k][c].as_f64().unwrap();
    let lane = lanes.iter().find(|l| l.track == 199252800).unwrap();
    for k in 0..10 {
        let u = k as f64 / 9.0;
        let lx =
            b("left_lane_boundary", 0, "x") + (b("left_lane_boundary", 1, "x") - b("left_lane_boundary", 0, "x")) * u;
        let ly =
            b("left_lane_boundary", 0, "y") + (b("left_lane_boundary", 1, "y") - b("left_lane_boundary", 0, "y")) * u;
        let rx = b("right_lane_boundary", 0, "x")
            + (b("right_lane_boundary", 1, "x") - b("right_lane_boundary", 0, "x")) * u;
        let ry = b("right_lane_boundary", 0, "y")
            + (b("right_lane_boundary", 1, "y") - b("right_lane_boundary", 0, "y")) * u;
        let p = lane.points[k];
        assert!((p.x - (lx + rx) / 2.0).abs() < 1e-9 && (p.y - (ly + ry) / 2.0).abs() < 1e-9, "point {k}: {p:?}");
    }
    // First and last points by hand: ((2036.3 + 2033.3) / 2, (710.47 + 714.35) / 2), ((1980 + 1980) / 2,
    // (663.33 + 670.16) / 2).
    assert!((lane.points[0].x - 2034.8).abs() < 1e-9 && (lane.points[0].y - 712.41).abs() < 1e-9);
    assert!((lane.points[9].x - 1980.0).abs() < 1e-9 && (lane.points[9].y - 666.745).abs() < 1e-9);

    // Segment 199256307 (13 and 15 boundary points, with height): point 4 as computed by av2's
    // `compute_midpoint_line` in numpy (3-D arc length; a 2-D arc length would be about 1 mm off).
    let lane = lanes.iter().find(|l| l.track == 199256307).unwrap();
    let p = lane.points[4];
    assert!((p.x - 1952.7298121292888).abs() < 1e-9 && (p.y - 641.6393378947702).abs() < 1e-9, "{p:?}");
}

#[test]
fn av2_committed_fixture_is_reproduced_byte_for_byte() {
    let ds = import::import_av2(&[av2_fixture()]).unwrap();
    assert_eq!(ds.source, format!("tpcn-tools import av2 --in {AV2_ID}"));
    let bytes = dataset::to_bytes(&ds).unwrap();
    let committed = std::fs::read(fixtures().join(format!("av2_{AV2_ID}.tpcnd"))).unwrap();
    assert!(bytes == committed, "re-import differs from the committed av2 fixture");
    // The folder holding scenario folders imports the same scene.
    let ds2 = import::import_av2(&[fixtures().join("av2")]).unwrap();
    assert_eq!(ds2.scenes, ds.scenes);
}

#[test]
fn av2_errors_name_the_file() {
    let dir = tempfile::tempdir().unwrap();
    // A folder without a parquet is not a scenario.
    let e = import::import_av2(&[dir.path().to_path_buf()]).unwrap_err().to_string();
    assert!(e.contains(&dir.path().display().to_string()), "{e}");
    // A corrupt parquet.
    let sc = dir.path().join("s1");
    std::fs::create_dir(&sc).unwrap();
    std::fs::write(sc.join("scenario_s1.parquet"), b"PAR1 not really").unwrap();
    std::fs::copy(av2_fixture().join(format!("log_map_archive_{AV2_ID}.json")), sc.join("log_map_archive_s1.json"))
        .unwrap();
    let e = av2::read_scenario(&sc, 0).unwrap_err().to_string();
    assert!(e.contains("scenario_s1.parquet") && e.contains("not a readable parquet file"), "{e}");
    // The real parquet under another name: its scenario_id column does not match.
    std::fs::copy(av2_fixture().join(format!("scenario_{AV2_ID}.parquet")), sc.join("scenario_s1.parquet")).unwrap();
    let e = av2::read_scenario(&sc, 0).unwrap_err().to_string();
    assert!(e.contains("scenario_s1.parquet") && e.contains(&format!("scenario_id column is `{AV2_ID}`")), "{e}");
    // A bad map: truncated JSON, and a lane boundary of zero length.
    let sc = dir.path().join(AV2_ID);
    std::fs::create_dir(&sc).unwrap();
    std::fs::copy(
        av2_fixture().join(format!("scenario_{AV2_ID}.parquet")),
        sc.join(format!("scenario_{AV2_ID}.parquet")),
    )
    .unwrap();
    let map_path = sc.join(format!("log_map_archive_{AV2_ID}.json"));
    std::fs::write(&map_path, r#"{"lane_segments": {"5": {"id": 5, "left_lane_boundary": ["#).unwrap();
    let e = av2::read_scenario(&sc, 0).unwrap_err().to_string();
    assert!(e.contains(&map_path.display().to_string()) && e.contains("map JSON"), "{e}");
    let p = r#"{"x": 1.0, "y": 2.0, "z": 0.0}"#;
    let q = r#"{"x": 4.0, "y": 6.0, "z": 0.0}"#;
    std::fs::write(
        &map_path,
        format!(r#"{{"lane_segments": {{"5": {{"id": 5, "left_lane_boundary": [{p}, {p}], "right_lane_boundary": [{p}, {q}]}}}}}}"#),
    )
    .unwrap();
    let e = av2::read_scenario(&sc, 0).unwrap_err().to_string();
    assert!(e.contains(&map_path.display().to_string()) && e.contains("lane segment 5: left boundary"), "{e}");
    // A valid one-lane map works: centerline of left (1,2)-(1,2)... replaced by a proper segment.
    let r = r#"{"x": 3.0, "y": 2.0, "z": 0.0}"#;
    let s = r#"{"x": 3.0, "y": 6.0, "z": 0.0}"#;
    let l2 = r#"{"x": 1.0, "y": 6.0, "z": 0.0}"#;
    std::fs::write(
        &map_path,
        format!(r#"{{"lane_segments": {{"5": {{"id": 5, "left_lane_boundary": [{p}, {l2}], "right_lane_boundary": [{r}, {s}]}}}}}}"#),
    )
    .unwrap();
    let (scene, _) = av2::read_scenario(&sc, 3).unwrap();
    let lane = scene.instances.last().unwrap();
    assert_eq!((scene.id, lane.kind, lane.track), (3, Kind::Lane, 5));
    // Left x = 1, right x = 3, both from y = 2 to y = 6: the centerline is x = 2, y = 2 + 4 k / 9.
    for (k, p) in lane.points.iter().enumerate() {
        assert!((p.x - 2.0).abs() < 1e-12 && (p.y - (2.0 + 4.0 * k as f64 / 9.0)).abs() < 1e-12, "{k}: {p:?}");
    }
}

/// A parquet row: track id, timestep, x, y.
type Row<'a> = (&'a str, i64, f64, f64);

/// Write a scenario parquet with the columns the importer reads (uncompressed; the reader handles both).
fn write_parquet(path: &Path, scenario: &str, focal: &str, rows: &[Row]) {
    use parquet::data_type::{ByteArray, ByteArrayType, DoubleType, Int64Type};
    use parquet::file::properties::WriterProperties;
    use parquet::file::writer::SerializedFileWriter;
    use parquet::schema::parser::parse_message_type;
    let schema = parse_message_type(
        "message schema { REQUIRED BYTE_ARRAY track_id (UTF8); REQUIRED INT64 timestep; REQUIRED DOUBLE position_x; \
         REQUIRED DOUBLE position_y; REQUIRED BYTE_ARRAY scenario_id (UTF8); REQUIRED BYTE_ARRAY focal_track_id (UTF8); }",
    )
    .unwrap();
    let file = std::fs::File::create(path).unwrap();
    let mut w =
        SerializedFileWriter::new(file, std::sync::Arc::new(schema), WriterProperties::builder().build().into())
            .unwrap();
    let mut rg = w.next_row_group().unwrap();
    let strings = |f: &dyn Fn(&Row) -> String| -> Vec<ByteArray> {
        rows.iter().map(|r| ByteArray::from(f(r).as_str())).collect()
    };
    let mut k = 0;
    while let Some(mut col) = rg.next_column().unwrap() {
        match k {
            0 => col.typed::<ByteArrayType>().write_batch(&strings(&|r| r.0.to_string()), None, None),
            1 => col.typed::<Int64Type>().write_batch(&rows.iter().map(|r| r.1).collect::<Vec<_>>(), None, None),
            2 => col.typed::<DoubleType>().write_batch(&rows.iter().map(|r| r.2).collect::<Vec<_>>(), None, None),
            3 => col.typed::<DoubleType>().write_batch(&rows.iter().map(|r| r.3).collect::<Vec<_>>(), None, None),
            4 => col.typed::<ByteArrayType>().write_batch(&strings(&|_| scenario.to_string()), None, None),
            _ => col.typed::<ByteArrayType>().write_batch(&strings(&|_| focal.to_string()), None, None),
        }
        .unwrap();
        col.close().unwrap();
        k += 1;
    }
    rg.close().unwrap();
    w.close().unwrap();
}

fn small_scenario(dir: &Path, rows: &[Row]) -> PathBuf {
    let sc = dir.join("s");
    std::fs::create_dir_all(&sc).unwrap();
    write_parquet(&sc.join("scenario_s.parquet"), "s", "F", rows);
    std::fs::write(sc.join("log_map_archive_s.json"), r#"{"lane_segments": {}}"#).unwrap();
    sc
}

#[test]
fn av2_test_split_scenario_has_no_future_and_window_is_applied() {
    let dir = tempfile::tempdir().unwrap();
    // F: timesteps 0..49 (a test-split scenario: no future). A: 29 (outside), 30, 49. B: only 60 (future only).
    // C: only 10 (before the window).
    let mut rows: Vec<Row> = (0..50).map(|t| ("F", t, t as f64, -(t as f64))).collect();
    rows.extend([
        ("A", 29, 9.0, 9.0),
        ("A", 30, 1.0, 2.0),
        ("A", 49, 3.0, 4.0),
        ("B", 60, 5.0, 5.0),
        ("C", 10, 0.0, 0.0),
    ]);
    let sc = small_scenario(dir.path(), &rows);
    let (s, stats) = av2::read_scenario(&sc, 0).unwrap();
    assert_eq!(stats, av2::ScenarioStats { future_only_tracks: 1, outside_window_tracks: 1 });
    assert_eq!(s.instances.len(), 2);
    let t = s.target().unwrap();
    assert_eq!(t.track, 0);
    assert!(t.future.is_empty());
    assert_eq!(t.points.first(), Some(&pt(30.0, -30.0, 0)));
    assert_eq!(t.points.last(), Some(&pt(49.0, -49.0, 19)));
    assert_eq!(s.instances[1].points, vec![pt(1.0, 2.0, 0), pt(3.0, 4.0, 19)]);
}

#[test]
fn av2_malformed_tracks_are_errors_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let check = |rows: &[Row], want: &str| {
        let sc = small_scenario(dir.path(), rows);
        let e = av2::read_scenario(&sc, 0).unwrap_err().to_string();
        assert!(e.contains("scenario_s.parquet") && e.contains(want), "`{e}` lacks `{want}`");
    };
    let focal: Vec<Row> = (30..50).map(|t| ("F", t, 0.0, 0.0)).collect();
    let mut rows = focal.clone();
    rows.push(("F", 40, 1.0, 1.0));
    check(&rows, "row 20: track `F` already has timestep 40 at row 10");
    let mut rows = focal.clone();
    rows[5].2 = f64::NAN;
    check(&rows, "row 5: `position_x` is NaN");
    rows[5].2 = f64::INFINITY;
    check(&rows, "row 5: `position_x` is inf");
    check(&focal[..19], "focal track `F` has no row at timestep 49");
    check(&[("G", 49, 0.0, 0.0)], "focal track `F` has no row");
    check(&[], "no rows");
}

#[test]
fn av2_shared_scenarios_import() {
    let Some(shared) = shared() else {
        println!("skipped: shared data not found");
        return;
    };
    let root = shared.join("data/av2");
    if !root.is_dir() {
        println!("skipped: shared data not found ({} missing)", root.display());
        return;
    }
    let ds = import::import_av2(std::slice::from_ref(&root)).unwrap();
    assert_eq!(ds.scenes.len(), 4);
    for (k, s) in ds.scenes.iter().enumerate() {
        assert_eq!(s.id, k as i64);
        let map = root.join(&s.name).join(format!("log_map_archive_{}.json", s.name));
        let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(map).unwrap()).unwrap();
        let n = v["lane_segments"].as_object().unwrap().len();
        assert_eq!(s.instances.iter().filter(|i| i.kind == Kind::Lane).count(), n, "{}", s.name);
        let split = std::fs::read_to_string(root.join(&s.name).join("SPLIT")).unwrap();
        let has_future = s.instances.iter().any(|i| !i.future.is_empty());
        assert_eq!(has_future, split.trim() != "test", "{}: split {split}", s.name);
    }
}

// ---------------------------------------------------------------- the command line

fn cli(args: &[&std::ffi::OsStr]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_tpcn-tools")).arg("import").args(args).output().unwrap()
}

#[test]
fn cli_imports_a_directory_split_and_reports() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("val.tpcnd");
    let o = cli(&[
        "av1".as_ref(),
        "--in".as_ref(),
        fixtures().join("av1").as_os_str(),
        "--split".as_ref(),
        "val".as_ref(),
        "--out".as_ref(),
        out.as_os_str(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("3 of 3 selected files imported, 0 skipped; 3 future-only tracks not written"), "{err}");
    assert!(err.contains("warning: ") && err.contains("not the 3000"), "{err}");
    let ds = dataset::read(&out).unwrap();
    assert_eq!(ds.scenes.iter().map(|s| s.id).collect::<Vec<_>>(), vec![1554, 3463, 3553]);
    assert_eq!(ds.source, "tpcn-tools import av1 --split val --in av1");
}

#[test]
fn cli_av2_reproduces_the_committed_fixture_and_fails_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("s.tpcnd");
    let o = cli(&["av2".as_ref(), "--in".as_ref(), av2_fixture().as_os_str(), "--out".as_ref(), out.as_os_str()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(std::fs::read(&out).unwrap() == std::fs::read(fixtures().join(format!("av2_{AV2_ID}.tpcnd"))).unwrap());
    // A broken CSV in a list of files: exit status 1, the message names the file and line, no output written.
    let bad = write_csv(dir.path(), "20.csv", &[av1::HEADER.to_string(), "1,a,AGENT,x,1,PIT".to_string()]);
    let out = dir.path().join("bad.tpcnd");
    let o = cli(&["av1".as_ref(), "--in".as_ref(), bad.as_os_str(), "--out".as_ref(), out.as_os_str()]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains(&format!("{}:2: X `x` is not a number", bad.display())), "{err}");
    assert!(!out.exists());
}

//! Argoverse 2 motion-forecasting scenarios (a `scenario_<id>.parquet` with its `log_map_archive_<id>.json`) into
//! [`Scene`]s.
//!
//! The mapping (docs/DATA.md, "Importers"):
//!
//! - **Frames**: timesteps 30..=49 are the observed frames 0..=19, timesteps 50..=79 the future frames 20..=49;
//!   rows at other timesteps are outside the window and not used. A test-split scenario (50 timesteps) has no
//!   future.
//! - **Kinds**: the `focal_track_id` track is the target (it must have a row at timestep 49); every other track
//!   with at least one row at timesteps 30..=49 is an agent, whatever its `object_type` (vehicles, pedestrians,
//!   cyclists, buses, static and background objects, ... all are kept). Tracks with no observed row in the
//!   window are not written (counted in [`ScenarioStats::future_only_tracks`]).
//! - **Track ids**: agents: the order of first appearance of the `track_id` among the parquet rows (0 for the
//!   first); lanes: the lane segment id.
//! - **Lanes**: one [`Kind::Lane`] instance per lane segment of the map, in ascending id order, after the agents.
//!   Its points are the segment's centerline computed from the left and right boundaries as the av2 API does
//!   ([`centerline`]).
//! - **Scene**: id = index of the scenario in the import (0 for the first), name = the scenario id.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use parquet::file::reader::{FileReader, SerializedFileReader};
use parquet::record::Field;
use serde::Deserialize;

use super::{ErrorKind, ImportError};
use crate::dataset::{Instance, Kind, Point, Scene, HISTORY, HORIZON};

/// The first timestep of the observed window (frame 0).
pub const FIRST_TIMESTEP: i64 = 30;
/// Points per lane centerline in the av2 API (`NUM_CENTERLINE_INTERP_PTS`).
pub const CENTERLINE_POINTS: usize = 10;

/// What an import of one scenario counted besides the scene.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ScenarioStats {
    /// Tracks with rows in the future window only: not written.
    pub future_only_tracks: usize,
    /// Tracks with no row at timesteps 30..=79 at all: not written.
    pub outside_window_tracks: usize,
}

/// Whether `dir` is a scenario folder (holds a `scenario_*.parquet`).
pub fn is_scenario_dir(dir: &Path) -> bool {
    dir.is_dir() && find_one(dir, "scenario_", ".parquet").is_ok()
}

/// The scenario folders inside `dir`, sorted by name.
pub fn list_scenarios(dir: &Path) -> Result<Vec<PathBuf>, ImportError> {
    let io = |error| ImportError::Io { path: dir.display().to_string(), error };
    let mut out = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(io)? {
        let p = entry.map_err(io)?.path();
        if is_scenario_dir(&p) {
            out.push(p);
        }
    }
    out.sort();
    Ok(out)
}

/// Read scenario folders; scene `k` gets id `k`. The first failing folder is the error.
pub fn read_scenarios(folders: &[PathBuf]) -> Result<Vec<Scene>, ImportError> {
    let bar = crate::progress::bar(folders.len() as u64, "importing", "scenarios", folders.len() < 2);
    let scenes = folders
        .iter()
        .enumerate()
        .map(|(k, f)| {
            let r = read_scenario(f, k as i64).map(|(s, _)| s);
            bar.inc(1);
            r
        })
        .collect();
    bar.finish_and_clear();
    scenes
}

fn find_one(dir: &Path, prefix: &str, suffix: &str) -> Result<PathBuf, ImportError> {
    let io = |error| ImportError::Io { path: dir.display().to_string(), error };
    let mut found = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(io)? {
        let p = entry.map_err(io)?.path();
        let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
        if name.starts_with(prefix) && name.ends_with(suffix) && name.len() > prefix.len() + suffix.len() {
            found.push(p);
        }
    }
    found.sort();
    match found.len() {
        1 => Ok(found.remove(0)),
        n => Err(ImportError::File {
            path: dir.display().to_string(),
            kind: ErrorKind::Format,
            msg: format!("{n} files named {prefix}<id>{suffix}, expected exactly 1"),
        }),
    }
}

/// Read one scenario folder (`scenario_<id>.parquet` + `log_map_archive_<id>.json`) as scene `id`.
pub fn read_scenario(dir: &Path, id: i64) -> Result<(Scene, ScenarioStats), ImportError> {
    let parquet = find_one(dir, "scenario_", ".parquet")?;
    let map = find_one(dir, "log_map_archive_", ".json")?;
    let scenario_id = parquet
        .file_name()
        .and_then(|n| n.to_str())
        .and_then(|n| n.strip_prefix("scenario_"))
        .and_then(|n| n.strip_suffix(".parquet"))
        .unwrap_or_default()
        .to_string();
    let tracks = read_tracks(&parquet)?;
    if tracks.scenario_id != scenario_id {
        return Err(ImportError::File {
            path: parquet.display().to_string(),
            kind: ErrorKind::Format,
            msg: format!("scenario_id column is `{}` but the file is named for `{scenario_id}`", tracks.scenario_id),
        });
    }
    let (mut instances, stats) = track_instances(&parquet, &tracks)?;
    instances.extend(read_lanes(&map)?);
    Ok((Scene { id, name: scenario_id, instances }, stats))
}

/// The rows of a scenario parquet that the import uses.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Tracks {
    /// The `scenario_id` column (the same on every row).
    pub scenario_id: String,
    /// The `focal_track_id` column (the same on every row).
    pub focal_track_id: String,
    /// Track ids in order of first appearance.
    pub track_ids: Vec<String>,
    /// Rows: (index into `track_ids`, timestep, x, y, 0-based row number).
    pub rows: Vec<(usize, i64, f64, f64, usize)>,
}

/// Read the track rows of a scenario parquet (columns `track_id, timestep, position_x, position_y,
/// scenario_id, focal_track_id`). A panic of the parquet reader on a corrupt file is reported as a format error
/// where panics unwind (tests; docs/RELIABILITY.md finding F3); the release binary (`panic = "abort"`) aborts.
pub fn read_tracks(path: &Path) -> Result<Tracks, ImportError> {
    std::panic::catch_unwind(|| read_tracks_unguarded(path)).unwrap_or_else(|e| {
        let why = e.downcast_ref::<String>().map(String::as_str).or(e.downcast_ref::<&str>().copied()).unwrap_or("");
        Err(ImportError::File {
            path: path.display().to_string(),
            kind: ErrorKind::Format,
            msg: format!("not a readable parquet file: the parquet reader panicked ({why})"),
        })
    })
}

fn read_tracks_unguarded(path: &Path) -> Result<Tracks, ImportError> {
    let shown = path.display().to_string();
    let fail = |msg: String| ImportError::File { path: shown.clone(), kind: ErrorKind::Format, msg };
    let file = std::fs::File::open(path).map_err(|error| ImportError::Io { path: shown.clone(), error })?;
    let reader = SerializedFileReader::new(file).map_err(|e| fail(format!("not a readable parquet file: {e}")))?;
    let names = ["track_id", "timestep", "position_x", "position_y", "scenario_id", "focal_track_id"];
    let schema = reader.metadata().file_metadata().schema_descr_ptr();
    let mut col = [usize::MAX; 6];
    for (k, name) in names.iter().enumerate() {
        col[k] = (0..schema.num_columns())
            .find(|&c| schema.column(c).path().string() == *name)
            .ok_or_else(|| fail(format!("missing column `{name}`")))?;
    }
    let rows = reader.get_row_iter(None).map_err(|e| fail(format!("cannot read rows: {e}")))?;
    let mut out = Tracks::default();
    let mut index: HashMap<String, usize> = HashMap::new();
    for (r, row) in rows.enumerate() {
        let row = row.map_err(|e| fail(format!("row {r}: {e}")))?;
        let fields: Vec<&Field> = row.get_column_iter().map(|(_, f)| f).collect();
        let get = |k: usize| -> Result<&Field, ImportError> {
            fields.get(col[k]).copied().ok_or_else(|| fail(format!("row {r}: no `{}` field", names[k])))
        };
        let text = |k: usize| -> Result<String, ImportError> {
            match get(k)? {
                Field::Str(s) => Ok(s.clone()),
                f => Err(fail(format!("row {r}: `{}` is {f:?}, expected a string", names[k]))),
            }
        };
        let number = |k: usize| -> Result<f64, ImportError> {
            let v = match get(k)? {
                Field::Double(v) => *v,
                Field::Float(v) => f64::from(*v),
                f => return Err(fail(format!("row {r}: `{}` is {f:?}, expected a float", names[k]))),
            };
            if v.is_finite() {
                Ok(v)
            } else {
                Err(ImportError::File {
                    path: shown.clone(),
                    kind: ErrorKind::NonFinite,
                    msg: format!("row {r}: `{}` is {v}", names[k]),
                })
            }
        };
        let timestep = match get(1)? {
            Field::Long(v) => *v,
            Field::Int(v) => i64::from(*v),
            Field::ULong(v) => i64::try_from(*v).map_err(|_| fail(format!("row {r}: timestep {v} out of range")))?,
            f => return Err(fail(format!("row {r}: `timestep` is {f:?}, expected an integer"))),
        };
        let track = text(0)?;
        let (x, y) = (number(2)?, number(3)?);
        let (sid, focal) = (text(4)?, text(5)?);
        if r == 0 {
            out.scenario_id = sid;
            out.focal_track_id = focal;
        } else if sid != out.scenario_id || focal != out.focal_track_id {
            return Err(fail(format!(
                "row {r}: scenario_id / focal_track_id `{sid}` / `{focal}` differ from row 0's `{}` / `{}`",
                out.scenario_id, out.focal_track_id
            )));
        }
        let next = out.track_ids.len();
        let t = *index.entry(track.clone()).or_insert(next);
        if t == next {
            out.track_ids.push(track);
        }
        out.rows.push((t, timestep, x, y, r));
    }
    if out.rows.is_empty() {
        return Err(fail("no rows".into()));
    }
    Ok(out)
}

/// The frame of a timestep, if it lies in the window 30..=79.
pub fn frame_of_timestep(timestep: i64) -> Option<i32> {
    let f = timestep.checked_sub(FIRST_TIMESTEP)?;
    (0..i64::from(HISTORY + HORIZON)).contains(&f).then_some(f as i32)
}

/// Target and agent instances of a scenario's tracks (see the module documentation).
pub fn track_instances(path: &Path, tracks: &Tracks) -> Result<(Vec<Instance>, ScenarioStats), ImportError> {
    let shown = path.display().to_string();
    let focal = tracks.track_ids.iter().position(|t| *t == tracks.focal_track_id).ok_or_else(|| ImportError::File {
        path: shown.clone(),
        kind: ErrorKind::Agent,
        msg: format!("focal track `{}` has no row", tracks.focal_track_id),
    })?;
    const FRAMES: usize = (HISTORY + HORIZON) as usize;
    let mut cells: Vec<[Option<(f64, f64, usize)>; FRAMES]> = vec![[None; FRAMES]; tracks.track_ids.len()];
    for &(t, timestep, x, y, r) in &tracks.rows {
        let Some(f) = frame_of_timestep(timestep) else { continue };
        if let Some((_, _, prev)) = cells[t][f as usize] {
            return Err(ImportError::File {
                path: shown.clone(),
                kind: ErrorKind::Duplicate,
                msg: format!("row {r}: track `{}` already has timestep {timestep} at row {prev}", tracks.track_ids[t]),
            });
        }
        cells[t][f as usize] = Some((x, y, r));
    }
    let mut stats = ScenarioStats::default();
    let mut out = Vec::new();
    for (t, cell) in cells.iter().enumerate() {
        let pt = |(f, c): (usize, &Option<(f64, f64, usize)>)| c.map(|(x, y, _)| Point { x, y, frame: f as i32 });
        let points: Vec<Point> = cell.iter().enumerate().take(HISTORY as usize).filter_map(pt).collect();
        let future: Vec<Point> = cell.iter().enumerate().skip(HISTORY as usize).filter_map(pt).collect();
        if t == focal && points.last().map(|p| p.frame) != Some(HISTORY - 1) {
            return Err(ImportError::File {
                path: shown.clone(),
                kind: ErrorKind::Agent,
                msg: format!("focal track `{}` has no row at timestep 49 (\"now\")", tracks.track_ids[t]),
            });
        }
        if points.is_empty() {
            if future.is_empty() {
                stats.outside_window_tracks += 1;
            } else {
                stats.future_only_tracks += 1;
            }
            continue;
        }
        let kind = if t == focal { Kind::Target } else { Kind::Agent };
        out.push(Instance { kind, track: t as i64, points, future });
    }
    Ok((out, stats))
}

#[derive(Deserialize)]
struct MapFile {
    lane_segments: BTreeMap<String, LaneSegment>,
}

#[derive(Deserialize)]
struct LaneSegment {
    id: i64,
    left_lane_boundary: Vec<Xyz>,
    right_lane_boundary: Vec<Xyz>,
}

#[derive(Deserialize)]
struct Xyz {
    x: f64,
    y: f64,
    z: f64,
}

/// Read the lane segments of a map file as lane instances (ascending id, centerline by [`centerline`]).
pub fn read_lanes(path: &Path) -> Result<Vec<Instance>, ImportError> {
    let shown = path.display().to_string();
    let bad = |kind: ErrorKind, msg: String| ImportError::File { path: shown.clone(), kind, msg };
    let text = std::fs::read_to_string(path).map_err(|error| ImportError::Io { path: shown.clone(), error })?;
    let map: MapFile = serde_json::from_str(&text).map_err(|e| bad(ErrorKind::Format, format!("map JSON: {e}")))?;
    let mut lanes = Vec::with_capacity(map.lane_segments.len());
    for (key, seg) in &map.lane_segments {
        if key.parse::<i64>().ok() != Some(seg.id) {
            return Err(bad(ErrorKind::Map, format!("lane segment under key `{key}` has id {}", seg.id)));
        }
        let xyz = |b: &[Xyz]| b.iter().map(|p| [p.x, p.y, p.z]).collect::<Vec<[f64; 3]>>();
        let points = centerline(&xyz(&seg.left_lane_boundary), &xyz(&seg.right_lane_boundary), CENTERLINE_POINTS)
            .map_err(|m| bad(ErrorKind::Map, format!("lane segment {}: {m}", seg.id)))?;
        lanes.push(Instance {
            kind: Kind::Lane,
            track: seg.id,
            points: points.into_iter().map(|[x, y]| Point { x, y, frame: 0 }).collect(),
            future: Vec::new(),
        });
    }
    lanes.sort_by_key(|l| l.track);
    Ok(lanes)
}

/// The centerline of a lane segment as av2's `compute_midpoint_line` computes it: both boundaries resampled to
/// `n` points equally spaced in 3-D arc length ([`interp_arc`]) and averaged, x and y kept. A boundary of a single
/// point (a cul-de-sac) is paired with every point of the other boundary instead (av2's
/// `compute_mid_pivot_arc`), giving as many points as that boundary has.
pub fn centerline(left: &[[f64; 3]], right: &[[f64; 3]], n: usize) -> Result<Vec<[f64; 2]>, String> {
    if let Some(p) = left.iter().chain(right).find(|p| p.iter().any(|v| !v.is_finite())) {
        return Err(format!("non-finite boundary point {p:?}"));
    }
    let mid = |a: &[f64; 3], b: &[f64; 3]| [(a[0] + b[0]) / 2.0, (a[1] + b[1]) / 2.0];
    match (left, right) {
        ([], _) | (_, []) => Err("empty lane boundary".into()),
        ([one], other) | (other, [one]) => Ok(other.iter().map(|p| mid(one, p)).collect()),
        _ => {
            let l = interp_arc(n, left).map_err(|m| format!("left boundary: {m}"))?;
            let r = interp_arc(n, right).map_err(|m| format!("right boundary: {m}"))?;
            Ok(l.iter().zip(&r).map(|(a, b)| mid(a, b)).collect())
        }
    }
}

/// `n` points equally spaced in arc length along a polyline of at least two points, as av2's `interp_arc`:
/// parameters `k / (n - 1)` of the normalised cumulative chord length, each placed on the segment whose
/// cumulative range holds it (`np.digitize`), the first and last parameters on the first and last segments.
/// A zero-length segment that would be chosen (av2 divides by its length and gets NaN) gives its start point.
/// A polyline of zero total length is an error.
pub fn interp_arc(n: usize, points: &[[f64; 3]]) -> Result<Vec<[f64; 3]>, String> {
    let m = points.len();
    if m < 2 {
        return Err(format!("{m} points, need at least 2"));
    }
    let chord: Vec<f64> = points
        .windows(2)
        .map(|w| ((w[1][0] - w[0][0]).powi(2) + (w[1][1] - w[0][1]).powi(2) + (w[1][2] - w[0][2]).powi(2)).sqrt())
        .collect();
    let total: f64 = chord.iter().sum();
    if total <= 0.0 || !total.is_finite() {
        return Err(format!("zero or non-finite length ({total})"));
    }
    let chord: Vec<f64> = chord.iter().map(|c| c / total).collect();
    let mut cum = vec![0.0; m];
    for k in 0..m - 1 {
        cum[k + 1] = cum[k] + chord[k];
    }
    let step = if n > 1 { 1.0 / (n - 1) as f64 } else { 0.0 };
    let mut out = Vec::with_capacity(n);
    for k in 0..n {
        let s = if k + 1 == n && n > 1 { 1.0 } else { k as f64 * step };
        // np.digitize: number of cumulative values <= s.
        let mut bin = cum.partition_point(|&c| c <= s);
        if bin == 0 || s <= 0.0 {
            bin = 1;
        }
        if bin >= m || s >= 1.0 {
            bin = m - 1;
        }
        let (a, b) = (points[bin - 1], points[bin]);
        let len = chord[bin - 1];
        let u = if len > 0.0 { (s - cum[bin - 1]) / len } else { 0.0 };
        out.push([a[0] + (b[0] - a[0]) * u, a[1] + (b[1] - a[1]) * u, a[2] + (b[2] - a[2]) * u]);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_window() {
        assert_eq!(frame_of_timestep(29), None);
        assert_eq!(frame_of_timestep(30), Some(0));
        assert_eq!(frame_of_timestep(49), Some(19));
        assert_eq!(frame_of_timestep(50), Some(20));
        assert_eq!(frame_of_timestep(79), Some(49));
        assert_eq!(frame_of_timestep(80), None);
        assert_eq!(frame_of_timestep(i64::MIN), None);
    }

    #[test]
    fn interp_arc_spaces_points_by_length() {
        // An L: 3 m along x, then 1 m along y (total 4); 5 points at 0, 1, 2, 3, 4 m.
        let p = [[0.0, 0.0, 0.0], [3.0, 0.0, 0.0], [3.0, 1.0, 0.0]];
        let out = interp_arc(5, &p).unwrap();
        let want = [[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0], [3.0, 1.0]];
        for (o, w) in out.iter().zip(want) {
            assert!((o[0] - w[0]).abs() < 1e-12 && (o[1] - w[1]).abs() < 1e-12, "{o:?} vs {w:?}");
        }
        // Height counts in the arc length: a 3-4-5 climb of 5 m, then 5 m flat: the midpoint is the corner.
        let q = [[0.0, 0.0, 0.0], [3.0, 0.0, 4.0], [8.0, 0.0, 4.0]];
        assert_eq!(interp_arc(3, &q).unwrap()[1], [3.0, 0.0, 4.0]);
    }

    #[test]
    fn interp_arc_rejects_degenerate_lines() {
        assert!(interp_arc(10, &[[1.0, 2.0, 0.0]]).is_err());
        assert!(interp_arc(10, &[[1.0, 2.0, 0.0], [1.0, 2.0, 0.0]]).is_err());
        // A repeated point inside a line is harmless.
        let out = interp_arc(3, &[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]]).unwrap();
        assert_eq!(out, vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]]);
    }

    #[test]
    fn centerline_pivots_around_a_single_point() {
        let c = centerline(&[[0.0, 0.0, 0.0]], &[[2.0, 2.0, 0.0], [4.0, 0.0, 0.0], [2.0, -2.0, 0.0]], 10).unwrap();
        assert_eq!(c, vec![[1.0, 1.0], [2.0, 0.0], [1.0, -1.0]]);
    }
}

//! Argoverse 1 motion-forecasting CSV files (one scene per file) into [`Scene`]s.
//!
//! A file has the header `TIMESTAMP,TRACK_ID,OBJECT_TYPE,X,Y,CITY_NAME` and one row per track per timestamp.
//! The mapping (docs/DATA.md, "Importers"):
//!
//! - **Frames**: the rank of a row's timestamp among the 50 distinct timestamps of the `AGENT` track. Ranks 0..19
//!   are observed (`points`), 20..49 the future (`future`). A row whose timestamp is not one of the 50 is snapped
//!   to the nearest one if it lies within [`SNAP_TOLERANCE_S`] of it (counted in [`FileStats::snapped_rows`]),
//!   otherwise the file is rejected with an error naming the line.
//! - **Kinds**: `AGENT` is the target, `AV` and `OTHERS` are agents.
//! - **Track ids**: the order of first appearance of the `TRACK_ID` in the file (0 for the first track seen);
//!   the UUID string is not kept. Instances are written in that order.
//! - **Scene**: id = the file's number (`1234.csv` -> 1234), name = the file name.
//! - Tracks seen only in the future (no observed point) are not written; they are counted in
//!   [`FileStats::future_only_tracks`].

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use rayon::prelude::*;

use super::{ErrorKind, ImportError};
use crate::dataset::{Instance, Kind, Point, Scene, HISTORY, HORIZON};

/// The header line every file must start with.
pub const HEADER: &str = "TIMESTAMP,TRACK_ID,OBJECT_TYPE,X,Y,CITY_NAME";

/// A row whose timestamp lies within this many seconds of one of the AGENT's timestamps is snapped to it
/// (a hundredth of the smallest step seen in the data, 0.09 s); farther away is an error.
pub const SNAP_TOLERANCE_S: f64 = 1e-3;

/// Frames per scene (observed and future).
const FRAMES: usize = (HISTORY + HORIZON) as usize;

/// Number of files in the full Argoverse 1 set of this project and the size of its validation split.
pub const FULL_SET_FILES: usize = 3000;
/// The last this many files (by numeric name) of a directory are the validation split.
pub const VAL_FILES: usize = 500;

/// Which files of a directory to import (docs/DATA.md: files sorted by numeric name, the last 500 are
/// validation, the others training).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Split {
    /// All but the last 500 files.
    Train,
    /// The last 500 files.
    Val,
    /// Every file.
    All,
}

impl Split {
    /// The lower-case name used on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Val => "val",
            Split::All => "all",
        }
    }

    /// The index range of the split among `n` files sorted by numeric name.
    pub fn range(self, n: usize) -> std::ops::Range<usize> {
        let first_val = n.saturating_sub(VAL_FILES);
        match self {
            Split::Train => 0..first_val,
            Split::Val => first_val..n,
            Split::All => 0..n,
        }
    }
}

/// What an import of one file counted besides the scene.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct FileStats {
    /// Tracks with rows only at future timestamps: not written (the format has no place for them).
    pub future_only_tracks: usize,
    /// Rows whose timestamp was snapped to an AGENT timestamp within [`SNAP_TOLERANCE_S`].
    pub snapped_rows: usize,
}

/// One file that was not imported.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Skipped {
    /// The file.
    pub path: PathBuf,
    /// The category of the fault (a short phrase, used for the summary).
    pub reason: &'static str,
    /// The full message (names the file and, where there is one, the line).
    pub message: String,
}

/// What a directory import did.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Report {
    /// `*.csv` files in the directory with a numeric name (the set the split is taken over).
    pub files_in_dir: usize,
    /// Files of the requested split.
    pub selected: usize,
    /// Files imported (one scene each).
    pub imported: usize,
    /// Files not imported, in numeric order (also `*.csv` files without a numeric name, outside the split).
    pub skipped: Vec<Skipped>,
    /// Sum of [`FileStats::future_only_tracks`] over the imported files.
    pub future_only_tracks: usize,
    /// Sum of [`FileStats::snapped_rows`] over the imported files.
    pub snapped_rows: usize,
    /// Warnings (e.g. a directory that does not hold the 3,000 files the split is defined on).
    pub warnings: Vec<String>,
}

impl Report {
    /// Skipped files counted by reason, in order of first occurrence.
    pub fn skipped_by_reason(&self) -> Vec<(&'static str, usize)> {
        let mut out: Vec<(&'static str, usize)> = Vec::new();
        for s in &self.skipped {
            match out.iter_mut().find(|(r, _)| *r == s.reason) {
                Some(e) => e.1 += 1,
                None => out.push((s.reason, 1)),
            }
        }
        out
    }

    /// A human-readable summary: counts, skipped files by reason and the first `examples` messages.
    pub fn summary(&self, examples: usize) -> String {
        let mut s = format!(
            "{} of {} selected files imported, {} skipped; {} future-only tracks not written, {} rows snapped",
            self.imported,
            self.selected,
            self.skipped.len(),
            self.future_only_tracks,
            self.snapped_rows
        );
        for w in &self.warnings {
            s.push_str(&format!("\nwarning: {w}"));
        }
        for (reason, n) in self.skipped_by_reason() {
            s.push_str(&format!("\n  skipped ({reason}): {n}"));
        }
        for k in self.skipped.iter().take(examples) {
            s.push_str(&format!("\n  {}", k.message));
        }
        if self.skipped.len() > examples {
            s.push_str(&format!("\n  ... and {} more", self.skipped.len() - examples));
        }
        s
    }
}

/// Read one Argoverse 1 CSV file into a scene.
pub fn read_file(path: &Path) -> Result<Scene, ImportError> {
    read_file_stats(path).map(|(s, _)| s)
}

/// Read one Argoverse 1 CSV file into a scene, with what the import counted.
pub fn read_file_stats(path: &Path) -> Result<(Scene, FileStats), ImportError> {
    let (shown, text) = read_text(path)?;
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let id = file_number(path).ok_or_else(|| ImportError::File {
        path: shown.clone(),
        kind: ErrorKind::Name,
        msg: "file name is not `<number>.csv` (the number is the scene id)".into(),
    })?;
    parse(&shown, id, &name, &text)
}

/// The file's text and its name as shown in errors.
fn read_text(path: &Path) -> Result<(String, String), ImportError> {
    let shown = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|error| ImportError::Io { path: shown.clone(), error })?;
    let text = String::from_utf8(bytes).map_err(|e| {
        let valid = &e.as_bytes()[..e.utf8_error().valid_up_to()];
        ImportError::Line {
            path: shown.clone(),
            line: valid.iter().filter(|&&b| b == b'\n').count() + 1,
            kind: ErrorKind::Encoding,
            msg: format!("not UTF-8 (byte {})", valid.len()),
        }
    })?;
    Ok((shown, text))
}

/// Read one Argoverse 1 CSV file of any name into a scene for `predict`, with each track's original `TRACK_ID`
/// (`ids[track]`, for the scene's track numbers). The scene id is the file's number for a file named `<n>.csv`,
/// else 0; the name is the file name.
pub fn read_any_name(path: &Path) -> Result<(Scene, Vec<String>), ImportError> {
    let (shown, text) = read_text(path)?;
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let (scene, _, ids) = parse_ids(&shown, file_number(path).unwrap_or(0), &name, &text)?;
    Ok((scene, ids))
}

/// The number `n` of a file named `<n>.csv`.
pub fn file_number(path: &Path) -> Option<i64> {
    if path.extension()? != "csv" {
        return None;
    }
    let stem = path.file_stem()?.to_str()?;
    if stem.is_empty() || !stem.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    stem.parse().ok()
}

struct Row {
    line: usize,
    ts: f64,
    track: usize,
    x: f64,
    y: f64,
}

/// Parse the text of one file (a leading byte-order mark is ignored). `path` is used in error messages only; `id`
/// and `name` become the scene's.
pub fn parse(path: &str, id: i64, name: &str, text: &str) -> Result<(Scene, FileStats), ImportError> {
    parse_ids(path, id, name, text).map(|(s, f, _)| (s, f))
}

/// [`parse`], also giving the `TRACK_ID` of each track number (the order of first appearance).
fn parse_ids(path: &str, id: i64, name: &str, text: &str) -> Result<(Scene, FileStats, Vec<String>), ImportError> {
    let at = |line: usize, kind: ErrorKind, msg: String| ImportError::Line { path: path.to_string(), line, kind, msg };
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut lines = text.lines().enumerate().map(|(k, l)| (k + 1, l.strip_suffix('\r').unwrap_or(l)));
    match lines.next() {
        Some((_, h)) if h == HEADER => {}
        Some((_, h)) => {
            return Err(at(1, ErrorKind::Header, format!("header is `{}`, expected `{HEADER}`", clip(h))));
        }
        None => return Err(ImportError::File { path: path.into(), kind: ErrorKind::Header, msg: "empty file".into() }),
    }
    let mut ids: HashMap<&str, usize> = HashMap::new();
    // Per track: object type and first line.
    let mut tracks: Vec<(&str, usize)> = Vec::new();
    let mut names: Vec<&str> = Vec::new();
    let mut rows = Vec::new();
    let mut city: Option<&str> = None;
    let mut agent: Option<usize> = None;
    for (line, l) in lines {
        if l.trim().is_empty() {
            continue;
        }
        let mut f = l.split(',');
        let mut fields = [""; 6];
        let mut n = 0;
        for part in f.by_ref() {
            if n < 6 {
                fields[n] = part;
            }
            n += 1;
        }
        if n != 6 {
            return Err(at(line, ErrorKind::Columns, format!("{n} fields, expected 6 ({HEADER})")));
        }
        let [ts, track_id, obj, x, y, c] = fields;
        let num = |v: &str, col: &str| -> Result<f64, ImportError> {
            let parsed: f64 = v
                .trim()
                .parse()
                .map_err(|_| at(line, ErrorKind::Number, format!("{col} `{}` is not a number", clip(v))))?;
            if parsed.is_finite() {
                Ok(parsed)
            } else {
                Err(at(line, ErrorKind::NonFinite, format!("{col} `{}` is not finite", clip(v))))
            }
        };
        let ts = num(ts, "TIMESTAMP")?;
        let x = num(x, "X")?;
        let y = num(y, "Y")?;
        if track_id.is_empty() {
            return Err(at(line, ErrorKind::Columns, "empty TRACK_ID".into()));
        }
        if !matches!(obj, "AGENT" | "AV" | "OTHERS") {
            return Err(at(
                line,
                ErrorKind::ObjectType,
                format!("OBJECT_TYPE `{}` is not AGENT, AV or OTHERS", clip(obj)),
            ));
        }
        match city {
            None => city = Some(c),
            Some(prev) if prev != c => {
                return Err(at(line, ErrorKind::City, format!("CITY_NAME `{}` after `{}`", clip(c), clip(prev))));
            }
            Some(_) => {}
        }
        let next = tracks.len();
        let track = *ids.entry(track_id).or_insert(next);
        if track == next {
            tracks.push((obj, line));
            names.push(track_id);
            if obj == "AGENT" {
                if let Some(a) = agent {
                    return Err(at(
                        line,
                        ErrorKind::Agent,
                        format!("second AGENT track `{}` (the first began on line {})", clip(track_id), tracks[a].1),
                    ));
                }
                agent = Some(track);
            }
        } else if tracks[track].0 != obj {
            return Err(at(
                line,
                ErrorKind::ObjectType,
                format!("track `{}` is {obj} here but {} on line {}", clip(track_id), tracks[track].0, tracks[track].1),
            ));
        }
        rows.push(Row { line, ts, track, x, y });
    }
    let agent = agent.ok_or_else(|| ImportError::File {
        path: path.into(),
        kind: ErrorKind::Agent,
        msg: "no AGENT track".into(),
    })?;
    let mut stamps: Vec<f64> = rows.iter().filter(|r| r.track == agent).map(|r| r.ts).collect();
    stamps.sort_by(f64::total_cmp);
    stamps.dedup();
    let frames = FRAMES;
    if stamps.len() != frames {
        return Err(at(
            tracks[agent].1,
            ErrorKind::Agent,
            format!("the AGENT track (first row here) has {} distinct timestamps, expected {frames}", stamps.len()),
        ));
    }
    // frame_of[track][frame] = index of the row, to catch duplicates.
    let mut cells: Vec<[Option<usize>; FRAMES]> = vec![[None; FRAMES]; tracks.len()];
    let mut stats = FileStats::default();
    for (k, r) in rows.iter().enumerate() {
        let (frame, snapped) = frame_of(&stamps, r.ts).ok_or_else(|| {
            let (lo, hi) = (stamps[0], stamps[frames - 1]);
            at(
                r.line,
                ErrorKind::Timestamp,
                format!(
                    "TIMESTAMP {} is not one of the AGENT's {frames} timestamps ({lo} ..= {hi}) and not within \
                     {SNAP_TOLERANCE_S} s of one",
                    r.ts
                ),
            )
        })?;
        if let Some(prev) = cells[r.track][frame] {
            return Err(at(
                r.line,
                ErrorKind::Duplicate,
                format!(
                    "track already has a row at frame {frame} (timestamp {}) on line {}",
                    stamps[frame], rows[prev].line
                ),
            ));
        }
        cells[r.track][frame] = Some(k);
        stats.snapped_rows += snapped as usize;
    }
    let mut instances = Vec::with_capacity(tracks.len());
    for (t, cell) in cells.iter().enumerate() {
        let pt = |(f, c): (usize, &Option<usize>)| c.map(|k| Point { x: rows[k].x, y: rows[k].y, frame: f as i32 });
        let points: Vec<Point> = cell.iter().enumerate().take(HISTORY as usize).filter_map(pt).collect();
        let future: Vec<Point> = cell.iter().enumerate().skip(HISTORY as usize).filter_map(pt).collect();
        if points.is_empty() {
            stats.future_only_tracks += 1;
            continue;
        }
        let kind = if t == agent { Kind::Target } else { Kind::Agent };
        instances.push(Instance { kind, track: t as i64, points, future });
    }
    Ok((Scene { id, name: name.to_string(), instances }, stats, names.into_iter().map(String::from).collect()))
}

/// Rank of `ts` among `stamps` (sorted), exact or within [`SNAP_TOLERANCE_S`]; `(rank, snapped)`.
fn frame_of(stamps: &[f64], ts: f64) -> Option<(usize, bool)> {
    match stamps.binary_search_by(|s| s.total_cmp(&ts)) {
        Ok(k) => Some((k, false)),
        Err(k) => {
            let below = k.checked_sub(1).map(|j| (j, ts - stamps[j]));
            let above = stamps.get(k).map(|s| (k, s - ts));
            let best = match (below, above) {
                (Some(b), Some(a)) => Some(if a.1 < b.1 { a } else { b }),
                (b, a) => b.or(a),
            }?;
            (best.1 <= SNAP_TOLERANCE_S).then_some((best.0, true))
        }
    }
}

fn clip(s: &str) -> String {
    const MAX: usize = 60;
    if s.chars().count() <= MAX {
        s.to_string()
    } else {
        format!("{}...", s.chars().take(MAX).collect::<String>())
    }
}

/// The `*.csv` files of a directory.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct DirListing {
    /// Files named `<n>.csv`, sorted by `n`.
    pub numbered: Vec<(i64, PathBuf)>,
    /// Other `*.csv` files, sorted by name.
    pub other: Vec<PathBuf>,
}

/// List the `*.csv` files of a directory.
pub fn list_dir(dir: &Path) -> Result<DirListing, ImportError> {
    let io = |error| ImportError::Io { path: dir.display().to_string(), error };
    let mut l = DirListing::default();
    for entry in std::fs::read_dir(dir).map_err(io)? {
        let p = entry.map_err(io)?.path();
        if p.extension().is_some_and(|e| e == "csv") && p.is_file() {
            match file_number(&p) {
                Some(n) => l.numbered.push((n, p)),
                None => l.other.push(p),
            }
        }
    }
    l.numbered.sort();
    l.other.sort();
    Ok(l)
}

/// Import the files of `split` from a directory of `<n>.csv` files.
///
/// Files are sorted by their number; the split is taken over all numbered `*.csv` files of the directory before
/// any is read, so a broken file does not move the boundary. A directory that does not hold
/// [`FULL_SET_FILES`] files still gets the last [`VAL_FILES`] as validation, with a warning in the report.
/// Files that fail are skipped and listed in the report with their error. Reads files in parallel; the scenes are
/// in numeric order. Shows a progress bar when stderr is a terminal.
pub fn read_dir(dir: &Path, split: Split) -> Result<(Vec<Scene>, Report), ImportError> {
    let DirListing { numbered, other } = list_dir(dir)?;
    let mut report = Report { files_in_dir: numbered.len(), ..Report::default() };
    if numbered.len() != FULL_SET_FILES && split != Split::All {
        report.warnings.push(format!(
            "{} holds {} numbered CSV files, not the {FULL_SET_FILES} the split is defined on: taking the last \
             {VAL_FILES} (or all, if fewer) as validation and the rest as training",
            dir.display(),
            numbered.len()
        ));
    }
    for p in other {
        report.skipped.push(Skipped {
            message: format!("{}: file name is not `<number>.csv`", p.display()),
            path: p,
            reason: ErrorKind::Name.reason(),
        });
    }
    let selected = &numbered[split.range(numbered.len())];
    report.selected = selected.len();
    let bar = crate::progress::bar(selected.len() as u64, "importing", "files", false);
    let results: Vec<Result<(Scene, FileStats), ImportError>> = selected
        .par_iter()
        .map(|(_, p)| {
            let r = read_file_stats(p);
            bar.inc(1);
            r
        })
        .collect();
    bar.finish_and_clear();
    let mut scenes = Vec::with_capacity(results.len());
    for ((_, p), r) in selected.iter().zip(results) {
        match r {
            Ok((s, st)) => {
                report.imported += 1;
                report.future_only_tracks += st.future_only_tracks;
                report.snapped_rows += st.snapped_rows;
                scenes.push(s);
            }
            Err(e) => {
                report.skipped.push(Skipped { path: p.clone(), reason: e.kind().reason(), message: e.to_string() })
            }
        }
    }
    Ok((scenes, report))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn split_ranges() {
        assert_eq!(Split::Train.range(3000), 0..2500);
        assert_eq!(Split::Val.range(3000), 2500..3000);
        assert_eq!(Split::All.range(3000), 0..3000);
        assert_eq!(Split::Train.range(300), 0..0);
        assert_eq!(Split::Val.range(300), 0..300);
    }

    #[test]
    fn frame_of_snaps_only_within_tolerance() {
        let s = [1.0, 1.1, 1.25];
        assert_eq!(frame_of(&s, 1.1), Some((1, false)));
        assert_eq!(frame_of(&s, 1.1004), Some((1, true)));
        assert_eq!(frame_of(&s, 1.2496), Some((2, true)));
        assert_eq!(frame_of(&s, 0.9995), Some((0, true)));
        assert_eq!(frame_of(&s, 1.18), None);
        assert_eq!(frame_of(&s, 1.3), None);
    }

    #[test]
    fn file_number_needs_a_numeric_stem() {
        assert_eq!(file_number(Path::new("/a/b/3332.csv")), Some(3332));
        assert_eq!(file_number(Path::new("x3332.csv")), None);
        assert_eq!(file_number(Path::new("3332.txt")), None);
        assert_eq!(file_number(Path::new("-3.csv")), None);
    }
}

//! `tpcn-tools import`: real data (Argoverse 1 CSV, Argoverse 2 scenario + map) into the dataset format.
//!
//! The mappings are documented in docs/DATA.md, "Importers", and in [`av1`] and [`av2`].

pub mod av1;
pub mod av2;

use std::path::{Path, PathBuf};

use crate::dataset::{self, Dataset, Scene};

/// Arguments of `tpcn-tools import`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Source format.
    #[arg(value_parser = ["av1", "av2"])]
    pub format: String,
    /// Input. av1: one directory of `<n>.csv` files, or one or more CSV files (`--in a.csv --in b.csv`).
    /// av2: one or more scenario folders, or one directory of scenario folders.
    #[arg(long = "in", required = true, num_args = 1..)]
    pub input: Vec<PathBuf>,
    /// Output dataset file.
    #[arg(long)]
    pub out: PathBuf,
    /// av1 directories: which files to import, by numeric name: train = all but the last 500, val = the last
    /// 500, all (default).
    #[arg(long, value_enum)]
    pub split: Option<av1::Split>,
}

/// Which check an input failed (the category used in the import report).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ErrorKind {
    /// The file could not be read.
    Io,
    /// The file name does not carry the scene id.
    Name,
    /// A text file that is not valid UTF-8.
    Encoding,
    /// Missing or wrong header.
    Header,
    /// A row with the wrong number of fields, or a missing column.
    Columns,
    /// A field that is not a number.
    Number,
    /// A number that is infinite or NaN.
    NonFinite,
    /// An unknown object type, or a track whose type changes.
    ObjectType,
    /// The city changes within a file.
    City,
    /// No target track, two of them, or a target with the wrong timestamps.
    Agent,
    /// A timestamp that maps to no frame.
    Timestamp,
    /// Two rows of one track at the same frame.
    Duplicate,
    /// A file that is not a valid container (parquet, JSON) or lacks a required field.
    Format,
    /// A map element with invalid geometry.
    Map,
}

impl ErrorKind {
    /// A short phrase for summaries.
    pub fn reason(self) -> &'static str {
        match self {
            ErrorKind::Io => "unreadable",
            ErrorKind::Name => "file name is not a number",
            ErrorKind::Encoding => "not UTF-8",
            ErrorKind::Header => "bad header",
            ErrorKind::Columns => "missing or extra columns",
            ErrorKind::Number => "bad number",
            ErrorKind::NonFinite => "non-finite value",
            ErrorKind::ObjectType => "bad object type",
            ErrorKind::City => "city changes",
            ErrorKind::Agent => "bad AGENT track",
            ErrorKind::Timestamp => "timestamp off the AGENT's",
            ErrorKind::Duplicate => "duplicate (track, timestamp)",
            ErrorKind::Format => "bad container or missing field",
            ErrorKind::Map => "bad map",
        }
    }
}

/// An input could not be imported. The message names the file and, where there is one, the line (`file:line:`).
#[derive(Debug, thiserror::Error)]
pub enum ImportError {
    /// I/O failure.
    #[error("{path}: {error}")]
    Io {
        /// File or directory.
        path: String,
        /// Cause (not chained as `source`: the message already shows it).
        error: std::io::Error,
    },
    /// A fault at one line of a text file.
    #[error("{path}:{line}: {msg}")]
    Line {
        /// File.
        path: String,
        /// 1-based line number (the header is line 1).
        line: usize,
        /// Category.
        kind: ErrorKind,
        /// What is wrong.
        msg: String,
    },
    /// A fault of a whole file (or of a row or element without a line number).
    #[error("{path}: {msg}")]
    File {
        /// File.
        path: String,
        /// Category.
        kind: ErrorKind,
        /// What is wrong.
        msg: String,
    },
}

impl ImportError {
    /// The category of the fault.
    pub fn kind(&self) -> ErrorKind {
        match self {
            ImportError::Io { .. } => ErrorKind::Io,
            ImportError::Line { kind, .. } | ImportError::File { kind, .. } => *kind,
        }
    }
}

/// The `source` text of an imported dataset: the command, with only the last component of each input path so
/// that the same data imported from another folder gives the same bytes.
pub fn source_text(format: &str, inputs: &[PathBuf], split: Option<av1::Split>) -> String {
    let mut s = format!("tpcn-tools import {format}");
    if let Some(sp) = split {
        s.push_str(&format!(" --split {}", sp.name()));
    }
    for p in inputs {
        let name = p.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| p.display().to_string());
        s.push_str(&format!(" --in {name}"));
    }
    s
}

/// Import Argoverse 1 input as [`run`] does: one directory (with `split`, default all) or a list of files (no
/// split; any failing file is an error). Returns the dataset and, for a directory, the report.
pub fn import_av1(inputs: &[PathBuf], split: Option<av1::Split>) -> anyhow::Result<(Dataset, Option<av1::Report>)> {
    let source = source_text("av1", inputs, split);
    if let [dir] = inputs {
        if dir.is_dir() {
            let (scenes, report) = av1::read_dir(dir, split.unwrap_or(av1::Split::All))?;
            return Ok((Dataset { scenes, source }, Some(report)));
        }
    }
    if let Some(d) = inputs.iter().find(|p| p.is_dir()) {
        anyhow::bail!("{}: a directory must be the only --in of an av1 import", d.display());
    }
    if split.is_some() {
        anyhow::bail!("--split applies to a directory of CSV files, not to a list of files");
    }
    let bar = crate::progress::bar(inputs.len() as u64, "importing", "files", inputs.len() < 2);
    let scenes = inputs
        .iter()
        .map(|p| {
            let r = av1::read_file(p);
            bar.inc(1);
            r
        })
        .collect::<Result<Vec<Scene>, _>>();
    bar.finish_and_clear();
    Ok((Dataset { scenes: scenes?, source }, None))
}

/// Import Argoverse 2 input as [`run`] does: scenario folders, or one directory of scenario folders.
pub fn import_av2(inputs: &[PathBuf]) -> anyhow::Result<Dataset> {
    let source = source_text("av2", inputs, None);
    let mut folders = Vec::new();
    for p in inputs {
        if av2::is_scenario_dir(p) {
            folders.push(p.clone());
        } else if p.is_dir() && inputs.len() == 1 {
            folders = av2::list_scenarios(p)?;
            if folders.is_empty() {
                anyhow::bail!("{}: no scenario folder (with scenario_<id>.parquet) inside", p.display());
            }
        } else {
            anyhow::bail!("{}: not a scenario folder (scenario_<id>.parquet + log_map_archive_<id>.json)", p.display());
        }
    }
    let scenes = av2::read_scenarios(&folders)?;
    Ok(Dataset { scenes, source })
}

/// Run the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    let ds = match args.format.as_str() {
        "av1" => {
            let (ds, report) = import_av1(&args.input, args.split)?;
            if let Some(r) = &report {
                eprintln!("{}", r.summary(5));
                if r.imported == 0 {
                    let what = args.input.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", ");
                    if r.selected == 0 {
                        anyhow::bail!(
                            "{what}: --split {} selects no file (train = all but the last 500 numbered files, \
                             val = the last 500)",
                            args.split.unwrap_or(av1::Split::All).name()
                        );
                    }
                    anyhow::bail!("{what}: no file imported (every selected file was skipped, see above)");
                }
            }
            ds
        }
        "av2" => {
            if args.split.is_some() {
                anyhow::bail!("--split applies to av1 directories only");
            }
            import_av2(&args.input)?
        }
        other => anyhow::bail!("unknown format {other}"),
    };
    write(&args.out, &ds)?;
    eprintln!("wrote {} scenes to {}", ds.scenes.len(), args.out.display());
    Ok(())
}

fn write(out: &Path, ds: &Dataset) -> anyhow::Result<()> {
    dataset::write(out, ds)?;
    Ok(())
}

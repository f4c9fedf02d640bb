//! Shared by the benches (docs/PERFORMANCE.md): the models and scenes they run on.
//!
//! Models: f32 and f16 blobs converted at start-up from the committed `models/av1-agents.safetensors` (the default
//! config), and the committed int8 blob `models/default.tpcn` when it exists. Scenes: the committed fixtures (two
//! AV1 validation scenes, four synthetic scenes with maps) and larger scenes tiled from a synthetic one
//! (`tpcn_tools::bench::tile`: copies of every lane and agent under the symmetries of the crop square).
#![allow(dead_code)] // each bench uses part of this module

use std::path::PathBuf;
use std::sync::Mutex;

use tpcn::blob::Precision;
use tpcn_tools::dataset::{self, Kind, Scene as DScene};

/// The engine of the benches (default capacities): a static, never the stack (docs/ENGINE.md).
pub static ENGINE: Mutex<tpcn::Engine> = Mutex::new(tpcn::Engine::new());

/// The repository root (this package lives in `benches/`).
pub fn repo() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
}

/// `(label, blob)`: f32, f16 and, when `models/default.tpcn` exists, its precision.
pub fn models() -> Vec<(String, Vec<u8>)> {
    let st = std::fs::read(repo().join("models/av1-agents.safetensors")).expect("models/av1-agents.safetensors");
    let mut out = vec![
        ("f32".to_string(), tpcn_tools::convert::convert_bytes(&st, Precision::F32).expect("f32 blob")),
        ("f16".to_string(), tpcn_tools::convert::convert_bytes(&st, Precision::F16).expect("f16 blob")),
    ];
    if let Ok(b) = std::fs::read(repo().join("models/default.tpcn")) {
        match tpcn::Model::from_bytes(&b) {
            Ok(m) => {
                let p = format!("{:?}", m.head.fc1.weight.dtype()).to_lowercase();
                out.push((format!("{p} (models/default.tpcn)"), b));
            }
            Err(e) => eprintln!("models/default.tpcn: {e}; not benchmarked"),
        }
    }
    out
}

/// A committed dataset fixture.
pub fn fixture(name: &str) -> Vec<DScene> {
    dataset::read(&repo().join("tests/fixtures").join(name)).expect("fixture").scenes
}

/// `(label, scene)`: the AV1 fixture scenes, the synthetic ones, and the smallest synthetic one tiled 1, 2, 4 and 8
/// times.
pub fn scenes() -> Vec<(String, DScene)> {
    let mut out = Vec::new();
    for (i, s) in fixture("av1_val.tpcnd").into_iter().enumerate() {
        out.push((format!("av1_{i}"), s));
    }
    let synth = fixture("synth_small.tpcnd");
    for (i, s) in synth.iter().enumerate() {
        out.push((format!("synth_{i}"), s.clone()));
    }
    let base = synth.iter().min_by_key(|s| tpcn_tools::bench::points_in_crop(s, 48.0).unwrap_or(usize::MAX));
    out.extend(tiled(base.expect("synthetic fixture scenes")));
    out
}

/// `base` tiled 1, 2, 4 and 8 times.
pub fn tiled(base: &DScene) -> Vec<(String, DScene)> {
    [1, 2, 4, 8]
        .into_iter()
        .map(|k| (format!("tiled_x{k}"), tpcn_tools::bench::tile(base, k, 48.0).expect("tile")))
        .collect()
}

/// A scene as the core takes it: `(kind, track, points)` per instance.
pub type Insts = Vec<(tpcn::Kind, i64, Vec<tpcn::Point>)>;

/// The core's view of a dataset scene.
pub fn insts(s: &DScene) -> Insts {
    let kind = |k: Kind| match k {
        Kind::Target => tpcn::Kind::Target,
        Kind::Agent => tpcn::Kind::Agent,
        Kind::Lane => tpcn::Kind::Lane,
    };
    s.instances
        .iter()
        .map(|i| (kind(i.kind), i.track, i.points.iter().map(|p| tpcn::Point::new(p.x, p.y, p.frame)).collect()))
        .collect()
}

/// Copies a scene into the core's scene buffer.
pub fn fill(insts: &Insts, core: &mut tpcn::Scene) {
    core.clear();
    for (kind, track, pts) in insts {
        core.add(*kind, *track, pts).expect("scene fits the core's scene buffer");
    }
}

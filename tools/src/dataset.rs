//! The project's dataset format (`docs/DATA.md`): many scenes of ragged instances in one safetensors file.
//!
//! [`Dataset`] is the in-memory form every tool works on; [`read`] validates every invariant of the format and
//! names the tensor, scene and instance of the first fault; [`write`] produces a file that [`read`] accepts.

use std::collections::BTreeMap;
use std::path::Path;

use safetensors::tensor::{Dtype, TensorView};
use safetensors::SafeTensors;

/// Observed frames per scene (t = 0..19, t = 19 is "now").
pub const HISTORY: i32 = 20;
/// Future frames (t = 20..49).
pub const HORIZON: i32 = 30;

/// What an instance is: the stored byte of the dataset format; [`tpcn::Kind`] is the core's (converted by
/// `From` both ways).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[repr(u8)]
pub enum Kind {
    /// The agent to forecast (exactly one per scene, observed at t = 19).
    Target = 0,
    /// Any other traffic participant.
    Agent = 1,
    /// A lane centerline (frame 0 for every point).
    Lane = 2,
}

impl Kind {
    /// From the stored byte.
    pub fn from_u8(v: u8) -> Option<Kind> {
        match v {
            0 => Some(Kind::Target),
            1 => Some(Kind::Agent),
            2 => Some(Kind::Lane),
            _ => None,
        }
    }
    /// Target or agent.
    pub fn is_agent(self) -> bool {
        self != Kind::Lane
    }
}

/// One point: world position in metres and frame index.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Point {
    /// World x, m.
    pub x: f64,
    /// World y, m.
    pub y: f64,
    /// Frame: 0..19 observed, 20..49 future, 0 for lanes.
    pub frame: i32,
}

/// One instance of a scene.
#[derive(Clone, Debug, PartialEq)]
pub struct Instance {
    /// Target, agent or lane.
    pub kind: Kind,
    /// Track id within the scene.
    pub track: i64,
    /// Observed points, frames strictly increasing (lanes: polyline order, frame 0).
    pub points: Vec<Point>,
    /// Ground-truth future points where known (frames 20..49, strictly increasing); empty for lanes.
    pub future: Vec<Point>,
}

/// One scene.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct Scene {
    /// Source id (AV1 file number, synthetic scene index, ...).
    pub id: i64,
    /// Human-readable name (source file or scenario), may be empty.
    pub name: String,
    /// Instances in canonical order.
    pub instances: Vec<Instance>,
}

impl Scene {
    /// The target instance, if exactly one exists.
    pub fn target(&self) -> Option<&Instance> {
        let mut it = self.instances.iter().filter(|i| i.kind == Kind::Target);
        let t = it.next()?;
        if it.next().is_some() {
            None
        } else {
            Some(t)
        }
    }

    /// The target-centred frame of the scene, by the core's rule ([`tpcn::preprocess::Frame::of_target`],
    /// docs/MODEL.md 2.1-2.3), if exactly one target exists.
    pub fn frame(&self) -> Option<tpcn::preprocess::Frame> {
        let xy: Vec<[f64; 2]> = self.target()?.points.iter().map(Point::xy).collect();
        Some(tpcn::preprocess::Frame::of_target(&xy))
    }

    /// Every instance as the core's [`tpcn::Scene::add`] takes it (kind, track, observed points), in scene order.
    pub fn core_instances(&self) -> impl Iterator<Item = (tpcn::Kind, i64, Vec<tpcn::Point>)> + '_ {
        self.instances
            .iter()
            .map(|i| (tpcn::Kind::from(i.kind), i.track, i.points.iter().map(Point::to_core).collect()))
    }

    /// Clears `core` and adds every instance (observed points only) in scene order: the one dataset -> core
    /// conversion. The error is the core's for the first instance it refuses.
    pub fn load_into<const P: usize, const I: usize>(
        &self,
        core: &mut tpcn::Scene<P, I>,
    ) -> Result<(), tpcn::SceneError> {
        core.clear();
        for (kind, track, points) in self.core_instances() {
            core.add(kind, track, &points)?;
        }
        Ok(())
    }
}

impl Point {
    /// World position `[x, y]`, m.
    pub fn xy(&self) -> [f64; 2] {
        [self.x, self.y]
    }

    /// The same point as the core's [`tpcn::Point`].
    pub fn to_core(&self) -> tpcn::Point {
        tpcn::Point::new(self.x, self.y, self.frame)
    }
}

impl From<Kind> for tpcn::Kind {
    fn from(k: Kind) -> tpcn::Kind {
        match k {
            Kind::Target => tpcn::Kind::Target,
            Kind::Agent => tpcn::Kind::Agent,
            Kind::Lane => tpcn::Kind::Lane,
        }
    }
}

impl From<tpcn::Kind> for Kind {
    fn from(k: tpcn::Kind) -> Kind {
        match k {
            tpcn::Kind::Target => Kind::Target,
            tpcn::Kind::Agent => Kind::Agent,
            tpcn::Kind::Lane => Kind::Lane,
        }
    }
}

/// Many scenes.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct Dataset {
    /// The scenes.
    pub scenes: Vec<Scene>,
    /// Free text: how the file was made.
    pub source: String,
}

/// A dataset file could not be read or violates the format.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// I/O failure.
    #[error("{path}: {cause}")]
    Io {
        /// File.
        path: String,
        /// Cause (not chained as `source`: the message already shows it).
        cause: std::io::Error,
    },
    /// Not a safetensors file.
    #[error("{path}: not a safetensors file: {msg}")]
    Container {
        /// File.
        path: String,
        /// Parser message.
        msg: String,
    },
    /// A tensor is missing, of the wrong dtype or the wrong shape.
    #[error("{path}: tensor `{tensor}`: {msg}")]
    Tensor {
        /// File.
        path: String,
        /// Tensor name.
        tensor: &'static str,
        /// What is wrong.
        msg: String,
    },
    /// The content violates an invariant of docs/DATA.md.
    #[error("{path}: scene {scene} (id {id}){}: {msg}", instance.map(|i| format!(", instance {i}")).unwrap_or_default())]
    Invalid {
        /// File.
        path: String,
        /// Scene index in the file.
        scene: usize,
        /// Scene id.
        id: i64,
        /// Instance index within the scene.
        instance: Option<usize>,
        /// What is wrong.
        msg: String,
    },
}

/// Check one scene against the format's invariants; `Err((instance, message))`.
pub fn validate_scene(scene: &Scene) -> Result<(), (Option<usize>, String)> {
    let targets = scene.instances.iter().filter(|i| i.kind == Kind::Target).count();
    if targets != 1 {
        return Err((None, format!("{targets} target instances, expected exactly 1")));
    }
    for (ii, inst) in scene.instances.iter().enumerate() {
        if inst.points.is_empty() {
            return Err((Some(ii), "no observed point".into()));
        }
        for (k, p) in inst.points.iter().chain(inst.future.iter()).enumerate() {
            if !p.x.is_finite() || !p.y.is_finite() {
                return Err((Some(ii), format!("point {k}: non-finite coordinate ({}, {})", p.x, p.y)));
            }
        }
        match inst.kind {
            Kind::Lane => {
                if let Some(p) = inst.points.iter().find(|p| p.frame != 0) {
                    return Err((Some(ii), format!("lane point with frame {} (lanes use frame 0)", p.frame)));
                }
                if !inst.future.is_empty() {
                    return Err((Some(ii), "lane with future points".into()));
                }
            }
            Kind::Target | Kind::Agent => {
                check_frames(&inst.points, 0, HISTORY - 1).map_err(|m| (Some(ii), format!("observed {m}")))?;
                check_frames(&inst.future, HISTORY, HISTORY + HORIZON - 1)
                    .map_err(|m| (Some(ii), format!("future {m}")))?;
            }
        }
        if inst.kind == Kind::Target && inst.points.last().map(|p| p.frame) != Some(HISTORY - 1) {
            return Err((Some(ii), format!("target not observed at t = {}", HISTORY - 1)));
        }
    }
    Ok(())
}

fn check_frames(points: &[Point], lo: i32, hi: i32) -> Result<(), String> {
    let mut prev = None;
    for (k, p) in points.iter().enumerate() {
        if p.frame < lo || p.frame > hi {
            return Err(format!("point {k}: frame {} outside {lo}..={hi}", p.frame));
        }
        if let Some(q) = prev {
            if p.frame <= q {
                return Err(format!("point {k}: frame {} after frame {q} (frames must strictly increase)", p.frame));
            }
        }
        prev = Some(p.frame);
    }
    Ok(())
}

fn bytes_of<T: Copy>(v: &[T], f: impl Fn(&T) -> Vec<u8>) -> Vec<u8> {
    v.iter().flat_map(f).collect()
}

/// Serialise a dataset to bytes (validates every scene first).
pub fn to_bytes(ds: &Dataset) -> Result<Vec<u8>, DatasetError> {
    let mut scene_offsets = vec![0i64];
    let mut scene_id = Vec::new();
    let mut kind = Vec::new();
    let mut track = Vec::new();
    let mut point_offsets = vec![0i64];
    let mut point_xy = Vec::new();
    let mut point_frame = Vec::new();
    let mut future_offsets = vec![0i64];
    let mut future_xy = Vec::new();
    let mut future_frame = Vec::new();
    for (si, s) in ds.scenes.iter().enumerate() {
        validate_scene(s).map_err(|(instance, msg)| DatasetError::Invalid {
            path: "<write>".into(),
            scene: si,
            id: s.id,
            instance,
            msg,
        })?;
        scene_id.push(s.id);
        for inst in &s.instances {
            kind.push(inst.kind as u8);
            track.push(inst.track);
            for p in &inst.points {
                point_xy.push(p.x);
                point_xy.push(p.y);
                point_frame.push(p.frame);
            }
            for p in &inst.future {
                future_xy.push(p.x);
                future_xy.push(p.y);
                future_frame.push(p.frame);
            }
            point_offsets.push(point_frame.len() as i64);
            future_offsets.push(future_frame.len() as i64);
        }
        scene_offsets.push(kind.len() as i64);
    }
    let le64 = |v: &i64| v.to_le_bytes().to_vec();
    let lef = |v: &f64| v.to_le_bytes().to_vec();
    let le32 = |v: &i32| v.to_le_bytes().to_vec();
    let n_i = kind.len();
    let n_p = point_frame.len();
    let n_q = future_frame.len();
    let data: Vec<(&str, Dtype, Vec<usize>, Vec<u8>)> = vec![
        ("scene_offsets", Dtype::I64, vec![scene_offsets.len()], bytes_of(&scene_offsets, le64)),
        ("scene_id", Dtype::I64, vec![scene_id.len()], bytes_of(&scene_id, le64)),
        ("instance_kind", Dtype::U8, vec![n_i], kind.clone()),
        ("instance_track", Dtype::I64, vec![n_i], bytes_of(&track, le64)),
        ("point_offsets", Dtype::I64, vec![n_i + 1], bytes_of(&point_offsets, le64)),
        ("point_xy", Dtype::F64, vec![n_p, 2], bytes_of(&point_xy, lef)),
        ("point_frame", Dtype::I32, vec![n_p], bytes_of(&point_frame, le32)),
        ("future_offsets", Dtype::I64, vec![n_i + 1], bytes_of(&future_offsets, le64)),
        ("future_xy", Dtype::F64, vec![n_q, 2], bytes_of(&future_xy, lef)),
        ("future_frame", Dtype::I32, vec![n_q], bytes_of(&future_frame, le32)),
    ];
    let views: Vec<(String, TensorView)> = data
        .iter()
        .map(|(n, d, s, b)| (n.to_string(), TensorView::new(*d, s.clone(), b).expect("shape matches data")))
        .collect();
    let mut meta = BTreeMap::new();
    meta.insert("format".to_string(), "tpcn-dataset".to_string());
    meta.insert("version".to_string(), "1".to_string());
    meta.insert("source".to_string(), ds.source.clone());
    let names: Vec<&str> = ds.scenes.iter().map(|s| s.name.as_str()).collect();
    meta.insert("names".to_string(), serde_json::to_string(&names).expect("strings serialise"));
    let meta: std::collections::HashMap<String, String> = meta.into_iter().collect();
    let bytes = safetensors::serialize(views, &Some(meta))
        .map_err(|e| DatasetError::Container { path: "<write>".into(), msg: e.to_string() })?;
    canonical_header(bytes)
}

/// Rewrite the safetensors JSON header with sorted keys: `safetensors::serialize` writes `__metadata__` in
/// `HashMap` order, which differs from run to run; same dataset, same bytes needs a canonical header.
/// Tensor entries keep their data offsets, so only the header text (and its padded length) changes.
fn canonical_header(bytes: Vec<u8>) -> Result<Vec<u8>, DatasetError> {
    let err = |msg: String| DatasetError::Container { path: "<write>".into(), msg };
    let n = u64::from_le_bytes(bytes[..8].try_into().expect("safetensors writes an 8-byte length")) as usize;
    let header: serde_json::Value =
        serde_json::from_slice(&bytes[8..8 + n]).map_err(|e| err(format!("header: {e}")))?;
    // serde_json's map is a BTreeMap (no `preserve_order`), so this serialises keys sorted.
    let mut text = serde_json::to_vec(&header).map_err(|e| err(format!("header: {e}")))?;
    text.resize(text.len().div_ceil(8) * 8, b' ');
    let mut out = Vec::with_capacity(8 + text.len() + bytes.len() - 8 - n);
    out.extend_from_slice(&(text.len() as u64).to_le_bytes());
    out.extend_from_slice(&text);
    out.extend_from_slice(&bytes[8 + n..]);
    Ok(out)
}

/// Write a dataset file.
pub fn write(path: &Path, ds: &Dataset) -> Result<(), DatasetError> {
    let bytes = to_bytes(ds).map_err(|e| relabel(e, path))?;
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|cause| DatasetError::Io { path: dir.display().to_string(), cause })?;
    }
    std::fs::write(path, bytes).map_err(|cause| DatasetError::Io { path: path.display().to_string(), cause })
}

fn relabel(e: DatasetError, path: &Path) -> DatasetError {
    let p = path.display().to_string();
    match e {
        DatasetError::Invalid { scene, id, instance, msg, .. } => {
            DatasetError::Invalid { path: p, scene, id, instance, msg }
        }
        DatasetError::Container { msg, .. } => DatasetError::Container { path: p, msg },
        DatasetError::Tensor { tensor, msg, .. } => DatasetError::Tensor { path: p, tensor, msg },
        DatasetError::Io { cause, .. } => DatasetError::Io { path: p, cause },
    }
}

/// Read and validate a dataset file.
pub fn read(path: &Path) -> Result<Dataset, DatasetError> {
    let bytes = std::fs::read(path).map_err(|cause| DatasetError::Io { path: path.display().to_string(), cause })?;
    from_bytes(&bytes).map_err(|e| relabel(e, path))
}

struct Reader<'a> {
    st: SafeTensors<'a>,
}

impl<'a> Reader<'a> {
    fn tensor(
        &self,
        name: &'static str,
        dtype: Dtype,
        ndim_cols: Option<usize>,
    ) -> Result<TensorView<'a>, DatasetError> {
        let err = |msg: String| DatasetError::Tensor { path: String::new(), tensor: name, msg };
        let t = self.st.tensor(name).map_err(|_| err("missing".into()))?;
        if t.dtype() != dtype {
            return Err(err(format!("dtype {:?}, expected {:?}", t.dtype(), dtype)));
        }
        let shape = t.shape();
        let ok = match ndim_cols {
            None => shape.len() == 1,
            Some(c) => shape.len() == 2 && shape[1] == c,
        };
        if !ok {
            return Err(err(format!("shape {shape:?} is not {}", if ndim_cols.is_some() { "[n, 2]" } else { "[n]" })));
        }
        Ok(t)
    }
    fn i64s(&self, name: &'static str) -> Result<Vec<i64>, DatasetError> {
        let t = self.tensor(name, Dtype::I64, None)?;
        Ok(t.data().chunks_exact(8).map(|c| i64::from_le_bytes(c.try_into().expect("8 bytes"))).collect())
    }
    fn i32s(&self, name: &'static str) -> Result<Vec<i32>, DatasetError> {
        let t = self.tensor(name, Dtype::I32, None)?;
        Ok(t.data().chunks_exact(4).map(|c| i32::from_le_bytes(c.try_into().expect("4 bytes"))).collect())
    }
    fn xy(&self, name: &'static str) -> Result<Vec<f64>, DatasetError> {
        let t = self.tensor(name, Dtype::F64, Some(2))?;
        Ok(t.data().chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes"))).collect())
    }
}

fn check_offsets(name: &'static str, off: &[i64], len: usize, target_len: usize) -> Result<(), DatasetError> {
    let err = |msg: String| DatasetError::Tensor { path: String::new(), tensor: name, msg };
    if off.len() != len {
        return Err(err(format!("{} entries, expected {len}", off.len())));
    }
    if off.first() != Some(&0) {
        return Err(err("does not start at 0".into()));
    }
    if let Some(k) = off.windows(2).position(|w| w[1] < w[0]) {
        return Err(err(format!("decreases at entry {}", k + 1)));
    }
    if off.last().copied() != Some(target_len as i64) {
        return Err(err(format!("ends at {:?}, expected {target_len}", off.last())));
    }
    Ok(())
}

/// Parse and validate a dataset from bytes.
pub fn from_bytes(bytes: &[u8]) -> Result<Dataset, DatasetError> {
    let (_, meta) = SafeTensors::read_metadata(bytes)
        .map_err(|e| DatasetError::Container { path: String::new(), msg: e.to_string() })?;
    let st = SafeTensors::deserialize(bytes)
        .map_err(|e| DatasetError::Container { path: String::new(), msg: e.to_string() })?;
    let meta = meta.metadata().clone().unwrap_or_default();
    if meta.get("format").map(String::as_str) != Some("tpcn-dataset") {
        return Err(DatasetError::Container {
            path: String::new(),
            msg: "metadata `format` is not \"tpcn-dataset\"".into(),
        });
    }
    if meta.get("version").map(String::as_str) != Some("1") {
        return Err(DatasetError::Container {
            path: String::new(),
            msg: format!("unsupported dataset version {:?} (this build reads 1)", meta.get("version")),
        });
    }
    let names: Vec<String> = meta.get("names").and_then(|n| serde_json::from_str(n).ok()).unwrap_or_default();
    let r = Reader { st };
    let scene_id = r.i64s("scene_id")?;
    let scene_offsets = r.i64s("scene_offsets")?;
    let kinds = r.tensor("instance_kind", Dtype::U8, None)?.data().to_vec();
    let track = r.i64s("instance_track")?;
    let point_offsets = r.i64s("point_offsets")?;
    let point_xy = r.xy("point_xy")?;
    let point_frame = r.i32s("point_frame")?;
    let future_offsets = r.i64s("future_offsets")?;
    let future_xy = r.xy("future_xy")?;
    let future_frame = r.i32s("future_frame")?;
    let n_i = kinds.len();
    check_offsets("scene_offsets", &scene_offsets, scene_id.len() + 1, n_i)?;
    if track.len() != n_i {
        return Err(DatasetError::Tensor {
            path: String::new(),
            tensor: "instance_track",
            msg: format!("{} entries, expected {n_i}", track.len()),
        });
    }
    if point_xy.len() != 2 * point_frame.len() {
        return Err(DatasetError::Tensor {
            path: String::new(),
            tensor: "point_xy",
            msg: "length differs from point_frame".into(),
        });
    }
    if future_xy.len() != 2 * future_frame.len() {
        return Err(DatasetError::Tensor {
            path: String::new(),
            tensor: "future_xy",
            msg: "length differs from future_frame".into(),
        });
    }
    check_offsets("point_offsets", &point_offsets, n_i + 1, point_frame.len())?;
    check_offsets("future_offsets", &future_offsets, n_i + 1, future_frame.len())?;
    let points = |xy: &[f64], fr: &[i32], a: i64, b: i64| -> Vec<Point> {
        (a as usize..b as usize).map(|k| Point { x: xy[2 * k], y: xy[2 * k + 1], frame: fr[k] }).collect()
    };
    let mut scenes = Vec::with_capacity(scene_id.len());
    for (si, &id) in scene_id.iter().enumerate() {
        let (a, b) = (scene_offsets[si] as usize, scene_offsets[si + 1] as usize);
        let mut instances = Vec::with_capacity(b - a);
        for ii in a..b {
            let kind = Kind::from_u8(kinds[ii]).ok_or_else(|| DatasetError::Invalid {
                path: String::new(),
                scene: si,
                id,
                instance: Some(ii - a),
                msg: format!("instance_kind {} is not 0, 1 or 2", kinds[ii]),
            })?;
            instances.push(Instance {
                kind,
                track: track[ii],
                points: points(&point_xy, &point_frame, point_offsets[ii], point_offsets[ii + 1]),
                future: points(&future_xy, &future_frame, future_offsets[ii], future_offsets[ii + 1]),
            });
        }
        let scene = Scene { id, name: names.get(si).cloned().unwrap_or_default(), instances };
        validate_scene(&scene).map_err(|(instance, msg)| DatasetError::Invalid {
            path: String::new(),
            scene: si,
            id,
            instance,
            msg,
        })?;
        scenes.push(scene);
    }
    Ok(Dataset { scenes, source: meta.get("source").cloned().unwrap_or_default() })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pt(x: f64, y: f64, frame: i32) -> Point {
        Point { x, y, frame }
    }

    fn scene() -> Scene {
        Scene {
            id: 7,
            name: "seven".into(),
            instances: vec![
                Instance {
                    kind: Kind::Agent,
                    track: 3,
                    points: vec![pt(1.0, 2.0, 4), pt(1.5, 2.0, 6)],
                    future: vec![],
                },
                Instance {
                    kind: Kind::Target,
                    track: 1,
                    points: (0..20).map(|t| pt(4000.25 + t as f64, -12.5, t)).collect(),
                    future: (20..50).map(|t| pt(4000.25 + t as f64, -12.5, t)).collect(),
                },
                Instance { kind: Kind::Lane, track: 9, points: vec![pt(0.0, 0.0, 0), pt(5.0, 0.0, 0)], future: vec![] },
            ],
        }
    }

    #[test]
    fn round_trip_keeps_every_value() {
        let ds = Dataset { scenes: vec![scene(), Scene { id: 8, ..scene() }], source: "test".into() };
        let bytes = to_bytes(&ds).unwrap();
        let back = from_bytes(&bytes).unwrap();
        assert_eq!(back, ds);
        assert_eq!(back.scenes[0].instances[1].points[19], pt(4019.25, -12.5, 19));
    }

    #[test]
    fn rejects_scene_without_target_naming_scene() {
        let mut s = scene();
        s.instances.remove(1);
        let err = to_bytes(&Dataset { scenes: vec![s], source: String::new() }).unwrap_err();
        assert!(err.to_string().contains("scene 0 (id 7): 0 target instances"), "{err}");
    }

    #[test]
    fn rejects_duplicate_frames_naming_instance_and_point() {
        let mut s = scene();
        s.instances[0].points[1].frame = 4;
        let (inst, msg) = validate_scene(&s).unwrap_err();
        assert_eq!(inst, Some(0));
        assert_eq!(msg, "observed point 1: frame 4 after frame 4 (frames must strictly increase)");
    }

    #[test]
    fn rejects_target_not_at_now() {
        let mut s = scene();
        s.instances[1].points.pop();
        let (inst, msg) = validate_scene(&s).unwrap_err();
        assert_eq!((inst, msg.as_str()), (Some(1), "target not observed at t = 19"));
    }

    #[test]
    fn rejects_corrupt_offsets_in_file() {
        let ds = Dataset { scenes: vec![scene()], source: String::new() };
        let mut bytes = to_bytes(&ds).unwrap();
        // Find the point_offsets payload: [0, 2, 22, 24] as i64 LE, and break its monotonicity.
        let pat: Vec<u8> = [0i64, 2, 22, 24].iter().flat_map(|v| v.to_le_bytes()).collect();
        let at = bytes.windows(pat.len()).position(|w| w == pat.as_slice()).unwrap();
        bytes[at + 8..at + 16].copy_from_slice(&30i64.to_le_bytes());
        let err = from_bytes(&bytes).unwrap_err();
        assert!(err.to_string().contains("tensor `point_offsets`: decreases at entry 2"), "{err}");
    }
}

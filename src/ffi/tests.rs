//! Unit tests of the C ABI: argument and model statuses, scenes, predictions and results through the `extern "C"`
//! functions.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing, clippy::panic)]
#![allow(clippy::undocumented_unsafe_blocks)] // tests: every call passes live, correctly sized buffers

use super::fault::scene_info;
use super::state::AnyState;
use super::*;
use crate::blob::{Precision, TensorSource};
use crate::config::{Config, MAX_INTERVALS};
use crate::engine::DEFAULT_WIDTH;
use crate::{Engine, Point, Scene, TensorId};
use std::collections::BTreeMap;
use std::sync::Mutex;
use std::vec;
use std::vec::Vec;

/// The Rust API side of the comparisons (static: 14 MB, too large for a test thread's stack).
static ENGINE: Mutex<Engine> = Mutex::new(Engine::new());
static SCENE: Mutex<Scene> = Mutex::new(Scene::new());

#[repr(C, align(16))]
#[derive(Clone, Copy)]
struct Chunk([u8; 16]);

/// Engine memory, aligned to 16.
struct Mem(Vec<Chunk>);
impl Mem {
    fn new() -> Mem {
        Mem::of(TPCN_ENGINE_ANY)
    }
    /// Memory for an engine of kind `kind`.
    fn of(kind: TpcnEngineKind) -> Mem {
        Mem(vec![Chunk([0xA5; 16]); tpcn_engine_size_of(kind).div_ceil(16) + 1])
    }
    fn ptr(&mut self) -> *mut c_void {
        self.0.as_mut_ptr().cast()
    }
    fn len(&self) -> usize {
        self.0.len() * 16
    }
}

struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
}

struct Weights(BTreeMap<TensorId, Vec<f32>>);
impl TensorSource for Weights {
    fn tensor(&self, id: TensorId) -> Option<&[f32]> {
        self.0.get(&id).map(|v| v.as_slice())
    }
}

fn config(width: usize) -> Config {
    let mut intervals = [0; MAX_INTERVALS];
    intervals[..3].copy_from_slice(&[2, 5, 16]);
    Config {
        width,
        bottleneck: 8,
        temporal: 8,
        head: 24,
        nsample: 6,
        radii: [0.5, 1.0, 2.0, 4.0],
        voxel_sizes: [0.5, 1.0, 1.0, 2.0],
        intervals,
        n_intervals: 3,
        modes: 3,
        crop: 20.0,
        ..Config::default()
    }
}

fn blob_for(cfg: &Config) -> Vec<u8> {
    let mut r = Rng(0x9e37_79b9_7f4a_7c15);
    let mut m = BTreeMap::new();
    for (id, s) in TensorId::all(cfg) {
        let b = 1.0 / ((s.numel() / s.dims[0]).max(1) as f64).sqrt();
        m.insert(id, (0..s.numel()).map(|_| ((r.next() * 2.0 - 1.0) * b) as f32).collect());
    }
    let mut out = vec![0u8; blob::encoded_len(cfg, Precision::F32)];
    blob::write(cfg, Precision::F32, &Weights(m), &mut out).unwrap();
    out
}

fn blob() -> Vec<u8> {
    blob_for(&config(16))
}

type Inst = (u32, i64, Vec<(f64, f64, i32)>);

/// A target on a curve, two agents (one sparse), two lanes.
fn scene(seed: u64) -> Vec<Inst> {
    let mut r = Rng(seed * 7919 + 3);
    let (x0, y0) = (100.0 + r.next() * 50.0, -40.0 + r.next() * 20.0);
    let target = (3..20).map(|t| (x0 + 0.8 * t as f64, y0 + 0.02 * (t * t) as f64, t)).collect();
    let a1 = (0..20).map(|t| (x0 + 5.0 - 0.5 * t as f64, y0 + 3.0 + r.next() * 0.1, t)).collect();
    let a2 = (0..20).step_by(3).map(|t| (x0 - 4.0, y0 - 2.0 + 0.3 * t as f64, t)).collect();
    let lane = |dy: f64| (0..25).map(|k| (x0 - 10.0 + 1.0 * k as f64, y0 + dy, 0)).collect();
    vec![(1, 100, a1), (0, 7, target), (1, 101, a2), (2, 1000, lane(-1.5)), (2, 1001, lane(1.5))]
}

fn kind(k: u32) -> Kind {
    kind_of(k).unwrap()
}

fn add(e: *mut TpcnEngine, k: u32, track: i64, pts: &[(f64, f64, i32)]) -> TpcnStatus {
    let x: Vec<f64> = pts.iter().map(|p| p.0).collect();
    let y: Vec<f64> = pts.iter().map(|p| p.1).collect();
    let f: Vec<i32> = pts.iter().map(|p| p.2).collect();
    let mut index = usize::MAX;
    let s = unsafe { tpcn_scene_add(e, k, track, x.as_ptr(), y.as_ptr(), f.as_ptr(), pts.len(), &mut index) };
    if s == TpcnStatus::Ok {
        let mut n = 0;
        unsafe { tpcn_scene_count(e, &mut n, ptr::null_mut()) };
        assert_eq!(index + 1, n);
    }
    s
}

fn last_error(e: *mut TpcnEngine) -> TpcnErrorInfo {
    let mut info = TpcnErrorInfo::new(TpcnStatus::Ok);
    assert_eq!(unsafe { tpcn_engine_last_error(e, &mut info) }, TpcnStatus::Ok);
    info
}

fn message(info: &TpcnErrorInfo) -> std::string::String {
    // `c_char` is `i8` on x86-64 and `u8` on aarch64 (where the cast is the identity)
    #[allow(clippy::unnecessary_cast)]
    let bytes: Vec<u8> = info.message.iter().take_while(|&&c| c != 0).map(|&c| c as u8).collect();
    std::string::String::from_utf8(bytes).unwrap()
}

fn init(mem: &mut Mem, model: &[u8]) -> *mut TpcnEngine {
    let mut e = ptr::null_mut();
    let s = unsafe { tpcn_engine_init(mem.ptr(), mem.len(), model.as_ptr().cast(), model.len(), &mut e) };
    assert_eq!(s, TpcnStatus::Ok);
    assert_eq!(e.cast::<c_void>(), mem.ptr());
    e
}

#[test]
fn engine_size_matches_the_header() {
    std::println!("size_of::<AnyState>() = {} (align {})", size_of::<AnyState>(), align_of::<AnyState>());
    assert_eq!(tpcn_engine_size(), TPCN_ENGINE_SIZE);
    assert_eq!(tpcn_engine_align(), TPCN_ENGINE_ALIGN);
    assert!(tpcn_engine_size() >= size_of::<Engine>() + size_of::<Scene>());
    assert_eq!(tpcn_abi_version(), TPCN_ABI_VERSION);
    assert_eq!(tpcn_blob_format_version(), blob::FORMAT_VERSION);
    let v = unsafe { core::ffi::CStr::from_ptr(tpcn_version()) };
    assert_eq!(v.to_str().unwrap(), crate::VERSION);
}

#[test]
fn statuses_are_distinct_and_have_messages() {
    let mut values: Vec<i32> = TpcnStatus::ALL.iter().map(|s| *s as i32).collect();
    values.sort();
    values.dedup();
    assert_eq!(values.len(), TpcnStatus::ALL.len());
    for s in TpcnStatus::ALL {
        assert_eq!(TpcnStatus::from_i32(s as i32), Some(s));
        let m = unsafe { core::ffi::CStr::from_ptr(tpcn_status_str(s as i32)) }.to_str().unwrap();
        assert!(!m.is_empty() && m.is_ascii(), "{s:?}");
        assert_eq!(m.len() + 1, s.message().len(), "{s:?}: one NUL, at the end");
    }
    for v in [-1, 10, 19, 77, i32::MAX] {
        let m = unsafe { core::ffi::CStr::from_ptr(tpcn_status_str(v)) };
        assert_eq!(m.to_str().unwrap(), "unknown status");
    }
}

#[test]
#[cfg_attr(miri, ignore)] // places the 16 MB engine: over 150 s each under Miri (docs/RELIABILITY.md)
fn init_rejects_bad_memory_and_models() {
    let model = blob();
    let mut mem = Mem::new();
    let (m, ml, b, bl) = (mem.ptr(), mem.len(), model.as_ptr().cast::<c_void>(), model.len());
    let mut e: *mut TpcnEngine = ptr::NonNull::dangling().as_ptr();
    let init = |m, ml, b, bl, e: &mut *mut TpcnEngine| unsafe { tpcn_engine_init(m, ml, b, bl, e) };
    assert_eq!(unsafe { tpcn_engine_init(m, ml, b, bl, ptr::null_mut()) }, TpcnStatus::NullPointer);
    assert_eq!(init(ptr::null_mut(), ml, b, bl, &mut e), TpcnStatus::NullPointer);
    assert!(e.is_null(), "a failed init writes NULL");
    assert_eq!(init(m, ml, ptr::null(), bl, &mut e), TpcnStatus::NullPointer);
    let odd = unsafe { m.cast::<u8>().add(8) }.cast::<c_void>();
    assert_eq!(init(odd, ml - 8, b, bl, &mut e), TpcnStatus::Misaligned);
    assert_eq!(init(m, tpcn_engine_size() - 1, b, bl, &mut e), TpcnStatus::MemoryTooSmall);
    assert_eq!(init(m, 0, b, bl, &mut e), TpcnStatus::MemoryTooSmall);
    // the blob inside the engine memory
    assert_eq!(init(m, ml, unsafe { m.cast::<u8>().add(4096) }.cast(), 1000, &mut e), TpcnStatus::Overlap);
    // none of the failures touched the memory
    assert!(mem.0.iter().all(|c| c.0 == [0xA5; 16]));
    // model faults, each its status, and the details from tpcn_model_check
    let cases: Vec<(Vec<u8>, TpcnStatus)> = vec![
        (model[..100].to_vec(), TpcnStatus::ModelTooShort),
        (
            {
                let mut v = model.clone();
                v[0] ^= 1;
                v
            },
            TpcnStatus::ModelBadMagic,
        ),
        (
            {
                let mut v = model.clone();
                v[8] = 9;
                v
            },
            TpcnStatus::ModelVersion,
        ),
        (model[..model.len() - 64].to_vec(), TpcnStatus::ModelLength),
        (
            {
                let mut v = model.clone();
                let n = v.len();
                v[n - 100] ^= 0x10;
                v
            },
            TpcnStatus::ModelChecksum,
        ),
        (blob_for(&config(80)), TpcnStatus::CapacityWidth),
    ];
    for (bytes, want) in &cases {
        let mut e = ptr::NonNull::dangling().as_ptr();
        let got = unsafe { tpcn_engine_init(m, ml, bytes.as_ptr().cast(), bytes.len(), &mut e) };
        assert_eq!(got, *want);
        assert!(e.is_null());
        let mut info = TpcnErrorInfo::new(TpcnStatus::Ok);
        assert_eq!(unsafe { tpcn_model_check(bytes.as_ptr().cast(), bytes.len(), &mut info) }, *want);
        assert_eq!(info.status, *want);
        let rust = match Model::from_bytes(bytes) {
            Err(err) => std::format!("{err}"),
            Ok(model) => std::format!("{}", CheckEngine::new().check(&model).unwrap_err()),
        };
        assert_eq!(message(&info), rust);
    }
    let mut info = TpcnErrorInfo::new(TpcnStatus::Ok);
    assert_eq!(
        unsafe { tpcn_model_check(cases[3].0.as_ptr().cast(), cases[3].0.len(), &mut info) },
        TpcnStatus::ModelLength
    );
    assert_eq!((info.limit, info.value), (model.len() as i64, model.len() as i64 - 64));
    let wide = &cases[5].0;
    unsafe { tpcn_model_check(wide.as_ptr().cast(), wide.len(), &mut info) };
    assert_eq!((info.limit, info.value), (DEFAULT_WIDTH as i64, 80));
    assert_eq!(unsafe { tpcn_model_check(b, bl, ptr::null_mut()) }, TpcnStatus::Ok);
    assert_eq!(unsafe { tpcn_model_check(ptr::null(), 0, ptr::null_mut()) }, TpcnStatus::NullPointer);
    assert!(mem.0.iter().all(|c| c.0 == [0xA5; 16]));
}

#[test]
#[cfg_attr(miri, ignore)] // places the 16 MB engine: over 150 s each under Miri (docs/RELIABILITY.md)
fn handles_are_checked_before_use() {
    let model = blob();
    let mut mem = Mem::new();
    let raw = mem.ptr().cast::<TpcnEngine>();
    let mut n = 0usize;
    // memory that was never initialised, a NULL and a misaligned handle
    assert_eq!(unsafe { tpcn_predict(raw) }, TpcnStatus::NotInitialized);
    assert_eq!(unsafe { tpcn_scene_clear(ptr::null_mut()) }, TpcnStatus::NullPointer);
    let odd = unsafe { raw.cast::<u8>().add(4) }.cast::<TpcnEngine>();
    assert_eq!(unsafe { tpcn_result_count(odd, &mut n) }, TpcnStatus::Misaligned);
    let e = init(&mut mem, &model);
    // out-parameters
    // the out pointer is checked first, before whether there is a result (issue #20)
    assert_eq!(unsafe { tpcn_result_count(e, ptr::null_mut()) }, TpcnStatus::NullPointer);
    assert_eq!(unsafe { tpcn_engine_last_error(e, ptr::null_mut()) }, TpcnStatus::NullPointer);
    assert_eq!(unsafe { tpcn_scene_set(e, ptr::null()) }, TpcnStatus::NullPointer);
    // release: the handle is rejected afterwards, twice too
    assert_eq!(unsafe { tpcn_engine_deinit(e) }, TpcnStatus::Ok);
    assert_eq!(unsafe { tpcn_engine_deinit(e) }, TpcnStatus::NotInitialized);
    assert_eq!(unsafe { tpcn_scene_count(e, &mut n, &mut n) }, TpcnStatus::NotInitialized);
    let mut has = 0u32;
    assert_eq!(unsafe { tpcn_engine_has_probabilities(e, &mut has) }, TpcnStatus::NotInitialized);
    assert_eq!(unsafe { tpcn_engine_has_probabilities(raw, &mut has) }, TpcnStatus::NotInitialized);
}

/// Every scene fault through `tpcn_scene_add` gives the status and details of the Rust `Scene::add` on the same
/// input, and leaves the scene as the Rust scene is left.
#[test]
#[cfg_attr(miri, ignore)] // places the 16 MB engine: over 150 s each under Miri (docs/RELIABILITY.md)
fn scene_add_validates_as_the_rust_api() {
    let model = blob();
    let mut mem = Mem::new();
    let e = init(&mut mem, &model);
    let mut rust = SCENE.lock().unwrap();
    rust.clear();
    let n = f64::NAN;
    let lane = |len: usize, bad: Option<(usize, (f64, i32))>| -> Vec<(f64, f64, i32)> {
        (0..len)
            .map(|k| match bad {
                Some((at, (x, f))) if at == k => (x, 0.0, f),
                _ => (k as f64 * 0.01, 1.0, 0),
            })
            .collect()
    };
    let steps: Vec<Inst> = vec![
        (0, 7, vec![(0.0, 0.0, 18), (1.0, 0.0, 19)]),
        (1, 1, vec![]),
        (1, 1, vec![(0.0, 0.0, 3), (n, 0.0, 4)]),
        (1, 1, vec![(0.0, f64::INFINITY, 3)]),
        (1, 1, vec![(0.0, 0.0, 0), (0.0, 0.0, 20)]),
        (1, 1, vec![(0.0, 0.0, -1)]),
        (2, 1, vec![(0.0, 0.0, 0), (0.0, 0.0, 1)]),
        (1, 1, vec![(0.0, 0.0, 3), (0.0, 0.0, 5), (0.0, 0.0, 4)]),
        (1, 1, vec![(0.0, 0.0, 3), (0.0, 0.0, 3)]),
        (0, 8, vec![(0.0, 0.0, 19)]),
        (2, 9, lane(5000, None)),
        // past the scene's room: the first faulty point wins, even beyond the capacity, else TooManyPoints
        (2, 10, lane(9000, Some((8500, (n, 0))))),
        (2, 10, lane(9000, Some((8193, (0.0, 1))))),
        (2, 10, lane(9000, Some((8192, (f64::INFINITY, 0))))),
        (2, 10, lane(9000, Some((3000, (n, 0))))),
        (2, 10, lane(9000, None)),
        (2, 10, lane(3191, None)),
        (2, 10, lane(3190, None)),
        (1, 11, vec![(0.0, 0.0, 0)]),
    ];
    for (i, (k, track, pts)) in steps.iter().enumerate() {
        let got = add(e, *k, *track, pts);
        let points: Vec<Point> = pts.iter().map(|p| Point::new(p.0, p.1, p.2)).collect();
        let want = rust.add(kind(*k), *track, &points);
        match want {
            Ok(_) => assert_eq!(got, TpcnStatus::Ok, "step {i}"),
            Err(err) => {
                let info = last_error(e);
                let w = scene_info(&err);
                assert_eq!((got, info.status), (w.status, w.status), "step {i}: {err:?}");
                assert_eq!(
                    (info.instance, info.point, info.frame, info.limit, info.value),
                    (w.instance, w.point, w.frame, w.limit, w.value),
                    "step {i}"
                );
                assert_eq!(message(&info), std::format!("scene: {err}"), "step {i}");
            }
        }
        let (mut ni, mut np) = (0, 0);
        unsafe { tpcn_scene_count(e, &mut ni, &mut np) };
        assert_eq!((ni, np), (rust.instance_count(), rust.point_count()), "step {i}");
    }
    // the scene was filled to 8192 points by the last lanes: the final agent did not fit
    assert_eq!(rust.point_count(), 2 + 5000 + 3190);
    // an unknown kind, NULL arrays, misaligned arrays
    let x = [0.0f64; 4];
    let f = [0i32; 4];
    let s = |k, xp: *const f64, fp: *const i32, n| unsafe { tpcn_scene_add(e, k, 1, xp, xp, fp, n, ptr::null_mut()) };
    assert_eq!(s(3, x.as_ptr(), f.as_ptr(), 1), TpcnStatus::InvalidKind);
    assert_eq!(last_error(e).value, 3);
    assert_eq!(s(1, ptr::null(), f.as_ptr(), 1), TpcnStatus::NullPointer);
    let xo = unsafe { x.as_ptr().cast::<u8>().add(1) }.cast::<f64>();
    assert_eq!(s(1, xo, f.as_ptr(), 1), TpcnStatus::Misaligned);
    assert_eq!(s(1, ptr::null(), ptr::null(), 0), TpcnStatus::SceneEmptyInstance);
    assert_eq!(s(1, x.as_ptr(), f.as_ptr(), usize::MAX), TpcnStatus::LengthMismatch);
}

/// kinds, tracks, lengths, x, y, frames
type Arrays = (Vec<u8>, Vec<i64>, Vec<u32>, Vec<f64>, Vec<f64>, Vec<i32>);

fn arrays(insts: &[Inst]) -> Arrays {
    let mut a = (vec![], vec![], vec![], vec![], vec![], vec![]);
    for (k, t, pts) in insts {
        a.0.push(*k as u8);
        a.1.push(*t);
        a.2.push(pts.len() as u32);
        for p in pts {
            a.3.push(p.0);
            a.4.push(p.1);
            a.5.push(p.2);
        }
    }
    a
}

fn set(e: *mut TpcnEngine, a: &Arrays) -> TpcnStatus {
    let s = TpcnSceneArrays {
        n_instances: a.0.len(),
        kinds: a.0.as_ptr(),
        tracks: a.1.as_ptr(),
        lengths: a.2.as_ptr(),
        n_points: a.3.len(),
        x: a.3.as_ptr(),
        y: a.4.as_ptr(),
        frames: a.5.as_ptr(),
    };
    unsafe { tpcn_scene_set(e, &s) }
}

/// Predictions through the C ABI (both ways of giving the scene, views and copies) are the Rust API's, bit
/// for bit; one engine is reused over many scenes; errors leave no result. A model without mode scores: every
/// probability is 0.
#[test]
#[cfg_attr(miri, ignore)] // places the 16 MB engine: over 150 s each under Miri (docs/RELIABILITY.md)
fn predict_matches_the_rust_api_over_many_scenes() {
    predict_matches_the_rust_api(&config(16));
}

/// As above, for a model with mode scores (and the head's history input): the probabilities are the Rust API's
/// bit for bit, positive, and sum to 1.
#[test]
#[cfg_attr(miri, ignore)] // places the 16 MB engine: over 150 s each under Miri (docs/RELIABILITY.md)
fn predict_matches_the_rust_api_with_mode_probabilities() {
    let cfg = Config { version: 2, mode_scores: true, head_history: true, ..config(16) };
    predict_matches_the_rust_api(&cfg);
}

fn predict_matches_the_rust_api(cfg: &Config) {
    let model_bytes = blob_for(cfg);
    let model = Model::from_bytes(&model_bytes).unwrap();
    assert_eq!(model.config().mode_scores, cfg.mode_scores);
    let mut mem = Mem::new();
    let e = init(&mut mem, &model_bytes);
    let mut has = 7u32;
    assert_eq!(unsafe { tpcn_engine_has_probabilities(e, &mut has) }, TpcnStatus::Ok);
    assert_eq!(has, u32::from(cfg.mode_scores));
    assert_eq!(unsafe { tpcn_engine_has_probabilities(e, ptr::null_mut()) }, TpcnStatus::NullPointer);
    let mut rust_engine = ENGINE.lock().unwrap();
    let mut rust = SCENE.lock().unwrap();
    let mut n = 0usize;
    assert_eq!(unsafe { tpcn_result_count(e, &mut n) }, TpcnStatus::NoResult);
    for seed in 0..6u64 {
        let insts = scene(seed);
        rust.clear();
        for (k, t, p) in &insts {
            let pts: Vec<Point> = p.iter().map(|q| Point::new(q.0, q.1, q.2)).collect();
            rust.add(kind(*k), *t, &pts).unwrap();
        }
        let want = rust_engine.predict(&model, &*rust).unwrap();
        if seed % 2 == 0 {
            assert_eq!(unsafe { tpcn_scene_clear(e) }, TpcnStatus::Ok);
            for (k, t, p) in &insts {
                assert_eq!(add(e, *k, *t, p), TpcnStatus::Ok);
            }
        } else {
            assert_eq!(set(e, &arrays(&insts)), TpcnStatus::Ok);
        }
        assert_eq!(unsafe { tpcn_predict(e) }, TpcnStatus::Ok);
        assert_eq!(unsafe { tpcn_result_count(e, &mut n) }, TpcnStatus::Ok);
        assert_eq!(n, want.agents.len());
        assert_eq!(n, 3, "target and two agents");
        let mut c = TpcnCounters::default();
        assert_eq!(unsafe { tpcn_result_counters(e, &mut c) }, TpcnStatus::Ok);
        assert_eq!(c, TpcnCounters::from(&want.counters));
        assert!(c.points_used > 0 && c.voxels[0] > 0);
        for (i, a) in want.agents.iter().enumerate() {
            let mut v = TpcnAgentView {
                track: 0,
                instance: 0,
                modes: 0,
                horizon: 0,
                world: ptr::null(),
                disp: ptr::null(),
                prob: ptr::null(),
            };
            assert_eq!(unsafe { tpcn_result_agent(e, i, &mut v) }, TpcnStatus::Ok);
            assert_eq!((v.track, v.instance, v.modes as usize, v.horizon as usize), (a.track, a.instance, a.modes, 30));
            let world = unsafe { core::slice::from_raw_parts(v.world, a.modes * 60) };
            let disp = unsafe { core::slice::from_raw_parts(v.disp, a.modes) };
            let want_world: Vec<u64> = a.world().iter().flatten().flatten().map(|x| x.to_bits()).collect();
            assert_eq!(world.iter().map(|x| x.to_bits()).collect::<Vec<_>>(), want_world);
            assert_eq!(
                disp.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
                a.disp().iter().map(|x| x.to_bits()).collect::<Vec<_>>()
            );
            assert!(disp.windows(2).all(|w| w[0] <= w[1]), "sorted");
            assert!(!v.prob.is_null());
            let prob = unsafe { core::slice::from_raw_parts(v.prob, a.modes) };
            let bits = |p: &[f32]| p.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(prob), bits(a.prob()));
            if cfg.mode_scores {
                let sum: f32 = prob.iter().sum();
                assert!(prob.iter().all(|p| *p > 0.0 && *p <= 1.0), "{prob:?}");
                assert!((sum - 1.0).abs() < 1e-5, "probabilities sum to {sum}");
            } else {
                assert!(prob.iter().all(|p| p.to_bits() == 0), "no mode scores: all 0, {prob:?}");
            }
            let mut fc = core::mem::MaybeUninit::<TpcnForecast>::uninit();
            assert_eq!(unsafe { tpcn_result_copy(e, i, fc.as_mut_ptr()) }, TpcnStatus::Ok);
            let fc = unsafe { fc.assume_init() };
            assert_eq!((fc.track, fc.instance, fc.modes as usize), (a.track, a.instance, a.modes));
            assert_eq!(
                fc.world[..a.modes].iter().flatten().flatten().map(|x| x.to_bits()).collect::<Vec<_>>(),
                want_world
            );
            assert!(fc.world[a.modes..].iter().flatten().flatten().all(|x| *x == 0.0));
            assert_eq!(bits(&fc.disp[..a.modes]), bits(a.disp()));
            assert_eq!(bits(&fc.prob[..a.modes]), bits(a.prob()));
            assert!(fc.disp[a.modes..].iter().chain(&fc.prob[a.modes..]).all(|x| x.to_bits() == 0));
        }
        assert_eq!(want.agents[0].track, 7, "the target first");
        let mut v = core::mem::MaybeUninit::<TpcnAgentView>::uninit();
        assert_eq!(unsafe { tpcn_result_agent(e, n, v.as_mut_ptr()) }, TpcnStatus::IndexOutOfRange);
        assert_eq!((last_error(e).limit, last_error(e).value), (n as i64, n as i64));
    }
    // a failed prediction leaves no result
    assert_eq!(unsafe { tpcn_scene_clear(e) }, TpcnStatus::Ok);
    assert_eq!(add(e, 1, 1, &[(0.0, 0.0, 19)]), TpcnStatus::Ok);
    assert_eq!(unsafe { tpcn_predict(e) }, TpcnStatus::SceneNoTarget);
    assert_eq!(last_error(e).status, TpcnStatus::SceneNoTarget);
    assert_eq!(unsafe { tpcn_result_count(e, &mut n) }, TpcnStatus::NoResult);
}

#[test]
#[cfg_attr(miri, ignore)] // places the 16 MB engine: over 150 s each under Miri (docs/RELIABILITY.md)
fn scene_set_validates_lengths_and_kinds() {
    let model = blob();
    let mut mem = Mem::new();
    let e = init(&mut mem, &model);
    let mut a = arrays(&scene(1));
    a.2[1] += 1;
    assert_eq!(set(e, &a), TpcnStatus::LengthMismatch);
    let info = last_error(e);
    assert_eq!((info.limit, info.value), (a.3.len() as i64, a.3.len() as i64 + 1));
    a.2[1] -= 1;
    a.0[2] = 7;
    assert_eq!(set(e, &a), TpcnStatus::InvalidKind);
    assert_eq!((last_error(e).instance, last_error(e).value), (2, 7));
    a.0[2] = 1;
    // a fault of instance 3 (a lane point with frame 1): named, and the scene is left empty
    let lane_start = (a.2[0] + a.2[1] + a.2[2]) as usize;
    a.5[lane_start + 4] = 1;
    assert_eq!(set(e, &a), TpcnStatus::SceneFrameOutOfRange);
    let info = last_error(e);
    assert_eq!((info.instance, info.point, info.frame), (3, 4, 1));
    let (mut ni, mut np) = (9, 9);
    unsafe { tpcn_scene_count(e, &mut ni, &mut np) };
    assert_eq!((ni, np), (0, 0));
    a.5[lane_start + 4] = 0;
    assert_eq!(set(e, &a), TpcnStatus::Ok);
    unsafe { tpcn_scene_count(e, &mut ni, &mut np) };
    assert_eq!((ni, np), (5, a.3.len()));
}

/// Issue #20: a message longer than `tpcn_error_info.message` is cut between words (marked "..."), never inside one.
#[test]
fn long_messages_are_cut_between_words() {
    let long = "abcdef ".repeat(30) + "end";
    let m = message(&TpcnErrorInfo::new(TpcnStatus::Ok).with_message(format_args!("{long}")));
    assert!(m.len() < 160, "{m}");
    let kept = m.strip_suffix("...").unwrap_or_else(|| panic!("a cut message ends with \"...\": {m:?}"));
    assert!(long.starts_with(kept), "{m:?}");
    assert_eq!(long.as_bytes()[kept.len()], b' ', "cut inside a word: {m:?}");
    // a message that fits is kept whole
    let m = message(&TpcnErrorInfo::new(TpcnStatus::Ok).with_message(format_args!("short message")));
    assert_eq!(m, "short message");
}

/// Issue #20: the blob messages with fixed text fit `tpcn_error_info.message` whole (the version hints included).
#[test]
fn model_messages_fit_the_error_info() {
    use crate::blob::{ModelError, TensorFault};
    let mut errors = vec![
        ModelError::TooShort { len: usize::MAX },
        ModelError::BadMagic,
        ModelError::Length { header: usize::MAX, actual: usize::MAX },
        ModelError::Checksum { stored: u32::MAX, computed: u32::MAX },
        ModelError::Table,
        ModelError::Padding { offset: usize::MAX },
    ];
    for found in [0, 1, 2, 3, 5, u32::MAX] {
        errors.push(ModelError::Version { found });
    }
    for fault in [
        TensorFault::Unknown,
        TensorFault::Duplicate,
        TensorFault::Missing,
        TensorFault::DType(255),
        TensorFault::Shape,
        TensorFault::Misaligned,
        TensorFault::OutOfBounds,
        TensorFault::Length,
        TensorFault::Reserved,
        TensorFault::NonFinite,
        TensorFault::QuantRecord,
    ] {
        // every id (each names its tensor); under Miri, which checks memory rather than lengths, one in 41 (3,300
        // messages take 400 s there)
        for id in (0..=300).step_by(if cfg!(miri) { 41 } else { 1 }).chain([u16::MAX]) {
            errors.push(ModelError::Tensor { id: TensorId(id), fault });
        }
    }
    for e in errors {
        let full = std::format!("{e}");
        let m = message(&super::fault::model_info(&e));
        assert_eq!(m, full, "{e:?}: the message is cut ({} bytes, room for 159)", full.len());
    }
}

// ---------------------------------------------------------------------------------------------------------------
// Engine kinds
// ---------------------------------------------------------------------------------------------------------------

const KINDS: [TpcnEngineKind; 3] = [TPCN_ENGINE_ANY, TPCN_ENGINE_INT8, TPCN_ENGINE_INT8_SMALL];

/// The shipped int8 model (12-bit activations).
fn int8_blob() -> Vec<u8> {
    std::fs::read(concat!(env!("CARGO_MANIFEST_DIR"), "/models/default.tpcn")).unwrap()
}

/// Its 8-bit conversion (the small kind's).
fn int8_a8_blob() -> Vec<u8> {
    std::fs::read(concat!(env!("CARGO_MANIFEST_DIR"), "/models/default-a8.tpcn")).unwrap()
}

fn init_kind(kind: TpcnEngineKind, mem: &mut Mem, model: &[u8]) -> (TpcnStatus, *mut TpcnEngine) {
    let mut e = mem.ptr().cast::<TpcnEngine>(); // not NULL: a failed init must write NULL
    let s = unsafe { tpcn_engine_init_kind(kind, mem.ptr(), mem.len(), model.as_ptr().cast(), model.len(), &mut e) };
    (s, e)
}

#[test]
fn kinds_have_their_sizes_and_capacities() {
    use crate::Int8Engine;
    // the sizes and capacities, stated independently of the state types
    let want = [
        (TPCN_ENGINE_ANY, TPCN_ENGINE_SIZE, 1, 8192, 1024, 8192, 1024, 8192, 256),
        (TPCN_ENGINE_INT8, TPCN_INT8_ENGINE_SIZE, 0, 8192, 1024, 8192, 1024, 4096, 55),
        (TPCN_ENGINE_INT8_SMALL, TPCN_INT8_SMALL_ENGINE_SIZE, 0, 2048, 128, 1024, 128, 1024, 16),
    ];
    for (kind, size, float, sp, si, p, i, v, a) in want {
        assert_eq!(tpcn_engine_size_of(kind), size, "kind {kind}");
        assert_eq!(tpcn_engine_align_of(kind), 16, "kind {kind}");
        let mut info = core::mem::MaybeUninit::<TpcnEngineInfo>::uninit();
        assert_eq!(unsafe { tpcn_engine_kind_info(kind, info.as_mut_ptr()) }, TpcnStatus::Ok);
        let info = unsafe { info.assume_init() };
        assert_eq!((info.kind, info.size, info.align, info.runs_float), (kind, size, 16, float));
        assert_eq!((info.scene_max_points, info.scene_max_instances), (sp, si), "kind {kind}");
        assert_eq!((info.max_points, info.max_instances, info.max_voxels, info.max_agents), (p, i, v, a));
        assert_eq!((info.max_nsample, info.max_width, info.max_head), (32, 64, 512));
        assert_eq!(info.max_act_bits, if kind == TPCN_ENGINE_INT8_SMALL { 8 } else { 12 }, "kind {kind}");
    }
    assert_eq!(tpcn_engine_size_of(TPCN_ENGINE_ANY), tpcn_engine_size());
    assert_eq!(tpcn_engine_align_of(TPCN_ENGINE_ANY), tpcn_engine_align());
    // each state is its engine and its scene plus a common part (the model's weight views, errors: < 8 KiB)
    let parts = [
        size_of::<Engine>() + size_of::<Scene<8192, 1024>>(),
        size_of::<Int8Engine>() + size_of::<Scene<8192, 1024>>(),
        size_of::<Int8Engine<1024, 128, 1024, 16, 32, 64, 512, u8>>() + size_of::<Scene<2048, 128>>(),
    ];
    for (kind, part) in KINDS.into_iter().zip(parts) {
        let size = tpcn_engine_size_of(kind);
        assert!(size > part && size < part + 8192, "kind {kind}: {size} vs {part}");
    }
    for bad in [3, 4, 0xFFFF_FFFF, 0x8000_0000] {
        assert_eq!(tpcn_engine_size_of(bad), 0);
        assert_eq!(tpcn_engine_align_of(bad), 0);
        let mut info = core::mem::MaybeUninit::<TpcnEngineInfo>::uninit();
        assert_eq!(unsafe { tpcn_engine_kind_info(bad, info.as_mut_ptr()) }, TpcnStatus::InvalidEngineKind);
    }
    assert_eq!(unsafe { tpcn_engine_kind_info(TPCN_ENGINE_INT8, ptr::null_mut()) }, TpcnStatus::NullPointer);
}

#[test]
fn bad_kinds_are_rejected() {
    // the kind is checked before the memory and the model: neither needs to be valid (and Miri stays fast)
    let model = [0u8; 64];
    let mut mem = Mem(vec![Chunk([0xA5; 16]); 4]);
    for bad in [3, 7, u32::MAX] {
        let (s, e) = init_kind(bad, &mut mem, &model);
        assert_eq!((s, e), (TpcnStatus::InvalidEngineKind, ptr::null_mut()));
        assert!(mem.0.iter().all(|c| c.0 == [0xA5; 16]), "memory untouched");
        let mut info = TpcnErrorInfo::new(TpcnStatus::Ok);
        let st = unsafe { tpcn_model_check_kind(bad, model.as_ptr().cast(), model.len(), &mut info) };
        assert_eq!((st, info.status, info.value), (TpcnStatus::InvalidEngineKind, st, bad as i64));
        assert!(message(&info).contains("not one of TPCN_ENGINE_*"), "{}", message(&info));
    }
    // a valid magic with a kind no init writes is not an engine
    let mut raw = Mem(vec![Chunk([0; 16]); 4]);
    let head = raw.ptr().cast::<u64>();
    unsafe {
        head.write(state::MAGIC);
        head.add(1).write(9);
    }
    assert_eq!(unsafe { tpcn_scene_clear(raw.ptr().cast()) }, TpcnStatus::NotInitialized);
    assert_eq!(unsafe { tpcn_engine_deinit(raw.ptr().cast()) }, TpcnStatus::NotInitialized);
}

#[test]
#[cfg_attr(miri, ignore)] // places 2 MB engines
fn int8_kinds_reject_a_float_model() {
    let model = blob();
    assert!(!Model::from_bytes(&model).unwrap().is_int8());
    for kind in [TPCN_ENGINE_INT8, TPCN_ENGINE_INT8_SMALL] {
        let mut mem = Mem::of(kind);
        let (s, e) = init_kind(kind, &mut mem, &model);
        assert_eq!((s, e), (TpcnStatus::ModelPrecision, ptr::null_mut()), "kind {kind}");
        assert!(mem.0.iter().all(|c| c.0 == [0xA5; 16]), "memory untouched");
        let mut info = TpcnErrorInfo::new(TpcnStatus::Ok);
        let st = unsafe { tpcn_model_check_kind(kind, model.as_ptr().cast(), model.len(), &mut info) };
        assert_eq!((st, info.value), (TpcnStatus::ModelPrecision, kind as i64));
        let name = if kind == TPCN_ENGINE_INT8 { "TPCN_ENGINE_INT8 runs" } else { "TPCN_ENGINE_INT8_SMALL runs" };
        assert!(message(&info).starts_with(name) && message(&info).contains("int8 models only"), "{}", message(&info));
    }
    // the all-precision kind takes it
    let st = unsafe { tpcn_model_check_kind(TPCN_ENGINE_ANY, model.as_ptr().cast(), model.len(), ptr::null_mut()) };
    assert_eq!(st, TpcnStatus::Ok);
    // a memory too small for the kind
    let mut mem = Mem::of(TPCN_ENGINE_INT8_SMALL);
    let int8 = int8_blob();
    let mut e = ptr::null_mut();
    let s = unsafe {
        tpcn_engine_init_kind(TPCN_ENGINE_INT8, mem.ptr(), mem.len(), int8.as_ptr().cast(), int8.len(), &mut e)
    };
    assert_eq!(s, TpcnStatus::MemoryTooSmall);
    let s = unsafe {
        tpcn_engine_init_kind(
            TPCN_ENGINE_INT8_SMALL,
            mem.ptr(),
            TPCN_INT8_SMALL_ENGINE_SIZE - 1,
            int8.as_ptr().cast(),
            int8.len(),
            &mut e,
        )
    };
    assert_eq!(s, TpcnStatus::MemoryTooSmall);
}

#[test]
#[cfg_attr(miri, ignore)] // fills a scene of 2048 points
fn small_kind_rejects_a_scene_over_its_capacity() {
    let mut mem = Mem::of(TPCN_ENGINE_INT8_SMALL);
    // the 12-bit shipped model is refused (8-bit activation words), naming the bits
    let (s, e) = init_kind(TPCN_ENGINE_INT8_SMALL, &mut mem, &int8_blob());
    assert_eq!((s, e), (TpcnStatus::ModelActivationBits, ptr::null_mut()));
    let mut info = TpcnErrorInfo::new(TpcnStatus::Ok);
    let m = int8_blob();
    let st = unsafe { tpcn_model_check_kind(TPCN_ENGINE_INT8_SMALL, m.as_ptr().cast(), m.len(), &mut info) };
    assert_eq!((st, info.limit, info.value), (TpcnStatus::ModelActivationBits, 8, 12));
    let model = int8_a8_blob();
    let (s, e) = init_kind(TPCN_ENGINE_INT8_SMALL, &mut mem, &model);
    assert_eq!(s, TpcnStatus::Ok);
    let mut info = core::mem::MaybeUninit::<TpcnEngineInfo>::uninit();
    assert_eq!(unsafe { tpcn_engine_get_info(e, info.as_mut_ptr()) }, TpcnStatus::Ok);
    assert_eq!(unsafe { info.assume_init() }.kind, TPCN_ENGINE_INT8_SMALL);
    // points: 2000 fit, then 49 more do not (2048 is the capacity; the first that does not fit is point 48)
    let lane = |n: usize| (0..n).map(|k| (k as f64 * 0.01, 0.0, 0)).collect::<Vec<_>>();
    assert_eq!(add(e, 2, 1, &lane(2000)), TpcnStatus::Ok);
    assert_eq!(add(e, 2, 2, &lane(49)), TpcnStatus::SceneTooManyPoints);
    let err = last_error(e);
    assert_eq!((err.instance, err.point, err.limit), (1, 48, 2048));
    assert!(message(&err).contains("more than 2048 points"), "{}", message(&err));
    assert_eq!(add(e, 2, 2, &lane(48)), TpcnStatus::Ok);
    // instances: 128
    assert_eq!(unsafe { tpcn_scene_clear(e) }, TpcnStatus::Ok);
    for k in 0..128 {
        assert_eq!(add(e, 2, k, &lane(1)), TpcnStatus::Ok);
    }
    assert_eq!(add(e, 2, 128, &lane(1)), TpcnStatus::SceneTooManyInstances);
    let err = last_error(e);
    assert_eq!((err.instance, err.limit), (128, 128));
    // the same through tpcn_scene_set: 2049 points in one instance
    let insts: Vec<Inst> = vec![(2, 1, lane(2049))];
    assert_eq!(set(e, &arrays(&insts)), TpcnStatus::SceneTooManyPoints);
    assert_eq!((last_error(e).instance, last_error(e).point, last_error(e).limit), (0, 2048, 2048));
    let mut n = 99;
    assert_eq!(unsafe { tpcn_scene_count(e, &mut n, ptr::null_mut()) }, TpcnStatus::Ok);
    assert_eq!(n, 0, "a failed set leaves the scene empty");
    assert_eq!(unsafe { tpcn_engine_deinit(e) }, TpcnStatus::Ok);
    assert_eq!(unsafe { tpcn_engine_get_info(e, ptr::null_mut()) }, TpcnStatus::NotInitialized);
}

/// Every kind predicts the same scenes with the shipped int8 model bit for bit as the Rust `Engine` (whose
/// int8 path the Rust `Int8Engine` matches: ffi_tests), and a scene with more agents than the small kind holds
/// fails with its capacity.
#[test]
#[cfg_attr(miri, ignore)] // whole scenes through three engines
fn every_kind_predicts_as_the_rust_api() {
    // the 8-bit conversion of the shipped model: every kind runs it (the 12-bit one: the C tests, ffi_tests)
    let model_bytes = int8_a8_blob();
    let model = Model::from_bytes(&model_bytes).unwrap();
    let mut rust_engine = ENGINE.lock().unwrap();
    let mut rust = SCENE.lock().unwrap();
    let mut mems: Vec<Mem> = KINDS.iter().map(|&k| Mem::of(k)).collect();
    let engines: Vec<*mut TpcnEngine> = KINDS
        .iter()
        .zip(&mut mems)
        .map(|(&k, m)| {
            let (s, e) = init_kind(k, m, &model_bytes);
            assert_eq!(s, TpcnStatus::Ok, "kind {k}");
            e
        })
        .collect();
    for seed in 0..3u64 {
        let insts = scene(seed);
        rust.clear();
        for (k, t, p) in &insts {
            let pts: Vec<Point> = p.iter().map(|q| Point::new(q.0, q.1, q.2)).collect();
            rust.add(kind(*k), *t, &pts).unwrap();
        }
        let want = rust_engine.predict(&model, &*rust).unwrap();
        for (&kind, &e) in KINDS.iter().zip(&engines) {
            assert_eq!(set(e, &arrays(&insts)), TpcnStatus::Ok);
            assert_eq!(unsafe { tpcn_predict(e) }, TpcnStatus::Ok, "kind {kind}");
            let mut n = 0usize;
            assert_eq!(unsafe { tpcn_result_count(e, &mut n) }, TpcnStatus::Ok);
            assert_eq!(n, want.agents.len());
            let mut c = TpcnCounters::default();
            assert_eq!(unsafe { tpcn_result_counters(e, &mut c) }, TpcnStatus::Ok);
            assert_eq!(c, TpcnCounters::from(&want.counters));
            for (i, a) in want.agents.iter().enumerate() {
                let mut fc = core::mem::MaybeUninit::<TpcnForecast>::uninit();
                assert_eq!(unsafe { tpcn_result_copy(e, i, fc.as_mut_ptr()) }, TpcnStatus::Ok);
                let fc = unsafe { fc.assume_init() };
                let bits = |w: &[[[f64; 2]; 30]]| w.iter().flatten().flatten().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&fc.world[..a.modes]), bits(a.world()), "kind {kind} agent {i}");
                let fb = |p: &[f32]| p.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(fb(&fc.disp[..a.modes]), fb(a.disp()));
                assert_eq!(fb(&fc.prob[..a.modes]), fb(a.prob()));
            }
        }
    }
    // 17 agents: over the small kind's 16, within the others'
    let mut insts: Vec<Inst> = vec![(0, 7, (0..20).map(|t| (100.0 + t as f64 * 0.5, 50.0, t)).collect())];
    for k in 0..16 {
        insts.push((1, 100 + k, (15..20).map(|t| (95.0 + k as f64, 45.0 + t as f64 * 0.1, t)).collect()));
    }
    for (&kind, &e) in KINDS.iter().zip(&engines) {
        assert_eq!(set(e, &arrays(&insts)), TpcnStatus::Ok);
        let s = unsafe { tpcn_predict(e) };
        if kind == TPCN_ENGINE_INT8_SMALL {
            assert_eq!(s, TpcnStatus::CapacityAgents);
            assert_eq!((last_error(e).limit, last_error(e).value), (16, 17));
        } else {
            assert_eq!(s, TpcnStatus::Ok, "kind {kind}");
            let mut n = 0usize;
            assert_eq!(unsafe { tpcn_result_count(e, &mut n) }, TpcnStatus::Ok);
            assert_eq!(n, 17);
        }
    }
    for e in engines {
        assert_eq!(unsafe { tpcn_engine_deinit(e) }, TpcnStatus::Ok);
    }
}

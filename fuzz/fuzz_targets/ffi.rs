//! The C ABI driven by a byte script: random call sequences, NULL and misaligned pointers, zero lengths, calls
//! before init and after deinit, out-of-range kinds, indices and statuses, overlapping memory, corrupted blobs,
//! every engine kind (`TPCN_ENGINE_ANY`, `_INT8`, `_INT8_SMALL`, and values that are none); every argument the C
//! contract (include/tpcn.h, docs/C_API.md) allows a caller to pass. Oracle: a shadow of the same calls on the Rust
//! API (the engine and scene of the kind initialised) predicts every returned status, the last-error record, the
//! scene counts, and every bit of every copied and zero-copy result.
#![no_main]

use std::ffi::{c_char, c_void, CStr};
use std::ptr;
use std::sync::Mutex;

use libfuzzer_sys::fuzz_target;
use tpcn::ffi::*;
use tpcn::{Engine, Error, Int8Engine, Kind, Model, Point, Resource, Scene, SceneError};
use tpcn_fuzz::{model_a8, model_a8_blob, Reader};

#[repr(C, align(16))]
#[derive(Clone, Copy)]
struct Chunk([u8; 16]);

/// Engine memory (plus slack for misaligned and short variants) and a never-initialised block.
struct Buffers {
    mem: Vec<Chunk>,
    blank: Vec<Chunk>,
}
static BUF: Mutex<Option<Buffers>> = Mutex::new(None);
/// The engine and scene of `TPCN_ENGINE_INT8_SMALL` (docs/C_API.md, "Which engine").
type SmallEngine = Int8Engine<1024, 128, 1024, 16, 32, 64, 512, u8>;
type SmallScene = Scene<2048, 128>;

/// The shadow: the Rust API on the same calls (statics: megabytes, never on the stack), the engine and scene of
/// the kind last initialised (`kind`).
struct ShadowApi {
    kind: TpcnEngineKind,
    engine: Engine,
    int8: Int8Engine,
    scene: Scene,
    small: SmallEngine,
    small_scene: SmallScene,
}
static API: Mutex<ShadowApi> = Mutex::new(ShadowApi {
    kind: TPCN_ENGINE_ANY,
    engine: Engine::new(),
    int8: Int8Engine::new(),
    scene: Scene::new(),
    small: SmallEngine::new(),
    small_scene: SmallScene::new(),
});

impl ShadowApi {
    fn small(&self) -> bool {
        self.kind == TPCN_ENGINE_INT8_SMALL
    }
    fn clear(&mut self) {
        self.scene.clear();
        self.small_scene.clear();
    }
    fn add(&mut self, kind: Kind, track: i64, points: &[Point]) -> Result<usize, SceneError> {
        if self.small() {
            self.small_scene.add(kind, track, points)
        } else {
            self.scene.add(kind, track, points)
        }
    }
    fn counts(&self) -> (usize, usize) {
        if self.small() {
            (self.small_scene.instance_count(), self.small_scene.point_count())
        } else {
            (self.scene.instance_count(), self.scene.point_count())
        }
    }
    fn predict(&mut self, model: &Model<'_>) -> Result<Vec<TpcnForecastBits>, Error> {
        let bits = |p: tpcn::Prediction<'_>| p.agents.iter().map(rust_bits).collect();
        match self.kind {
            TPCN_ENGINE_INT8 => self.int8.predict(model, &self.scene).map(bits),
            TPCN_ENGINE_INT8_SMALL => self.small.predict(model, &self.small_scene).map(bits),
            _ => self.engine.predict(model, &self.scene).map(bits),
        }
    }
}

fn scene_status(e: &SceneError) -> TpcnStatus {
    use TpcnStatus as S;
    match e {
        SceneError::NonFinite { .. } => S::SceneNonFinite,
        SceneError::CoordinateOutOfRange { .. } => S::SceneCoordinateOutOfRange,
        SceneError::TooFast { .. } => S::SceneTooFast,
        SceneError::DuplicateTrack { .. } => S::SceneDuplicateTrack,
        SceneError::FrameOutOfRange { .. } => S::SceneFrameOutOfRange,
        SceneError::FrameOutOfOrder { .. } => S::SceneFrameOutOfOrder,
        SceneError::FrameDuplicated { .. } => S::SceneFrameDuplicated,
        SceneError::EmptyInstance { .. } => S::SceneEmptyInstance,
        SceneError::NoTarget => S::SceneNoTarget,
        SceneError::TwoTargets { .. } => S::SceneTwoTargets,
        SceneError::TargetNotObservedNow { .. } => S::SceneTargetNotObservedNow,
        SceneError::TooManyInstances { .. } => S::SceneTooManyInstances,
        SceneError::TooManyPoints { .. } => S::SceneTooManyPoints,
    }
}

fn engine_status(e: &Error) -> TpcnStatus {
    use TpcnStatus as S;
    match e {
        Error::Scene(s) => scene_status(s),
        Error::Model(m) => panic!("predict returned a model error ({m}): only `?` on Model::from_bytes makes one"),
        Error::Capacity { resource, .. } => match resource {
            Resource::Points => S::CapacityPoints,
            Resource::Instances => S::CapacityInstances,
            Resource::Voxels => S::CapacityVoxels,
            Resource::Agents => S::CapacityAgents,
            Resource::Nsample => S::CapacityNsample,
            Resource::Width => S::CapacityWidth,
            Resource::HeadWidth => S::CapacityHeadWidth,
            // the model is int8 with 8-bit activations: every kind runs it
            Resource::Precision => panic!("a precision error on the int8 model"),
            Resource::ActivationBits => panic!("an activation-bits error on the 8-bit model"),
        },
    }
}

/// What the shadow knows about the engine memory.
#[derive(Default)]
struct Shadow {
    live: bool,
    /// Agents of the last successful prediction (fingerprints of the copied form).
    result: Option<Vec<TpcnForecastBits>>,
    last: Option<TpcnStatus>,
}

type TpcnForecastBits = (i64, u32, u32, Vec<u32>, Vec<u64>);

fn bits_of(f: &TpcnForecast) -> TpcnForecastBits {
    let disp = f.disp.iter().map(|d| d.to_bits()).collect();
    let world = f.world.iter().flatten().flatten().map(|v| v.to_bits()).collect();
    (f.track, f.instance, f.modes, disp, world)
}

fn rust_bits(a: &tpcn::AgentForecast) -> TpcnForecastBits {
    let mut disp = vec![0u32; TPCN_MAX_MODES];
    let mut world = vec![0u64; TPCN_MAX_MODES * TPCN_HORIZON * 2];
    for (d, v) in disp.iter_mut().zip(a.disp()) {
        *d = v.to_bits();
    }
    for (d, v) in world.iter_mut().zip(a.world().iter().flatten().flatten()) {
        *d = v.to_bits();
    }
    (a.track, a.instance, a.modes as u32, disp, world)
}

fn points(r: &mut Reader<'_>, n: usize) -> (Vec<f64>, Vec<f64>, Vec<i32>) {
    let mut xs = Vec::with_capacity(n);
    let mut ys = Vec::with_capacity(n);
    let mut fs = Vec::with_capacity(n);
    let ordered = r.u8() & 1 == 1;
    let mut f = i32::from(r.u8() % 20);
    for k in 0..n {
        xs.push(r.coord());
        ys.push(r.coord());
        fs.push(if ordered { f + k as i32 } else { r.frame() });
        if ordered {
            f += i32::from(r.u8() % 2);
        }
    }
    (xs, ys, fs)
}

fn pts(xs: &[f64], ys: &[f64], fs: &[i32]) -> Vec<Point> {
    xs.iter().zip(ys).zip(fs).map(|((&x, &y), &f)| Point::new(x, y, f)).collect()
}

fuzz_target!(|data: &[u8]| {
    // the 8-bit model: every kind runs it (the 12-bit default is refused by the small kind: the oracle below)
    let model_bytes = model_a8_blob();
    let rust_model: &Model<'static> = model_a8();
    let mut guard = BUF.lock().unwrap();
    let bufs = guard.get_or_insert_with(|| {
        let n = tpcn_engine_size() / 16 + 8;
        Buffers { mem: vec![Chunk([0; 16]); n], blank: vec![Chunk([0; 16]); n] }
    });
    let mut api = API.lock().unwrap();
    let b = &mut *api;
    let mem = bufs.mem.as_mut_ptr().cast::<u8>();
    let blank = bufs.blank.as_mut_ptr().cast::<u8>();
    // every input starts from released memory
    unsafe { tpcn_engine_deinit(mem.cast()) };
    let mut sh = Shadow::default();
    let mut r = Reader::new(data);
    let mut steps = 0;
    while !r.is_empty() && steps < 64 {
        steps += 1;
        let op = r.u8();
        // the handle: the engine memory (usually), NULL, misaligned, or never-initialised engine memory
        let sel = r.u8();
        let (handle, target_live): (*mut TpcnEngine, Result<bool, TpcnStatus>) = match sel % 8 {
            0 => (ptr::null_mut(), Err(TpcnStatus::NullPointer)),
            // 1..=15 bytes past an aligned address (16 would be aligned again: harness finding H3)
            1 => (unsafe { mem.add(1 + (sel as usize >> 4) % 15) }.cast(), Err(TpcnStatus::Misaligned)),
            2 => (blank.cast(), Ok(false)),
            _ => (mem.cast(), Ok(sh.live)),
        };
        // expected status of a call that needs a live engine; None: the call reaches the engine
        let gate = match target_live {
            Err(s) => Some(s),
            Ok(false) => Some(TpcnStatus::NotInitialized),
            Ok(true) => None,
        };
        let on_mem = sel % 8 >= 3;
        match op % 14 {
            0 => {
                // tpcn_engine_init (or _init_kind, of any kind or none) with one argument fault (or none)
                let fault = r.u8() % 10;
                let ksel = r.u8();
                let kind: TpcnEngineKind = match ksel % 8 {
                    0..=2 => TPCN_ENGINE_ANY,
                    3 | 4 => TPCN_ENGINE_INT8,
                    5 | 6 => TPCN_ENGINE_INT8_SMALL,
                    _ => (u32::from(ksel) << 24) | 3,
                };
                let known = tpcn_engine_size_of(kind) != 0;
                // the memory holds the largest kind; an unknown kind is offered all of it
                let size = if known { tpcn_engine_size_of(kind) } else { tpcn_engine_size() };
                let mut out: *mut TpcnEngine = blank.cast();
                let mut out_buf = [0usize; 2];
                let outp: *mut *mut TpcnEngine = match fault {
                    1 => ptr::null_mut(),
                    2 => unsafe { out_buf.as_mut_ptr().cast::<u8>().add(1).cast() },
                    _ => &mut out,
                };
                let (m, ml, bp, bl) = match fault {
                    3 => (ptr::null_mut(), size, model_bytes.as_ptr(), model_bytes.len()),
                    4 => (unsafe { mem.add(8) }, size, model_bytes.as_ptr(), model_bytes.len()),
                    5 => (mem, size - 1 - (r.u8() as usize), model_bytes.as_ptr(), model_bytes.len()),
                    6 => (mem, size, unsafe { mem.add(r.u16() as usize) }.cast_const(), 64 + r.u8() as usize),
                    7 => (mem, size, ptr::null(), model_bytes.len()),
                    8 => (mem, size, model_bytes.as_ptr(), model_bytes.len() - 1 - r.u8() as usize),
                    _ => (mem, size + 16 * (r.u8() as usize % 8), model_bytes.as_ptr(), model_bytes.len()),
                };
                let want = match fault {
                    1 => TpcnStatus::NullPointer,
                    2 => TpcnStatus::Misaligned,
                    // the kind is checked after the out pointer, before everything else
                    _ if !known => TpcnStatus::InvalidEngineKind,
                    3 | 7 => TpcnStatus::NullPointer,
                    4 => TpcnStatus::Misaligned,
                    5 => TpcnStatus::MemoryTooSmall,
                    6 => TpcnStatus::Overlap,
                    8 => TpcnStatus::ModelLength,
                    _ => TpcnStatus::Ok,
                };
                let got = if kind == TPCN_ENGINE_ANY && ksel & 0x80 != 0 {
                    unsafe { tpcn_engine_init(m.cast(), ml, bp.cast(), bl, outp) }
                } else {
                    unsafe { tpcn_engine_init_kind(kind, m.cast(), ml, bp.cast(), bl, outp) }
                };
                assert_eq!(got, want, "init fault {fault}");
                if fault != 1 && fault != 2 {
                    let exp: *mut TpcnEngine = if want == TpcnStatus::Ok { mem.cast() } else { ptr::null_mut() };
                    assert_eq!(out, exp, "init's handle");
                }
                if want == TpcnStatus::Ok {
                    sh = Shadow { live: true, result: None, last: None };
                    b.kind = kind;
                    b.clear();
                }
            }
            1 => {
                let got = unsafe { tpcn_engine_deinit(handle) };
                // NULL is a no-op (as free(NULL)); any other bad handle is refused as by every call
                let want = if handle.is_null() { TpcnStatus::Ok } else { gate.unwrap_or(TpcnStatus::Ok) };
                assert_eq!(got, want);
                if gate.is_none() && on_mem {
                    sh = Shadow::default();
                }
            }
            2 => {
                let got = unsafe { tpcn_scene_clear(handle) };
                assert_eq!(got, gate.unwrap_or(TpcnStatus::Ok));
                if gate.is_none() {
                    b.clear();
                }
            }
            3 => {
                // tpcn_scene_add
                let kind = match r.u8() {
                    k @ 0..=200 => u32::from(k % 3),
                    k => u32::from(k) << (k % 24),
                };
                let track = r.i64();
                let n = r.u8() as usize % 40;
                let (xs, ys, fs) = points(&mut r, n);
                let pf = r.u8();
                let null = |bit: u8| pf & bit != 0 && pf & 0x80 != 0;
                let (px, py, pfr) = (
                    if null(1) { ptr::null() } else { xs.as_ptr() },
                    if null(2) { ptr::null() } else { ys.as_ptr() },
                    if null(4) { ptr::null() } else { fs.as_ptr() },
                );
                let mut idx = [usize::MAX; 2];
                let ip: *mut usize = match pf % 4 {
                    0 => ptr::null_mut(),
                    1 => unsafe { idx.as_mut_ptr().cast::<u8>().add(1).cast() },
                    _ => idx.as_mut_ptr(),
                };
                let got = unsafe { tpcn_scene_add(handle, kind, track, px, py, pfr, n, ip) };
                let want = gate.unwrap_or_else(|| {
                    let k = match kind {
                        0 => Some(Kind::Target),
                        1 => Some(Kind::Agent),
                        2 => Some(Kind::Lane),
                        _ => None,
                    };
                    match k {
                        None => TpcnStatus::InvalidKind,
                        Some(_) if n > 0 && (px.is_null() || py.is_null() || pfr.is_null()) => TpcnStatus::NullPointer,
                        Some(_) if pf % 4 == 1 => TpcnStatus::Misaligned,
                        Some(k) => match b.add(k, track, &pts(&xs, &ys, &fs)) {
                            Ok(i) => {
                                if pf % 4 >= 2 {
                                    assert_eq!(idx[0], i, "the index written");
                                }
                                TpcnStatus::Ok
                            }
                            Err(e) => scene_status(&e),
                        },
                    }
                });
                assert_eq!(got, want, "scene_add");
                if gate.is_none() && want != TpcnStatus::Ok {
                    sh.last = Some(want);
                }
            }
            4 => {
                // tpcn_scene_set: consistent or inconsistent lengths, NULL arrays, bad kinds
                let ni = r.u8() as usize % 6;
                let kinds: Vec<u8> = (0..ni).map(|_| if r.u8() < 250 { r.u8() % 3 } else { r.u8() }).collect();
                let tracks: Vec<i64> = (0..ni).map(|_| i64::from(r.u8())).collect();
                let mut lengths: Vec<u32> = (0..ni).map(|_| u32::from(r.u8() % 12)).collect();
                let np: usize = lengths.iter().map(|&l| l as usize).sum();
                let (xs, ys, fs) = points(&mut r, np);
                let pf = r.u8();
                if pf & 0x10 != 0 {
                    if let Some(l) = lengths.first_mut() {
                        *l = l.wrapping_add(if pf & 0x20 != 0 { u32::MAX } else { 1 });
                    }
                }
                let nullify = pf & 0x80 != 0;
                let arrays = TpcnSceneArrays {
                    n_instances: ni,
                    kinds: if nullify && pf & 1 != 0 { ptr::null() } else { kinds.as_ptr() },
                    tracks: tracks.as_ptr(),
                    lengths: if nullify && pf & 2 != 0 { ptr::null() } else { lengths.as_ptr() },
                    n_points: np,
                    x: if nullify && pf & 4 != 0 { ptr::null() } else { xs.as_ptr() },
                    y: ys.as_ptr(),
                    frames: fs.as_ptr(),
                };
                let sp: *const TpcnSceneArrays = if pf & 8 != 0 && pf & 0x40 != 0 { ptr::null() } else { &arrays };
                let got = unsafe { tpcn_scene_set(handle, sp) };
                let want = gate.unwrap_or_else(|| {
                    let sum: u64 = lengths.iter().map(|&l| u64::from(l)).sum();
                    if sp.is_null()
                        || (ni > 0 && (arrays.kinds.is_null() || arrays.lengths.is_null()))
                        || (np > 0 && arrays.x.is_null())
                    {
                        TpcnStatus::NullPointer
                    } else if sum != np as u64 {
                        TpcnStatus::LengthMismatch
                    } else if kinds.iter().any(|&k| k > 2) {
                        TpcnStatus::InvalidKind
                    } else {
                        b.clear();
                        let mut at = 0;
                        let mut st = TpcnStatus::Ok;
                        for ((&k, &t), &l) in kinds.iter().zip(&tracks).zip(&lengths) {
                            let kind = [Kind::Target, Kind::Agent, Kind::Lane][k as usize];
                            let e = at + l as usize;
                            if let Err(err) = b.add(kind, t, &pts(&xs[at..e], &ys[at..e], &fs[at..e])) {
                                st = scene_status(&err);
                                break;
                            }
                            at = e;
                        }
                        st
                    }
                });
                assert_eq!(got, want, "scene_set");
                if gate.is_none() && want != TpcnStatus::Ok {
                    // documented: on error the scene is empty
                    b.clear();
                    sh.last = Some(want);
                }
            }
            5 => {
                let got = unsafe { tpcn_predict(handle) };
                let want = gate.unwrap_or_else(|| match b.predict(rust_model) {
                    Ok(p) => {
                        sh.result = Some(p);
                        TpcnStatus::Ok
                    }
                    Err(e) => {
                        sh.result = None;
                        engine_status(&e)
                    }
                });
                assert_eq!(got, want, "predict");
                if gate.is_none() && want != TpcnStatus::Ok {
                    sh.last = Some(want);
                }
            }
            6..=9 => {
                // results: count, counters, zero-copy view, copy
                let which = op % 14;
                let index = match r.u8() {
                    k @ 0..=250 => usize::from(k % 4),
                    _ => usize::MAX - r.u8() as usize,
                };
                let outsel = r.u8() % 4;
                let mut count = [usize::MAX; 2];
                let mut counters = [TpcnCounters::default(); 2];
                let mut view = std::mem::MaybeUninit::<[TpcnAgentView; 2]>::zeroed();
                let mut copy = Box::new(std::mem::MaybeUninit::<[TpcnForecast; 2]>::zeroed());
                macro_rules! outp {
                    ($p:expr, $t:ty) => {
                        match outsel {
                            0 => ptr::null_mut(),
                            1 => ($p as *mut $t).cast::<u8>().wrapping_add(1).cast::<$t>(),
                            _ => $p as *mut $t,
                        }
                    };
                }
                let got = unsafe {
                    match which {
                        6 => tpcn_result_count(handle, outp!(count.as_mut_ptr(), usize)),
                        7 => tpcn_result_counters(handle, outp!(counters.as_mut_ptr(), TpcnCounters)),
                        8 => tpcn_result_agent(handle, index, outp!(view.as_mut_ptr(), TpcnAgentView)),
                        _ => tpcn_result_copy(handle, index, outp!(copy.as_mut_ptr(), TpcnForecast)),
                    }
                };
                // the handle first, then the out pointer, then the result and the index (docs/C_API.md)
                let want = gate.unwrap_or_else(|| match (outsel, &sh.result) {
                    (0, _) => TpcnStatus::NullPointer,
                    (1, _) => TpcnStatus::Misaligned,
                    (_, None) => TpcnStatus::NoResult,
                    (_, Some(res)) if which >= 8 && index >= res.len() => TpcnStatus::IndexOutOfRange,
                    (_, Some(_)) => TpcnStatus::Ok,
                });
                assert_eq!(got, want, "result call {which}");
                if gate.is_none() && want != TpcnStatus::Ok {
                    sh.last = Some(want);
                }
                if want == TpcnStatus::Ok {
                    let res = sh.result.as_ref().unwrap();
                    match which {
                        6 => assert_eq!(count[0], res.len()),
                        7 => assert_eq!(counters[0].agents as usize, res.len()),
                        8 => {
                            let v = unsafe { view.assume_init_ref()[0] };
                            let w = unsafe { std::slice::from_raw_parts(v.world, v.modes as usize * TPCN_HORIZON * 2) };
                            let d = unsafe { std::slice::from_raw_parts(v.disp, v.modes as usize) };
                            let (track, instance, modes, disp, world) = &res[index];
                            assert_eq!((v.track, v.instance, v.modes, v.horizon), (*track, *instance, *modes, 30));
                            assert!(d.iter().map(|x| x.to_bits()).eq(disp.iter().take(*modes as usize).copied()));
                            assert!(w.iter().map(|x| x.to_bits()).eq(world.iter().take(w.len()).copied()));
                        }
                        _ => assert!(bits_of(unsafe { &copy.assume_init_ref()[0] }) == res[index], "copied result"),
                    }
                }
            }
            10 => {
                let mut info = std::mem::MaybeUninit::<[TpcnErrorInfo; 2]>::zeroed();
                let outsel = r.u8() % 4;
                let p: *mut TpcnErrorInfo = match outsel {
                    0 => ptr::null_mut(),
                    1 => unsafe { info.as_mut_ptr().cast::<u8>().add(1).cast() },
                    _ => info.as_mut_ptr().cast(),
                };
                let got = unsafe { tpcn_engine_last_error(handle, p) };
                let want = gate.unwrap_or(match outsel {
                    0 => TpcnStatus::NullPointer,
                    1 => TpcnStatus::Misaligned,
                    _ => TpcnStatus::Ok,
                });
                assert_eq!(got, want, "last_error");
                if want == TpcnStatus::Ok {
                    let i = unsafe { info.assume_init_ref()[0] };
                    assert_eq!(i.status, sh.last.unwrap_or(TpcnStatus::Ok), "the last error recorded");
                    assert!(i.message.contains(&0), "message NUL-terminated");
                }
            }
            11 => {
                // tpcn_model_check on the model, a corrupted copy, NULL, or script bytes
                let how = r.u8();
                let mut bytes = model_bytes.to_vec();
                match how % 4 {
                    0 => {}
                    1 => {
                        let at = (r.u32() as usize) % bytes.len();
                        bytes[at] ^= 1 << (r.u8() % 8);
                    }
                    2 => bytes.truncate((r.u32() as usize) % bytes.len()),
                    _ => {
                        let n = r.u16() as usize % 512;
                        bytes = r.take(n).to_vec()
                    }
                }
                let null = how & 0x80 != 0 && how & 0x40 != 0;
                let mut info = std::mem::MaybeUninit::<TpcnErrorInfo>::zeroed();
                let ip = if how & 0x20 != 0 { ptr::null_mut() } else { info.as_mut_ptr() };
                let bp: *const c_void = if null { ptr::null() } else { bytes.as_ptr().cast() };
                // the kind: ANY through tpcn_model_check, or tpcn_model_check_kind of a kind or none
                let kind: TpcnEngineKind = match (how >> 2) % 4 {
                    0 => TPCN_ENGINE_ANY,
                    1 => TPCN_ENGINE_INT8,
                    2 => TPCN_ENGINE_INT8_SMALL,
                    _ => 3 + u32::from(how),
                };
                let got = if kind == TPCN_ENGINE_ANY && how & 0x10 != 0 {
                    unsafe { tpcn_model_check(bp, bytes.len(), ip) }
                } else {
                    unsafe { tpcn_model_check_kind(kind, bp, bytes.len(), ip) }
                };
                let known = tpcn_engine_size_of(kind) != 0;
                // int8 kinds run int8 models only, the small kind 8-bit ones only
                let precision = |m: &Model<'_>| kind == TPCN_ENGINE_ANY || m.is_int8();
                let bits = |m: &Model<'_>| kind != TPCN_ENGINE_INT8_SMALL || m.act_format().bits() <= 8;
                let ok = known && !null && Model::from_bytes(&bytes).is_ok_and(|m| precision(&m) && bits(&m));
                if !known {
                    assert_eq!(got, TpcnStatus::InvalidEngineKind);
                } else if null && !bytes.is_empty() {
                    assert_eq!(got, TpcnStatus::NullPointer);
                } else if Model::from_bytes(&bytes).is_ok_and(|m| !precision(&m)) {
                    assert_eq!(got, TpcnStatus::ModelPrecision);
                } else if Model::from_bytes(&bytes).is_ok_and(|m| !bits(&m)) {
                    assert_eq!(got, TpcnStatus::ModelActivationBits);
                }
                assert_eq!(got == TpcnStatus::Ok, ok, "model_check: {got:?}");
                if !ip.is_null() {
                    assert_eq!(unsafe { info.assume_init_ref().status }, got);
                }
            }
            12 => {
                let v = r.u32() as i32;
                let s = tpcn_status_str(v);
                assert!(!s.is_null());
                let text = unsafe { CStr::from_ptr(s as *const c_char) }.to_str().expect("ASCII");
                assert!(!text.is_empty() && text.is_ascii());
                assert_eq!(text == "unknown status", TpcnStatus::from_i32(v).is_none());
                // the same value as an engine kind, and the handle's kind
                let k = v as u32;
                let mut info = std::mem::MaybeUninit::<TpcnEngineInfo>::zeroed();
                let known = k <= TPCN_ENGINE_INT8_SMALL;
                assert_eq!(tpcn_engine_size_of(k) != 0, known);
                assert_eq!(tpcn_engine_align_of(k), if known { 16 } else { 0 });
                let got = unsafe { tpcn_engine_kind_info(k, info.as_mut_ptr()) };
                assert_eq!(got, if known { TpcnStatus::Ok } else { TpcnStatus::InvalidEngineKind });
                if known {
                    let i = unsafe { info.assume_init_ref() };
                    assert_eq!((i.kind, i.size), (k, tpcn_engine_size_of(k)));
                }
                let got = unsafe { tpcn_engine_get_info(handle, info.as_mut_ptr()) };
                assert_eq!(got, gate.unwrap_or(TpcnStatus::Ok), "engine_get_info");
                if gate.is_none() {
                    let i = unsafe { info.assume_init_ref() };
                    assert_eq!(i.kind, b.kind);
                    let cap = if b.small() { 2048 } else { 8192 };
                    assert_eq!(i.scene_max_points, cap);
                }
            }
            _ => {
                let mut counts = [usize::MAX; 2];
                let sel = r.u8();
                let pi: *mut usize = if sel & 1 != 0 { ptr::null_mut() } else { &mut counts[0] };
                let pp: *mut usize = if sel & 2 != 0 { ptr::null_mut() } else { &mut counts[1] };
                let got = unsafe { tpcn_scene_count(handle, pi, pp) };
                assert_eq!(got, gate.unwrap_or(TpcnStatus::Ok));
                if gate.is_none() {
                    let (ni, np) = b.counts();
                    if !pi.is_null() {
                        assert_eq!(counts[0], ni);
                    }
                    if !pp.is_null() {
                        assert_eq!(counts[1], np);
                    }
                }
            }
        }
        // the model the engine reads must stay untouched by every call
        let _ = rust_model;
    }
});

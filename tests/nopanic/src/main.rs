//! Calls every entry point of the core's forecast path on inputs the optimiser cannot see (`black_box`): the
//! Rust API (`Model::from_bytes`, `Scene::add`, `Scene::validate`, `Engine::check`, `Engine::predict`) and the C
//! ABI (`tpcn_model_check`, `_check_kind`, `tpcn_engine_init`, `_init_kind` with a kind it cannot see, so every
//! kind's calls, `tpcn_scene_add`, `tpcn_scene_set`, `tpcn_predict`, the result calls). The core's panic handler (feature `panic-link-check`) calls an undefined symbol, so the binary links only
//! if no panic path survives.
#![no_std]
#![no_main]

use core::hint::black_box;
use core::mem::MaybeUninit;
use core::ptr;

use tpcn::ffi::*;
use tpcn::{Engine, Kind, Model, Point, Scene};

const BLOB_LEN: usize = 1 << 21;
static BLOB: [u8; BLOB_LEN] = [0; BLOB_LEN];

#[repr(C, align(16))]
struct EngineMem([u8; TPCN_ENGINE_SIZE]);
static mut FFI_MEM: EngineMem = EngineMem([0; TPCN_ENGINE_SIZE]);
static mut ENGINE: Engine = Engine::new();
static mut SCENE: Scene = Scene::new();
static mut POINTS: [Point; 64] = [Point::new(0.0, 0.0, 0); 64];

fn rust_api() -> usize {
    let len = black_box(BLOB_LEN);
    let bytes = black_box(&BLOB[..len.min(BLOB_LEN)]);
    let Ok(model) = Model::from_bytes(bytes) else { return 1 };
    // SAFETY: single-threaded, these statics are only used here.
    let (engine, scene, pts) =
        unsafe { (&mut *ptr::addr_of_mut!(ENGINE), &mut *ptr::addr_of_mut!(SCENE), &mut *ptr::addr_of_mut!(POINTS)) };
    if engine.check(&model).is_err() {
        return 2;
    }
    scene.clear();
    for k in 0..black_box(8usize) {
        let kind = [Kind::Target, Kind::Agent, Kind::Lane][black_box(k) % 3];
        let n = black_box(k * 7) % 65;
        let _ = scene.add(kind, black_box(k as i64), black_box(&pts[..n.min(64)]));
    }
    if scene.validate().is_err() {
        return 3;
    }
    match engine.predict(&model, scene) {
        Ok(p) => p.agents.iter().map(|a| a.world().len() + a.disp().len()).sum::<usize>() + p.counters.points_used,
        Err(_) => 4,
    }
}

fn c_api() -> i32 {
    let len = black_box(BLOB_LEN);
    let blob = black_box(BLOB.as_ptr()).cast();
    let mut info = MaybeUninit::<TpcnErrorInfo>::uninit();
    let mut handle: *mut TpcnEngine = ptr::null_mut();
    let mem = black_box(ptr::addr_of_mut!(FFI_MEM)).cast();
    // SAFETY: the C contract: the pointers are valid for the lengths given, the memory is used for nothing else.
    unsafe {
        let mut st = tpcn_model_check(blob, len, info.as_mut_ptr()) as i32;
        // an engine kind the optimiser cannot see: every kind's init (and, through the handle, every kind's calls)
        let kind = black_box(TPCN_ENGINE_INT8_SMALL);
        st += tpcn_model_check_kind(kind, blob, len, info.as_mut_ptr()) as i32;
        st += tpcn_engine_init_kind(kind, mem, black_box(TPCN_ENGINE_SIZE), blob, len, &mut handle) as i32;
        st += tpcn_engine_init(mem, black_box(TPCN_ENGINE_SIZE), blob, len, &mut handle) as i32;
        let mut ki = MaybeUninit::<TpcnEngineInfo>::uninit();
        st += tpcn_engine_kind_info(kind, ki.as_mut_ptr()) as i32;
        st += tpcn_engine_get_info(handle, ki.as_mut_ptr()) as i32;
        st += (tpcn_engine_size_of(kind) + tpcn_engine_align_of(kind)) as i32;
        let xs = black_box([0.0f64; 32]);
        let ys = black_box([0.0f64; 32]);
        let fs = black_box([19i32; 32]);
        let mut index = 0usize;
        st += tpcn_scene_add(handle, black_box(0), 1, xs.as_ptr(), ys.as_ptr(), fs.as_ptr(), black_box(32), &mut index)
            as i32;
        let kinds = black_box([0u8, 1, 2]);
        let tracks = black_box([1i64, 2, 3]);
        let lengths = black_box([10u32, 10, 12]);
        let arrays = TpcnSceneArrays {
            n_instances: black_box(3),
            kinds: kinds.as_ptr(),
            tracks: tracks.as_ptr(),
            lengths: lengths.as_ptr(),
            n_points: black_box(32),
            x: xs.as_ptr(),
            y: ys.as_ptr(),
            frames: fs.as_ptr(),
        };
        st += tpcn_scene_set(handle, &arrays) as i32;
        st += tpcn_predict(handle) as i32;
        let mut n = 0usize;
        st += tpcn_result_count(handle, &mut n) as i32;
        let mut counters = MaybeUninit::<TpcnCounters>::uninit();
        st += tpcn_result_counters(handle, counters.as_mut_ptr()) as i32;
        let mut view = MaybeUninit::<TpcnAgentView>::uninit();
        st += tpcn_result_agent(handle, black_box(0), view.as_mut_ptr()) as i32;
        let mut copy = MaybeUninit::<TpcnForecast>::uninit();
        st += tpcn_result_copy(handle, black_box(n), copy.as_mut_ptr()) as i32;
        st += tpcn_engine_last_error(handle, info.as_mut_ptr()) as i32;
        st += tpcn_scene_clear(handle) as i32;
        st += tpcn_engine_deinit(handle) as i32;
        st += *tpcn_status_str(black_box(77)) as i32;
        st
    }
}

#[cfg(feature = "canary")]
fn canary() -> usize {
    // a bounds-checked index the optimiser cannot prove in range: keeps a panic path
    let a = black_box([1usize, 2, 3]);
    a[black_box(7)]
}
#[cfg(not(feature = "canary"))]
fn canary() -> usize {
    0
}

/// The entry point (never run: the binary exists to be linked).
#[no_mangle]
pub extern "C" fn _start() -> ! {
    loop {
        black_box(rust_api() + canary());
        black_box(c_api());
    }
}

//! The C ABI (`include/tpcn.h`, generated from this module by cbindgen; reference in `docs/C_API.md`): the
//! constants and the `extern "C"` functions here; `status` the statuses, declared once; `types` the structs
//! of the header; `state` the engine state in the caller's memory and the checks of every pointer from C; `fault`
//! every Rust error mapped to its status and details.
//!
//! An engine lives in memory the caller provides (`tpcn_engine_size_of(kind)` bytes aligned to
//! `tpcn_engine_align_of(kind)`): `tpcn_engine_init_kind` validates the model blob, zeroes that memory and places
//! the state of that kind in it (`state::State`: a common part, which starts with the magic word and the kind, then
//! the kind's `Scene` and engine: `Engine`, `Int8Engine` or the small `Int8Engine`). Every other function takes the
//! same handle whatever its kind and dispatches on the kind (`state::state`). The blob stays where it is (zero copy, e.g. in flash) and
//! must outlive the engine. Nothing is allocated, there is no global mutable state, and no function panics or
//! unwinds: every fault of the arguments (null, misaligned, too small, unknown values, an engine that was never
//! initialised) is a `TpcnStatus`, and so is every error of the Rust API, one status per error.
//!
//! Soundness rests on three facts checked here: the all-zero bit pattern is a valid state of every kind (proven at compile time
//! by `ZERO_STATE_IS_VALID`: const evaluation rejects an invalid value), a handle is dereferenced only after its
//! alignment, its magic word (written last by init) and its kind are checked, and every slice built from C pointers is first
//! checked for null, alignment and a length whose byte size fits `isize`. What cannot be checked is documented as
//! the caller's contract in `docs/C_API.md`: a handle points to `tpcn_engine_size_of(kind)` bytes, arrays have the length
//! passed, the blob is not modified or freed while an engine uses it, one thread uses an engine at a time.
#![deny(clippy::unwrap_used, clippy::expect_used, clippy::panic, clippy::indexing_slicing)]
#![deny(unsafe_op_in_unsafe_fn, clippy::undocumented_unsafe_blocks)]
// The C names (`tpcn_*`) are the ABI.
#![allow(non_camel_case_types)]

mod fault;
mod state;
mod status;
#[cfg(test)]
mod tests;
mod types;

pub use status::TpcnStatus;
pub use types::{
    TpcnAgentView, TpcnCounters, TpcnEngine, TpcnEngineInfo, TpcnErrorInfo, TpcnForecast, TpcnKind, TpcnSceneArrays,
};

use core::ffi::{c_char, c_void};
use core::mem::{align_of, size_of};
use core::ptr;

use crate::blob;
use crate::config::{HISTORY, HORIZON, MAX_MODES};
use crate::engine::{DEFAULT_AGENTS, INT8_DEFAULT_AGENTS};
use crate::output::AgentForecast;
use crate::{Kind, Model};
use fault::{plain, Fault};
use state::{
    arg_out, arg_slice, kind_info, put, slice, state, with_state, AnyState, Body, CheckEngine, Int8SmallState,
    Int8State, KindState, MAGIC, SMALL_AGENTS,
};
use types::kind_of;

// ---------------------------------------------------------------------------------------------------------------
// Constants of the header
// ---------------------------------------------------------------------------------------------------------------

/// Version of this C ABI; changes whenever a signature, a struct layout, a status value or the engine's memory
/// layout changes incompatibly. Compare with `tpcn_abi_version` to detect a header/library mismatch.
pub const TPCN_ABI_VERSION: u32 = 5;
/// The model blob format version this library reads (`docs/FORMAT.md`); also `tpcn_blob_format_version`.
pub const TPCN_BLOB_FORMAT_VERSION: u32 = 4;
/// The most modes (K) a forecast has.
pub const TPCN_MAX_MODES: usize = 6;
/// Future points per trajectory (T, 10 Hz, 3 s).
pub const TPCN_HORIZON: usize = 30;
/// Observed frames: agent points have frames `0..=19`, frame 19 is "now".
pub const TPCN_HISTORY: usize = 20;

/// An engine kind (`tpcn_engine_init_kind`): one of `TPCN_ENGINE_*`, chosen at run time; every other value is
/// rejected (`TPCN_STATUS_INVALID_ENGINE_KIND`). docs/C_API.md, "Which engine".
pub type TpcnEngineKind = u32;
/// The all-precision engine (`tpcn_engine_init`): f32, f16 and int8 models, the Argoverse capacities;
/// `TPCN_ENGINE_SIZE` bytes.
pub const TPCN_ENGINE_ANY: TpcnEngineKind = 0;
/// The int8 engine: int8 models only (bit-identical results to `TPCN_ENGINE_ANY` on them), the Argoverse
/// capacities with fewer agents (`TPCN_INT8_MAX_AGENTS`); `TPCN_INT8_ENGINE_SIZE` bytes.
pub const TPCN_ENGINE_INT8: TpcnEngineKind = 1;
/// The small int8 engine for microcontrollers: int8 models only, small capacities (`TPCN_INT8_SMALL_*`; the
/// firmware's int8-small configuration, docs/EMBEDDED.md); `TPCN_INT8_SMALL_ENGINE_SIZE` bytes.
pub const TPCN_ENGINE_INT8_SMALL: TpcnEngineKind = 2;

/// The most points a scene may hold (all instances together), `TPCN_ENGINE_ANY`.
pub const TPCN_SCENE_MAX_POINTS: usize = 8192;
/// The most instances a scene may hold, `TPCN_ENGINE_ANY`.
pub const TPCN_SCENE_MAX_INSTANCES: usize = 1024;
/// The largest accepted `|x|` and `|y|` of a scene point, metres (`TPCN_STATUS_SCENE_COORDINATE_OUT_OF_RANGE`).
pub const TPCN_MAX_COORDINATE: f64 = 1e7;
/// The largest accepted distance between consecutive points of one agent, metres per frame of gap
/// (`TPCN_STATUS_SCENE_TOO_FAST`).
pub const TPCN_MAX_STEP: f64 = 100.0;
// the header's limits are the core's
const _: () = assert!(TPCN_MAX_COORDINATE == crate::scene::MAX_COORDINATE && TPCN_MAX_STEP == crate::scene::MAX_STEP);
/// The most forecast agents (target included) of one prediction, `TPCN_ENGINE_ANY`.
pub const TPCN_MAX_AGENTS: usize = 256;
/// Alignment of the engine memory, bytes, `TPCN_ENGINE_ANY` (also `tpcn_engine_align`).
pub const TPCN_ENGINE_ALIGN: usize = 16;
/// Bytes of engine memory of `TPCN_ENGINE_ANY` on targets with 64-bit pointers (also `tpcn_engine_size`).
#[cfg(target_pointer_width = "64")]
pub const TPCN_ENGINE_SIZE: usize = 17_655_872;
/// Bytes of engine memory of `TPCN_ENGINE_ANY` on targets with 32-bit pointers (also `tpcn_engine_size`).
#[cfg(target_pointer_width = "32")]
pub const TPCN_ENGINE_SIZE: usize = 17_652_416;

/// The most points a scene may hold, `TPCN_ENGINE_INT8`.
pub const TPCN_INT8_SCENE_MAX_POINTS: usize = 8192;
/// The most instances a scene may hold, `TPCN_ENGINE_INT8`.
pub const TPCN_INT8_SCENE_MAX_INSTANCES: usize = 1024;
/// The most forecast agents of one prediction, `TPCN_ENGINE_INT8`.
pub const TPCN_INT8_MAX_AGENTS: usize = 55;
/// Alignment of the engine memory of `TPCN_ENGINE_INT8`, bytes.
pub const TPCN_INT8_ENGINE_ALIGN: usize = 16;
/// Bytes of engine memory of `TPCN_ENGINE_INT8` on targets with 64-bit pointers.
#[cfg(target_pointer_width = "64")]
pub const TPCN_INT8_ENGINE_SIZE: usize = 3_575_616;
/// Bytes of engine memory of `TPCN_ENGINE_INT8` on targets with 32-bit pointers.
#[cfg(target_pointer_width = "32")]
pub const TPCN_INT8_ENGINE_SIZE: usize = 3_572_160;

/// The most points a scene may hold, `TPCN_ENGINE_INT8_SMALL`.
pub const TPCN_INT8_SMALL_SCENE_MAX_POINTS: usize = 2048;
/// The most instances a scene may hold, `TPCN_ENGINE_INT8_SMALL`.
pub const TPCN_INT8_SMALL_SCENE_MAX_INSTANCES: usize = 128;
/// The most forecast agents of one prediction, `TPCN_ENGINE_INT8_SMALL`.
pub const TPCN_INT8_SMALL_MAX_AGENTS: usize = 16;
/// Alignment of the engine memory of `TPCN_ENGINE_INT8_SMALL`, bytes.
pub const TPCN_INT8_SMALL_ENGINE_ALIGN: usize = 16;
/// Bytes of engine memory of `TPCN_ENGINE_INT8_SMALL` on targets with 64-bit pointers.
#[cfg(target_pointer_width = "64")]
pub const TPCN_INT8_SMALL_ENGINE_SIZE: usize = 390_080;
/// Bytes of engine memory of `TPCN_ENGINE_INT8_SMALL` on targets with 32-bit pointers.
#[cfg(target_pointer_width = "32")]
pub const TPCN_INT8_SMALL_ENGINE_SIZE: usize = 386_624;

const _: () = {
    assert!(TPCN_BLOB_FORMAT_VERSION == blob::FORMAT_VERSION);
    assert!(TPCN_MAX_MODES == MAX_MODES);
    assert!(TPCN_HORIZON == HORIZON);
    assert!(TPCN_HISTORY == HISTORY);
    assert!(TPCN_MAX_AGENTS == DEFAULT_AGENTS);
    assert!(TPCN_ENGINE_ALIGN == align_of::<AnyState>());
    assert!(TPCN_INT8_ENGINE_ALIGN == align_of::<Int8State>());
    assert!(TPCN_INT8_SMALL_ENGINE_ALIGN == align_of::<Int8SmallState>());
    assert!(TPCN_INT8_MAX_AGENTS == INT8_DEFAULT_AGENTS);
    assert!(TPCN_INT8_SMALL_MAX_AGENTS == SMALL_AGENTS);
    assert!(AnyState::INFO.max_agents == TPCN_MAX_AGENTS && AnyState::INFO.scene_max_points == TPCN_SCENE_MAX_POINTS);
    assert!(Int8State::INFO.max_agents == TPCN_INT8_MAX_AGENTS);
    assert!(Int8State::INFO.scene_max_points == TPCN_INT8_SCENE_MAX_POINTS);
    assert!(Int8State::INFO.scene_max_instances == TPCN_INT8_SCENE_MAX_INSTANCES);
    assert!(Int8SmallState::INFO.max_agents == TPCN_INT8_SMALL_MAX_AGENTS);
    assert!(Int8SmallState::INFO.scene_max_points == TPCN_INT8_SMALL_SCENE_MAX_POINTS);
    assert!(Int8SmallState::INFO.scene_max_instances == TPCN_INT8_SMALL_SCENE_MAX_INSTANCES);
    // the small kind is the firmware's int8-small configuration (docs/EMBEDDED.md): under 400 KB
    assert!(TPCN_INT8_SMALL_ENGINE_SIZE < 400_000);
};

// The sizes are exact. If an engine's memory changes, its line fails to compile with "expected an array with a size
// of <the constant>, found one with a size of <the new size>": set the constant above for this pointer width to the
// new size (64-bit: this host; 32-bit: `cargo build -p tpcn --target thumbv7em-none-eabihf`), bump
// TPCN_ABI_VERSION and regenerate include/tpcn.h (`TPCN_BLESS=1 cargo test -p tpcn-ffi-tests --test header`).
const _: [(); TPCN_ENGINE_SIZE] = [(); size_of::<AnyState>()];
const _: [(); TPCN_INT8_ENGINE_SIZE] = [(); size_of::<Int8State>()];
const _: [(); TPCN_INT8_SMALL_ENGINE_SIZE] = [(); size_of::<Int8SmallState>()];

// ---------------------------------------------------------------------------------------------------------------
// Versions and memory
// ---------------------------------------------------------------------------------------------------------------

/// The library version ("0.1.0"), a static NUL-terminated string.
#[no_mangle]
pub extern "C" fn tpcn_version() -> *const c_char {
    concat!(env!("CARGO_PKG_VERSION"), "\0").as_ptr().cast()
}

/// The C ABI version of the library; equals `TPCN_ABI_VERSION` of the header it was built with.
#[no_mangle]
pub extern "C" fn tpcn_abi_version() -> u32 {
    TPCN_ABI_VERSION
}

/// The model blob format version this library reads.
#[no_mangle]
pub extern "C" fn tpcn_blob_format_version() -> u32 {
    blob::FORMAT_VERSION
}

/// Bytes of memory an all-precision engine (`TPCN_ENGINE_ANY`) needs (exact; `TPCN_ENGINE_SIZE`).
#[no_mangle]
pub extern "C" fn tpcn_engine_size() -> usize {
    size_of::<AnyState>()
}

/// Alignment the memory of an all-precision engine needs, bytes (`TPCN_ENGINE_ALIGN`).
#[no_mangle]
pub extern "C" fn tpcn_engine_align() -> usize {
    align_of::<AnyState>()
}

/// Bytes of memory an engine of kind `kind` needs (exact: `TPCN_ENGINE_SIZE`, `TPCN_INT8_ENGINE_SIZE`,
/// `TPCN_INT8_SMALL_ENGINE_SIZE`); 0 for a value that is no `TPCN_ENGINE_*`.
#[no_mangle]
pub extern "C" fn tpcn_engine_size_of(kind: TpcnEngineKind) -> usize {
    kind_info(kind).map_or(0, |i| i.size)
}

/// Alignment the memory of an engine of kind `kind` needs, bytes (`TPCN_ENGINE_ALIGN`, `TPCN_INT8_ENGINE_ALIGN`,
/// `TPCN_INT8_SMALL_ENGINE_ALIGN`); 0 for a value that is no `TPCN_ENGINE_*`.
#[no_mangle]
pub extern "C" fn tpcn_engine_align_of(kind: TpcnEngineKind) -> usize {
    kind_info(kind).map_or(0, |i| i.align)
}

/// The description of engine kind `kind` (models it runs, memory, capacities) into `info`, without an engine.
///
/// # Safety
/// `info` must be NULL or writable.
#[no_mangle]
pub unsafe extern "C" fn tpcn_engine_kind_info(kind: TpcnEngineKind, info: *mut TpcnEngineInfo) -> TpcnStatus {
    let Some(v) = kind_info(kind) else { return TpcnStatus::InvalidEngineKind };
    // SAFETY: the caller's contract for `info`; `put` checks null and alignment.
    match unsafe { put(info, v) } {
        Ok(()) => TpcnStatus::Ok,
        Err(s) => s,
    }
}

/// The kind and capacities of an initialised engine into `info` (as `tpcn_engine_kind_info` of its kind).
///
/// # Safety
/// `engine`: see `tpcn_engine_init_kind`; `info` writable.
#[no_mangle]
pub unsafe extern "C" fn tpcn_engine_get_info(engine: *mut TpcnEngine, info: *mut TpcnEngineInfo) -> TpcnStatus {
    let f = |s: &mut dyn Body| {
        arg_out("info", info)?;
        // SAFETY: writable (caller's contract).
        unsafe { put(info, s.info()) }.map_err(plain)
    };
    // SAFETY: forwarded contract.
    unsafe { with_state(engine, f) }
}

/// The C ABI's engine kinds as Rust sees them (for tools that report them; C uses `tpcn_engine_kind_info`): the
/// description of `kind`, if it is one of `TPCN_ENGINE_*`.
pub fn engine_kind_info(kind: TpcnEngineKind) -> Option<TpcnEngineInfo> {
    kind_info(kind)
}

/// The C name of engine kind `kind` (`"TPCN_ENGINE_INT8"`), if it is one.
pub fn engine_kind_name(kind: TpcnEngineKind) -> Option<&'static str> {
    kind_info(kind).map(|_| fault::kind_name(kind))
}

/// `tpcn_model_check_kind` for Rust callers (tools): the details it gives for the blob `bytes` and an engine of
/// kind `kind` (status `TpcnStatus::Ok` if that engine runs it).
pub fn model_check_kind(kind: TpcnEngineKind, bytes: &[u8]) -> TpcnErrorInfo {
    let result = match kind_info(kind) {
        None => Err(Fault::EngineKind { kind }),
        Some(_) => check_model(kind, bytes).map(|_| ()),
    };
    match result {
        Ok(()) => TpcnErrorInfo::new(TpcnStatus::Ok),
        Err(f) => f.info(),
    }
}

/// The static message of a status ("unknown status" for a value that is none), NUL-terminated; never NULL.
#[no_mangle]
pub extern "C" fn tpcn_status_str(status: i32) -> *const c_char {
    TpcnStatus::from_i32(status).map_or("unknown status\0", TpcnStatus::message).as_ptr().cast()
}

/// Validates a model blob as `tpcn_engine_init` does (format, checksum, every tensor, and that the model fits the
/// engine's capacities) without an engine. `info` may be NULL; otherwise it receives the details (also on success,
/// with status OK).
///
/// # Safety
/// `model` must point to `model_len` readable bytes; `info`, if not NULL, to a writable `tpcn_error_info`.
#[no_mangle]
pub unsafe extern "C" fn tpcn_model_check(
    model: *const c_void,
    model_len: usize,
    info: *mut TpcnErrorInfo,
) -> TpcnStatus {
    // SAFETY: forwarded contract.
    unsafe { tpcn_model_check_kind(TPCN_ENGINE_ANY, model, model_len, info) }
}

/// `tpcn_model_check` for an engine of kind `kind`: also that the kind runs the model's precision (the int8 kinds:
/// `TPCN_STATUS_MODEL_PRECISION` for a float model). An unknown kind is `TPCN_STATUS_INVALID_ENGINE_KIND`.
///
/// # Safety
/// As `tpcn_model_check`.
#[no_mangle]
pub unsafe extern "C" fn tpcn_model_check_kind(
    kind: TpcnEngineKind,
    model: *const c_void,
    model_len: usize,
    info: *mut TpcnErrorInfo,
) -> TpcnStatus {
    let model = model.cast::<u8>();
    let result = if kind_info(kind).is_none() {
        Err(Fault::EngineKind { kind })
    } else {
        // SAFETY: the caller's contract for `model`.
        match unsafe { slice(model, model_len) } {
            Ok(_) if model.is_null() => Err(plain(TpcnStatus::NullPointer)),
            Ok(bytes) => check_model(kind, bytes).map(|_| ()),
            Err(s) => Err(plain(s)),
        }
    };
    let out = match result {
        Ok(()) => TpcnErrorInfo::new(TpcnStatus::Ok),
        Err(f) => f.info(),
    };
    if !info.is_null() {
        // SAFETY: the caller's contract for `info`.
        if let Err(s) = unsafe { put(info, out) } {
            return s;
        }
    }
    out.status
}

/// The model in `bytes`, validated, and checked against the capacities of engine kind `kind`.
fn check_model(kind: TpcnEngineKind, bytes: &[u8]) -> Result<Model<'_>, Fault> {
    let model = Model::from_bytes(bytes).map_err(Fault::Model)?;
    let fits = match kind {
        TPCN_ENGINE_INT8 => Int8State::fits(&model),
        TPCN_ENGINE_INT8_SMALL => Int8SmallState::fits(&model),
        TPCN_ENGINE_ANY => CheckEngine::fits(&model),
        _ => return Err(Fault::EngineKind { kind }),
    };
    match fits {
        Err(crate::Error::Capacity { resource: crate::Resource::Precision, .. }) => Err(Fault::Precision { kind }),
        other => other.map_err(Fault::Engine),
    }?;
    Ok(model)
}

/// Places an all-precision engine (`TPCN_ENGINE_ANY`) in `mem` (`mem_len >= tpcn_engine_size()` bytes aligned
/// to `tpcn_engine_align()`), for the model blob `model` (validated here; it is read in place from then on). On
/// success `*engine` is the handle (the address `mem`); on failure `*engine` is NULL, `mem` is untouched and
/// `tpcn_model_check` gives the details of a model error. Initialising memory that holds an engine replaces it.
/// Equals `tpcn_engine_init_kind(TPCN_ENGINE_ANY, ...)`.
///
/// # Safety
/// `mem` must be valid for `mem_len` bytes of reads and writes and used for nothing else while the engine lives;
/// `model` must point to `model_len` bytes that stay valid and unmodified until the engine is released or its
/// memory reused; `engine` must be writable.
#[no_mangle]
pub unsafe extern "C" fn tpcn_engine_init(
    mem: *mut c_void,
    mem_len: usize,
    model: *const c_void,
    model_len: usize,
    engine: *mut *mut TpcnEngine,
) -> TpcnStatus {
    // SAFETY: forwarded contract.
    unsafe { tpcn_engine_init_kind(TPCN_ENGINE_ANY, mem, mem_len, model, model_len, engine) }
}

/// Places an engine of kind `kind` (`TPCN_ENGINE_*`, docs/C_API.md "Which engine") in `mem` (`mem_len >=
/// tpcn_engine_size_of(kind)` bytes aligned to `tpcn_engine_align_of(kind)`), for the model blob `model`
/// (validated here, also that the kind runs its precision: `TPCN_STATUS_MODEL_PRECISION`; read in place from then
/// on). On success `*engine` is the handle (the address `mem`), which every other function takes whatever its kind;
/// on failure `*engine` is NULL, `mem` is untouched and `tpcn_model_check_kind` gives the details of a model
/// error. An unknown kind is `TPCN_STATUS_INVALID_ENGINE_KIND`. Initialising memory that holds an engine replaces
/// it.
///
/// # Safety
/// As `tpcn_engine_init`, with `tpcn_engine_size_of(kind)` bytes.
#[no_mangle]
pub unsafe extern "C" fn tpcn_engine_init_kind(
    kind: TpcnEngineKind,
    mem: *mut c_void,
    mem_len: usize,
    model: *const c_void,
    model_len: usize,
    engine: *mut *mut TpcnEngine,
) -> TpcnStatus {
    let (mem, model) = (mem.cast::<u8>(), model.cast::<u8>());
    if engine.is_null() {
        return TpcnStatus::NullPointer;
    }
    if !engine.is_aligned() {
        return TpcnStatus::Misaligned;
    }
    // SAFETY: non-null, aligned, writable by the contract.
    unsafe { engine.write(ptr::null_mut()) };
    let placed = match kind {
        // SAFETY: forwarded contract.
        TPCN_ENGINE_ANY => unsafe { init::<AnyState>(mem, mem_len, model, model_len) },
        // SAFETY: forwarded contract.
        TPCN_ENGINE_INT8 => unsafe { init::<Int8State>(mem, mem_len, model, model_len) },
        // SAFETY: forwarded contract.
        TPCN_ENGINE_INT8_SMALL => unsafe { init::<Int8SmallState>(mem, mem_len, model, model_len) },
        _ => Err(TpcnStatus::InvalidEngineKind),
    };
    match placed {
        Ok(handle) => {
            // SAFETY: as above.
            unsafe { engine.write(handle) };
            TpcnStatus::Ok
        }
        Err(status) => status,
    }
}

/// # Safety
/// As `tpcn_engine_init_kind`, with `size_of::<S>()` bytes.
unsafe fn init<S: KindState>(
    mem: *mut u8,
    mem_len: usize,
    model: *const u8,
    model_len: usize,
) -> Result<*mut TpcnEngine, TpcnStatus> {
    if mem.is_null() || model.is_null() {
        return Err(TpcnStatus::NullPointer);
    }
    let p = mem.cast::<S>();
    if !p.is_aligned() {
        return Err(TpcnStatus::Misaligned);
    }
    if mem_len < size_of::<S>() {
        return Err(TpcnStatus::MemoryTooSmall);
    }
    let (m0, m1) = (mem as usize, (mem as usize).saturating_add(size_of::<S>()));
    let (b0, b1) = (model as usize, (model as usize).saturating_add(model_len));
    if b0 < m1 && m0 < b1 {
        return Err(TpcnStatus::Overlap);
    }
    // SAFETY: non-null, byte pointer (always aligned), `model_len` bytes by the contract, which also keeps them
    // valid and unmodified for as long as the engine uses them: that is the `'static` the engine is given.
    let bytes: &'static [u8] = unsafe { slice(model, model_len) }?;
    let model = check_model(S::KIND, bytes).map_err(|f| f.info().status)?;
    // SAFETY: `p` is aligned and valid for `size_of::<S>()` bytes of writes (checked length, contract). After the
    // zeroing the memory holds a valid `S` (ZERO_STATE_IS_VALID), so the reference is to a valid value, and it is
    // the only one (contract: the memory is used for nothing else).
    let s = unsafe {
        ptr::write_bytes(p, 0, 1);
        &mut *p
    };
    let c = s.common();
    c.kind = S::KIND;
    c.model.write(model);
    c.last_error = TpcnErrorInfo::new(TpcnStatus::Ok);
    // the magic last: a handle is trusted only once everything else is in place
    c.magic = MAGIC;
    Ok(p.cast::<TpcnEngine>())
}

/// Releases an engine: afterwards the handle is rejected (`TPCN_STATUS_NOT_INITIALIZED`) and the memory (and the
/// blob) may be reused or freed by the caller. Nothing else is freed: the library never owned the memory. NULL is
/// a no-op that returns `TPCN_STATUS_OK` (as `free(NULL)`); a released or never initialised engine gives
/// `TPCN_STATUS_NOT_INITIALIZED`.
///
/// # Safety
/// `engine` must be NULL or point to engine memory (see `tpcn_engine_init`).
#[no_mangle]
pub unsafe extern "C" fn tpcn_engine_deinit(engine: *mut TpcnEngine) -> TpcnStatus {
    if engine.is_null() {
        return TpcnStatus::Ok;
    }
    // SAFETY: forwarded contract.
    match unsafe { state(engine) } {
        Ok(s) => {
            let c = s.common();
            c.magic = 0;
            c.has_result = false;
            TpcnStatus::Ok
        }
        Err(status) => status,
    }
}

/// Details of the last call on this engine that failed (errno-like: successful calls leave it; after init it
/// reports OK).
///
/// # Safety
/// `engine`: see `tpcn_engine_init`; `info` must be writable.
#[no_mangle]
pub unsafe extern "C" fn tpcn_engine_last_error(engine: *mut TpcnEngine, info: *mut TpcnErrorInfo) -> TpcnStatus {
    // SAFETY: forwarded contract.
    match unsafe { state(engine) } {
        // SAFETY: forwarded contract.
        Ok(s) => match unsafe { put(info, s.common_ref().last_error) } {
            Ok(()) => TpcnStatus::Ok,
            Err(st) => st,
        },
        Err(status) => status,
    }
}

/// Whether the engine's model gives mode probabilities: `*has` = 1 if it has mode scores (then each forecast's
/// `prob` holds the softmax of the score logits, summing to 1), 0 if not (then every `prob` is all 0). A property
/// of the model: known from `tpcn_engine_init` on, no prediction needed.
///
/// # Safety
/// `engine`: see `tpcn_engine_init`; `has` writable.
#[no_mangle]
pub unsafe extern "C" fn tpcn_engine_has_probabilities(engine: *mut TpcnEngine, has: *mut u32) -> TpcnStatus {
    let f = |s: &mut dyn Body| {
        arg_out("has", has)?;
        // SAFETY: `model` is written by `tpcn_engine_init_kind` before `magic`, and a state is only reached through
        // `state()`, which checked `magic`.
        let model = unsafe { s.common_ref().model.assume_init_ref() };
        let v = u32::from(model.config().mode_scores);
        // SAFETY: writable (caller's contract).
        unsafe { put(has, v) }.map_err(plain)
    };
    // SAFETY: forwarded contract.
    unsafe { with_state(engine, f) }
}

// ---------------------------------------------------------------------------------------------------------------
// Scene
// ---------------------------------------------------------------------------------------------------------------

/// Removes every instance from the engine's scene (the last prediction stays readable).
///
/// # Safety
/// `engine`: see `tpcn_engine_init`.
#[no_mangle]
pub unsafe extern "C" fn tpcn_scene_clear(engine: *mut TpcnEngine) -> TpcnStatus {
    let f = |s: &mut dyn Body| {
        s.scene_clear();
        Ok(())
    };
    // SAFETY: forwarded contract.
    unsafe { with_state(engine, f) }
}

/// Adds one instance of `n` points (`x[i]`, `y[i]` world metres, `frame[i]`) to the scene, validated exactly as
/// the Rust `Scene::add`: on error the scene is unchanged. `index`, if not NULL, receives the instance's index.
///
/// # Safety
/// `engine`: see `tpcn_engine_init`; `x`, `y`, `frame` must point to `n` values each (may be NULL if `n == 0`);
/// `index` NULL or writable.
#[no_mangle]
pub unsafe extern "C" fn tpcn_scene_add(
    engine: *mut TpcnEngine,
    kind: u32,
    track: i64,
    x: *const f64,
    y: *const f64,
    frame: *const i32,
    n: usize,
    index: *mut usize,
) -> TpcnStatus {
    let f = |s: &mut dyn Body| {
        let kind = kind_of(kind).ok_or(Fault::Kind { instance: s.scene_counts().0, kind })?;
        // SAFETY: `x`, `y`, `frame` point to `n` values each (caller's contract), read only during this call.
        let (xs, ys, fs) = unsafe { (arg_slice("x", x, n)?, arg_slice("y", y, n)?, arg_slice("frame", frame, n)?) };
        if !index.is_null() {
            arg_out("index", index)?;
        }
        let i = s.add_instance(kind, track, xs, ys, fs).map_err(Fault::Scene)?;
        if !index.is_null() {
            // SAFETY: `index` is writable (caller's contract).
            unsafe { put(index, i) }.map_err(plain)?;
        }
        Ok(())
    };
    // SAFETY: forwarded contract.
    unsafe { with_state(engine, f) }
}

/// Replaces the scene with `scene` (all instances in flat arrays), validated exactly as adding each instance with
/// `tpcn_scene_add` after `tpcn_scene_clear`. On every error (arguments included) the scene is empty, so a
/// following `tpcn_predict` fails with `TPCN_STATUS_SCENE_NO_TARGET`; a scene error names the instance.
///
/// # Safety
/// `engine`: see `tpcn_engine_init`; `scene` must point to a `tpcn_scene_arrays` whose arrays have the lengths it
/// states.
#[no_mangle]
pub unsafe extern "C" fn tpcn_scene_set(engine: *mut TpcnEngine, scene: *const TpcnSceneArrays) -> TpcnStatus {
    let f = |s: &mut dyn Body| {
        // first: whatever is rejected below, the scene is then empty (never the previous one)
        s.scene_clear();
        arg_out("scene", scene.cast_mut())?;
        // SAFETY: non-null, aligned, a readable `tpcn_scene_arrays` (caller's contract); all fields are plain data.
        let a = unsafe { scene.read() };
        // SAFETY: the arrays have the lengths `a` states (caller's contract) and are only read during this call.
        let (kinds, tracks, lengths, xs, ys, fs) = unsafe {
            (
                arg_slice("scene->kinds", a.kinds, a.n_instances)?,
                arg_slice("scene->tracks", a.tracks, a.n_instances)?,
                arg_slice("scene->lengths", a.lengths, a.n_instances)?,
                arg_slice("scene->x", a.x, a.n_points)?,
                arg_slice("scene->y", a.y, a.n_points)?,
                arg_slice("scene->frames", a.frames, a.n_points)?,
            )
        };
        let total = lengths.iter().try_fold(0usize, |acc, &l| acc.checked_add(l as usize));
        if total != Some(a.n_points) {
            let sum = lengths.iter().map(|&l| l as u64).sum::<u64>();
            return Err(Fault::LengthSum { sum, n_points: a.n_points });
        }
        if let Some(instance) = kinds.iter().position(|&k| kind_of(k as u32).is_none()) {
            return Err(Fault::Kind { instance, kind: kinds.get(instance).copied().unwrap_or(0) as u32 });
        }
        let mut start = 0usize;
        for ((&k, &track), &len) in kinds.iter().zip(tracks).zip(lengths) {
            let end = start + len as usize;
            let (px, py, pf) = (xs.get(start..end), ys.get(start..end), fs.get(start..end));
            let kind = kind_of(k as u32).unwrap_or(Kind::Agent);
            let r = s.add_instance(kind, track, px.unwrap_or(&[]), py.unwrap_or(&[]), pf.unwrap_or(&[]));
            if let Err(e) = r {
                s.scene_clear();
                return Err(Fault::Scene(e));
            }
            start = end;
        }
        Ok(())
    };
    // SAFETY: forwarded contract.
    unsafe { with_state(engine, f) }
}

/// The scene's instance and point counts; either pointer may be NULL.
///
/// # Safety
/// `engine`: see `tpcn_engine_init`; the pointers NULL or writable.
#[no_mangle]
pub unsafe extern "C" fn tpcn_scene_count(
    engine: *mut TpcnEngine,
    instances: *mut usize,
    points: *mut usize,
) -> TpcnStatus {
    let f = |s: &mut dyn Body| {
        let (ni, np) = s.scene_counts();
        for (name, p, v) in [("instances", instances, ni), ("points", points, np)] {
            if !p.is_null() {
                arg_out(name, p)?;
                // SAFETY: writable (caller's contract).
                unsafe { put(p, v) }.map_err(plain)?;
            }
        }
        Ok(())
    };
    // SAFETY: forwarded contract.
    unsafe { with_state(engine, f) }
}

// ---------------------------------------------------------------------------------------------------------------
// Predict and results
// ---------------------------------------------------------------------------------------------------------------

/// Forecasts every agent of the engine's scene. On success the results are readable until the next
/// `tpcn_predict`; on failure there is no result (`TPCN_STATUS_NO_RESULT`) and `tpcn_engine_last_error` has the
/// details.
///
/// # Safety
/// `engine`: see `tpcn_engine_init`.
#[no_mangle]
pub unsafe extern "C" fn tpcn_predict(engine: *mut TpcnEngine) -> TpcnStatus {
    let f = |s: &mut dyn Body| s.predict().map_err(Fault::Engine);
    // SAFETY: forwarded contract.
    unsafe { with_state(engine, f) }
}

/// Number of forecast agents of the last prediction (the target is agent 0).
///
/// # Safety
/// `engine`: see `tpcn_engine_init`; `count` writable.
#[no_mangle]
pub unsafe extern "C" fn tpcn_result_count(engine: *mut TpcnEngine, count: *mut usize) -> TpcnStatus {
    let f = |s: &mut dyn Body| {
        arg_out("count", count)?;
        let n = s.agents().map_err(plain)?.len();
        // SAFETY: writable (caller's contract).
        unsafe { put(count, n) }.map_err(plain)
    };
    // SAFETY: forwarded contract.
    unsafe { with_state(engine, f) }
}

/// Counters of the last prediction.
///
/// # Safety
/// `engine`: see `tpcn_engine_init`; `counters` writable.
#[no_mangle]
pub unsafe extern "C" fn tpcn_result_counters(engine: *mut TpcnEngine, counters: *mut TpcnCounters) -> TpcnStatus {
    let f = |s: &mut dyn Body| {
        arg_out("counters", counters)?;
        s.agents().map_err(plain)?;
        // SAFETY: writable (caller's contract).
        unsafe { put(counters, TpcnCounters::from(&s.common_ref().counters)) }.map_err(plain)
    };
    // SAFETY: forwarded contract.
    unsafe { with_state(engine, f) }
}

fn agent_at(s: &dyn Body, index: usize) -> Result<&AgentForecast, Fault> {
    let agents = s.agents().map_err(plain)?;
    agents.get(index).ok_or(Fault::Index { index, len: agents.len() })
}

/// A zero-copy view of forecast agent `index` (0 = the target) of the last prediction; its pointers are valid
/// until the next `tpcn_predict`, `tpcn_engine_deinit` or `tpcn_engine_init` on this memory.
///
/// # Safety
/// `engine`: see `tpcn_engine_init`; `view` writable.
#[no_mangle]
pub unsafe extern "C" fn tpcn_result_agent(
    engine: *mut TpcnEngine,
    index: usize,
    view: *mut TpcnAgentView,
) -> TpcnStatus {
    let f = |s: &mut dyn Body| {
        arg_out("view", view)?;
        let a = agent_at(s, index)?;
        let v = TpcnAgentView {
            track: a.track,
            instance: a.instance,
            modes: a.modes as u32,
            horizon: HORIZON as u32,
            world: a.world.as_ptr().cast::<f64>(),
            disp: a.disp.as_ptr(),
            prob: a.prob.as_ptr(),
        };
        // SAFETY: writable (caller's contract).
        unsafe { put(view, v) }.map_err(plain)
    };
    // SAFETY: forwarded contract.
    unsafe { with_state(engine, f) }
}

/// Copies forecast agent `index` (0 = the target) of the last prediction into `out`.
///
/// # Safety
/// `engine`: see `tpcn_engine_init`; `out` writable.
#[no_mangle]
pub unsafe extern "C" fn tpcn_result_copy(engine: *mut TpcnEngine, index: usize, out: *mut TpcnForecast) -> TpcnStatus {
    let f = |s: &mut dyn Body| {
        arg_out("out", out)?;
        let a = agent_at(s, index)?;
        let mut fc = TpcnForecast {
            track: a.track,
            instance: a.instance,
            modes: a.modes as u32,
            disp: [0.0; TPCN_MAX_MODES],
            prob: [0.0; TPCN_MAX_MODES],
            world: [[[0.0; 2]; TPCN_HORIZON]; TPCN_MAX_MODES],
        };
        for (d, v) in fc.disp.iter_mut().zip(a.disp()) {
            *d = *v;
        }
        for (d, v) in fc.prob.iter_mut().zip(a.prob()) {
            *d = *v;
        }
        for (d, v) in fc.world.iter_mut().zip(a.world()) {
            *d = *v;
        }
        // SAFETY: writable (caller's contract).
        unsafe { put(out, fc) }.map_err(plain)
    };
    // SAFETY: forwarded contract.
    unsafe { with_state(engine, f) }
}

//! The C ABI (`include/tpcn.h`, generated from this file by cbindgen; reference in `docs/C_API.md`).
//!
//! An engine lives in memory the caller provides (`tpcn_engine_size` bytes aligned to `tpcn_engine_align`):
//! `tpcn_engine_init` validates the model blob, zeroes that memory and places a `Engine`, a
//! `Scene` and the model's weight views in it. The blob stays where it is (zero copy, e.g. in flash) and
//! must outlive the engine. Nothing is allocated, there is no global mutable state, and no function panics or
//! unwinds: every fault of the arguments (null, misaligned, too small, unknown values, an engine that was never
//! initialised) is a `TpcnStatus`, and so is every error of the Rust API, one status per error.
//!
//! Soundness rests on three facts checked here: the all-zero bit pattern is a valid `State` (proven at compile time
//! by `ZERO_STATE_IS_VALID`: const evaluation rejects an invalid value), a handle is dereferenced only after its
//! alignment and its magic word (written last by init) are checked, and every slice built from C pointers is first
//! checked for null, alignment and a length whose byte size fits `isize`. What cannot be checked is documented as
//! the caller's contract in `docs/C_API.md`: a handle points to `tpcn_engine_size()` bytes, arrays have the length
//! passed, the blob is not modified or freed while an engine uses it, one thread uses an engine at a time.
#![deny(clippy::unwrap_used, clippy::expect_used, clippy::panic, clippy::indexing_slicing)]
#![deny(unsafe_op_in_unsafe_fn, clippy::undocumented_unsafe_blocks)]
// The C names (`tpcn_*`) are the ABI.
#![allow(non_camel_case_types)]

use core::ffi::{c_char, c_void};
use core::fmt::{self, Write as _};
use core::mem::{align_of, size_of, MaybeUninit};
use core::ptr;

use crate::blob::{self, ModelError, TensorFault};
use crate::config::{HISTORY, HORIZON, MAX_MODES};
use crate::engine::{DEFAULT_AGENTS, DEFAULT_HEAD, DEFAULT_NSAMPLE, DEFAULT_WIDTH};
use crate::error::{Error, Resource};
use crate::output::{AgentForecast, Counters};
use crate::scene::SceneError;
use crate::{Engine, Kind, Model, Point, Scene};

// ---------------------------------------------------------------------------------------------------------------
// Constants of the header
// ---------------------------------------------------------------------------------------------------------------

/// Version of this C ABI; changes whenever a signature, a struct layout, a status value or the engine's memory
/// layout changes incompatibly. Compare with `tpcn_abi_version` to detect a header/library mismatch.
pub const TPCN_ABI_VERSION: u32 = 2;
/// The model blob format version this library reads (`docs/FORMAT.md`); also `tpcn_blob_format_version`.
pub const TPCN_BLOB_FORMAT_VERSION: u32 = 2;
/// The most modes (K) a forecast has.
pub const TPCN_MAX_MODES: usize = 6;
/// Future points per trajectory (T, 10 Hz, 3 s).
pub const TPCN_HORIZON: usize = 30;
/// Observed frames: agent points have frames `0..=19`, frame 19 is "now".
pub const TPCN_HISTORY: usize = 20;
/// The most points a scene may hold (all instances together).
pub const TPCN_SCENE_MAX_POINTS: usize = 8192;
/// The most instances a scene may hold.
pub const TPCN_SCENE_MAX_INSTANCES: usize = 1024;
/// The most forecast agents (target included) of one prediction.
pub const TPCN_MAX_AGENTS: usize = 256;
/// Alignment of the engine memory, bytes (also `tpcn_engine_align`).
pub const TPCN_ENGINE_ALIGN: usize = 16;
/// Bytes of engine memory on targets with 64-bit pointers (also `tpcn_engine_size`).
#[cfg(target_pointer_width = "64")]
pub const TPCN_ENGINE_SIZE: usize = 16_270_304;
/// Bytes of engine memory on targets with 32-bit pointers (also `tpcn_engine_size`).
#[cfg(target_pointer_width = "32")]
pub const TPCN_ENGINE_SIZE: usize = 16_266_896;

const _: () = {
    assert!(TPCN_BLOB_FORMAT_VERSION == blob::FORMAT_VERSION);
    assert!(TPCN_MAX_MODES == MAX_MODES);
    assert!(TPCN_HORIZON == HORIZON);
    assert!(TPCN_HISTORY == HISTORY);
    assert!(TPCN_MAX_AGENTS == DEFAULT_AGENTS);
    assert!(TPCN_ENGINE_ALIGN == align_of::<State>());
};

// TPCN_ENGINE_SIZE is exact. If the engine's memory changes, this line fails to compile with "expected an array with
// a size of <TPCN_ENGINE_SIZE>, found one with a size of <the new size>": set TPCN_ENGINE_SIZE above for this
// pointer width to the new size (64-bit: this host; 32-bit: `cargo build -p tpcn --target thumbv7em-none-eabihf`),
// bump TPCN_ABI_VERSION and regenerate include/tpcn.h (`TPCN_BLESS=1 cargo test -p tpcn-ffi-tests --test header`).
const _: [(); TPCN_ENGINE_SIZE] = [(); size_of::<State>()];

// ---------------------------------------------------------------------------------------------------------------
// Status
// ---------------------------------------------------------------------------------------------------------------

/// What a function of the C ABI returns: `TPCN_STATUS_OK` (0) or why it failed. One value per error of the Rust
/// API (model, scene, capacity) plus the faults of the arguments. Values are stable within an ABI version.
#[repr(i32)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TpcnStatus {
    /// Success.
    Ok = 0,
    /// A required pointer argument is NULL.
    NullPointer = 1,
    /// A pointer is not aligned for its type (engine memory: to `TPCN_ENGINE_ALIGN`).
    Misaligned = 2,
    /// The engine memory is smaller than `tpcn_engine_size()`.
    MemoryTooSmall = 3,
    /// The engine handle does not point to an initialised engine (never initialised, or released).
    NotInitialized = 4,
    /// An instance kind is not one of `TPCN_KIND_*`.
    InvalidKind = 5,
    /// Array lengths disagree (the instance lengths of a scene do not sum to its point count), or a length is too
    /// large to address.
    LengthMismatch = 6,
    /// An index is out of range (agent index >= agent count).
    IndexOutOfRange = 7,
    /// No prediction to read: none was made yet, or the last `tpcn_predict` failed.
    NoResult = 8,
    /// The model blob overlaps the engine memory (initialisation would overwrite it).
    Overlap = 9,

    /// Model blob: shorter than its fixed header.
    ModelTooShort = 20,
    /// Model blob: the magic bytes are wrong (not a tpcn blob).
    ModelBadMagic = 21,
    /// Model blob: format version not supported by this library.
    ModelVersion = 22,
    /// Model blob: length in the header differs from the length given (truncated or trailing bytes).
    ModelLength = 23,
    /// Model blob: CRC-32 mismatch (corrupted).
    ModelChecksum = 24,
    /// Model blob: a config value is invalid.
    ModelConfig = 25,
    /// Model blob: the tensor table is malformed.
    ModelTable = 26,
    /// Model blob: a reserved or padding byte is not zero (`tpcn_error_info.value`: its offset).
    ModelPadding = 27,
    /// Model blob: a tensor id names no tensor of the config.
    ModelTensorUnknown = 30,
    /// Model blob: a tensor is listed twice.
    ModelTensorDuplicate = 31,
    /// Model blob: a tensor is missing.
    ModelTensorMissing = 32,
    /// Model blob: a tensor's dtype is unknown or not supported.
    ModelTensorDtype = 33,
    /// Model blob: a tensor's shape is wrong for the config.
    ModelTensorShape = 34,
    /// Model blob: a tensor's offset is not aligned.
    ModelTensorMisaligned = 35,
    /// Model blob: a tensor's data lies outside the blob's data section.
    ModelTensorOutOfBounds = 36,
    /// Model blob: a tensor's byte length does not match its shape and dtype.
    ModelTensorLength = 37,
    /// Model blob: a tensor's reserved fields are not zero.
    ModelTensorReserved = 38,
    /// Model blob: a tensor holds a NaN or infinite value.
    ModelTensorNonFinite = 39,

    /// Scene: a coordinate is NaN or infinite.
    SceneNonFinite = 50,
    /// Scene: a frame outside 0..=19 (agents) or not 0 (lanes).
    SceneFrameOutOfRange = 51,
    /// Scene: a frame smaller than the previous point's.
    SceneFrameOutOfOrder = 52,
    /// Scene: a frame equal to the previous point's.
    SceneFrameDuplicated = 53,
    /// Scene: an instance with no point.
    SceneEmptyInstance = 54,
    /// Scene: no instance is the target.
    SceneNoTarget = 55,
    /// Scene: a second target.
    SceneTwoTargets = 56,
    /// Scene: the target has no point at frame 19.
    SceneTargetNotObservedNow = 57,
    /// Scene: more than `TPCN_SCENE_MAX_INSTANCES` instances.
    SceneTooManyInstances = 58,
    /// Scene: more than `TPCN_SCENE_MAX_POINTS` points.
    SceneTooManyPoints = 59,

    /// Engine capacity exceeded: points surviving the crop.
    CapacityPoints = 70,
    /// Engine capacity exceeded: instances surviving the crop.
    CapacityInstances = 71,
    /// Engine capacity exceeded: distinct voxels of one block.
    CapacityVoxels = 72,
    /// Engine capacity exceeded: forecast agents.
    CapacityAgents = 73,
    /// Engine capacity exceeded: the model's nsample.
    CapacityNsample = 74,
    /// Engine capacity exceeded: the model's widest row.
    CapacityWidth = 75,
    /// Engine capacity exceeded: the model's head width.
    CapacityHeadWidth = 76,
}

impl TpcnStatus {
    /// Every status, in value order (tests and `tpcn_status_str`).
    pub const ALL: [TpcnStatus; 45] = {
        use TpcnStatus::*;
        [
            Ok,
            NullPointer,
            Misaligned,
            MemoryTooSmall,
            NotInitialized,
            InvalidKind,
            LengthMismatch,
            IndexOutOfRange,
            NoResult,
            Overlap,
            ModelTooShort,
            ModelBadMagic,
            ModelVersion,
            ModelLength,
            ModelChecksum,
            ModelConfig,
            ModelTable,
            ModelPadding,
            ModelTensorUnknown,
            ModelTensorDuplicate,
            ModelTensorMissing,
            ModelTensorDtype,
            ModelTensorShape,
            ModelTensorMisaligned,
            ModelTensorOutOfBounds,
            ModelTensorLength,
            ModelTensorReserved,
            ModelTensorNonFinite,
            SceneNonFinite,
            SceneFrameOutOfRange,
            SceneFrameOutOfOrder,
            SceneFrameDuplicated,
            SceneEmptyInstance,
            SceneNoTarget,
            SceneTwoTargets,
            SceneTargetNotObservedNow,
            SceneTooManyInstances,
            SceneTooManyPoints,
            CapacityPoints,
            CapacityInstances,
            CapacityVoxels,
            CapacityAgents,
            CapacityNsample,
            CapacityWidth,
            CapacityHeadWidth,
        ]
    };

    /// The status with this value, if any.
    pub fn from_i32(v: i32) -> Option<TpcnStatus> {
        TpcnStatus::ALL.iter().copied().find(|s| *s as i32 == v)
    }

    /// The static message of `tpcn_status_str`, NUL-terminated.
    pub const fn message(self) -> &'static str {
        use TpcnStatus::*;
        match self {
            Ok => "ok\0",
            NullPointer => "a required pointer argument is NULL\0",
            Misaligned => "a pointer is not aligned for its type (engine memory: TPCN_ENGINE_ALIGN)\0",
            MemoryTooSmall => "engine memory is smaller than tpcn_engine_size()\0",
            NotInitialized => "not an initialised engine (never initialised, or released)\0",
            InvalidKind => "instance kind is not one of TPCN_KIND_*\0",
            LengthMismatch => "array lengths disagree or are too large\0",
            IndexOutOfRange => "index out of range\0",
            NoResult => "no prediction to read (none made, or the last one failed)\0",
            Overlap => "the model blob overlaps the engine memory\0",
            ModelTooShort => "model blob shorter than its header\0",
            ModelBadMagic => "not a tpcn model blob (bad magic)\0",
            ModelVersion => "model blob format version not supported\0",
            ModelLength => "model blob length differs from its header (truncated or trailing data)\0",
            ModelChecksum => "model blob checksum mismatch (corrupted)\0",
            ModelConfig => "model blob config value invalid\0",
            ModelTable => "model blob tensor table malformed\0",
            ModelPadding => "model blob reserved or padding byte not zero\0",
            ModelTensorUnknown => "model blob tensor id unknown\0",
            ModelTensorDuplicate => "model blob tensor listed twice\0",
            ModelTensorMissing => "model blob tensor missing\0",
            ModelTensorDtype => "model blob tensor dtype not supported\0",
            ModelTensorShape => "model blob tensor shape wrong for the config\0",
            ModelTensorMisaligned => "model blob tensor offset misaligned\0",
            ModelTensorOutOfBounds => "model blob tensor data out of bounds\0",
            ModelTensorLength => "model blob tensor byte length wrong\0",
            ModelTensorReserved => "model blob tensor reserved fields not zero\0",
            ModelTensorNonFinite => "model blob tensor value not finite\0",
            SceneNonFinite => "scene coordinate not finite\0",
            SceneFrameOutOfRange => "scene frame out of range (agents 0..=19, lanes 0)\0",
            SceneFrameOutOfOrder => "scene frame earlier than the previous point's\0",
            SceneFrameDuplicated => "scene frame equal to the previous point's\0",
            SceneEmptyInstance => "scene instance has no point\0",
            SceneNoTarget => "scene has no target\0",
            SceneTwoTargets => "scene has a second target\0",
            SceneTargetNotObservedNow => "scene target not observed at frame 19\0",
            SceneTooManyInstances => "scene has more than TPCN_SCENE_MAX_INSTANCES instances\0",
            SceneTooManyPoints => "scene has more than TPCN_SCENE_MAX_POINTS points\0",
            CapacityPoints => "engine capacity exceeded: points after the crop\0",
            CapacityInstances => "engine capacity exceeded: instances after the crop\0",
            CapacityVoxels => "engine capacity exceeded: voxels of one block\0",
            CapacityAgents => "engine capacity exceeded: forecast agents\0",
            CapacityNsample => "engine capacity exceeded: model nsample\0",
            CapacityWidth => "engine capacity exceeded: model row width\0",
            CapacityHeadWidth => "engine capacity exceeded: model head width\0",
        }
    }
}

/// Kind of a scene instance (the values of the `kind` arguments).
#[repr(u32)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TpcnKind {
    /// The agent to forecast: exactly one per scene, observed at frame 19.
    Target = 0,
    /// Any other moving participant (forecast too).
    Agent = 1,
    /// A lane centerline: every point has frame 0.
    Lane = 2,
}

fn kind_of(v: u32) -> Option<Kind> {
    match v {
        0 => Some(Kind::Target),
        1 => Some(Kind::Agent),
        2 => Some(Kind::Lane),
        _ => None,
    }
}

// ---------------------------------------------------------------------------------------------------------------
// Structs of the header
// ---------------------------------------------------------------------------------------------------------------

/// Details of the last failed call on an engine (`tpcn_engine_last_error`) or of a blob check
/// (`tpcn_model_check`). Fields that do not apply to the status are -1.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct TpcnErrorInfo {
    /// The status the call returned.
    pub status: TpcnStatus,
    /// Scene errors: the instance index (order of addition).
    pub instance: i64,
    /// Scene errors: the point index within the instance.
    pub point: i64,
    /// `SCENE_FRAME_OUT_OF_RANGE`: the frame.
    pub frame: i64,
    /// Model tensor errors: the tensor id (docs/FORMAT.md).
    pub tensor: i64,
    /// A limit: capacity (capacity, too many instances/points), length in the header (`MODEL_LENGTH`), header size
    /// (`MODEL_TOO_SHORT`), supported version (`MODEL_VERSION`), stored CRC (`MODEL_CHECKSUM`).
    pub limit: i64,
    /// A value: needed (capacity), bytes given (`MODEL_LENGTH`, `MODEL_TOO_SHORT`), version found, computed CRC,
    /// dtype code (`MODEL_TENSOR_DTYPE`), offset of the byte (`MODEL_PADDING`).
    pub value: i64,
    /// The Rust API's message, NUL-terminated, ASCII (e.g. "scene: instance 3 point 7: frame 25 out of range").
    pub message: [c_char; 160],
}

impl TpcnErrorInfo {
    fn new(status: TpcnStatus) -> TpcnErrorInfo {
        let mut info = TpcnErrorInfo {
            status,
            instance: -1,
            point: -1,
            frame: -1,
            tensor: -1,
            limit: -1,
            value: -1,
            message: [0; 160],
        };
        let text = status.message();
        let _ = write!(MessageBuf::new(&mut info.message), "{}", text.trim_end_matches('\0'));
        info
    }

    fn with_message(mut self, args: fmt::Arguments<'_>) -> TpcnErrorInfo {
        self.message = [0; 160];
        let _ = MessageBuf::new(&mut self.message).write_fmt(args);
        self
    }
}

/// Writes into a fixed C string, truncating, always NUL-terminated.
struct MessageBuf<'a> {
    buf: &'a mut [c_char; 160],
    len: usize,
}

impl<'a> MessageBuf<'a> {
    fn new(buf: &'a mut [c_char; 160]) -> MessageBuf<'a> {
        MessageBuf { buf, len: 0 }
    }
}

impl fmt::Write for MessageBuf<'_> {
    fn write_str(&mut self, s: &str) -> fmt::Result {
        for b in s.bytes() {
            // keep the last byte for the NUL; non-ASCII bytes become '?' so the text stays valid in any C locale
            if self.len + 1 >= self.buf.len() {
                return Ok(());
            }
            let c = if b.is_ascii() { b } else { b'?' };
            if let Some(slot) = self.buf.get_mut(self.len) {
                *slot = c as c_char;
            }
            self.len += 1;
        }
        Ok(())
    }
}

/// A whole scene as flat arrays (struct of arrays), for `tpcn_scene_set`: instance `i` has kind `kinds[i]`, track
/// id `tracks[i]` and the next `lengths[i]` points of `x`, `y`, `frames` (instances are concatenated in order).
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct TpcnSceneArrays {
    /// Number of instances (entries of `kinds`, `tracks`, `lengths`).
    pub n_instances: usize,
    /// `TPCN_KIND_*` of each instance.
    pub kinds: *const u8,
    /// Track id of each instance.
    pub tracks: *const i64,
    /// Points of each instance; they must sum to `n_points`.
    pub lengths: *const u32,
    /// Number of points (entries of `x`, `y`, `frames`).
    pub n_points: usize,
    /// World x of each point, m.
    pub x: *const f64,
    /// World y of each point, m.
    pub y: *const f64,
    /// Frame of each point: 0..=19 for agents (strictly increasing within an instance), 0 for lanes.
    pub frames: *const i32,
}

/// Counters of the last prediction.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct TpcnCounters {
    /// Points that entered the network.
    pub points_used: u64,
    /// Points removed by the crop.
    pub points_cropped: u64,
    /// Instances that survived the crop.
    pub instances: u64,
    /// Forecast agents (target included).
    pub agents: u64,
    /// Distinct voxels per block.
    pub voxels: [u64; 4],
    /// Ball-query neighbours kept, summed over points, per block.
    pub neighbours: [u64; 4],
}

impl From<&Counters> for TpcnCounters {
    fn from(c: &Counters) -> Self {
        let w = |v: usize| v as u64;
        TpcnCounters {
            points_used: w(c.points_used),
            points_cropped: w(c.points_cropped),
            instances: w(c.instances),
            agents: w(c.agents),
            voxels: c.voxels.map(w),
            neighbours: c.neighbours.map(w),
        }
    }
}

/// A zero-copy view of one forecast agent, valid until the next `tpcn_predict`, `tpcn_engine_deinit` or
/// `tpcn_engine_init` on the same engine memory.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct TpcnAgentView {
    /// Track id, as given to the scene.
    pub track: i64,
    /// Index of the instance in the scene (order of addition).
    pub instance: u32,
    /// Number of modes K (1..=TPCN_MAX_MODES).
    pub modes: u32,
    /// Points per trajectory T (TPCN_HORIZON).
    pub horizon: u32,
    /// Trajectories in world coordinates, `modes * horizon * 2` doubles: mode `k`, step `t` is
    /// `world[(k * horizon + t) * 2]` (x) and `[... + 1]` (y). Modes are sorted by `disp`, best first.
    pub world: *const f64,
    /// Expected endpoint error of each mode in metres (the predicted distance between the mode's endpoint at 3 s
    /// and the true one; may be slightly negative), `modes` floats, ascending: best mode first.
    pub disp: *const f32,
}

/// A copied forecast agent (`tpcn_result_copy`): owns its values, valid forever.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct TpcnForecast {
    /// Track id, as given to the scene.
    pub track: i64,
    /// Index of the instance in the scene (order of addition).
    pub instance: u32,
    /// Number of modes K; entries past K are 0.
    pub modes: u32,
    /// Expected endpoint error of each mode in metres (the predicted distance between the mode's endpoint at 3 s
    /// and the true one; may be slightly negative), ascending: best mode first.
    pub disp: [f32; TPCN_MAX_MODES],
    /// Trajectories in world coordinates, `[mode][t][x, y]`, modes sorted by `disp`.
    pub world: [[[f64; 2]; TPCN_HORIZON]; TPCN_MAX_MODES],
}

/// An engine (opaque): lives in the memory given to `tpcn_engine_init`.
pub struct TpcnEngine {
    _opaque: [u8; 0],
}

// ---------------------------------------------------------------------------------------------------------------
// The engine state in caller memory
// ---------------------------------------------------------------------------------------------------------------

const MAGIC: u64 = 0x7470_636e_656e_6731; // "tpcneng1"

type FfiEngine = Engine;
type FfiScene = Scene<TPCN_SCENE_MAX_POINTS, TPCN_SCENE_MAX_INSTANCES>;
/// An engine with the same model capacities (nsample, widths) and minimal buffers: checks a model before the
/// caller's memory is touched.
type CheckEngine = Engine<1, 1, 1, 1, DEFAULT_NSAMPLE, DEFAULT_WIDTH, DEFAULT_HEAD>;

/// What `tpcn_engine_init` places in the caller's memory. `magic` is first (repr(C)) so that a handle can be
/// checked before the rest is trusted.
#[repr(C, align(16))]
struct State {
    magic: u64,
    /// Set when `magic` is; the blob bytes are borrowed for the engine's life (the caller's contract).
    model: MaybeUninit<Model<'static>>,
    /// A successful prediction is readable (`n_agents`, `agents_offset`, `counters`).
    has_result: bool,
    n_agents: usize,
    /// Byte offset of the prediction's first agent from the start of the state (an offset rather than a pointer,
    /// so that a state copied elsewhere stays consistent).
    agents_offset: usize,
    counters: Counters,
    last_error: TpcnErrorInfo,
    scene: FfiScene,
    /// Points of one instance converted from the C arrays (one more than a scene holds: see `add_instance`).
    staging: [Point; TPCN_SCENE_MAX_POINTS + 1],
    engine: FfiEngine,
}

/// Const evaluation validates the final value of a constant: if the all-zero bytes were not a valid `State` (an
/// enum whose 0 is no variant, a reference, a niche), this would not compile ("constructing invalid value").
/// `tpcn_engine_init` relies on it. Never used at run time, so never emitted.
#[allow(clippy::undocumented_unsafe_blocks, dead_code)]
// SAFETY: evaluated by the compiler only, which rejects an invalid value.
const ZERO_STATE_IS_VALID: State = unsafe { core::mem::zeroed() };

// ---------------------------------------------------------------------------------------------------------------
// Mapping the Rust errors
// ---------------------------------------------------------------------------------------------------------------

fn scene_info(e: &SceneError) -> TpcnErrorInfo {
    use TpcnStatus as S;
    let i = |v: usize| v as i64;
    let mut info = match *e {
        SceneError::NonFinite { instance, point } => {
            TpcnErrorInfo { instance: i(instance), point: i(point), ..TpcnErrorInfo::new(S::SceneNonFinite) }
        }
        SceneError::FrameOutOfRange { instance, point, frame } => TpcnErrorInfo {
            instance: i(instance),
            point: i(point),
            frame: frame as i64,
            ..TpcnErrorInfo::new(S::SceneFrameOutOfRange)
        },
        SceneError::FrameOutOfOrder { instance, point } => {
            TpcnErrorInfo { instance: i(instance), point: i(point), ..TpcnErrorInfo::new(S::SceneFrameOutOfOrder) }
        }
        SceneError::FrameDuplicated { instance, point } => {
            TpcnErrorInfo { instance: i(instance), point: i(point), ..TpcnErrorInfo::new(S::SceneFrameDuplicated) }
        }
        SceneError::EmptyInstance { instance } => {
            TpcnErrorInfo { instance: i(instance), ..TpcnErrorInfo::new(S::SceneEmptyInstance) }
        }
        SceneError::NoTarget => TpcnErrorInfo::new(S::SceneNoTarget),
        SceneError::TwoTargets { first, second } => {
            TpcnErrorInfo { instance: i(second), value: i(first), ..TpcnErrorInfo::new(S::SceneTwoTargets) }
        }
        SceneError::TargetNotObservedNow { instance } => {
            TpcnErrorInfo { instance: i(instance), ..TpcnErrorInfo::new(S::SceneTargetNotObservedNow) }
        }
        SceneError::TooManyInstances { instance, capacity } => {
            TpcnErrorInfo { instance: i(instance), limit: i(capacity), ..TpcnErrorInfo::new(S::SceneTooManyInstances) }
        }
        SceneError::TooManyPoints { instance, point, capacity } => TpcnErrorInfo {
            instance: i(instance),
            point: i(point),
            limit: i(capacity),
            ..TpcnErrorInfo::new(S::SceneTooManyPoints)
        },
    };
    info = info.with_message(format_args!("scene: {e}"));
    info
}

fn engine_info(e: &Error) -> TpcnErrorInfo {
    use TpcnStatus as S;
    match e {
        Error::Scene(s) => scene_info(s),
        Error::Capacity { resource, capacity, needed } => {
            let status = match resource {
                Resource::Points => S::CapacityPoints,
                Resource::Instances => S::CapacityInstances,
                Resource::Voxels => S::CapacityVoxels,
                Resource::Agents => S::CapacityAgents,
                Resource::Nsample => S::CapacityNsample,
                Resource::Width => S::CapacityWidth,
                Resource::HeadWidth => S::CapacityHeadWidth,
                // only `Int8Engine` reports it; the C API's engine runs every precision
                Resource::Precision => S::CapacityWidth,
            };
            TpcnErrorInfo { limit: *capacity as i64, value: *needed as i64, ..TpcnErrorInfo::new(status) }
                .with_message(format_args!("{e}"))
        }
    }
}

fn model_info(e: &ModelError) -> TpcnErrorInfo {
    use TpcnStatus as S;
    let info = match *e {
        ModelError::TooShort { len } => {
            TpcnErrorInfo { limit: blob::HEADER_LEN as i64, value: len as i64, ..TpcnErrorInfo::new(S::ModelTooShort) }
        }
        ModelError::BadMagic => TpcnErrorInfo::new(S::ModelBadMagic),
        ModelError::Version { found } => TpcnErrorInfo {
            limit: blob::FORMAT_VERSION as i64,
            value: found as i64,
            ..TpcnErrorInfo::new(S::ModelVersion)
        },
        ModelError::Length { header, actual } => {
            TpcnErrorInfo { limit: header as i64, value: actual as i64, ..TpcnErrorInfo::new(S::ModelLength) }
        }
        ModelError::Checksum { stored, computed } => {
            TpcnErrorInfo { limit: stored as i64, value: computed as i64, ..TpcnErrorInfo::new(S::ModelChecksum) }
        }
        ModelError::Config(_) => TpcnErrorInfo::new(S::ModelConfig),
        ModelError::Table => TpcnErrorInfo::new(S::ModelTable),
        ModelError::Padding { offset } => TpcnErrorInfo { value: offset as i64, ..TpcnErrorInfo::new(S::ModelPadding) },
        ModelError::Tensor { id, fault } => {
            let (status, value) = match fault {
                TensorFault::Unknown => (S::ModelTensorUnknown, -1),
                TensorFault::Duplicate => (S::ModelTensorDuplicate, -1),
                TensorFault::Missing => (S::ModelTensorMissing, -1),
                TensorFault::DType(code) => (S::ModelTensorDtype, code as i64),
                TensorFault::Shape => (S::ModelTensorShape, -1),
                TensorFault::Misaligned => (S::ModelTensorMisaligned, -1),
                TensorFault::OutOfBounds => (S::ModelTensorOutOfBounds, -1),
                TensorFault::Length => (S::ModelTensorLength, -1),
                TensorFault::Reserved => (S::ModelTensorReserved, -1),
                TensorFault::NonFinite => (S::ModelTensorNonFinite, -1),
            };
            TpcnErrorInfo { tensor: id.0 as i64, value, ..TpcnErrorInfo::new(status) }
        }
    };
    info.with_message(format_args!("{e}"))
}

// ---------------------------------------------------------------------------------------------------------------
// Pointer checks
// ---------------------------------------------------------------------------------------------------------------

/// A shared slice over `n` values at `p`: null is allowed only for `n == 0`.
///
/// # Safety
/// If `p` is not null, it must point to `n` initialised values of `T` that are not written during `'a`.
unsafe fn slice<'a, T>(p: *const T, n: usize) -> Result<&'a [T], TpcnStatus> {
    if n == 0 {
        return Ok(&[]);
    }
    if p.is_null() {
        return Err(TpcnStatus::NullPointer);
    }
    if !p.is_aligned() {
        return Err(TpcnStatus::Misaligned);
    }
    if n > isize::MAX as usize / size_of::<T>().max(1) {
        return Err(TpcnStatus::LengthMismatch);
    }
    // SAFETY: non-null, aligned, the byte size fits isize; validity of the `n` values is the caller's contract.
    Ok(unsafe { core::slice::from_raw_parts(p, n) })
}

/// Writes `v` to an out-parameter.
///
/// # Safety
/// If `p` is not null, it must be valid for a write of `T`.
unsafe fn put<T>(p: *mut T, v: T) -> Result<(), TpcnStatus> {
    if p.is_null() {
        return Err(TpcnStatus::NullPointer);
    }
    if !p.is_aligned() {
        return Err(TpcnStatus::Misaligned);
    }
    // SAFETY: non-null and aligned; valid for writes by the caller's contract. `write` neither reads nor drops the
    // old bytes, which may be uninitialised.
    unsafe { p.write(v) };
    Ok(())
}

/// The state behind a handle, after checking null, alignment and the magic word.
///
/// # Safety
/// If `e` is not null and aligned, it must point to `tpcn_engine_size()` readable bytes, and no other reference to
/// them may be alive while the result is (one thread per engine).
unsafe fn state<'a>(e: *mut TpcnEngine) -> Result<&'a mut State, TpcnStatus> {
    let p = e.cast::<State>();
    if p.is_null() {
        return Err(TpcnStatus::NullPointer);
    }
    if !p.is_aligned() {
        return Err(TpcnStatus::Misaligned);
    }
    // SAFETY: `p` is non-null and aligned and points to engine memory (caller's contract); `magic` is the first
    // field (repr(C)) and a u64 is valid for any bytes. Volatile: the bytes may be ones Rust never wrote.
    let magic = unsafe { ptr::addr_of!((*p).magic).read_volatile() };
    if magic != MAGIC {
        return Err(TpcnStatus::NotInitialized);
    }
    // SAFETY: the magic is written last by `tpcn_engine_init`, after the memory was zeroed (a valid `State`, see
    // ZERO_STATE_IS_VALID) and the model placed, so the memory holds a valid `State`; exclusivity is the contract.
    Ok(unsafe { &mut *p })
}

impl State {
    fn fail(&mut self, info: TpcnErrorInfo) -> TpcnStatus {
        let s = info.status;
        self.last_error = info;
        s
    }

    /// The agents of the last successful prediction.
    fn agents(&self) -> Result<&[AgentForecast], TpcnStatus> {
        if !self.has_result {
            return Err(TpcnStatus::NoResult);
        }
        let base = (self as *const State).cast::<u8>();
        // SAFETY: `agents_offset` and `n_agents` were taken from the slice `Engine::predict` returned, which lies
        // inside `self.engine` (so inside this state, at the same offset wherever the state is); `self.engine` has
        // not been mutated since (`has_result` is cleared before every mutation of the engine). The pointer is
        // derived from `self`, so it has the provenance of the whole state.
        Ok(unsafe {
            let first = base.add(self.agents_offset).cast::<AgentForecast>();
            core::slice::from_raw_parts(first, self.n_agents)
        })
    }

    /// Adds one instance exactly as `Scene::add` would for the whole `n` points, without a buffer of `n` points:
    /// the first `m = min(n, P + 1)` points go through `Scene::add` (the per-point checks and, past the capacity,
    /// `TooManyPoints`); if `n > m` and that call ran out of room, the remaining points are checked, each with its
    /// predecessor, by `Scene::add` on a two-point scene, so the first faulty point wins as it would in Rust.
    fn add_instance(&mut self, kind: Kind, track: i64, x: &[f64], y: &[f64], f: &[i32]) -> Result<usize, SceneError> {
        let n = x.len();
        let m = n.min(self.staging.len());
        for (slot, ((&px, &py), &pf)) in self.staging.iter_mut().zip(x.iter().zip(y).zip(f)).take(m) {
            *slot = Point::new(px, py, pf);
        }
        let head = self.staging.get(..m).unwrap_or(&[]);
        match self.scene.add(kind, track, head) {
            Err(SceneError::TooManyPoints { instance, point, capacity }) if n > m => {
                let mut pair: Scene<2, 1> = Scene::new();
                for j in m..n {
                    let at = |k: usize| {
                        Point::new(
                            x.get(k).copied().unwrap_or(0.0),
                            y.get(k).copied().unwrap_or(0.0),
                            f.get(k).copied().unwrap_or(0),
                        )
                    };
                    pair.clear();
                    // a lane or agent kind with the same rules; never a target, so the pair scene has no TwoTargets
                    let k = if kind == Kind::Lane { Kind::Lane } else { Kind::Agent };
                    if let Err(e) = pair.add(k, track, &[at(j - 1), at(j)]) {
                        let p = |q: usize| j - 1 + q;
                        return Err(match e {
                            SceneError::NonFinite { point, .. } => SceneError::NonFinite { instance, point: p(point) },
                            SceneError::FrameOutOfRange { point, frame, .. } => {
                                SceneError::FrameOutOfRange { instance, point: p(point), frame }
                            }
                            SceneError::FrameOutOfOrder { point, .. } => {
                                SceneError::FrameOutOfOrder { instance, point: p(point) }
                            }
                            SceneError::FrameDuplicated { point, .. } => {
                                SceneError::FrameDuplicated { instance, point: p(point) }
                            }
                            other => other,
                        });
                    }
                }
                Err(SceneError::TooManyPoints { instance, point, capacity })
            }
            other => other,
        }
    }
}

/// Runs `f` on the engine behind `e`, recording an error in `last_error`.
///
/// # Safety
/// As [`state`].
unsafe fn with_state(e: *mut TpcnEngine, f: impl FnOnce(&mut State) -> Result<(), Fault>) -> TpcnStatus {
    // SAFETY: forwarded contract.
    match unsafe { state(e) } {
        Ok(s) => match f(s) {
            Ok(()) => TpcnStatus::Ok,
            Err(fault) => s.fail(fault.info()),
        },
        Err(status) => status,
    }
}

/// Why a call failed: small enough to pass around, turned into a `TpcnErrorInfo` once, when it is recorded.
#[derive(Clone, Copy, Debug)]
enum Fault {
    Status(TpcnStatus),
    Scene(SceneError),
    Engine(Error),
    Model(ModelError),
    LengthSum { sum: u64, n_points: usize },
    Kind { instance: usize, kind: u32 },
    Index { index: usize, len: usize },
}

impl Fault {
    fn info(&self) -> TpcnErrorInfo {
        match *self {
            Fault::Status(s) => TpcnErrorInfo::new(s),
            Fault::Scene(e) => scene_info(&e),
            Fault::Engine(e) => engine_info(&e),
            Fault::Model(e) => model_info(&e),
            Fault::LengthSum { sum, n_points } => TpcnErrorInfo {
                limit: n_points as i64,
                value: sum as i64,
                ..TpcnErrorInfo::new(TpcnStatus::LengthMismatch)
            }
            .with_message(format_args!("instance lengths sum to {sum}, n_points is {n_points}")),
            Fault::Kind { instance, kind } => TpcnErrorInfo {
                instance: instance as i64,
                value: kind as i64,
                ..TpcnErrorInfo::new(TpcnStatus::InvalidKind)
            }
            .with_message(format_args!("instance {instance}: kind {kind} is not one of TPCN_KIND_*")),
            Fault::Index { index, len } => TpcnErrorInfo {
                limit: len as i64,
                value: index as i64,
                ..TpcnErrorInfo::new(TpcnStatus::IndexOutOfRange)
            }
            .with_message(format_args!("agent index {index}, the prediction has {len} agents")),
        }
    }
}

fn plain(status: TpcnStatus) -> Fault {
    Fault::Status(status)
}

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

/// Bytes of memory an engine needs (exact; `TPCN_ENGINE_SIZE`).
#[no_mangle]
pub extern "C" fn tpcn_engine_size() -> usize {
    size_of::<State>()
}

/// Alignment the engine memory needs, bytes (`TPCN_ENGINE_ALIGN`).
#[no_mangle]
pub extern "C" fn tpcn_engine_align() -> usize {
    align_of::<State>()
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
    let model = model.cast::<u8>();
    // SAFETY: the caller's contract for `model`.
    let result = match unsafe { slice(model, model_len) } {
        Ok(_) if model.is_null() => Err(plain(TpcnStatus::NullPointer)),
        Ok(bytes) => check_model(bytes).map(|_| ()),
        Err(s) => Err(plain(s)),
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

fn check_model(bytes: &[u8]) -> Result<Model<'_>, Fault> {
    let model = Model::from_bytes(bytes).map_err(Fault::Model)?;
    CheckEngine::new().check(&model).map_err(Fault::Engine)?;
    Ok(model)
}

/// Places an engine in `mem` (`mem_len >= tpcn_engine_size()` bytes aligned to `tpcn_engine_align()`), for the
/// model blob `model` (validated here; it is read in place from then on). On success `*engine` is the handle (the
/// address `mem`); on failure `*engine` is NULL, `mem` is untouched and `tpcn_model_check` gives the details of a
/// model error. Initialising memory that holds an engine replaces it.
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
    let (mem, model) = (mem.cast::<u8>(), model.cast::<u8>());
    if engine.is_null() {
        return TpcnStatus::NullPointer;
    }
    if !engine.is_aligned() {
        return TpcnStatus::Misaligned;
    }
    // SAFETY: non-null, aligned, writable by the contract.
    unsafe { engine.write(ptr::null_mut()) };
    // SAFETY: forwarded contract.
    match unsafe { init(mem, mem_len, model, model_len) } {
        Ok(handle) => {
            // SAFETY: as above.
            unsafe { engine.write(handle) };
            TpcnStatus::Ok
        }
        Err(status) => status,
    }
}

/// # Safety
/// As `tpcn_engine_init`.
unsafe fn init(
    mem: *mut u8,
    mem_len: usize,
    model: *const u8,
    model_len: usize,
) -> Result<*mut TpcnEngine, TpcnStatus> {
    if mem.is_null() || model.is_null() {
        return Err(TpcnStatus::NullPointer);
    }
    let p = mem.cast::<State>();
    if !p.is_aligned() {
        return Err(TpcnStatus::Misaligned);
    }
    if mem_len < size_of::<State>() {
        return Err(TpcnStatus::MemoryTooSmall);
    }
    let (m0, m1) = (mem as usize, (mem as usize).saturating_add(size_of::<State>()));
    let (b0, b1) = (model as usize, (model as usize).saturating_add(model_len));
    if b0 < m1 && m0 < b1 {
        return Err(TpcnStatus::Overlap);
    }
    // SAFETY: non-null, byte pointer (always aligned), `model_len` bytes by the contract, which also keeps them
    // valid and unmodified for as long as the engine uses them: that is the `'static` the engine is given.
    let bytes: &'static [u8] = unsafe { slice(model, model_len) }?;
    let model = check_model(bytes).map_err(|f| f.info().status)?;
    // SAFETY: `p` is aligned and valid for `size_of::<State>()` bytes of writes (checked length, contract). After
    // the zeroing the memory holds a valid `State` (ZERO_STATE_IS_VALID), so the reference is to a valid value, and
    // it is the only one (contract: the memory is used for nothing else).
    let s = unsafe {
        ptr::write_bytes(p, 0, 1);
        &mut *p
    };
    s.model.write(model);
    s.last_error = TpcnErrorInfo::new(TpcnStatus::Ok);
    // the magic last: a handle is trusted only once everything else is in place
    s.magic = MAGIC;
    Ok(p.cast::<TpcnEngine>())
}

/// Releases an engine: afterwards the handle is rejected (`TPCN_STATUS_NOT_INITIALIZED`) and the memory (and the
/// blob) may be reused or freed by the caller. Nothing else is freed: the library never owned the memory.
///
/// # Safety
/// `engine` must be NULL or point to engine memory (see `tpcn_engine_init`).
#[no_mangle]
pub unsafe extern "C" fn tpcn_engine_deinit(engine: *mut TpcnEngine) -> TpcnStatus {
    // SAFETY: forwarded contract.
    match unsafe { state(engine) } {
        Ok(s) => {
            s.magic = 0;
            s.has_result = false;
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
        Ok(s) => match unsafe { put(info, s.last_error) } {
            Ok(()) => TpcnStatus::Ok,
            Err(st) => st,
        },
        Err(status) => status,
    }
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
    let f = |s: &mut State| {
        s.scene.clear();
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
    let f = |s: &mut State| {
        let kind = kind_of(kind).ok_or(Fault::Kind { instance: s.scene.instance_count(), kind })?;
        // SAFETY: `x`, `y`, `frame` point to `n` values each (caller's contract), read only during this call.
        let (xs, ys, fs) = unsafe { (slice(x, n), slice(y, n), slice(frame, n)) };
        let (xs, ys, fs) = (xs.map_err(plain)?, ys.map_err(plain)?, fs.map_err(plain)?);
        if !index.is_null() && !index.is_aligned() {
            return Err(plain(TpcnStatus::Misaligned));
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
/// `tpcn_scene_add` after `tpcn_scene_clear`. On error the scene is empty and the error names the instance.
///
/// # Safety
/// `engine`: see `tpcn_engine_init`; `scene` must point to a `tpcn_scene_arrays` whose arrays have the lengths it
/// states.
#[no_mangle]
pub unsafe extern "C" fn tpcn_scene_set(engine: *mut TpcnEngine, scene: *const TpcnSceneArrays) -> TpcnStatus {
    let f = |s: &mut State| {
        if scene.is_null() {
            return Err(plain(TpcnStatus::NullPointer));
        }
        if !scene.is_aligned() {
            return Err(plain(TpcnStatus::Misaligned));
        }
        // SAFETY: non-null, aligned, a readable `tpcn_scene_arrays` (caller's contract); all fields are plain data.
        let a = unsafe { scene.read() };
        // SAFETY: the arrays have the lengths `a` states (caller's contract) and are only read during this call.
        let arrays = unsafe {
            (
                slice(a.kinds, a.n_instances),
                slice(a.tracks, a.n_instances),
                slice(a.lengths, a.n_instances),
                slice(a.x, a.n_points),
                slice(a.y, a.n_points),
                slice(a.frames, a.n_points),
            )
        };
        let (kinds, tracks, lengths) = (arrays.0.map_err(plain)?, arrays.1.map_err(plain)?, arrays.2.map_err(plain)?);
        let (xs, ys, fs) = (arrays.3.map_err(plain)?, arrays.4.map_err(plain)?, arrays.5.map_err(plain)?);
        let total = lengths.iter().try_fold(0usize, |acc, &l| acc.checked_add(l as usize));
        if total != Some(a.n_points) {
            let sum = lengths.iter().map(|&l| l as u64).sum::<u64>();
            return Err(Fault::LengthSum { sum, n_points: a.n_points });
        }
        if let Some(instance) = kinds.iter().position(|&k| kind_of(k as u32).is_none()) {
            return Err(Fault::Kind { instance, kind: kinds.get(instance).copied().unwrap_or(0) as u32 });
        }
        s.scene.clear();
        let mut start = 0usize;
        for ((&k, &track), &len) in kinds.iter().zip(tracks).zip(lengths) {
            let end = start + len as usize;
            let (px, py, pf) = (xs.get(start..end), ys.get(start..end), fs.get(start..end));
            let kind = kind_of(k as u32).unwrap_or(Kind::Agent);
            let r = s.add_instance(kind, track, px.unwrap_or(&[]), py.unwrap_or(&[]), pf.unwrap_or(&[]));
            if let Err(e) = r {
                s.scene.clear();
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
    let f = |s: &mut State| {
        for (p, v) in [(instances, s.scene.instance_count()), (points, s.scene.point_count())] {
            if !p.is_null() {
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
    let f = |s: &mut State| {
        s.has_result = false;
        let base = (s as *const State) as usize;
        // SAFETY: `model` is written by `tpcn_engine_init` before `magic`, and a `State` is only reached through
        // `state()`, which checked `magic`.
        let model = unsafe { s.model.assume_init_ref() };
        let pred = s.engine.predict(model, &s.scene).map_err(Fault::Engine)?;
        let offset = (pred.agents.as_ptr() as usize).wrapping_sub(base);
        let (n, counters) = (pred.agents.len(), pred.counters);
        s.agents_offset = offset;
        s.n_agents = n;
        s.counters = counters;
        s.has_result = true;
        Ok(())
    };
    // SAFETY: forwarded contract.
    unsafe { with_state(engine, f) }
}

/// Number of forecast agents of the last prediction (the target is agent 0).
///
/// # Safety
/// `engine`: see `tpcn_engine_init`; `count` writable.
#[no_mangle]
pub unsafe extern "C" fn tpcn_result_count(engine: *mut TpcnEngine, count: *mut usize) -> TpcnStatus {
    let f = |s: &mut State| {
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
    let f = |s: &mut State| {
        s.agents().map_err(plain)?;
        // SAFETY: writable (caller's contract).
        unsafe { put(counters, TpcnCounters::from(&s.counters)) }.map_err(plain)
    };
    // SAFETY: forwarded contract.
    unsafe { with_state(engine, f) }
}

fn agent_at(s: &State, index: usize) -> Result<&AgentForecast, Fault> {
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
    let f = |s: &mut State| {
        let a = agent_at(s, index)?;
        let v = TpcnAgentView {
            track: a.track,
            instance: a.instance,
            modes: a.modes as u32,
            horizon: HORIZON as u32,
            world: a.world.as_ptr().cast::<f64>(),
            disp: a.disp.as_ptr(),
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
    let f = |s: &mut State| {
        let a = agent_at(s, index)?;
        let mut fc = TpcnForecast {
            track: a.track,
            instance: a.instance,
            modes: a.modes as u32,
            disp: [0.0; TPCN_MAX_MODES],
            world: [[[0.0; 2]; TPCN_HORIZON]; TPCN_MAX_MODES],
        };
        for (d, v) in fc.disp.iter_mut().zip(a.disp()) {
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

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing, clippy::panic)]
#[allow(clippy::undocumented_unsafe_blocks)] // tests: every call passes live, correctly sized buffers
mod tests {
    use super::*;
    use crate::blob::{Precision, TensorSource};
    use crate::config::{Config, MAX_INTERVALS};
    use crate::TensorId;
    use std::collections::BTreeMap;
    use std::sync::Mutex;
    use std::vec;
    use std::vec::Vec;

    /// The Rust API side of the comparisons (static: 14 MB, too large for a test thread's stack).
    static ENGINE: Mutex<Engine> = Mutex::new(Engine::new());
    static SCENE: Mutex<FfiScene> = Mutex::new(Scene::new());

    #[repr(C, align(16))]
    #[derive(Clone, Copy)]
    struct Chunk([u8; 16]);

    /// Engine memory, aligned to 16.
    struct Mem(Vec<Chunk>);
    impl Mem {
        fn new() -> Mem {
            Mem(vec![Chunk([0xA5; 16]); tpcn_engine_size().div_ceil(16) + 1])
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
        std::println!("size_of::<State>() = {} (align {})", size_of::<State>(), align_of::<State>());
        assert_eq!(tpcn_engine_size(), TPCN_ENGINE_SIZE);
        assert_eq!(tpcn_engine_align(), TPCN_ENGINE_ALIGN);
        assert!(tpcn_engine_size() >= size_of::<Engine>() + size_of::<FfiScene>());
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
        assert_eq!(unsafe { tpcn_result_count(e, ptr::null_mut()) }, TpcnStatus::NoResult);
        assert_eq!(unsafe { tpcn_engine_last_error(e, ptr::null_mut()) }, TpcnStatus::NullPointer);
        assert_eq!(unsafe { tpcn_scene_set(e, ptr::null()) }, TpcnStatus::NullPointer);
        // release: the handle is rejected afterwards, twice too
        assert_eq!(unsafe { tpcn_engine_deinit(e) }, TpcnStatus::Ok);
        assert_eq!(unsafe { tpcn_engine_deinit(e) }, TpcnStatus::NotInitialized);
        assert_eq!(unsafe { tpcn_scene_count(e, &mut n, &mut n) }, TpcnStatus::NotInitialized);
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
        let s =
            |k, xp: *const f64, fp: *const i32, n| unsafe { tpcn_scene_add(e, k, 1, xp, xp, fp, n, ptr::null_mut()) };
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
    /// for bit; one engine is reused over many scenes; errors leave no result.
    #[test]
    #[cfg_attr(miri, ignore)] // places the 16 MB engine: over 150 s each under Miri (docs/RELIABILITY.md)
    fn predict_matches_the_rust_api_over_many_scenes() {
        let model_bytes = blob();
        let model = Model::from_bytes(&model_bytes).unwrap();
        let mut mem = Mem::new();
        let e = init(&mut mem, &model_bytes);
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
                };
                assert_eq!(unsafe { tpcn_result_agent(e, i, &mut v) }, TpcnStatus::Ok);
                assert_eq!(
                    (v.track, v.instance, v.modes as usize, v.horizon as usize),
                    (a.track, a.instance, a.modes, 30)
                );
                let world = unsafe { core::slice::from_raw_parts(v.world, a.modes * 60) };
                let disp = unsafe { core::slice::from_raw_parts(v.disp, a.modes) };
                let want_world: Vec<u64> = a.world().iter().flatten().flatten().map(|x| x.to_bits()).collect();
                assert_eq!(world.iter().map(|x| x.to_bits()).collect::<Vec<_>>(), want_world);
                assert_eq!(
                    disp.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
                    a.disp().iter().map(|x| x.to_bits()).collect::<Vec<_>>()
                );
                assert!(disp.windows(2).all(|w| w[0] <= w[1]), "sorted");
                let mut fc = core::mem::MaybeUninit::<TpcnForecast>::uninit();
                assert_eq!(unsafe { tpcn_result_copy(e, i, fc.as_mut_ptr()) }, TpcnStatus::Ok);
                let fc = unsafe { fc.assume_init() };
                assert_eq!((fc.track, fc.instance, fc.modes as usize), (a.track, a.instance, a.modes));
                assert_eq!(
                    fc.world[..a.modes].iter().flatten().flatten().map(|x| x.to_bits()).collect::<Vec<_>>(),
                    want_world
                );
                assert!(fc.world[a.modes..].iter().flatten().flatten().all(|x| *x == 0.0));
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
}

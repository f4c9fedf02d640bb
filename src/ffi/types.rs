//! The types of the header (`include/tpcn.h`): kinds, error details, the scene arrays, counters and forecasts.

use core::ffi::c_char;
use core::fmt::{self, Write as _};

use super::{TpcnStatus, TPCN_HORIZON, TPCN_MAX_MODES};
use crate::output::Counters;
use crate::Kind;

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

pub(super) fn kind_of(v: u32) -> Option<Kind> {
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
    /// A value: the first instance (`SCENE_TWO_TARGETS`, `SCENE_DUPLICATE_TRACK`), needed (capacity), bytes given
    /// (`MODEL_LENGTH`, `MODEL_TOO_SHORT`), version found, computed CRC, dtype code (`MODEL_TENSOR_DTYPE`), offset
    /// of the byte (`MODEL_PADDING`).
    pub value: i64,
    /// The Rust API's message, NUL-terminated, ASCII (e.g. "scene: instance 3 point 7: frame 25 out of range").
    pub message: [c_char; 160],
}

impl TpcnErrorInfo {
    pub(super) fn new(status: TpcnStatus) -> TpcnErrorInfo {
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
        let mut buf = MessageBuf::new(&mut info.message);
        let _ = write!(buf, "{}", text.trim_end_matches('\0'));
        buf.finish();
        info
    }

    /// The message as text (up to its NUL; ASCII by construction).
    pub fn message_text(&self) -> &str {
        let n = self.message.iter().position(|&c| c == 0).unwrap_or(self.message.len());
        // SAFETY: `c_char` (i8 or u8) and `u8` have the same size and alignment and every bit pattern is valid
        // for both; `n <= 160`, inside the array.
        let bytes = unsafe { core::slice::from_raw_parts(self.message.as_ptr().cast::<u8>(), n) };
        core::str::from_utf8(bytes).unwrap_or("")
    }

    pub(super) fn with_message(mut self, args: fmt::Arguments<'_>) -> TpcnErrorInfo {
        self.message = [0; 160];
        let mut buf = MessageBuf::new(&mut self.message);
        let _ = buf.write_fmt(args);
        buf.finish();
        self
    }
}

/// Writes into a fixed C string, always NUL-terminated; a text that does not fit is cut between words and ends
/// with "..." (`finish`), never inside a word.
struct MessageBuf<'a> {
    buf: &'a mut [c_char; 160],
    len: usize,
    /// Some of the text did not fit.
    cut: bool,
}

impl<'a> MessageBuf<'a> {
    fn new(buf: &'a mut [c_char; 160]) -> MessageBuf<'a> {
        MessageBuf { buf, len: 0, cut: false }
    }

    /// If the text was cut: keeps the words before the last space that leaves room for "..." (or, with no such
    /// space, as much as that room), then "..." and the NUL.
    fn finish(self) {
        if !self.cut {
            return;
        }
        const MORE: &[u8] = b"...";
        let room = self.buf.len() - 1 - MORE.len();
        // `buf[room]` is a text byte too (the text filled the buffer), so a space there ends a whole word
        let keep = (1..=room).rev().find(|&i| self.buf.get(i) == Some(&(b' ' as c_char))).unwrap_or(room);
        let tail = self.buf.get_mut(keep..).unwrap_or(&mut []);
        tail.fill(0);
        for (slot, &b) in tail.iter_mut().zip(MORE) {
            *slot = b as c_char;
        }
    }
}

impl fmt::Write for MessageBuf<'_> {
    fn write_str(&mut self, s: &str) -> fmt::Result {
        for b in s.bytes() {
            // keep the last byte for the NUL; non-ASCII bytes become '?' so the text stays valid in any C locale
            if self.len + 1 >= self.buf.len() {
                self.cut = true;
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
    /// Agents of the scene not forecast: every point of theirs was cropped (ABI 4; last, so the fields before
    /// keep their offsets).
    pub agents_not_forecast: u64,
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
            agents_not_forecast: w(c.agents_not_forecast),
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
    /// Probability of each mode (that it is the best of the `modes`: the softmax of the model's score logits),
    /// `modes` floats in the order of `disp` (not sorted by probability; they sum to 1 up to rounding). Never
    /// NULL: all 0 when the model has no mode scores (`tpcn_engine_has_probabilities`).
    pub prob: *const f32,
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
    /// Probability of each mode, in the order of `disp` (as `tpcn_agent_view.prob`): sum 1 over the first
    /// `modes` up to rounding; all 0 when the model has no mode scores (`tpcn_engine_has_probabilities`).
    pub prob: [f32; TPCN_MAX_MODES],
    /// Trajectories in world coordinates, `[mode][t][x, y]`, modes sorted by `disp`.
    pub world: [[[f64; 2]; TPCN_HORIZON]; TPCN_MAX_MODES],
}

/// An engine (opaque): lives in the memory given to `tpcn_engine_init`.
pub struct TpcnEngine {
    _opaque: [u8; 0],
}

/// What an engine kind is (`tpcn_engine_kind_info`) or an initialised engine is (`tpcn_engine_get_info`): its kind,
/// the models it runs, its memory and its capacities.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TpcnEngineInfo {
    /// The `TPCN_ENGINE_*` kind.
    pub kind: super::TpcnEngineKind,
    /// 1 if the kind runs f32 and f16 models as well as int8 ones (`TPCN_ENGINE_ANY`), 0 if int8 models only.
    pub runs_float: u32,
    /// Bytes of engine memory (`tpcn_engine_size_of(kind)`).
    pub size: usize,
    /// Alignment of the engine memory, bytes (`tpcn_engine_align_of(kind)`).
    pub align: usize,
    /// The most points a scene may hold (`tpcn_scene_add` / `tpcn_scene_set`: `TPCN_STATUS_SCENE_TOO_MANY_POINTS`).
    pub scene_max_points: usize,
    /// The most instances a scene may hold (`TPCN_STATUS_SCENE_TOO_MANY_INSTANCES`).
    pub scene_max_instances: usize,
    /// The most points surviving the crop (`tpcn_predict`: `TPCN_STATUS_CAPACITY_POINTS`).
    pub max_points: usize,
    /// The most instances surviving the crop (`TPCN_STATUS_CAPACITY_INSTANCES`).
    pub max_instances: usize,
    /// The most distinct voxels of one block (`TPCN_STATUS_CAPACITY_VOXELS`).
    pub max_voxels: usize,
    /// The most forecast agents, target included (`TPCN_STATUS_CAPACITY_AGENTS`).
    pub max_agents: usize,
    /// The largest model nsample (`TPCN_STATUS_CAPACITY_NSAMPLE`).
    pub max_nsample: usize,
    /// The widest model row, max(8, C, Cb, 2Cm) (`TPCN_STATUS_CAPACITY_WIDTH`).
    pub max_width: usize,
    /// The widest model head (`TPCN_STATUS_CAPACITY_HEAD_WIDTH`).
    pub max_head: usize,
    /// The most activation bits of an int8 model it runs (the blob's `act_bits`): 12, or 8 for
    /// `TPCN_ENGINE_INT8_SMALL`, whose engine stores 8-bit activations (`TPCN_STATUS_MODEL_ACTIVATION_BITS`).
    pub max_act_bits: u32,
}

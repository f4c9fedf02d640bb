//! The engine state in the caller's memory, and the checks every pointer from C passes before it is used.

use core::mem::{align_of, size_of, MaybeUninit};
use core::ptr;

use super::fault::Fault;
use super::types::{TpcnEngine, TpcnEngineInfo, TpcnErrorInfo};
use super::{
    TpcnEngineKind, TpcnStatus, TPCN_ENGINE_ANY, TPCN_ENGINE_INT8, TPCN_ENGINE_INT8_SMALL,
    TPCN_INT8_SCENE_MAX_INSTANCES, TPCN_INT8_SCENE_MAX_POINTS, TPCN_INT8_SMALL_SCENE_MAX_INSTANCES,
    TPCN_INT8_SMALL_SCENE_MAX_POINTS, TPCN_SCENE_MAX_INSTANCES, TPCN_SCENE_MAX_POINTS,
};
use crate::backend::Backend;
use crate::engine::{DEFAULT_HEAD, DEFAULT_NSAMPLE, DEFAULT_WIDTH};
use crate::error::Error;
use crate::output::{AgentForecast, Counters, Prediction};
use crate::scene::SceneError;
use crate::{Engine, Int8Engine, Kind, Model, Point, Scene};

pub(super) const MAGIC: u64 = 0x7470_636e_656e_6732; // "tpcneng2"

/// Points after the crop of the small int8 engine (the firmware's int8-small configuration, docs/EMBEDDED.md).
pub(super) const SMALL_POINTS: usize = 1024;
/// Instances after the crop of the small int8 engine.
pub(super) const SMALL_INSTANCES: usize = 128;
/// Voxels per block of the small int8 engine.
pub(super) const SMALL_VOXELS: usize = 1024;
/// Forecast agents of the small int8 engine.
pub(super) const SMALL_AGENTS: usize = 16;

/// `TPCN_ENGINE_ANY`: every precision, the Argoverse capacities.
pub(super) type AnyState = State<TPCN_SCENE_MAX_POINTS, TPCN_SCENE_MAX_INSTANCES, Engine>;
/// `TPCN_ENGINE_INT8`: int8 models, the Argoverse capacities.
pub(super) type Int8State = State<TPCN_INT8_SCENE_MAX_POINTS, TPCN_INT8_SCENE_MAX_INSTANCES, Int8Engine>;
/// `TPCN_ENGINE_INT8_SMALL`: int8 models, the microcontroller capacities.
pub(super) type Int8SmallState = State<
    TPCN_INT8_SMALL_SCENE_MAX_POINTS,
    TPCN_INT8_SMALL_SCENE_MAX_INSTANCES,
    Int8Engine<
        SMALL_POINTS,
        SMALL_INSTANCES,
        SMALL_VOXELS,
        SMALL_AGENTS,
        DEFAULT_NSAMPLE,
        DEFAULT_WIDTH,
        DEFAULT_HEAD,
        u8,
    >,
>;

/// An engine with the same model capacities (nsample, widths) and minimal buffers: checks a model against
/// `tpcn_model_check` without a kind (the all-precision engine).
pub(super) type CheckEngine = Engine<1, 1, 1, 1, DEFAULT_NSAMPLE, DEFAULT_WIDTH, DEFAULT_HEAD>;

/// What every engine kind's state starts with (`repr(C)`, so at the same offsets in every kind): `magic`, then
/// `kind`, are read before the rest is trusted; the rest does not depend on the kind.
#[repr(C)]
pub(super) struct Common {
    pub(super) magic: u64,
    /// The `TPCN_ENGINE_*` of the state: which `State` the memory holds.
    pub(super) kind: TpcnEngineKind,
    /// Set when `magic` is; the blob bytes are borrowed for the engine's life (the caller's contract).
    pub(super) model: MaybeUninit<Model<'static>>,
    /// A successful prediction is readable (`n_agents`, `agents_offset`, `counters`).
    pub(super) has_result: bool,
    pub(super) n_agents: usize,
    /// Byte offset of the prediction's first agent from the start of the state (an offset rather than a pointer,
    /// so that a state copied elsewhere stays consistent).
    pub(super) agents_offset: usize,
    pub(super) counters: Counters,
    pub(super) last_error: TpcnErrorInfo,
}

/// What `tpcn_engine_init_kind` places in the caller's memory for one engine kind: the common part first
/// (repr(C)), then the scene (`SP` points, `SI` instances) and the engine `E`.
#[repr(C, align(16))]
pub(super) struct State<const SP: usize, const SI: usize, E> {
    pub(super) c: Common,
    pub(super) scene: Scene<SP, SI>,
    pub(super) engine: E,
}

/// Const evaluation validates the final value of a constant: if the all-zero bytes were not a valid state (an
/// enum whose 0 is no variant, a reference, a niche), this would not compile ("constructing invalid value").
/// `tpcn_engine_init_kind` relies on it. Never used at run time, so never emitted.
#[allow(clippy::undocumented_unsafe_blocks, dead_code)]
// SAFETY: evaluated by the compiler only, which rejects an invalid value.
const ZERO_STATE_IS_VALID: (AnyState, Int8State, Int8SmallState) = unsafe { core::mem::zeroed() };

/// The engines of the C ABI's kinds: a model check without an engine and a prediction on any scene.
pub(super) trait FfiEngine {
    /// The capacities `[P, I, V, A, NS, W, H]`.
    const CAPS: [usize; 7];
    /// `Engine::check` without the engine.
    fn fits(model: &Model<'_>) -> Result<(), Error>;
    /// `Engine::predict`.
    fn run<const SP: usize, const SI: usize>(
        &mut self,
        model: &Model<'_>,
        scene: &Scene<SP, SI>,
    ) -> Result<Prediction<'_>, Error>;
}

impl<
        const P: usize,
        const I: usize,
        const V: usize,
        const A: usize,
        const NS: usize,
        const W: usize,
        const H: usize,
        B: Backend<P, V, W, H>,
    > FfiEngine for Engine<P, I, V, A, NS, W, H, B>
{
    const CAPS: [usize; 7] = [P, I, V, A, NS, W, H];

    fn fits(model: &Model<'_>) -> Result<(), Error> {
        Engine::<P, I, V, A, NS, W, H, B>::fits(model)
    }

    fn run<const SP: usize, const SI: usize>(
        &mut self,
        model: &Model<'_>,
        scene: &Scene<SP, SI>,
    ) -> Result<Prediction<'_>, Error> {
        self.predict(model, scene)
    }
}

/// One engine kind: its value, its description (`tpcn_engine_info`) and its model check.
pub(super) trait KindState: Body + Sized {
    const KIND: TpcnEngineKind;
    const INFO: TpcnEngineInfo;
    fn fits(model: &Model<'_>) -> Result<(), Error>;
}

/// The description of a state `T` of scene capacity `scene` (points, instances) and engine capacities `caps`
/// (`FfiEngine::CAPS`).
const fn info_of<T>(
    kind: TpcnEngineKind,
    float: bool,
    scene: [usize; 2],
    caps: [usize; 7],
    bits: u32,
) -> TpcnEngineInfo {
    let [sp, si] = scene;
    let [p, i, v, a, ns, w, h] = caps;
    TpcnEngineInfo {
        kind,
        runs_float: float as u32,
        size: size_of::<T>(),
        align: align_of::<T>(),
        scene_max_points: sp,
        scene_max_instances: si,
        max_points: p,
        max_instances: i,
        max_voxels: v,
        max_agents: a,
        max_nsample: ns,
        max_width: w,
        max_head: h,
        max_act_bits: bits,
    }
}

macro_rules! kind_state {
    ($state:ty, $kind:expr, $float:expr, [$sp:expr, $si:expr], $engine:ty) => {
        impl KindState for $state {
            const KIND: TpcnEngineKind = $kind;
            const INFO: TpcnEngineInfo =
                info_of::<$state>($kind, $float, [$sp, $si], <$engine as FfiEngine>::CAPS, <$engine>::MAX_ACT_BITS);
            fn fits(model: &Model<'_>) -> Result<(), Error> {
                <$engine as FfiEngine>::fits(model)
            }
        }
    };
}

kind_state!(AnyState, TPCN_ENGINE_ANY, true, [TPCN_SCENE_MAX_POINTS, TPCN_SCENE_MAX_INSTANCES], Engine);
kind_state!(
    Int8State,
    TPCN_ENGINE_INT8,
    false,
    [TPCN_INT8_SCENE_MAX_POINTS, TPCN_INT8_SCENE_MAX_INSTANCES],
    Int8Engine
);
kind_state!(
    Int8SmallState,
    TPCN_ENGINE_INT8_SMALL,
    false,
    [TPCN_INT8_SMALL_SCENE_MAX_POINTS, TPCN_INT8_SMALL_SCENE_MAX_INSTANCES],
    Int8Engine<SMALL_POINTS, SMALL_INSTANCES, SMALL_VOXELS, SMALL_AGENTS, DEFAULT_NSAMPLE, DEFAULT_WIDTH, DEFAULT_HEAD, u8>
);

/// The description of engine kind `kind`, if it is one.
pub(super) fn kind_info(kind: TpcnEngineKind) -> Option<TpcnEngineInfo> {
    match kind {
        TPCN_ENGINE_ANY => Some(AnyState::INFO),
        TPCN_ENGINE_INT8 => Some(Int8State::INFO),
        TPCN_ENGINE_INT8_SMALL => Some(Int8SmallState::INFO),
        _ => None,
    }
}

/// What the functions of the C ABI do with an engine of any kind (`state` gives a `&mut dyn Body`).
pub(super) trait Body {
    fn common(&mut self) -> &mut Common;
    fn common_ref(&self) -> &Common;
    fn info(&self) -> TpcnEngineInfo;
    fn scene_clear(&mut self);
    /// Instances and points of the scene.
    fn scene_counts(&self) -> (usize, usize);
    /// Adds one instance of the points `(x[i], y[i], frame[i])` exactly as `Scene::add` would.
    fn add_instance(&mut self, kind: Kind, track: i64, x: &[f64], y: &[f64], f: &[i32]) -> Result<usize, SceneError>;
    /// Predicts the scene; on success the result is readable (`agents`).
    fn predict(&mut self) -> Result<(), Error>;
    /// The agents of the last successful prediction.
    fn agents(&self) -> Result<&[AgentForecast], TpcnStatus>;
}

impl<const SP: usize, const SI: usize, E: FfiEngine> Body for State<SP, SI, E>
where
    State<SP, SI, E>: KindState,
{
    fn common(&mut self) -> &mut Common {
        &mut self.c
    }

    fn common_ref(&self) -> &Common {
        &self.c
    }

    fn info(&self) -> TpcnEngineInfo {
        <Self as KindState>::INFO
    }

    fn scene_clear(&mut self) {
        self.scene.clear();
    }

    fn scene_counts(&self) -> (usize, usize) {
        (self.scene.instance_count(), self.scene.point_count())
    }

    fn add_instance(&mut self, kind: Kind, track: i64, x: &[f64], y: &[f64], f: &[i32]) -> Result<usize, SceneError> {
        let n = x.len().min(y.len()).min(f.len());
        let at = |i: usize| {
            Point::new(
                x.get(i).copied().unwrap_or(0.0),
                y.get(i).copied().unwrap_or(0.0),
                f.get(i).copied().unwrap_or(0),
            )
        };
        self.scene.add_with(kind, track, n, at)
    }

    fn predict(&mut self) -> Result<(), Error> {
        self.c.has_result = false;
        let base = (self as *const Self) as usize;
        // SAFETY: `model` is written by `tpcn_engine_init_kind` before `magic`, and a state is only reached
        // through `state()`, which checked `magic`.
        let model = unsafe { self.c.model.assume_init_ref() };
        let pred = self.engine.run(model, &self.scene)?;
        let offset = (pred.agents.as_ptr() as usize).wrapping_sub(base);
        let (n, counters) = (pred.agents.len(), pred.counters);
        self.c.agents_offset = offset;
        self.c.n_agents = n;
        self.c.counters = counters;
        self.c.has_result = true;
        Ok(())
    }

    fn agents(&self) -> Result<&[AgentForecast], TpcnStatus> {
        if !self.c.has_result {
            return Err(TpcnStatus::NoResult);
        }
        let base = (self as *const Self).cast::<u8>();
        // SAFETY: `agents_offset` and `n_agents` were taken from the slice `Engine::predict` returned, which lies
        // inside `self.engine` (so inside this state, at the same offset wherever the state is); `self.engine` has
        // not been mutated since (`has_result` is cleared before every mutation of the engine). The pointer is
        // derived from `self`, so it has the provenance of the whole state.
        Ok(unsafe {
            let first = base.add(self.c.agents_offset).cast::<AgentForecast>();
            core::slice::from_raw_parts(first, self.c.n_agents)
        })
    }
}

// ---------------------------------------------------------------------------------------------------------------
// Pointer checks
// ---------------------------------------------------------------------------------------------------------------

/// A shared slice over `n` values at `p`: null is allowed only for `n == 0`.
///
/// # Safety
/// If `p` is not null, it must point to `n` initialised values of `T` that are not written during `'a`.
pub(super) unsafe fn slice<'a, T>(p: *const T, n: usize) -> Result<&'a [T], TpcnStatus> {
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

/// [`slice`], its fault naming the argument (`name`, as the header spells it).
///
/// # Safety
/// As [`slice`].
pub(super) unsafe fn arg_slice<'a, T>(name: &'static str, p: *const T, n: usize) -> Result<&'a [T], Fault> {
    // SAFETY: forwarded contract.
    unsafe { slice(p, n) }.map_err(|status| Fault::Arg { status, name, align: align_of::<T>() })
}

/// Checks an out-parameter (`name`, as the header spells it) before anything else is looked at: NULL or
/// misaligned is a fault naming it.
pub(super) fn arg_out<T>(name: &'static str, p: *mut T) -> Result<(), Fault> {
    let status = if p.is_null() {
        TpcnStatus::NullPointer
    } else if !p.is_aligned() {
        TpcnStatus::Misaligned
    } else {
        return Ok(());
    };
    Err(Fault::Arg { status, name, align: align_of::<T>() })
}

/// Writes `v` to an out-parameter.
///
/// # Safety
/// If `p` is not null, it must be valid for a write of `T`.
pub(super) unsafe fn put<T>(p: *mut T, v: T) -> Result<(), TpcnStatus> {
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

/// The state behind a handle, after checking null, alignment, the magic word and the kind.
///
/// # Safety
/// If `e` is not null and aligned, it must point to engine memory: the memory given to `tpcn_engine_init_kind`
/// (at least `tpcn_engine_size_of(kind)` bytes of the engine's kind), or, never initialised, at least 16 readable
/// bytes; and no other reference to them may be alive while the result is (one thread per engine).
pub(super) unsafe fn state<'a>(e: *mut TpcnEngine) -> Result<&'a mut dyn Body, TpcnStatus> {
    let p = e.cast::<Common>();
    if p.is_null() {
        return Err(TpcnStatus::NullPointer);
    }
    if !e.cast::<AnyState>().is_aligned() {
        return Err(TpcnStatus::Misaligned);
    }
    // SAFETY: `p` is non-null and aligned and points to engine memory (caller's contract); `magic` is the first
    // field (repr(C)) and a u64 is valid for any bytes. Volatile: the bytes may be ones Rust never wrote.
    let magic = unsafe { ptr::addr_of!((*p).magic).read_volatile() };
    if magic != MAGIC {
        return Err(TpcnStatus::NotInitialized);
    }
    // SAFETY: as above; `kind` is the second field (bytes 8..12, inside the 16 bytes every engine memory has),
    // written by init before `magic`.
    let kind = unsafe { ptr::addr_of!((*p).kind).read_volatile() };
    // SAFETY (each arm): the magic is written last by `tpcn_engine_init_kind`, after the memory was zeroed (a valid
    // state, see ZERO_STATE_IS_VALID), `kind` set to the state's kind and the model placed, so the memory holds a
    // valid state of that kind, as large as that kind's (caller's contract); exclusivity is the contract.
    match kind {
        // SAFETY: see above.
        TPCN_ENGINE_ANY => Ok(unsafe { &mut *e.cast::<AnyState>() }),
        // SAFETY: see above.
        TPCN_ENGINE_INT8 => Ok(unsafe { &mut *e.cast::<Int8State>() }),
        // SAFETY: see above.
        TPCN_ENGINE_INT8_SMALL => Ok(unsafe { &mut *e.cast::<Int8SmallState>() }),
        // init writes only known kinds: the memory was overwritten
        _ => Err(TpcnStatus::NotInitialized),
    }
}

/// Records `info` as the engine's last error; returns its status.
pub(super) fn fail(s: &mut dyn Body, info: TpcnErrorInfo) -> TpcnStatus {
    let st = info.status;
    s.common().last_error = info;
    st
}

/// Runs `f` on the engine behind `e`, recording an error in `last_error`.
///
/// # Safety
/// As [`state`].
pub(super) unsafe fn with_state(e: *mut TpcnEngine, f: impl FnOnce(&mut dyn Body) -> Result<(), Fault>) -> TpcnStatus {
    // SAFETY: forwarded contract.
    match unsafe { state(e) } {
        Ok(s) => match f(&mut *s) {
            Ok(()) => TpcnStatus::Ok,
            Err(fault) => fail(s, fault.info()),
        },
        Err(status) => status,
    }
}

//! The engine state in the caller's memory, and the checks every pointer from C passes before it is used.

use core::mem::{align_of, size_of, MaybeUninit};
use core::ptr;

use super::fault::Fault;
use super::types::{TpcnEngine, TpcnErrorInfo};
use super::{TpcnStatus, TPCN_SCENE_MAX_INSTANCES, TPCN_SCENE_MAX_POINTS};
use crate::engine::{DEFAULT_HEAD, DEFAULT_NSAMPLE, DEFAULT_WIDTH};
use crate::output::{AgentForecast, Counters};
use crate::scene::SceneError;
use crate::{Engine, Kind, Model, Point, Scene};

pub(super) const MAGIC: u64 = 0x7470_636e_656e_6731; // "tpcneng1"

pub(super) type FfiEngine = Engine;
pub(super) type FfiScene = Scene<TPCN_SCENE_MAX_POINTS, TPCN_SCENE_MAX_INSTANCES>;
/// An engine with the same model capacities (nsample, widths) and minimal buffers: checks a model before the
/// caller's memory is touched.
pub(super) type CheckEngine = Engine<1, 1, 1, 1, DEFAULT_NSAMPLE, DEFAULT_WIDTH, DEFAULT_HEAD>;

/// What `tpcn_engine_init` places in the caller's memory. `magic` is first (repr(C)) so that a handle can be
/// checked before the rest is trusted.
#[repr(C, align(16))]
pub(super) struct State {
    pub(super) magic: u64,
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
    pub(super) scene: FfiScene,
    /// Points of one instance converted from the C arrays (one more than a scene holds: see `add_instance`).
    pub(super) staging: [Point; TPCN_SCENE_MAX_POINTS + 1],
    pub(super) engine: FfiEngine,
}

/// Const evaluation validates the final value of a constant: if the all-zero bytes were not a valid `State` (an
/// enum whose 0 is no variant, a reference, a niche), this would not compile ("constructing invalid value").
/// `tpcn_engine_init` relies on it. Never used at run time, so never emitted.
#[allow(clippy::undocumented_unsafe_blocks, dead_code)]
// SAFETY: evaluated by the compiler only, which rejects an invalid value.
const ZERO_STATE_IS_VALID: State = unsafe { core::mem::zeroed() };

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

/// The state behind a handle, after checking null, alignment and the magic word.
///
/// # Safety
/// If `e` is not null and aligned, it must point to `tpcn_engine_size()` readable bytes, and no other reference to
/// them may be alive while the result is (one thread per engine).
pub(super) unsafe fn state<'a>(e: *mut TpcnEngine) -> Result<&'a mut State, TpcnStatus> {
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
    pub(super) fn fail(&mut self, info: TpcnErrorInfo) -> TpcnStatus {
        let s = info.status;
        self.last_error = info;
        s
    }

    /// The agents of the last successful prediction.
    pub(super) fn agents(&self) -> Result<&[AgentForecast], TpcnStatus> {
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
    pub(super) fn add_instance(
        &mut self,
        kind: Kind,
        track: i64,
        x: &[f64],
        y: &[f64],
        f: &[i32],
    ) -> Result<usize, SceneError> {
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
                            SceneError::CoordinateOutOfRange { point, .. } => {
                                SceneError::CoordinateOutOfRange { instance, point: p(point) }
                            }
                            SceneError::TooFast { point, .. } => SceneError::TooFast { instance, point: p(point) },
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
pub(super) unsafe fn with_state(e: *mut TpcnEngine, f: impl FnOnce(&mut State) -> Result<(), Fault>) -> TpcnStatus {
    // SAFETY: forwarded contract.
    match unsafe { state(e) } {
        Ok(s) => match f(s) {
            Ok(()) => TpcnStatus::Ok,
            Err(fault) => s.fail(fault.info()),
        },
        Err(status) => status,
    }
}

//! A scene in world coordinates, built instance by instance and validated as it is built (MODEL.md section 1).
#![deny(clippy::unwrap_used, clippy::expect_used, clippy::panic, clippy::indexing_slicing)]

use core::fmt;

use crate::config::NOW;

/// The largest accepted `|x|` and `|y|` of a point, metres (docs/ENGINE.md, "Input contract"): 10,000 km, so UTM
/// (northings below 1e7 m) and earth-centred coordinates pass, and f64 keeps better than 2e-9 m at this magnitude.
pub const MAX_COORDINATE: f64 = 1e7;

/// The largest accepted distance between consecutive observed points of one agent (target included), metres per
/// frame of gap (docs/ENGINE.md, "Input contract"): 100 m per frame, 1000 m/s at 10 Hz, 5.5 times the largest step
/// of the 3,000 shared Argoverse 1 sequences (18.1 m in one frame, a tracking glitch).
pub const MAX_STEP: f64 = 100.0;

/// What an instance is (MODEL.md section 1).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum Kind {
    /// The agent to forecast; exactly one per scene, observed at `t = 19`.
    Target = 0,
    /// Any other moving participant.
    Agent = 1,
    /// A lane centerline; every point has `t = 0`.
    Lane = 2,
}

impl Kind {
    /// Target or agent (forecast, with per-frame displacement features).
    pub fn is_agent(self) -> bool {
        self != Kind::Lane
    }
}

/// One observed point: world position (m, f64) and frame (0..=19 for agents, 0 for lanes).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Point {
    /// World x, m.
    pub x: f64,
    /// World y, m.
    pub y: f64,
    /// Frame index.
    pub frame: i32,
}

impl Point {
    /// A point.
    pub const fn new(x: f64, y: f64, frame: i32) -> Point {
        Point { x, y, frame }
    }
}

/// A fault of the scene; instance and point indices are positions in the order they were added.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SceneError {
    /// A coordinate is NaN or infinite.
    NonFinite {
        /// Instance index.
        instance: usize,
        /// Point index within the instance.
        point: usize,
    },
    /// A coordinate beyond [`MAX_COORDINATE`] (`|x|` or `|y|` > 1e7 m).
    CoordinateOutOfRange {
        /// Instance index.
        instance: usize,
        /// Point index within the instance.
        point: usize,
    },
    /// An agent's (or the target's) point farther than [`MAX_STEP`] times the frame gap from its previous point.
    TooFast {
        /// Instance index.
        instance: usize,
        /// Point index within the instance (the later of the two points).
        point: usize,
    },
    /// Two agents (target included) with the same track id; lanes may share ids (docs/ENGINE.md, "Input
    /// contract").
    DuplicateTrack {
        /// The instance index of the first agent with this id.
        first: usize,
        /// The instance index of the second.
        second: usize,
        /// The track id.
        track: i64,
    },
    /// A frame outside 0..=19 (agents) or not 0 (lanes).
    FrameOutOfRange {
        /// Instance index.
        instance: usize,
        /// Point index within the instance.
        point: usize,
        /// The frame.
        frame: i32,
    },
    /// A frame smaller than the previous point's.
    FrameOutOfOrder {
        /// Instance index.
        instance: usize,
        /// Point index within the instance.
        point: usize,
    },
    /// A frame equal to the previous point's.
    FrameDuplicated {
        /// Instance index.
        instance: usize,
        /// Point index within the instance.
        point: usize,
    },
    /// An instance with no point.
    EmptyInstance {
        /// Instance index.
        instance: usize,
    },
    /// No instance is the target.
    NoTarget,
    /// A second target.
    TwoTargets {
        /// The first target's instance index.
        first: usize,
        /// The second target's instance index.
        second: usize,
    },
    /// The target has no point at `t = 19`.
    TargetNotObservedNow {
        /// The target's instance index.
        instance: usize,
    },
    /// More instances than the scene's capacity.
    TooManyInstances {
        /// The instance that did not fit.
        instance: usize,
        /// Capacity.
        capacity: usize,
    },
    /// More points than the scene's capacity.
    TooManyPoints {
        /// The instance being added.
        instance: usize,
        /// The point that did not fit.
        point: usize,
        /// Capacity.
        capacity: usize,
    },
}

impl fmt::Display for SceneError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            SceneError::NonFinite { instance, point } => {
                write!(f, "instance {instance} point {point}: coordinate not finite")
            }
            SceneError::CoordinateOutOfRange { instance, point } => {
                write!(f, "instance {instance} point {point}: coordinate beyond 1e7 m")
            }
            SceneError::TooFast { instance, point } => {
                write!(f, "instance {instance} point {point}: more than 100 m per frame from the previous point")
            }
            SceneError::DuplicateTrack { first, second, track } => {
                write!(f, "instances {first} and {second} are agents with the same track id {track}")
            }
            SceneError::FrameOutOfRange { instance, point, frame } => {
                write!(f, "instance {instance} point {point}: frame {frame} out of range")
            }
            SceneError::FrameOutOfOrder { instance, point } => {
                write!(f, "instance {instance} point {point}: frame earlier than the previous point's")
            }
            SceneError::FrameDuplicated { instance, point } => {
                write!(f, "instance {instance} point {point}: frame equal to the previous point's")
            }
            SceneError::EmptyInstance { instance } => write!(f, "instance {instance} has no point"),
            SceneError::NoTarget => write!(f, "scene has no target"),
            SceneError::TwoTargets { first, second } => {
                write!(f, "instances {first} and {second} are both targets")
            }
            SceneError::TargetNotObservedNow { instance } => {
                write!(f, "target (instance {instance}) not observed at t = 19")
            }
            SceneError::TooManyInstances { instance, capacity } => {
                write!(f, "instance {instance}: more than {capacity} instances")
            }
            SceneError::TooManyPoints { instance, point, capacity } => {
                write!(f, "instance {instance} point {point}: more than {capacity} points")
            }
        }
    }
}

/// One instance as stored.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InstanceInfo {
    /// Kind.
    pub kind: Kind,
    /// Track id.
    pub track: i64,
    /// First point in the scene's point array.
    pub start: u32,
    /// Number of points.
    pub len: u32,
}

const EMPTY_INSTANCE: InstanceInfo = InstanceInfo { kind: Kind::Target, track: 0, start: 0, len: 0 };

/// A scene of at most `P` points and `I` instances (defaults sized for Argoverse scenes, docs/ENGINE.md).
///
/// Reusable: [`Scene::clear`] empties it. [`Scene::add`] checks each instance as it arrives and leaves the scene
/// unchanged on error; [`Scene::validate`] checks what needs the whole scene.
#[derive(Clone, Debug)]
pub struct Scene<const P: usize = 8192, const I: usize = 1024> {
    xy: [[f64; 2]; P],
    frame: [u8; P],
    inst: [InstanceInfo; I],
    n_points: usize,
    n_inst: usize,
    target: Option<usize>,
}

impl<const P: usize, const I: usize> Default for Scene<P, I> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const P: usize, const I: usize> Scene<P, I> {
    /// An empty scene (`const`: usable for a `static`).
    pub const fn new() -> Self {
        Scene { xy: [[0.0; 2]; P], frame: [0; P], inst: [EMPTY_INSTANCE; I], n_points: 0, n_inst: 0, target: None }
    }

    /// Removes every instance.
    pub fn clear(&mut self) {
        self.n_points = 0;
        self.n_inst = 0;
        self.target = None;
    }

    /// Adds an instance; returns its index. Errors name the instance (its would-be index) and point. The checks,
    /// in this order (the first fault wins): instance capacity, no point, a second target, an agent track id
    /// already used by an agent, then per point: not finite, beyond [`MAX_COORDINATE`], frame out of range, out
    /// of order, duplicated, farther than [`MAX_STEP`] per frame from the previous point (agents); then the point
    /// capacity.
    pub fn add(&mut self, kind: Kind, track: i64, points: &[Point]) -> Result<usize, SceneError> {
        self.add_with(kind, track, points.len(), |i| points.get(i).copied().unwrap_or_default())
    }

    /// [`Scene::add`] for the `n` points `at(0), .., at(n - 1)`, without a slice of them (the C ABI reads its
    /// struct-of-arrays input through this: no staging buffer). `at` is called with `i < n` only, possibly more
    /// than once per point.
    pub(crate) fn add_with(
        &mut self,
        kind: Kind,
        track: i64,
        n: usize,
        at: impl Fn(usize) -> Point,
    ) -> Result<usize, SceneError> {
        let instance = self.n_inst;
        if instance >= I {
            return Err(SceneError::TooManyInstances { instance, capacity: I });
        }
        if n == 0 {
            return Err(SceneError::EmptyInstance { instance });
        }
        if kind == Kind::Target {
            if let Some(first) = self.target {
                return Err(SceneError::TwoTargets { first, second: instance });
            }
        }
        if kind.is_agent() {
            let same = self.instances().iter().position(|i| i.kind.is_agent() && i.track == track);
            if let Some(first) = same {
                return Err(SceneError::DuplicateTrack { first, second: instance, track });
            }
        }
        let mut prev: Option<Point> = None;
        for point in 0..n {
            let p = at(point);
            if !(p.x.is_finite() && p.y.is_finite()) {
                return Err(SceneError::NonFinite { instance, point });
            }
            if !(libm::fabs(p.x) <= MAX_COORDINATE && libm::fabs(p.y) <= MAX_COORDINATE) {
                return Err(SceneError::CoordinateOutOfRange { instance, point });
            }
            let ok = if kind.is_agent() { (0..=NOW as i32).contains(&p.frame) } else { p.frame == 0 };
            if !ok {
                return Err(SceneError::FrameOutOfRange { instance, point, frame: p.frame });
            }
            if let (true, Some(q)) = (kind.is_agent(), prev) {
                if p.frame < q.frame {
                    return Err(SceneError::FrameOutOfOrder { instance, point });
                }
                if p.frame == q.frame {
                    return Err(SceneError::FrameDuplicated { instance, point });
                }
                // |x|, |y| <= 1e7 and frames 0..=19: every value here is exact or far from overflow
                let (dx, dy) = (p.x - q.x, p.y - q.y);
                let reach = MAX_STEP * f64::from(p.frame - q.frame);
                if dx * dx + dy * dy > reach * reach {
                    return Err(SceneError::TooFast { instance, point });
                }
            }
            prev = Some(p);
        }
        let start = self.n_points;
        if n > P - start {
            return Err(SceneError::TooManyPoints { instance, point: P - start, capacity: P });
        }
        let dst_xy = self.xy.get_mut(start..start + n).unwrap_or(&mut []);
        let dst_f = self.frame.get_mut(start..start + n).unwrap_or(&mut []);
        for (i, (d, f)) in dst_xy.iter_mut().zip(dst_f.iter_mut()).enumerate() {
            let p = at(i);
            *d = [p.x, p.y];
            *f = p.frame as u8;
        }
        if let Some(slot) = self.inst.get_mut(instance) {
            *slot = InstanceInfo { kind, track, start: start as u32, len: n as u32 };
        }
        self.n_points += n;
        self.n_inst += 1;
        if kind == Kind::Target {
            self.target = Some(instance);
        }
        Ok(instance)
    }

    /// Checks what needs the whole scene: one target, observed at `t = 19`.
    pub fn validate(&self) -> Result<usize, SceneError> {
        let t = self.target.ok_or(SceneError::NoTarget)?;
        let info = self.inst.get(t).ok_or(SceneError::NoTarget)?;
        let last = (info.start + info.len) as usize;
        match self.frame.get(last.wrapping_sub(1)) {
            Some(&NOW) if info.len > 0 => Ok(t),
            _ => Err(SceneError::TargetNotObservedNow { instance: t }),
        }
    }

    /// Number of instances.
    pub fn instance_count(&self) -> usize {
        self.n_inst
    }
    /// Number of points.
    pub fn point_count(&self) -> usize {
        self.n_points
    }
    /// The instances, in the order added.
    pub fn instances(&self) -> &[InstanceInfo] {
        self.inst.get(..self.n_inst).unwrap_or(&[])
    }
    /// World coordinates of an instance's points.
    pub fn xy(&self, info: &InstanceInfo) -> &[[f64; 2]] {
        let (a, n) = (info.start as usize, info.len as usize);
        self.xy.get(a..a + n).unwrap_or(&[])
    }
    /// Frames of an instance's points.
    pub fn frames(&self, info: &InstanceInfo) -> &[u8] {
        let (a, n) = (info.start as usize, info.len as usize);
        self.frame.get(a..a + n).unwrap_or(&[])
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing, clippy::panic)]
mod tests {
    use super::*;

    fn pts(frames: &[i32]) -> [Point; 4] {
        let mut out = [Point::default(); 4];
        for (o, &f) in out.iter_mut().zip(frames) {
            *o = Point::new(f as f64, 0.0, f);
        }
        out
    }

    #[test]
    fn each_fault_has_its_error() {
        let mut s: Scene<8, 3> = Scene::new();
        assert_eq!(s.validate(), Err(SceneError::NoTarget));
        assert_eq!(s.add(Kind::Agent, 1, &[]), Err(SceneError::EmptyInstance { instance: 0 }));
        let bad = [Point::new(0.0, 0.0, 3), Point::new(f64::NAN, 0.0, 4)];
        assert_eq!(s.add(Kind::Agent, 1, &bad), Err(SceneError::NonFinite { instance: 0, point: 1 }));
        let bad = [Point::new(0.0, f64::INFINITY, 3)];
        assert_eq!(s.add(Kind::Agent, 1, &bad), Err(SceneError::NonFinite { instance: 0, point: 0 }));
        assert_eq!(
            s.add(Kind::Agent, 1, &pts(&[0, 20])[..2]),
            Err(SceneError::FrameOutOfRange { instance: 0, point: 1, frame: 20 })
        );
        assert_eq!(
            s.add(Kind::Agent, 1, &pts(&[-1])[..1]),
            Err(SceneError::FrameOutOfRange { instance: 0, point: 0, frame: -1 })
        );
        assert_eq!(
            s.add(Kind::Lane, 1, &pts(&[0, 1])[..2]),
            Err(SceneError::FrameOutOfRange { instance: 0, point: 1, frame: 1 })
        );
        assert_eq!(
            s.add(Kind::Agent, 1, &pts(&[3, 5, 4])[..3]),
            Err(SceneError::FrameOutOfOrder { instance: 0, point: 2 })
        );
        assert_eq!(
            s.add(Kind::Agent, 1, &pts(&[3, 3])[..2]),
            Err(SceneError::FrameDuplicated { instance: 0, point: 1 })
        );
        // nothing was stored by the failed calls
        assert_eq!((s.instance_count(), s.point_count()), (0, 0));
        assert_eq!(s.add(Kind::Target, 7, &pts(&[17, 18])[..2]), Ok(0));
        assert_eq!(s.validate(), Err(SceneError::TargetNotObservedNow { instance: 0 }));
        assert_eq!(s.add(Kind::Target, 8, &pts(&[19])[..1]), Err(SceneError::TwoTargets { first: 0, second: 1 }));
        assert_eq!(s.add(Kind::Lane, 9, &pts(&[0, 0, 0, 0])), Ok(1));
        // 6 of 8 points used: 3 more do not fit, the first that does not is point 2
        assert_eq!(
            s.add(Kind::Agent, 3, &pts(&[1, 2, 3])[..3]),
            Err(SceneError::TooManyPoints { instance: 2, point: 2, capacity: 8 })
        );
        assert_eq!(s.add(Kind::Agent, 3, &pts(&[1, 2])[..2]), Ok(2));
        assert_eq!(
            s.add(Kind::Agent, 3, &pts(&[1])[..1]),
            Err(SceneError::TooManyInstances { instance: 3, capacity: 3 })
        );
        s.clear();
        assert_eq!(s.add(Kind::Target, 7, &pts(&[18, 19])[..2]), Ok(0));
        assert_eq!(s.validate(), Ok(0));
        assert_eq!(s.frames(&s.instances()[0]), &[18, 19]);
        assert_eq!(s.xy(&s.instances()[0]), &[[18.0, 0.0], [19.0, 0.0]]);
    }

    #[test]
    fn coordinates_beyond_1e7_m_are_refused() {
        let mut s: Scene<16, 4> = Scene::new();
        let edge = MAX_COORDINATE; // exactly 1e7 m is accepted
        let beyond = f64::from_bits(edge.to_bits() + 1); // the next f64 above 1e7
        let t = [Point::new(edge, -edge, 18), Point::new(edge, -edge + 50.0, 19)];
        assert_eq!(s.add(Kind::Target, 1, &t), Ok(0));
        let bad = [Point::new(0.0, 0.0, 0), Point::new(0.0, 0.0, 0), Point::new(-beyond, 0.0, 0)];
        assert_eq!(s.add(Kind::Lane, 2, &bad), Err(SceneError::CoordinateOutOfRange { instance: 1, point: 2 }));
        let bad = [Point::new(0.0, 1e300, 4)];
        assert_eq!(s.add(Kind::Agent, 3, &bad), Err(SceneError::CoordinateOutOfRange { instance: 1, point: 0 }));
        // finiteness is checked first
        let bad = [Point::new(1e300, f64::NAN, 4)];
        assert_eq!(s.add(Kind::Agent, 3, &bad), Err(SceneError::NonFinite { instance: 1, point: 0 }));
        assert_eq!((s.instance_count(), s.point_count()), (1, 2));
        let msg = std::format!("{}", SceneError::CoordinateOutOfRange { instance: 1, point: 2 });
        assert_eq!(msg, "instance 1 point 2: coordinate beyond 1e7 m");
    }

    #[test]
    fn steps_beyond_100_m_per_frame_are_refused() {
        let mut s: Scene<16, 4> = Scene::new();
        // frames 3 and 5 (gap 2): (120, 160) is exactly 200 m away, accepted; 1 mm more is refused
        let ok = [Point::new(0.0, 0.0, 3), Point::new(120.0, 160.0, 5)];
        assert_eq!(s.add(Kind::Agent, 1, &ok), Ok(0));
        let bad =
            [Point::new(0.0, 0.0, 1), Point::new(1.0, 0.0, 2), Point::new(1.0, 0.0, 3), Point::new(1.0, 200.001, 5)];
        assert_eq!(s.add(Kind::Agent, 2, &bad), Err(SceneError::TooFast { instance: 1, point: 3 }));
        // the target too: 1e6 m in one frame
        let bad = [Point::new(0.0, 0.0, 18), Point::new(1e6, 0.0, 19)];
        assert_eq!(s.add(Kind::Target, 3, &bad), Err(SceneError::TooFast { instance: 1, point: 1 }));
        // lanes have no speed: points 5 km apart are fine
        assert_eq!(s.add(Kind::Lane, 4, &[Point::new(0.0, 0.0, 0), Point::new(5000.0, 0.0, 0)]), Ok(1));
        assert_eq!((s.instance_count(), s.point_count()), (2, 4));
        let msg = std::format!("{}", SceneError::TooFast { instance: 1, point: 3 });
        assert_eq!(msg, "instance 1 point 3: more than 100 m per frame from the previous point");
    }

    #[test]
    fn duplicate_agent_track_ids_are_refused_lanes_may_share() {
        let mut s: Scene<16, 8> = Scene::new();
        let one = |f: i32| [Point::new(0.0, 0.0, f)];
        assert_eq!(s.add(Kind::Agent, 7, &one(3)), Ok(0));
        assert_eq!(s.add(Kind::Lane, 7, &one(0)), Ok(1)); // a lane may reuse an agent's id
        assert_eq!(s.add(Kind::Lane, 7, &one(0)), Ok(2)); // and another lane's
        assert_eq!(s.add(Kind::Agent, 7, &one(4)), Err(SceneError::DuplicateTrack { first: 0, second: 3, track: 7 }));
        assert_eq!(s.add(Kind::Target, 7, &one(19)), Err(SceneError::DuplicateTrack { first: 0, second: 3, track: 7 }));
        assert_eq!(s.add(Kind::Target, -7, &one(19)), Ok(3));
        assert_eq!(s.add(Kind::Agent, -7, &one(5)), Err(SceneError::DuplicateTrack { first: 3, second: 4, track: -7 }));
        assert_eq!((s.instance_count(), s.point_count()), (4, 4));
        let msg = std::format!("{}", SceneError::DuplicateTrack { first: 3, second: 4, track: -7 });
        assert_eq!(msg, "instances 3 and 4 are agents with the same track id -7");
    }
}

//! MODEL.md section 2: scene frame, heading rule, rotation, raw features, crop, instance indices, input features.
#![deny(clippy::unwrap_used, clippy::expect_used, clippy::panic, clippy::indexing_slicing)]

use crate::config::{IN_FEATURES, NOW};
use crate::error::{Error, Resource};
use crate::scene::{Kind, Scene};

/// Minimum distance of the heading point from the origin, m (MODEL.md 2.2).
pub const HEADING_MIN_DIST: f64 = 0.5;

/// The scene's local frame: origin and rotation (f64).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Frame {
    /// World position of the target at `t = 19`.
    pub origin: [f64; 2],
    /// cos of the heading.
    pub c: f64,
    /// sin of the heading.
    pub s: f64,
}

impl Frame {
    /// The identity frame at the world origin.
    pub const IDENTITY: Frame = Frame { origin: [0.0, 0.0], c: 1.0, s: 0.0 };

    /// MODEL.md 2.1-2.3 from the target's points (world, frames strictly increasing, the last at `t = 19`).
    pub fn of_target(xy: &[[f64; 2]]) -> Frame {
        let Some((&o, earlier)) = xy.split_last() else {
            return Frame::IDENTITY;
        };
        let mut h = None;
        for q in earlier.iter().rev() {
            let d = [o[0] - q[0], o[1] - q[1]];
            if libm::sqrt(d[0] * d[0] + d[1] * d[1]) >= HEADING_MIN_DIST {
                h = Some(d);
                break;
            }
        }
        match h {
            None => Frame { origin: o, c: 1.0, s: 0.0 },
            Some(h) => {
                let n = libm::sqrt(h[0] * h[0] + h[1] * h[1]);
                if n.is_finite() {
                    return Frame { origin: o, c: h[0] / n, s: h[1] / n };
                }
                // |h| overflows f64 (coordinates beyond 1e154 m): normalise a scaled copy; if `h` itself is not
                // finite (the difference overflowed) fall back to the world axes (RELIABILITY.md)
                let m = libm::fabs(h[0]).max(libm::fabs(h[1]));
                let g = [h[0] / m, h[1] / m];
                let n = libm::sqrt(g[0] * g[0] + g[1] * g[1]);
                if m.is_finite() && n.is_finite() && n > 0.0 {
                    Frame { origin: o, c: g[0] / n, s: g[1] / n }
                } else {
                    Frame { origin: o, c: 1.0, s: 0.0 }
                }
            }
        }
    }

    /// World -> local (f64 arithmetic, then f32).
    #[inline]
    pub fn to_local(&self, p: [f64; 2]) -> [f32; 2] {
        let d = [p[0] - self.origin[0], p[1] - self.origin[1]];
        let lx = self.c * d[0] + self.s * d[1];
        let ly = -self.s * d[0] + self.c * d[1];
        [lx as f32, ly as f32]
    }

    /// Local f32 -> world f64.
    #[inline]
    pub fn to_world(&self, l: [f32; 2]) -> [f64; 2] {
        let (lx, ly) = (l[0] as f64, l[1] as f64);
        [self.origin[0] + (self.c * lx - self.s * ly), self.origin[1] + (self.s * lx + self.c * ly)]
    }
}

/// A surviving instance (canonical order).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Instance {
    /// First point (index into the per-point arrays).
    pub start: u32,
    /// Number of surviving points (>= 1).
    pub len: u32,
    /// Kind.
    pub kind: Kind,
    /// Index of the instance in the scene.
    pub source: u32,
    /// Track id.
    pub track: i64,
}

impl Instance {
    /// Placeholder.
    pub const EMPTY: Instance = Instance { start: 0, len: 0, kind: Kind::Target, source: 0, track: 0 };
    /// Point index range.
    pub fn range(&self) -> core::ops::Range<usize> {
        self.start as usize..(self.start + self.len) as usize
    }
}

/// The per-point and per-instance outputs of preprocessing, in the engine's buffers (the input features go to a
/// callback of [`run`]: each backend stores them in its own format).
pub struct Points<'a> {
    /// Local positions (f32).
    pub pos: &'a mut [[f32; 2]],
    /// Instance index of each point.
    pub ins: &'a mut [u32],
    /// Key frame of each point.
    pub kt: &'a mut [u8],
    /// Surviving instances.
    pub inst: &'a mut [Instance],
}

/// Counts of a preprocessed scene.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct Counts {
    /// Points kept.
    pub points: usize,
    /// Points removed by the crop.
    pub cropped: usize,
    /// Instances kept.
    pub instances: usize,
}

/// Raw feature (MODEL.md 2.4) of point `k` of an instance with local positions `loc(.)` and frames.
pub(crate) fn raw_feature(
    kind: Kind,
    k: usize,
    n: usize,
    loc: impl Fn(usize) -> [f32; 2],
    frame: impl Fn(usize) -> u8,
) -> [f32; 2] {
    if n < 2 {
        return [0.0, 0.0];
    }
    if kind.is_agent() {
        if k == 0 {
            return [0.0, 0.0];
        }
        let (p, q) = (loc(k), loc(k - 1));
        let dt = (frame(k) as f32) - (frame(k - 1) as f32);
        let d = [(p[0] - q[0]) / dt, (p[1] - q[1]) / dt];
        // a neighbour beyond f32 range (> 3.4e38 m from the origin) gives no displacement (RELIABILITY.md)
        if d[0].is_finite() && d[1].is_finite() {
            d
        } else {
            [0.0, 0.0]
        }
    } else {
        let (a, b) = if k + 1 < n { (k, k + 1) } else { (k - 1, k) };
        let (p, q) = (loc(a), loc(b));
        let seg = [q[0] - p[0], q[1] - p[1]];
        let norm = libm::sqrtf(seg[0] * seg[0] + seg[1] * seg[1]);
        if norm > 0.0 && norm.is_finite() {
            [seg[0] / norm, seg[1] / norm]
        } else {
            [0.0, 0.0]
        }
    }
}

/// Runs MODEL.md section 2 on a validated scene whose target is instance `target`; the input features (MODEL.md
/// 2.7) of surviving point `i` go to `feat(i, features)`, in point order.
pub fn run<const SP: usize, const SI: usize>(
    scene: &Scene<SP, SI>,
    target: usize,
    crop: f32,
    out: Points<'_>,
    mut feat: impl FnMut(usize, &[f32; IN_FEATURES]),
) -> Result<(Frame, Counts), Error> {
    let infos = scene.instances();
    let frame = infos.get(target).map_or(Frame::IDENTITY, |t| Frame::of_target(scene.xy(t)));
    let cap_p = out.pos.len().min(out.ins.len()).min(out.kt.len());
    let cap_i = out.inst.len();
    let mut counts = Counts::default();
    for (si, info) in infos.iter().enumerate() {
        let xy = scene.xy(info);
        let fr = scene.frames(info);
        let n = xy.len();
        let loc = |k: usize| xy.get(k).map_or([0.0, 0.0], |p| frame.to_local(*p));
        let frm = |k: usize| fr.get(k).copied().unwrap_or(0);
        let start = counts.points;
        let ins = counts.instances as u32;
        for k in 0..n {
            let l = loc(k);
            if !(libm::fabsf(l[0]) <= crop && libm::fabsf(l[1]) <= crop) {
                counts.cropped += 1;
                continue;
            }
            let i = counts.points;
            if i >= cap_p {
                return Err(Error::Capacity { resource: Resource::Points, capacity: cap_p, needed: cap_p + 1 });
            }
            let raw = raw_feature(info.kind, k, n, loc, frm);
            let t = if info.kind.is_agent() { frm(k) } else { 0 };
            let mut f = [0.0f32; IN_FEATURES];
            f[0] = l[0] / crop;
            f[1] = l[1] / crop;
            f[2] = raw[0];
            f[3] = raw[1];
            if info.kind.is_agent() {
                f[4] = (t as f32 - NOW as f32) / NOW as f32;
            }
            match info.kind {
                Kind::Target => f[5] = 1.0,
                Kind::Agent => f[6] = 1.0,
                Kind::Lane => f[7] = 1.0,
            }
            if let Some(p) = out.pos.get_mut(i) {
                *p = l;
            }
            feat(i, &f);
            if let Some(v) = out.ins.get_mut(i) {
                *v = ins;
            }
            if let Some(v) = out.kt.get_mut(i) {
                *v = t;
            }
            counts.points += 1;
        }
        let kept = counts.points - start;
        if kept > 0 {
            let slot = out.inst.get_mut(counts.instances).ok_or(Error::Capacity {
                resource: Resource::Instances,
                capacity: cap_i,
                needed: cap_i + 1,
            })?;
            *slot = Instance {
                start: start as u32,
                len: kept as u32,
                kind: info.kind,
                source: si as u32,
                track: info.track,
            };
            counts.instances += 1;
        }
    }
    Ok((frame, counts))
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing, clippy::panic)]
mod tests {
    use super::*;
    use crate::scene::Point;

    #[test]
    fn heading_rule_and_fallback() {
        // the t=18 point is 0.3 m behind (jitter), t=17 is 1 m behind at 45 degrees below: heading from t=17
        let f = Frame::of_target(&[[9.0, 11.0], [9.7, 11.7], [10.0, 12.0]]);
        assert_eq!(f.origin, [10.0, 12.0]);
        let r = core::f64::consts::FRAC_1_SQRT_2;
        assert!((f.c - r).abs() < 1e-15 && (f.s - r).abs() < 1e-15);
        // exactly 0.5 m counts
        let f = Frame::of_target(&[[0.0, -0.5], [0.0, 0.0]]);
        assert_eq!((f.c, f.s), (0.0, 1.0));
        // stationary and single point: world axes
        assert_eq!(
            Frame::of_target(&[[1.0, 1.0], [1.2, 1.0], [1.0, 1.1]]),
            Frame { origin: [1.0, 1.1], c: 1.0, s: 0.0 }
        );
        assert_eq!(Frame::of_target(&[[3.0, 4.0]]), Frame { origin: [3.0, 4.0], c: 1.0, s: 0.0 });
    }

    #[test]
    fn rotation_and_back() {
        // heading along +y: a world point 2 m ahead (+y) is local (2, 0); 1 m to the -x side is local left (0, 1)
        let f = Frame { origin: [5.0, 5.0], c: 0.0, s: 1.0 };
        assert_eq!(f.to_local([5.0, 7.0]), [2.0, 0.0]);
        assert_eq!(f.to_local([4.0, 5.0]), [0.0, 1.0]);
        assert_eq!(f.to_world([2.0, 0.0]), [5.0, 7.0]);
        let g = Frame { origin: [1.0, -2.0], c: 0.6, s: 0.8 };
        let l = g.to_local([4.0, 2.0]); // d = (3, 4): lx = 1.8 + 3.2 = 5, ly = -2.4 + 2.4 = 0
        assert!((l[0] - 5.0).abs() < 1e-6 && l[1].abs() < 1e-6);
    }

    #[test]
    fn features_crop_and_indices() {
        let mut s: Scene<16, 4> = Scene::new();
        // target moving +x at 1 m/frame with a missing frame: frames 16, 18, 19 at x = -3, -1, 0
        s.add(Kind::Target, 1, &[Point::new(-3.0, 0.0, 16), Point::new(-1.0, 0.0, 18), Point::new(0.0, 0.0, 19)])
            .unwrap();
        // lane entirely outside the crop: disappears
        s.add(Kind::Lane, 2, &[Point::new(60.0, 0.0, 0), Point::new(61.0, 0.0, 0)]).unwrap();
        // lane: (0,10) -> (3,14) -> (3,14) -> (48, 14) -> (48.5, 14): features (0.6,0.8), (0,0) zero segment,
        // (1,0), (1,0) last uses the previous segment, and the last point is cropped (48.5 > 48)
        s.add(
            Kind::Lane,
            3,
            &[
                Point::new(0.0, 10.0, 0),
                Point::new(3.0, 14.0, 0),
                Point::new(3.0, 14.0, 0),
                Point::new(48.0, 14.0, 0),
                Point::new(48.5, 14.0, 0),
            ],
        )
        .unwrap();
        // agent at y = -48 exactly (inclusive boundary) and y = -48.001
        s.add(Kind::Agent, 4, &[Point::new(0.0, -48.001, 0), Point::new(0.0, -48.0, 10)]).unwrap();
        let mut pos = [[0.0f32; 2]; 16];
        let mut feat = [[0.0f32; 8]; 16];
        let mut ins = [0u32; 16];
        let mut kt = [0u8; 16];
        let mut inst = [Instance::EMPTY; 4];
        let t = s.validate().unwrap();
        let (frame, c) =
            run(&s, t, 48.0, Points { pos: &mut pos, ins: &mut ins, kt: &mut kt, inst: &mut inst }, |i, f| {
                feat[i] = *f;
            })
            .unwrap();
        assert_eq!((frame.c, frame.s), (1.0, 0.0));
        assert_eq!(c, Counts { points: 8, cropped: 4, instances: 3 });
        assert_eq!(feat[0], [-3.0 / 48.0, 0.0, 0.0, 0.0, -3.0f32 / 19.0, 1.0, 0.0, 0.0]);
        assert_eq!(feat[1], [-1.0 / 48.0, 0.0, 1.0, 0.0, (-1.0f32 / 19.0), 1.0, 0.0, 0.0]);
        assert_eq!(feat[2], [0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 0.0, 0.0]);
        assert_eq!(feat[3], [0.0, 10.0 / 48.0, 0.6, 0.8, 0.0, 0.0, 0.0, 1.0]);
        assert_eq!(feat[4][2..4], [0.0, 0.0]);
        assert_eq!(feat[5][2..4], [1.0, 0.0]);
        assert_eq!(feat[6][..4], [1.0, 14.0 / 48.0, 1.0, 0.0]);
        // the agent's first point is cropped but its feature still comes from the uncropped instance
        let dy = (-48.0f32 - (-48.001f64 as f32)) / 10.0;
        assert_eq!(feat[7], [0.0, -1.0, 0.0, dy, -9.0 / 19.0, 0.0, 1.0, 0.0]);
        assert_eq!(ins[..8], [0, 0, 0, 1, 1, 1, 1, 2]);
        assert_eq!(kt[..8], [16, 18, 19, 0, 0, 0, 0, 10]);
        assert_eq!(inst[1], Instance { start: 3, len: 4, kind: Kind::Lane, source: 2, track: 3 });
        assert_eq!(inst[2].source, 3);
    }
}

//! From simulated ground truth to a dataset scene: target choice, map cut, sensor range, tracking noise, missing
//! frames, world placement.

use super::geom::{dot, heading, sub, Polyline, V2};
use super::network::Network;
use super::params as P;
use super::rng::Rng;
use super::traffic::{Traffic, FRAMES};
use crate::dataset::{Instance, Kind, Point, Scene, HISTORY};

/// Track id of the first lane instance (lanes count up from here).
pub const LANE_TRACK_BASE: i64 = 1_000_000;

/// Choose the target among the vehicles present at all 50 frames; `None` when no vehicle qualifies.
fn choose_target(traffic: &Traffic, rng: &mut Rng) -> Option<usize> {
    let mut cand = Vec::new();
    let mut weight = Vec::new();
    let now = HISTORY as usize - 1;
    for (i, t) in traffic.tracks.iter().enumerate() {
        if !t.driven || t.pose.iter().any(Option::is_none) {
            continue;
        }
        let pos: Vec<V2> = t.pose.iter().map(|p| p.map_or([0.0, 0.0], |q| q.0)).collect();
        let hist: f64 = pos[..=now].windows(2).map(|w| super::geom::norm(sub(w[1], w[0]))).sum();
        if hist < P::TARGET_MIN_HISTORY || super::geom::norm(pos[now]) > P::TARGET_RADIUS {
            continue;
        }
        let h0 = t.pose[now].map_or(0.0, |q| heading(q.1));
        let h1 = t.pose[FRAMES - 1].map_or(0.0, |q| heading(q.1));
        let mut dh = (h1 - h0).abs();
        if dh > core::f64::consts::PI {
            dh = 2.0 * core::f64::consts::PI - dh;
        }
        let w = if dh > 30.0 * core::f64::consts::PI / 180.0 {
            P::TARGET_W_TURN
        } else if t.lane_change[10..].iter().any(|&b| b) {
            P::TARGET_W_LANE_CHANGE
        } else {
            1.0
        };
        cand.push(i);
        weight.push(w);
    }
    if cand.is_empty() {
        return None;
    }
    Some(cand[rng.weighted(&weight)])
}

/// Which frames of a non-target track are reported (before the sensor range is applied).
fn dropout(rng: &mut Rng) -> [bool; FRAMES] {
    let mut keep = [true; FRAMES];
    if rng.chance(P::LATE_START_P) {
        let first = rng.int(1, HISTORY as usize - 1);
        keep[..first].iter_mut().for_each(|k| *k = false);
    }
    if rng.chance(P::EARLY_END_P) {
        let last = rng.int(10, FRAMES - 2);
        keep[last + 1..].iter_mut().for_each(|k| *k = false);
    }
    if rng.chance(P::OCCLUSION_P) {
        let start = rng.int(0, FRAMES - 1);
        let len = rng.int(P::OCCLUSION_LEN.0, P::OCCLUSION_LEN.1);
        keep[start..(start + len).min(FRAMES)].iter_mut().for_each(|k| *k = false);
    }
    for k in keep.iter_mut() {
        if rng.chance(P::MISS_P) {
            *k = false;
        }
    }
    keep
}

/// Build the scene, or `None` when no vehicle can be the target.
pub fn assemble(net: &Network, traffic: &Traffic, rng: &mut Rng, id: i64, name: String) -> Option<Scene> {
    let ti = choose_target(traffic, rng)?;
    let now = HISTORY as usize - 1;
    let (origin, h) = traffic.tracks[ti].pose[now]?;
    let local = |p: V2| -> V2 {
        let d = sub(p, origin);
        [dot(d, h), -h[1] * d[0] + h[0] * d[1]]
    };
    let inside = |p: V2, half: f64| {
        let l = local(p);
        l[0].abs() <= half && l[1].abs() <= half
    };
    let theta = rng.uni(0.0, 2.0 * core::f64::consts::PI);
    let (c, s) = (libm::cos(theta), libm::sin(theta));
    let off = [rng.uni(P::WORLD_X.0, P::WORLD_X.1), rng.uni(P::WORLD_Y.0, P::WORLD_Y.1)];
    let world =
        |p: V2, frame: i32| Point { x: off[0] + (c * p[0] - s * p[1]), y: off[1] + (s * p[0] + c * p[1]), frame };
    let sigma = rng.uni(P::NOISE_SIGMA.0, P::NOISE_SIGMA.1);
    let noisy = |rng: &mut Rng, p: V2| -> V2 { [p[0] + sigma * rng.normal(), p[1] + sigma * rng.normal()] };

    let mut instances = Vec::new();
    // Target: every frame.
    {
        let t = &traffic.tracks[ti];
        let mut pts = Vec::new();
        let mut fut = Vec::new();
        for (f, pose) in t.pose.iter().enumerate() {
            let (p, _) = (*pose)?;
            let q = world(noisy(rng, p), f as i32);
            if f < HISTORY as usize {
                pts.push(q);
            } else {
                fut.push(q);
            }
        }
        instances.push(Instance { kind: Kind::Target, track: t.id, points: pts, future: fut });
    }
    for (i, t) in traffic.tracks.iter().enumerate() {
        if i == ti {
            continue;
        }
        let keep = dropout(rng);
        let mut pts = Vec::new();
        let mut fut = Vec::new();
        for (f, pose) in t.pose.iter().enumerate() {
            let Some((p, _)) = *pose else { continue };
            if !keep[f] {
                continue;
            }
            if f < HISTORY as usize {
                if inside(p, P::SENSOR_HALF) {
                    pts.push(world(noisy(rng, p), f as i32));
                }
            } else {
                fut.push(world(noisy(rng, p), f as i32));
            }
        }
        if !pts.is_empty() {
            instances.push(Instance { kind: Kind::Agent, track: t.id, points: pts, future: fut });
        }
    }
    // Lanes: the parts inside the map square, cut into segments of at most SEGMENT_MAX, ~1 m point spacing.
    let mut lane_track = LANE_TRACK_BASE;
    for lane in &net.lanes {
        let pts = &lane.line.pts;
        let mut k = 0;
        while k < pts.len() {
            if !inside(pts[k], P::MAP_HALF) {
                k += 1;
                continue;
            }
            let start = k;
            while k < pts.len() && inside(pts[k], P::MAP_HALF) {
                k += 1;
            }
            let run = Polyline::new(pts[start..k].to_vec());
            let len = run.length();
            if len < P::LANE_POINT_STEP {
                continue;
            }
            let n = (len / P::SEGMENT_MAX).ceil().max(1.0) as usize;
            for j in 0..n {
                let (a, b) = (len * j as f64 / n as f64, len * (j + 1) as f64 / n as f64);
                let points = run.resample(a, b, P::LANE_POINT_STEP).into_iter().map(|p| world(p, 0)).collect();
                instances.push(Instance { kind: Kind::Lane, track: lane_track, points, future: Vec::new() });
                lane_track += 1;
            }
        }
    }
    Some(Scene { id, name, instances })
}

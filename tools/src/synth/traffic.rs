//! Microscopic traffic: vehicles follow lane routes with IDM car following, obey signals and stop signs, slow down
//! for turns and change lanes (mandatory to reach a turn lane, or discretionary); parked cars and pedestrians.

use super::geom::{add, lerp, right, scale, Polyline, V2};
use super::network::{Control, Light, Movement, Network, REF_STEP};
use super::params as P;
use super::rng::Rng;

/// Frames per scene (20 observed + 30 future).
pub const FRAMES: usize = 50;

/// Where a path piece takes its geometry from.
#[derive(Clone, Copy, Debug)]
enum Geom {
    /// A network lane.
    Lane(usize),
    /// The vehicle's own lane-change curve.
    Own,
}

/// A piece of a vehicle's path: path arc length `s0..s1` runs along `geom` from station `g0` and occupies lane
/// `key` from station `k0` (what other vehicles see when they look for a leader).
#[derive(Clone, Copy, Debug)]
struct Piece {
    geom: Geom,
    g0: f64,
    key: usize,
    k0: f64,
    s0: f64,
    s1: f64,
    cap: f64,
    lane_change: bool,
}

/// Driver and vehicle parameters.
#[derive(Clone, Copy, Debug)]
struct Driver {
    v0: f64,
    a: f64,
    b: f64,
    headway: f64,
    jam: f64,
    length: f64,
}

fn driver(rng: &mut Rng, limit: f64) -> Driver {
    let v0 = if rng.chance(P::SLOW_P) {
        rng.uni(P::SLOW_SPEED.0, P::SLOW_SPEED.1)
    } else {
        limit * rng.uni(P::SPEED_FACTOR.0, P::SPEED_FACTOR.1)
    };
    let length = if rng.chance(P::TRUCK_P) {
        rng.uni(P::TRUCK_LENGTH.0, P::TRUCK_LENGTH.1)
    } else {
        rng.uni(P::CAR_LENGTH.0, P::CAR_LENGTH.1)
    };
    Driver {
        v0,
        a: rng.uni(P::IDM_A.0, P::IDM_A.1),
        b: rng.uni(P::IDM_B.0, P::IDM_B.1),
        headway: rng.uni(P::IDM_T.0, P::IDM_T.1),
        jam: rng.uni(P::IDM_S0.0, P::IDM_S0.1),
        length,
    }
}

struct Vehicle {
    d: Driver,
    pieces: Vec<Piece>,
    own: Polyline,
    stops: Vec<(f64, Control)>,
    next_stop: usize,
    wait: Option<f64>,
    s: f64,
    v: f64,
    cursor: usize,
    alive: bool,
    track: usize,
    /// Decided to enter the coming connector (others treat it as occupied).
    committed: bool,
}

/// A vehicle about to enter an intersection connector.
#[derive(Clone, Copy, Debug)]
struct Approach {
    /// The connector.
    conn: usize,
    /// Distance from the vehicle's front to the end of its lane, m.
    dist: f64,
    /// Has priority (straight or right on green, or on an uncontrolled main road).
    major: bool,
}

impl Vehicle {
    /// Append geometry stations `g.0..g.1` of `geom` occupying lane `key.0` from station `key.1`.
    fn push(&mut self, geom: Geom, g: (f64, f64), key: (usize, f64), cap: f64, lane_change: bool) {
        if g.1 > g.0 {
            let s0 = self.end();
            let (g0, k0) = (g.0, key.1);
            self.pieces.push(Piece { geom, g0, key: key.0, k0, s0, s1: s0 + (g.1 - g.0), cap, lane_change });
        }
    }
    fn end(&self) -> f64 {
        self.pieces.last().map_or(0.0, |p| p.s1)
    }
    fn advance_cursor(&mut self) {
        while self.cursor + 1 < self.pieces.len() && self.s >= self.pieces[self.cursor].s1 {
            self.cursor += 1;
        }
    }
    fn pose(&self, net: &Network) -> (V2, V2, bool) {
        let p = self.pieces[self.cursor];
        let g = p.g0 + (self.s - p.s0);
        let line = match p.geom {
            Geom::Lane(l) => &net.lanes[l].line,
            Geom::Own => &self.own,
        };
        let (pos, tan) = line.eval(g);
        (pos, tan, p.lane_change)
    }
    /// Current lane key and station on it.
    fn key_station(&self) -> (usize, f64) {
        let p = self.pieces[self.cursor];
        (p.key, p.k0 + (self.s - p.s0))
    }
}

/// One agent's ground truth over the 50 frames.
#[derive(Clone, Debug)]
pub struct Track {
    /// Track id (vehicles: creation order; parked cars 100000 + i; pedestrians 200000 + i).
    pub id: i64,
    /// Position and unit heading at each frame where the agent exists.
    pub pose: Vec<Option<(V2, V2)>>,
    /// Frames where the vehicle is inside a lane change.
    pub lane_change: Vec<bool>,
    /// A vehicle driven by the simulation (not parked, not a pedestrian).
    pub driven: bool,
}

/// Index of the first point of `line` at or beyond `station`.
fn index_at(line: &Polyline, station: f64) -> usize {
    line.s.partition_point(|&x| x < station).min(line.pts.len() - 1)
}

/// Build a route from `lane` at `station`: movement at the intersection, optional lane change, connector and exit.
fn route(net: &Network, rng: &mut Rng, lane: usize, station: f64, d: &Driver, may_change: bool) -> Vehicle {
    let l = &net.lanes[lane];
    let own_moves: Vec<Movement> = {
        let mut m: Vec<Movement> = l.next.iter().map(|&(_, mv)| mv).collect();
        m.dedup();
        m
    };
    let cw = l.cw.map(|(c, slot, _)| (&net.cws[c], slot));
    // Movements available on the carriageway (a vehicle may change lanes to make its turn).
    let mut moves: Vec<Movement> = Vec::new();
    if let (Some((c, _)), true) = (cw, may_change) {
        for &id in &c.slots {
            for &(_, mv) in &net.lanes[id].next {
                if !moves.contains(&mv) {
                    moves.push(mv);
                }
            }
        }
    } else {
        moves = own_moves.clone();
    }
    let order = [Movement::Straight, Movement::Left, Movement::Right];
    let pick = |rng: &mut Rng, allowed: &[Movement]| -> Movement {
        let w: Vec<f64> =
            order.iter().zip(P::MOVEMENT_P).map(|(m, p)| if allowed.contains(m) { p } else { 0.0 }).collect();
        if allowed.is_empty() {
            Movement::Follow
        } else {
            order[rng.weighted(&w)]
        }
    };
    let mut mv = pick(rng, &moves);
    // Lane to be in at the end of the carriageway.
    let mut target = lane;
    if let (Some((c, slot)), true) = (cw, may_change) {
        let ok = |id: usize| mv == Movement::Follow || net.lanes[id].next.iter().any(|&(_, m)| m == mv);
        let adjacent: Vec<usize> = [slot.wrapping_sub(1), slot + 1]
            .iter()
            .filter_map(|&s| c.slots.get(s).copied())
            .filter(|&id| ok(id) && (!ok(lane) || net.lanes[id].entry))
            .collect();
        if !ok(lane) {
            match adjacent.first() {
                Some(&id) => target = id,
                None => mv = pick(rng, &own_moves),
            }
        } else if !adjacent.is_empty() && rng.chance(P::LANE_CHANGE_P) {
            target = adjacent[rng.int(0, adjacent.len() - 1)];
        }
    }
    let mut v = Vehicle {
        d: *d,
        pieces: Vec::new(),
        own: Polyline::new(Vec::new()),
        stops: Vec::new(),
        next_stop: 0,
        wait: None,
        s: 0.0,
        v: 0.0,
        cursor: 0,
        alive: true,
        track: 0,
        committed: false,
    };
    let mut last = lane;
    let mut from = station;
    if target != lane {
        if let Some(done) = lane_change(net, rng, lane, target, station, d, &mut v) {
            last = target;
            from = done;
        } else if !own_moves.contains(&mv) && mv != Movement::Follow {
            mv = pick(rng, &own_moves);
        }
    }
    let lt = &net.lanes[last];
    v.push(Geom::Lane(last), (from, lt.line.length()), (last, from), lt.cap, false);
    if mv != Movement::Follow {
        let options: Vec<usize> = lt.next.iter().filter(|&&(_, m)| m == mv).map(|&(id, _)| id).collect();
        if !options.is_empty() {
            let c = options[rng.int(0, options.len() - 1)];
            let cl = &net.lanes[c];
            v.push(Geom::Lane(c), (0.0, cl.line.length()), (c, 0.0), cl.cap, false);
            if let Some(&(out, _)) = cl.next.first() {
                let ol = &net.lanes[out];
                v.push(Geom::Lane(out), (0.0, ol.line.length()), (out, 0.0), ol.cap, false);
            }
        }
    }
    // Stop lines along the path.
    for p in &v.pieces {
        if let Geom::Lane(id) = p.geom {
            if let Some(stop) = net.lanes[id].stop {
                let g1 = p.g0 + (p.s1 - p.s0);
                if stop.station >= p.g0 && stop.station <= g1 + 1e-9 {
                    v.stops.push((p.s0 + (stop.station - p.g0), stop.control));
                }
            }
        }
    }
    v
}

/// Plan a lane change from `a` (at `station`) to the adjacent lane `b` of the same carriageway; pushes the pieces up
/// to the end of the manoeuvre and returns the station on `b` where it ends, or `None` when there is no room.
fn lane_change(
    net: &Network,
    rng: &mut Rng,
    a: usize,
    b: usize,
    station: f64,
    d: &Driver,
    v: &mut Vehicle,
) -> Option<f64> {
    let (la, lb) = (&net.lanes[a], &net.lanes[b]);
    let ((ci, _, ka0), (_, _, kb0)) = (la.cw?, lb.cw?);
    let (ka1, kb1) = (ka0 + la.line.pts.len(), kb0 + lb.line.pts.len());
    let margin = (5.0 / REF_STEP) as usize;
    let kc = ka0 + index_at(&la.line, station);
    let mut lo = (kc + margin).max(kb0 + 2);
    let mut hi = ka1.min(kb1).saturating_sub(1 + 2 * margin);
    if let Some(ks) = net.cws[ci].stop_k {
        if ks > lo && ks < hi {
            if ks - lo >= hi - ks {
                hi = ks.saturating_sub(2 * margin);
            } else {
                lo = ks + 2 * margin;
            }
        }
    }
    let need = ((d.v0.max(5.0) * rng.uni(P::LANE_CHANGE_TIME.0, P::LANE_CHANGE_TIME.1))
        .clamp(P::LANE_CHANGE_LEN.0, P::LANE_CHANGE_LEN.1)
        / REF_STEP) as usize;
    let min = (P::LANE_CHANGE_LEN.0 / REF_STEP) as usize;
    if hi <= lo || hi - lo < min {
        return None;
    }
    let n = need.min(hi - lo);
    let ka = lo + rng.int(0, hi - lo - n);
    let kb = ka + n;
    let pts: Vec<V2> = (ka..=kb)
        .map(|k| {
            let t = (k - ka) as f64 / n as f64;
            let alpha = t * t * (3.0 - 2.0 * t);
            lerp(la.line.pts[k - ka0], lb.line.pts[k - kb0], alpha)
        })
        .collect();
    v.own = Polyline::new(pts);
    let km = (ka + kb) / 2;
    let g_mid = v.own.s[km - ka];
    let g_end = v.own.length();
    let sa = la.line.s[ka - ka0];
    v.push(Geom::Lane(a), (station, sa), (a, station), la.cap, false);
    v.push(Geom::Own, (0.0, g_mid), (a, sa), la.cap, true);
    v.push(Geom::Own, (g_mid, g_end), (b, lb.line.s[km - kb0]), lb.cap, true);
    Some(lb.line.s[kb - kb0])
}

/// The connector a vehicle is about to enter, if it drives on a lane that ends at an intersection.
fn approach(net: &Network, v: &Vehicle, t: f64) -> Option<Approach> {
    let p = v.pieces[v.cursor];
    let (Geom::Lane(l), Some(next)) = (p.geom, v.pieces.get(v.cursor + 1)) else { return None };
    let Geom::Lane(conn) = next.geom else { return None };
    if net.lanes[conn].cw.is_some() {
        return None;
    }
    let mv = net.lanes[conn].movement;
    let major = mv != Movement::Left
        && match net.lanes[l].stop.map(|s| s.control) {
            None => true,
            Some(Control::StopSign) => false,
            Some(Control::Signal(sig, group)) => net.signals[sig].light(group, t) != Light::Red,
        };
    Some(Approach { conn, dist: p.s1 - (v.s + 0.5 * v.d.length), major })
}

/// Distance from the front to the next stop line if the driver must stop there now.
fn stop_demand(net: &Network, v: &Vehicle, t: f64) -> Option<f64> {
    let &(ss, control) = v.stops.get(v.next_stop)?;
    let dist = ss - (v.s + 0.5 * v.d.length);
    if dist >= P::LOOKAHEAD {
        return None;
    }
    let must = match control {
        Control::StopSign => v.wait.map_or(true, |w| w > 0.0),
        Control::Signal(sig, group) => match net.signals[sig].light(group, t) {
            Light::Green => false,
            Light::Yellow => dist > v.v * v.v / (2.0 * P::YELLOW_DECEL),
            Light::Red => dist > v.v * v.v / (2.0 * P::MAX_DECEL),
        },
    };
    must.then_some(dist)
}

const _: () = assert!(P::IDM_DELTA == 4, "idm() hard-codes delta = 4");

/// IDM acceleration towards desired speed `v0` behind a leader at `gap` moving at `vl`.
fn idm(d: &Driver, v: f64, v0: f64, leader: Option<(f64, f64)>) -> f64 {
    // delta = 4 (P::IDM_DELTA) as two squarings: no `powi`, whose expansion is not specified.
    let r2 = (v / v0) * (v / v0);
    let free = 1.0 - r2 * r2;
    let inter = leader.map_or(0.0, |(gap, vl)| {
        let s_star = d.jam + (v * d.headway + v * (v - vl) / (2.0 * (d.a * d.b).sqrt())).max(0.0);
        let r = s_star / gap.max(0.1);
        r * r
    });
    d.a * (free - inter)
}

/// All agents of a scene over the 50 frames.
pub struct Traffic {
    /// Simulated vehicles, parked cars and pedestrians.
    pub tracks: Vec<Track>,
}

/// Simulate the traffic of `net`.
pub fn simulate(net: &Network, rng: &mut Rng) -> Traffic {
    let limit = rng.uni(P::SPEED_LIMIT.0, P::SPEED_LIMIT.1);
    let rate = rng.uni(P::ARRIVAL_RATE.0, P::ARRIVAL_RATE.1);
    let warm = (rng.uni(P::WARMUP.0, P::WARMUP.1) / P::DT).round() as usize;
    let mut vehicles: Vec<Vehicle> = Vec::new();
    let mut tracks: Vec<Track> = Vec::new();
    // Initial population on every road lane.
    for (id, lane) in net.lanes.iter().enumerate() {
        if lane.cw.is_none() {
            continue;
        }
        let len = lane.line.length();
        let mean_extra = (limit / rate - 15.0).max(5.0);
        let mut st = rng.uni(0.0, mean_extra);
        while st < len - 1.0 {
            let d = driver(rng, limit);
            let mut v = route(net, rng, id, st, &d, lane.entry);
            v.v = d.v0 * rng.uni(0.5, 1.0);
            v.track = vehicles.len();
            if !v.pieces.is_empty() {
                vehicles.push(v);
            }
            st += d.length + d.jam + limit * d.headway + rng.exp(mean_extra);
        }
    }
    let entries: Vec<usize> = (0..net.lanes.len()).filter(|&i| net.lanes[i].entry).collect();
    let mut next_arrival: Vec<f64> = entries.iter().map(|_| rng.exp(1.0 / rate)).collect();
    let steps = warm + FRAMES - 1;
    let mut occ: Vec<Vec<(f64, f64, f64, usize)>> = vec![Vec::new(); net.lanes.len()];
    for step in 0..=steps {
        let t = step as f64 * P::DT;
        if step >= warm {
            let f = step - warm;
            for v in &vehicles {
                if !v.alive {
                    continue;
                }
                while tracks.len() <= v.track {
                    let id = tracks.len() as i64;
                    tracks.push(Track { id, pose: vec![None; FRAMES], lane_change: vec![false; FRAMES], driven: true });
                }
                let (p, tan, lc) = v.pose(net);
                tracks[v.track].pose[f] = Some((p, tan));
                tracks[v.track].lane_change[f] = lc;
            }
        }
        if step == steps {
            break;
        }
        // Occupancy of lanes: (station, speed, half length, vehicle).
        for o in &mut occ {
            o.clear();
        }
        for (i, v) in vehicles.iter().enumerate() {
            if v.alive {
                let (k, st) = v.key_station();
                occ[k].push((st, v.v, 0.5 * v.d.length, i));
            }
        }
        // Arrivals.
        for (e, &lane) in entries.iter().enumerate() {
            if t < next_arrival[e] {
                continue;
            }
            let d = driver(rng, limit);
            let nearest = occ[lane]
                .iter()
                .map(|o| (o.0 - o.2, o.1))
                .fold(None, |acc: Option<(f64, f64)>, o| Some(acc.map_or(o, |a| if o.0 < a.0 { o } else { a })));
            let room = nearest.map_or(true, |(back, _)| back > d.length + d.jam + 3.0);
            if !room {
                next_arrival[e] = t + 1.0;
                continue;
            }
            let mut v = route(net, rng, lane, 0.0, &d, true);
            if v.pieces.is_empty() {
                continue;
            }
            v.v = nearest.map_or(d.v0, |(_, vl)| vl.min(d.v0));
            v.track = vehicles.len();
            occ[lane].push((0.0, v.v, 0.5 * d.length, vehicles.len()));
            vehicles.push(v);
            next_arrival[e] = t + rng.exp(1.0 / rate);
        }
        // Accelerations, with yielding at intersections: a driver about to enter a connector waits while a
        // conflicting connector is occupied (or claimed), and a driver without priority also waits for priority
        // vehicles that reach their stop line within GAP_ACCEPT.
        let appr: Vec<Option<Approach>> =
            vehicles.iter().map(|v| if v.alive { approach(net, v, t) } else { None }).collect();
        let mut claimed = vec![false; net.lanes.len()];
        for (v, a) in vehicles.iter().zip(&appr) {
            if let (true, Some(a)) = (v.committed, a) {
                claimed[a.conn] = true;
            }
        }
        let mut acc = vec![0.0; vehicles.len()];
        let mut commit = vec![false; vehicles.len()];
        for (i, v) in vehicles.iter().enumerate() {
            if !v.alive {
                continue;
            }
            acc[i] = acceleration(net, &occ, i, v, t);
            let Some(ap) = appr[i] else { continue };
            if ap.dist > P::DECISION_DIST + v.v * v.v / (2.0 * v.d.b) || stop_demand(net, v, t).is_some() {
                continue;
            }
            if v.committed {
                commit[i] = true;
                continue;
            }
            let conf = &net.lanes[ap.conn].conflicts;
            let busy = conf.iter().any(|&c| claimed[c] || !occ[c].is_empty());
            let threat = !ap.major
                && appr.iter().enumerate().any(|(j, b)| {
                    b.is_some_and(|b| {
                        j != i && b.major && conf.contains(&b.conn) && b.dist / vehicles[j].v.max(0.5) < P::GAP_ACCEPT
                    })
                });
            if busy || threat {
                let v0 = v.d.v0.min(v.pieces[v.cursor].cap);
                acc[i] = acc[i].min(idm(&v.d, v.v, v0, Some((ap.dist + v.d.jam - 0.5, 0.0)))).max(-P::MAX_DECEL);
            } else {
                commit[i] = true;
                claimed[ap.conn] = true;
            }
        }
        for (i, v) in vehicles.iter_mut().enumerate() {
            if !v.alive {
                continue;
            }
            v.committed = commit[i];
            let nv = (v.v + acc[i] * P::DT).max(0.0);
            v.s += 0.5 * (v.v + nv) * P::DT;
            v.v = nv;
            if let Some(w) = v.wait.as_mut() {
                if v.v < 0.3 {
                    *w -= P::DT;
                }
            }
            if v.s >= v.end() {
                v.alive = false;
                continue;
            }
            v.advance_cursor();
            // Stop lines passed or served.
            while let Some(&(ss, control)) = v.stops.get(v.next_stop) {
                let front = v.s + 0.5 * v.d.length;
                let passed = front > ss + 0.5;
                let served = matches!(control, Control::StopSign) && v.wait.is_some_and(|w| w <= 0.0);
                if passed || served {
                    v.next_stop += 1;
                    v.wait = None;
                } else {
                    if matches!(control, Control::StopSign) && v.wait.is_none() && v.v < 0.3 && ss - front < 2.5 {
                        v.wait = Some(rng.uni(P::STOP_WAIT.0, P::STOP_WAIT.1));
                    }
                    break;
                }
            }
        }
    }
    let tracks = tracks.into_iter().filter(|t| t.pose.iter().any(Option::is_some)).collect();
    let mut traffic = Traffic { tracks };
    static_agents(net, rng, &mut traffic);
    traffic
}

fn acceleration(net: &Network, occ: &[Vec<(f64, f64, f64, usize)>], i: usize, v: &Vehicle, t: f64) -> f64 {
    let cur = v.pieces[v.cursor];
    let v0 = v.d.v0.min(cur.cap);
    let mut a = idm(&v.d, v.v, v0, None);
    // Leader: nearest vehicle ahead on the lanes of the coming pieces.
    let (_, my_st) = v.key_station();
    let half = 0.5 * v.d.length;
    for (pi, p) in v.pieces.iter().enumerate().skip(v.cursor) {
        let ahead_of_start = p.s0 - v.s;
        if ahead_of_start > P::LOOKAHEAD {
            break;
        }
        let mut best: Option<(f64, f64)> = None;
        for &(st, vl, hl, j) in &occ[p.key] {
            if j == i {
                continue;
            }
            let dist = if pi == v.cursor {
                if st <= my_st {
                    continue;
                }
                st - my_st
            } else {
                if st < p.k0 {
                    continue;
                }
                ahead_of_start + (st - p.k0)
            };
            let gap = dist - half - hl;
            if best.map_or(true, |(g, _)| gap < g) {
                best = Some((gap, vl));
            }
        }
        if let Some(l) = best {
            a = a.min(idm(&v.d, v.v, v0, Some(l)));
            break;
        }
        // Slow down ahead of a slower (curve) piece.
        if pi > v.cursor && p.cap < v.v {
            let dist = (ahead_of_start - half).max(0.5);
            a = a.min(-(v.v * v.v - p.cap * p.cap) / (2.0 * dist));
        }
    }
    // Stop line.
    if let Some(dist) = stop_demand(net, v, t) {
        a = a.min(idm(&v.d, v.v, v0, Some((dist + v.d.jam - 0.5, 0.0))));
    }
    a.clamp(-P::MAX_DECEL, v.d.a)
}

/// Parked cars (static, on the kerb-side parking lines) and pedestrians (walking along sidewalks).
fn static_agents(net: &Network, rng: &mut Rng, traffic: &mut Traffic) {
    let mut parked = 0i64;
    for (line, lo, hi) in &net.parking {
        if !rng.chance(P::PARKED_P) || hi - lo < 8.0 {
            continue;
        }
        let n = rng.int(P::PARKED_N.0, P::PARKED_N.1);
        let mut st = lo + rng.uni(0.0, 20.0);
        for _ in 0..n {
            if st > *hi {
                break;
            }
            let (p, tan) = line.eval(st);
            traffic.tracks.push(Track {
                id: 100_000 + parked,
                pose: vec![Some((p, tan)); FRAMES],
                lane_change: vec![false; FRAMES],
                driven: false,
            });
            parked += 1;
            st += rng.uni(6.0, 30.0);
        }
    }
    let n = rng.int(P::PEDESTRIANS.0, P::PEDESTRIANS.1);
    for k in 0..n {
        if net.sidewalks.is_empty() {
            break;
        }
        let walk = &net.sidewalks[rng.int(0, net.sidewalks.len() - 1)];
        let len = walk.length();
        let speed = rng.uni(P::WALK_SPEED.0, P::WALK_SPEED.1) * if rng.chance(0.5) { 1.0 } else { -1.0 };
        let s0 = rng.uni(0.0, len);
        let sway = rng.uni(0.0, 2.0 * core::f64::consts::PI);
        let pose = (0..FRAMES)
            .map(|f| {
                let s = s0 + speed * f as f64 * P::DT;
                (0.0..=len).contains(&s).then(|| {
                    let (p, tan) = walk.eval(s);
                    let side = 0.3 * libm::sin(sway + 0.4 * f as f64);
                    let tan = if speed < 0.0 { scale(tan, -1.0) } else { tan };
                    (add(p, scale(right(tan), side)), tan)
                })
            })
            .collect();
        traffic.tracks.push(Track { id: 200_000 + k as i64, pose, lane_change: vec![false; FRAMES], driven: false });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::network::{Carriageway, Lane, RoadType, Signal, Stop};

    fn test_driver() -> Driver {
        Driver { v0: 12.0, a: 1.5, b: 2.0, headway: 1.2, jam: 2.0, length: 4.5 }
    }

    #[test]
    fn idm_equilibria() {
        let d = test_driver();
        assert_eq!(idm(&d, 12.0, 12.0, None), 0.0);
        assert_eq!(idm(&d, 0.0, 12.0, None), 1.5);
        // Standing at the jam distance behind a standing leader: no acceleration.
        assert_eq!(idm(&d, 0.0, 12.0, Some((2.0, 0.0))), 0.0);
        // v = 6 behind a leader at 6 m/s, gap 20 m: s* = 2 + 7.2 = 9.2; a (1 - 1/16 - (9.2/20)^2).
        let want = 1.5 * (1.0 - 1.0 / 16.0 - 0.46 * 0.46);
        assert!((idm(&d, 6.0, 12.0, Some((20.0, 6.0))) - want).abs() < 1e-12);
    }

    /// One straight 300 m lane with a stop line at 150 m that is red from t = 3 s on.
    fn red_light_road() -> Network {
        let refl: Vec<V2> = (0..601).map(|k| [k as f64 * REF_STEP, 0.0]).collect();
        let line = Polyline::new(refl.clone());
        Network {
            kind: RoadType::Straight,
            lanes: vec![Lane {
                line,
                cw: Some((0, 0, 0)),
                next: Vec::new(),
                stop: Some(Stop { station: 150.0, control: Control::Signal(0, 0) }),
                cap: f64::INFINITY,
                entry: true,
                movement: Movement::Follow,
                conflicts: Vec::new(),
            }],
            cws: vec![Carriageway { refl, slots: vec![0], stop_k: Some(300), edge: 1.75 }],
            signals: vec![Signal { green: [0.0, 1000.0], offset: 0.0 }],
            width: 3.5,
            sidewalks: Vec::new(),
            parking: Vec::new(),
        }
    }

    #[test]
    fn vehicles_queue_at_a_red_light_without_collisions() {
        let net = red_light_road();
        let mut queued = 0;
        for seed in 0..8 {
            let traffic = simulate(&net, &mut Rng::for_scene(seed, 0));
            let cars: Vec<&Track> = traffic.tracks.iter().filter(|t| t.driven).collect();
            assert!(cars.len() >= 2, "seed {seed}: {} vehicles", cars.len());
            for t in &cars {
                // A vehicle before the line at frame 0 (red since t = 3 s, frame 0 at t >= 8 s) never crosses it:
                // its centre stays at least half a car (2 m) behind the line.
                if let Some((p, _)) = t.pose[0] {
                    if p[0] < 148.0 {
                        for (f, q) in t.pose.iter().enumerate() {
                            let x = q.map_or(0.0, |q| q.0[0]);
                            assert!(x <= 148.0 + 1e-9, "seed {seed} track {} frame {f} at x = {x}", t.id);
                        }
                    }
                }
                if let (Some((a, _)), Some((b, _))) = (t.pose[FRAMES - 11], t.pose[FRAMES - 1]) {
                    if b[0] < 150.0 && b[0] - a[0] < 0.01 {
                        queued += 1;
                    }
                }
            }
            // Car following keeps centres at least a car length (>= 4 m) apart on the single lane.
            for f in 0..FRAMES {
                let mut xs: Vec<f64> = cars.iter().filter_map(|t| t.pose[f].map(|p| p.0[0])).collect();
                xs.sort_by(f64::total_cmp);
                for w in xs.windows(2) {
                    assert!(w[1] - w[0] >= 4.0, "seed {seed} frame {f}: centres {} m apart", w[1] - w[0]);
                }
            }
        }
        assert!(queued >= 8, "only {queued} vehicles stand in the queue over 8 seeds");
    }
}

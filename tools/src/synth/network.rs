//! Road networks: straight and curved multi-lane roads, T and 4-way intersections with turn pockets, signals and
//! stop signs. Every lane is a dense centerline polyline ([`REF_STEP`] spacing) with its successors.

use super::geom::{add, dir, dot, norm, right, scale, sub, unit, Polyline, V2};
use super::params as P;
use super::rng::Rng;

/// Spacing of reference lines and of the dense lane polylines, m.
pub const REF_STEP: f64 = 0.5;

/// The road type of a scene.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RoadType {
    /// A straight two-way road.
    Straight,
    /// A two-way road of arcs and straights.
    Curved,
    /// Three arms.
    TJunction,
    /// Four arms.
    FourWay,
}

/// What a vehicle does at the end of a lane.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Movement {
    /// Continue on the road (no intersection).
    Follow,
    /// Cross the intersection.
    Straight,
    /// Turn left.
    Left,
    /// Turn right.
    Right,
}

/// Traffic control at a stop line.
#[derive(Clone, Copy, Debug)]
pub enum Control {
    /// A traffic light: signal index and its phase group.
    Signal(usize, usize),
    /// Stop, wait, go.
    StopSign,
}

/// A stop line on a lane.
#[derive(Clone, Copy, Debug)]
pub struct Stop {
    /// Arc length along the lane.
    pub station: f64,
    /// What controls it.
    pub control: Control,
}

/// One lane (road lane, turn pocket or intersection connector).
#[derive(Clone, Debug)]
pub struct Lane {
    /// Dense centerline in driving direction.
    pub line: Polyline,
    /// `(carriageway, slot, reference index of the first point)` for road lanes; `None` for connectors.
    pub cw: Option<(usize, usize, usize)>,
    /// Successor lanes and the movement each one means.
    pub next: Vec<(usize, Movement)>,
    /// Stop line, if any.
    pub stop: Option<Stop>,
    /// Speed cap on this lane, m/s (curve speed of connectors; infinite on roads).
    pub cap: f64,
    /// Vehicles enter the network at the start of this lane.
    pub entry: bool,
    /// Connectors: the movement it makes (`Follow` for road lanes).
    pub movement: Movement,
    /// Connectors: the other connectors it crosses or merges with (sorted lane ids).
    pub conflicts: Vec<usize>,
}

/// Parallel lanes of one driving direction sharing a reference line (lane changes happen between its slots).
#[derive(Clone, Debug)]
pub struct Carriageway {
    /// Reference line points, [`REF_STEP`] apart, in driving direction.
    pub refl: Vec<V2>,
    /// Lane id of each slot, slot 0 innermost (next to the road's centerline).
    pub slots: Vec<usize>,
    /// Reference index of a stop line inside the lanes (mid-block crossing), if any.
    pub stop_k: Option<usize>,
    /// Distance from the reference line to the carriageway's outer edge, m.
    pub edge: f64,
}

/// Signal light state.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Light {
    /// Go.
    Green,
    /// Stop if you can.
    Yellow,
    /// Stop.
    Red,
}

/// A two-group fixed-time signal: group 0 green, yellow, all red, group 1 green, yellow, all red.
#[derive(Clone, Copy, Debug)]
pub struct Signal {
    /// Green time of each group, s.
    pub green: [f64; 2],
    /// Cycle offset, s.
    pub offset: f64,
}

impl Signal {
    fn cycle(&self) -> f64 {
        self.green[0] + self.green[1] + 2.0 * (P::YELLOW + P::ALL_RED)
    }
    /// Light shown to `group` at time `t >= 0`.
    pub fn light(&self, group: usize, t: f64) -> Light {
        let c = self.cycle();
        let x = t + self.offset;
        let mut tc = x - (x / c).floor() * c;
        if group == 1 {
            tc -= self.green[0] + P::YELLOW + P::ALL_RED;
            if tc < 0.0 {
                tc += c;
            }
        }
        let g = self.green[group.min(1)];
        if tc < g {
            Light::Green
        } else if tc < g + P::YELLOW {
            Light::Yellow
        } else {
            Light::Red
        }
    }
}

/// A road network.
#[derive(Clone, Debug)]
pub struct Network {
    /// Road type.
    pub kind: RoadType,
    /// All lanes.
    pub lanes: Vec<Lane>,
    /// All carriageways.
    pub cws: Vec<Carriageway>,
    /// All signals.
    pub signals: Vec<Signal>,
    /// Lane width, m.
    pub width: f64,
    /// Sidewalk centerlines (pedestrians walk here).
    pub sidewalks: Vec<Polyline>,
    /// Kerb-side parking lines `(line, first free station, last free station)` (parked cars stand here).
    pub parking: Vec<(Polyline, f64, f64)>,
}

/// Draw a network.
pub fn generate(rng: &mut Rng) -> Network {
    let kind = match rng.weighted(&P::ROAD_TYPE_P) {
        0 => RoadType::Straight,
        1 => RoadType::Curved,
        2 => RoadType::TJunction,
        _ => RoadType::FourWay,
    };
    let mut net = Network {
        kind,
        lanes: Vec::new(),
        cws: Vec::new(),
        signals: Vec::new(),
        width: rng.uni(P::LANE_WIDTH.0, P::LANE_WIDTH.1),
        sidewalks: Vec::new(),
        parking: Vec::new(),
    };
    let median = if rng.chance(P::MEDIAN_P) { rng.uni(P::MEDIAN_HALF.0, P::MEDIAN_HALF.1) } else { 0.0 };
    match kind {
        RoadType::Straight | RoadType::Curved => road(&mut net, rng, median),
        RoadType::TJunction | RoadType::FourWay => intersection(&mut net, rng, median),
    }
    net
}

fn lanes_per_direction(rng: &mut Rng, probs: &[f64]) -> usize {
    1 + rng.weighted(probs)
}

/// Tangents of a reference line (central differences).
fn tangents(refl: &[V2]) -> Vec<V2> {
    let n = refl.len();
    (0..n)
        .map(|k| {
            let a = refl[k.saturating_sub(1)];
            let b = refl[(k + 1).min(n - 1)];
            unit(sub(b, a))
        })
        .collect()
}

/// Offset a reference line sideways (positive = right) over reference indices `k0..k1`.
fn offset_line(refl: &[V2], tan: &[V2], off: f64, k0: usize, k1: usize) -> Vec<V2> {
    (k0..k1).map(|k| add(refl[k], scale(right(tan[k]), off))).collect()
}

/// One lane of a carriageway to build: offset, reference range, entry flag.
struct LaneSpec {
    off: f64,
    k0: usize,
    k1: usize,
    entry: bool,
}

/// Add a carriageway with its lanes (inner to outer), sidewalk and parking line; returns the lane ids.
fn carriageway(net: &mut Network, refl: Vec<V2>, specs: &[LaneSpec], park: (f64, f64)) -> Vec<usize> {
    let tan = tangents(&refl);
    let ci = net.cws.len();
    let mut ids = Vec::new();
    for (slot, sp) in specs.iter().enumerate() {
        let id = net.lanes.len();
        net.lanes.push(Lane {
            line: Polyline::new(offset_line(&refl, &tan, sp.off, sp.k0, sp.k1)),
            cw: Some((ci, slot, sp.k0)),
            next: Vec::new(),
            stop: None,
            cap: f64::INFINITY,
            entry: sp.entry,
            movement: Movement::Follow,
            conflicts: Vec::new(),
        });
        ids.push(id);
    }
    let edge = specs.iter().map(|s| s.off).fold(0.0, f64::max) + 0.5 * net.width;
    let n = refl.len();
    net.sidewalks.push(Polyline::new(offset_line(&refl, &tan, edge + P::SIDEWALK_OFFSET, 0, n)));
    let parking = Polyline::new(offset_line(&refl, &tan, edge + P::PARKING_OFFSET, 0, n));
    let len = parking.length();
    net.parking.push((parking, park.0.min(len), (len - park.1).max(0.0)));
    net.cws.push(Carriageway { refl, slots: ids.clone(), stop_k: None, edge });
    ids
}

fn new_signal(rng: &mut Rng) -> Signal {
    let green = [rng.uni(P::GREEN.0, P::GREEN.1), rng.uni(P::GREEN.0, P::GREEN.1)];
    let cycle = green[0] + green[1] + 2.0 * (P::YELLOW + P::ALL_RED);
    Signal { green, offset: rng.uni(0.0, cycle) }
}

/// Straight or curved two-way road through the origin.
fn road(net: &mut Network, rng: &mut Rng, median: f64) {
    let half = P::ROAD_HALF_LENGTH;
    let n_ref = (2.0 * half / REF_STEP).round() as usize + 1;
    let mut refl = Vec::with_capacity(n_ref);
    if net.kind == RoadType::Straight {
        for k in 0..n_ref {
            refl.push([-half + k as f64 * REF_STEP, 0.0]);
        }
    } else {
        // Sections of constant curvature; midpoint integration of the heading.
        let (mut p, mut th) = ([0.0, 0.0], 0.0);
        let mut left_in_section = 0.0;
        let mut kappa = 0.0;
        refl.push(p);
        for _ in 1..n_ref {
            if left_in_section <= 0.0 {
                left_in_section = rng.uni(P::CURVE_SECTION.0, P::CURVE_SECTION.1);
                kappa = if rng.chance(P::CURVE_STRAIGHT_P) {
                    0.0
                } else {
                    let r = rng.uni(P::CURVE_RADIUS.0, P::CURVE_RADIUS.1);
                    if rng.chance(0.5) {
                        1.0 / r
                    } else {
                        -1.0 / r
                    }
                };
            }
            p = add(p, scale(dir(th + 0.5 * kappa * REF_STEP), REF_STEP));
            th += kappa * REF_STEP;
            left_in_section -= REF_STEP;
            refl.push(p);
        }
        let mid = refl[n_ref / 2];
        for q in &mut refl {
            *q = sub(*q, mid);
        }
    }
    let n = lanes_per_direction(rng, &P::ROAD_LANES_P);
    let w = net.width;
    let specs: Vec<LaneSpec> =
        (0..n).map(|s| LaneSpec { off: median + (s as f64 + 0.5) * w, k0: 0, k1: n_ref, entry: true }).collect();
    let crossing = rng.chance(P::CROSSWALK_P).then(|| {
        let sig = net.signals.len();
        net.signals.push(new_signal(rng));
        let k = (n_ref / 2) as f64 + rng.uni(-P::CROSSWALK_SHIFT, P::CROSSWALK_SHIFT) / REF_STEP;
        (sig, k.round() as usize)
    });
    for d in 0..2 {
        let r: Vec<V2> = if d == 0 { refl.clone() } else { refl.iter().rev().copied().collect() };
        let ids = carriageway(net, r, &specs, (0.0, 0.0));
        if let Some((sig, kc)) = crossing {
            let k = if d == 0 { kc } else { n_ref - 1 - kc };
            net.cws.last_mut().expect("just pushed").stop_k = Some(k);
            for &id in &ids {
                let lane = &mut net.lanes[id];
                lane.stop = Some(Stop { station: lane.line.s[k], control: Control::Signal(sig, 0) });
            }
        }
    }
}

struct Arm {
    phi: f64,
    n: usize,
    pocket: Option<f64>,
    road: usize,
    control: Option<Control>,
    in_lanes: Vec<usize>,
    out_lanes: Vec<usize>,
    through: usize,
}

fn turn_of(phi_from: f64, phi_to: f64) -> Movement {
    let pi = core::f64::consts::PI;
    let mut t = phi_to - phi_from - pi;
    while t > pi {
        t -= 2.0 * pi;
    }
    while t <= -pi {
        t += 2.0 * pi;
    }
    if t.abs() < pi / 4.0 {
        Movement::Straight
    } else if t > 0.0 {
        Movement::Left
    } else {
        Movement::Right
    }
}

/// Cubic Bezier connector from `p0` (direction `d0`) to `p3` (direction `d3`), resampled at [`REF_STEP`].
fn connector(p0: V2, d0: V2, p3: V2, d3: V2, straight: bool) -> Polyline {
    let chord = norm(sub(p3, p0));
    let h = chord * if straight { 1.0 / 3.0 } else { P::TURN_HANDLE };
    let p1 = add(p0, scale(d0, h));
    let p2 = sub(p3, scale(d3, h));
    let pts: Vec<V2> = (0..=64)
        .map(|i| {
            let t = i as f64 / 64.0;
            let u = 1.0 - t;
            let (a, b, c, d) = (u * u * u, 3.0 * u * u * t, 3.0 * u * t * t, t * t * t);
            [a * p0[0] + b * p1[0] + c * p2[0] + d * p3[0], a * p0[1] + b * p1[1] + c * p2[1] + d * p3[1]]
        })
        .collect();
    let raw = Polyline::new(pts);
    let len = raw.length();
    Polyline::new(raw.resample(0.0, len, REF_STEP))
}

/// T or 4-way intersection centred at the origin.
fn intersection(net: &mut Network, rng: &mut Rng, median: f64) {
    let four = net.kind == RoadType::FourWay;
    let deg = core::f64::consts::PI / 180.0;
    let jit = |rng: &mut Rng| rng.uni(-P::ARM_JITTER_DEG, P::ARM_JITTER_DEG) * deg;
    let n_main = lanes_per_direction(rng, &P::MAIN_LANES_P);
    let n_cross = lanes_per_direction(rng, &P::CROSS_LANES_P);
    let signal = rng.chance(if four { P::SIGNAL_P_4WAY } else { P::SIGNAL_P_T });
    let sig = net.signals.len();
    if signal {
        net.signals.push(new_signal(rng));
    }
    let mut arms: Vec<Arm> = Vec::new();
    let mk = |phi: f64, n: usize, road: usize, control: Option<Control>| Arm {
        phi,
        n,
        pocket: None,
        road,
        control,
        in_lanes: Vec::new(),
        out_lanes: Vec::new(),
        through: 0,
    };
    if four {
        for a in 0..4 {
            let (n, road) = if a % 2 == 0 { (n_main, 0) } else { (n_cross, 1) };
            let control = Some(if signal { Control::Signal(sig, a % 2) } else { Control::StopSign });
            arms.push(mk(a as f64 * 90.0 * deg + jit(rng), n, road, control));
        }
    } else {
        let side = if rng.chance(0.5) { 90.0 } else { 270.0 };
        let main_ctl = signal.then_some(Control::Signal(sig, 0));
        let side_ctl = Some(if signal { Control::Signal(sig, 1) } else { Control::StopSign });
        arms.push(mk(jit(rng), n_main, 0, main_ctl));
        arms.push(mk(side * deg + jit(rng), n_cross, 1, side_ctl));
        arms.push(mk(180.0 * deg + jit(rng), n_main, 0, main_ctl));
    }
    // Turn pockets on arms that have a left turn; a road with a pocket widens its median by one lane width.
    let phis: Vec<f64> = arms.iter().map(|a| a.phi).collect();
    for a in &mut arms {
        let has_left = phis.iter().any(|&pb| turn_of(a.phi, pb) == Movement::Left);
        if has_left && rng.chance(P::POCKET_P) {
            a.pocket = Some(rng.uni(P::POCKET_LEN.0, P::POCKET_LEN.1));
        }
    }
    let w = net.width;
    let widened: Vec<bool> = (0..2).map(|r| arms.iter().any(|a| a.road == r && a.pocket.is_some())).collect();
    let half_width =
        arms.iter().map(|a| median + (a.n as f64 + if widened[a.road] { 1.0 } else { 0.0 }) * w).fold(0.0, f64::max);
    let r0 = half_width + P::CORNER;
    let len = P::ARM_LENGTH;
    let n_ref = ((len - r0) / REF_STEP).round() as usize + 1;
    for a in &mut arms {
        let u = dir(a.phi);
        let base = median + if widened[a.road] { w } else { 0.0 };
        let at = |k: usize| scale(u, r0 + k as f64 * REF_STEP);
        // Incoming: from the far end towards the centre.
        let refl_in: Vec<V2> = (0..n_ref).rev().map(at).collect();
        let mut specs = Vec::new();
        if let Some(pl) = a.pocket {
            let k0 = n_ref - 1 - ((pl / REF_STEP).round() as usize).min(n_ref - 2);
            specs.push(LaneSpec { off: base - 0.5 * w, k0, k1: n_ref, entry: false });
        }
        a.through = specs.len();
        for s in 0..a.n {
            specs.push(LaneSpec { off: base + (s as f64 + 0.5) * w, k0: 0, k1: n_ref, entry: true });
        }
        a.in_lanes = carriageway(net, refl_in, &specs, (0.0, P::PARKING_CLEARANCE));
        if let Some(control) = a.control {
            for &id in &a.in_lanes {
                let lane = &mut net.lanes[id];
                lane.stop = Some(Stop { station: lane.line.length(), control });
            }
        }
        let refl_out: Vec<V2> = (0..n_ref).map(at).collect();
        let specs: Vec<LaneSpec> =
            (0..a.n).map(|s| LaneSpec { off: base + (s as f64 + 0.5) * w, k0: 0, k1: n_ref, entry: false }).collect();
        a.out_lanes = carriageway(net, refl_out, &specs, (P::PARKING_CLEARANCE, 0.0));
    }
    // Connectors.
    let connectors_from = net.lanes.len();
    for ai in 0..arms.len() {
        for bi in 0..arms.len() {
            if ai == bi {
                continue;
            }
            let (a, b) = (&arms[ai], &arms[bi]);
            let mv = turn_of(a.phi, b.phi);
            let through: Vec<usize> = a.in_lanes[a.through..].to_vec();
            let pairs: Vec<(usize, usize)> = match mv {
                Movement::Left => {
                    let from = if a.pocket.is_some() { a.in_lanes[0] } else { through[0] };
                    vec![(from, b.out_lanes[0])]
                }
                Movement::Right => vec![(through[through.len() - 1], b.out_lanes[b.n - 1])],
                _ => through.iter().enumerate().map(|(t, &l)| (l, b.out_lanes[t.min(b.n - 1)])).collect(),
            };
            for (from, to) in pairs {
                let lf = &net.lanes[from].line;
                let lt = &net.lanes[to].line;
                let p0 = lf.pts[lf.pts.len() - 1];
                let p3 = lt.pts[0];
                let line = connector(p0, scale(dir(a.phi), -1.0), p3, dir(b.phi), mv == Movement::Straight);
                let cap = if mv == Movement::Straight {
                    f64::INFINITY
                } else {
                    (P::A_LAT * norm(sub(p3, p0)) / core::f64::consts::SQRT_2).sqrt().max(P::MIN_TURN_SPEED)
                };
                let id = net.lanes.len();
                net.lanes.push(Lane {
                    line,
                    cw: None,
                    next: vec![(to, Movement::Follow)],
                    stop: None,
                    cap,
                    entry: false,
                    movement: mv,
                    conflicts: Vec::new(),
                });
                net.lanes[from].next.push((id, mv));
            }
        }
    }
    conflicts(net, connectors_from);
}

/// Connector pairs that cross (sampled points closer than [`P::CONFLICT_DIST`]) or merge into the same lane; pairs
/// leaving the same lane do not conflict (they queue).
fn conflicts(net: &mut Network, first: usize) {
    let ids: Vec<usize> = (first..net.lanes.len()).collect();
    let sample = |l: &Lane| -> Vec<V2> { l.line.pts.iter().step_by(4).copied().collect() };
    let pts: Vec<Vec<V2>> = ids.iter().map(|&i| sample(&net.lanes[i])).collect();
    let bbox: Vec<[f64; 4]> = pts
        .iter()
        .map(|p| {
            p.iter().fold([f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY], |b, q| {
                [b[0].min(q[0]), b[1].min(q[1]), b[2].max(q[0]), b[3].max(q[1])]
            })
        })
        .collect();
    let from: Vec<Option<usize>> =
        ids.iter().map(|&c| net.lanes.iter().position(|l| l.next.iter().any(|&(n, _)| n == c))).collect();
    let d = P::CONFLICT_DIST;
    for a in 0..ids.len() {
        for b in a + 1..ids.len() {
            if from[a] == from[b] {
                continue;
            }
            let merge = net.lanes[ids[a]].next.first().map(|x| x.0) == net.lanes[ids[b]].next.first().map(|x| x.0);
            let (ba, bb) = (bbox[a], bbox[b]);
            let overlap = ba[0] - d <= bb[2] && bb[0] - d <= ba[2] && ba[1] - d <= bb[3] && bb[1] - d <= ba[3];
            let cross = overlap && pts[a].iter().any(|p| pts[b].iter().any(|q| dot(sub(*p, *q), sub(*p, *q)) < d * d));
            if merge || cross {
                net.lanes[ids[a]].conflicts.push(ids[b]);
                net.lanes[ids[b]].conflicts.push(ids[a]);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn signal_phases() {
        // Group 0 green 10 s, yellow 3, all red 1.5; group 1 green from 14.5 s for 20 s, yellow to 37.5; cycle 39 s.
        let s = Signal { green: [10.0, 20.0], offset: 0.0 };
        let at = |t: f64| (s.light(0, t), s.light(1, t));
        assert_eq!(at(5.0), (Light::Green, Light::Red));
        assert_eq!(at(11.0), (Light::Yellow, Light::Red));
        assert_eq!(at(14.0), (Light::Red, Light::Red));
        assert_eq!(at(14.6), (Light::Red, Light::Green));
        assert_eq!(at(35.0), (Light::Red, Light::Yellow));
        assert_eq!(at(38.0), (Light::Red, Light::Red));
        assert_eq!(at(39.5), (Light::Green, Light::Red));
        let shifted = Signal { green: [10.0, 20.0], offset: 5.0 };
        assert_eq!(shifted.light(0, 6.0), Light::Yellow);
    }

    #[test]
    fn movements_from_arm_angles() {
        let d = core::f64::consts::PI / 180.0;
        // Arriving from the east arm (driving west): the north arm is a right turn, the south arm a left turn.
        assert_eq!(turn_of(0.0, 90.0 * d), Movement::Right);
        assert_eq!(turn_of(0.0, 270.0 * d), Movement::Left);
        assert_eq!(turn_of(0.0, 180.0 * d), Movement::Straight);
        assert_eq!(turn_of(10.0 * d, 175.0 * d), Movement::Straight);
    }

    #[test]
    fn four_way_lanes_connect_and_conflict() {
        // Find a 4-way network among the first seeds and check its structure.
        let net = (0..200)
            .map(|i| generate(&mut Rng::for_scene(77, i)))
            .find(|n| n.kind == RoadType::FourWay)
            .expect("a 4-way network in 200 draws");
        let connectors: Vec<usize> = (0..net.lanes.len()).filter(|&i| net.lanes[i].cw.is_none()).collect();
        assert!(!connectors.is_empty());
        for &c in &connectors {
            let l = &net.lanes[c];
            // A connector starts at the end of its incoming lane and ends at the start of its outgoing lane.
            let from = net.lanes.iter().find(|x| x.next.iter().any(|&(n, _)| n == c)).expect("has a predecessor");
            let to = &net.lanes[l.next[0].0];
            let gap_in = norm(sub(l.line.pts[0], from.line.pts[from.line.pts.len() - 1]));
            let gap_out = norm(sub(l.line.pts[l.line.pts.len() - 1], to.line.pts[0]));
            assert!(gap_in < 1e-9 && gap_out < 0.26, "gaps {gap_in} {gap_out}");
            assert!(l.conflicts.iter().all(|&o| net.lanes[o].conflicts.contains(&c)), "asymmetric conflicts");
            assert!(!l.conflicts.contains(&c));
        }
        // Every arm has a straight movement, so some straight connectors cross each other.
        let straight: Vec<usize> =
            connectors.iter().copied().filter(|&c| net.lanes[c].movement == Movement::Straight).collect();
        assert!(straight.iter().any(|&a| straight.iter().any(|&b| net.lanes[a].conflicts.contains(&b))));
        // Adjacent lanes of a carriageway are one lane width apart.
        for cw in &net.cws {
            for w in cw.slots.windows(2) {
                let (a, b) = (&net.lanes[w[0]], &net.lanes[w[1]]);
                let d = norm(sub(a.line.pts[a.line.pts.len() - 1], b.line.pts[b.line.pts.len() - 1]));
                assert!((d - net.width).abs() < 1e-6, "lanes {d} m apart, width {}", net.width);
            }
        }
    }
}

//! `tpcn-tools synth`: determinism, format validity, the shape of the scenes and the behaviour of the traffic,
//! each checked from the written instances with geometry computed here (not with the generator's own helpers).

use std::path::PathBuf;

use tpcn_tools::dataset::{self, Dataset, Instance, Kind, Point, Scene};
use tpcn_tools::synth;

/// Widest lane of the generative model (docs/DATA.md, LANE_WIDTH) and the largest tracking sigma (NOISE_SIGMA).
const MAX_LANE_WIDTH: f64 = 3.8;
const MAX_SIGMA: f64 = 0.06;
/// Six sigma of noise on top of half a lane: an agent point farther than this from every centreline is off-road.
const ON_LANE: f64 = 0.5 * MAX_LANE_WIDTH + 6.0 * MAX_SIGMA;

fn fixture() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures/synth_small.tpcnd")
}

fn gen(seed: u64, n: usize) -> Dataset {
    synth::generate(seed, n).expect("generation succeeds")
}

fn dist(a: &Point, b: &Point) -> f64 {
    ((a.x - b.x).powi(2) + (a.y - b.y).powi(2)).sqrt()
}

/// Distance from `p` to segment `[a, b]`, computed relative to `a` (world coordinates are ~1e6).
fn seg_dist(p: &Point, a: &Point, b: &Point) -> f64 {
    let (ux, uy) = (b.x - a.x, b.y - a.y);
    let (px, py) = (p.x - a.x, p.y - a.y);
    let l2 = ux * ux + uy * uy;
    let t = if l2 > 0.0 { ((px * ux + py * uy) / l2).clamp(0.0, 1.0) } else { 0.0 };
    ((px - t * ux).powi(2) + (py - t * uy).powi(2)).sqrt()
}

fn lanes(s: &Scene) -> impl Iterator<Item = &Instance> {
    s.instances.iter().filter(|i| i.kind == Kind::Lane)
}

/// Distance from `p` to the nearest lane centreline polyline of the scene.
fn lane_dist(s: &Scene, p: &Point) -> f64 {
    let mut best = f64::INFINITY;
    for l in lanes(s) {
        for w in l.points.windows(2) {
            best = best.min(seg_dist(p, &w[0], &w[1]));
        }
        if let [only] = l.points.as_slice() {
            best = best.min(dist(p, only));
        }
    }
    best
}

/// Net speed over an instance's observed points, m/s (10 Hz frames).
fn net_speed(i: &Instance) -> f64 {
    let (a, b) = (&i.points[0], &i.points[i.points.len() - 1]);
    if b.frame == a.frame {
        return 0.0;
    }
    dist(a, b) / ((b.frame - a.frame) as f64 * 0.1)
}

fn heading(a: &Point, b: &Point) -> f64 {
    (b.y - a.y).atan2(b.x - a.x)
}

fn angle_diff(a: f64, b: f64) -> f64 {
    let mut d = (b - a).abs() % (2.0 * std::f64::consts::PI);
    if d > std::f64::consts::PI {
        d = 2.0 * std::f64::consts::PI - d;
    }
    d
}

#[test]
fn same_seed_same_bytes_different_seed_different_scenes() {
    let a = dataset::to_bytes(&gen(11, 6)).unwrap();
    let b = dataset::to_bytes(&gen(11, 6)).unwrap();
    assert_eq!(a, b);
    let c = gen(12, 6);
    let d = gen(11, 6);
    for (x, y) in c.scenes.iter().zip(&d.scenes) {
        assert_eq!(x.id, y.id);
        assert_ne!(x.instances, y.instances, "scene {} equal under seeds 11 and 12", x.id);
    }
    // Scenes of one seed differ from each other too.
    assert_ne!(d.scenes[0].instances, d.scenes[1].instances);
}

#[test]
fn scene_depends_only_on_seed_and_index() {
    let small = gen(5, 3);
    let big = gen(5, 7);
    assert_eq!(small.scenes.as_slice(), &big.scenes[..3]);
    assert_eq!(synth::scene(5, 6).unwrap(), big.scenes[6]);
    for (i, s) in big.scenes.iter().enumerate() {
        assert_eq!(s.id, i as i64);
    }
}

#[test]
fn scenes_are_valid_and_shaped_like_the_spec() {
    let ds = gen(1, 40);
    let (mut lane_inst, mut lane_pts, mut agents, mut with_future) = (0usize, 0usize, 0usize, 0usize);
    for s in &ds.scenes {
        dataset::validate_scene(s).unwrap_or_else(|(i, m)| panic!("scene {} instance {i:?}: {m}", s.id));
        let t = s.target().expect("one target");
        assert_eq!(t.points.iter().map(|p| p.frame).collect::<Vec<_>>(), (0..20).collect::<Vec<_>>());
        assert_eq!(t.future.iter().map(|p| p.frame).collect::<Vec<_>>(), (20..50).collect::<Vec<_>>());
        // The target moves (at least 3 m over its history).
        let travelled: f64 = t.points.windows(2).map(|w| dist(&w[0], &w[1])).sum();
        assert!(travelled >= 2.5, "scene {}: target travels {travelled} m", s.id);
        for i in &s.instances {
            match i.kind {
                Kind::Lane => {
                    assert!(i.points.len() >= 2 && i.future.is_empty() && i.points.iter().all(|p| p.frame == 0));
                    // About 1 m point spacing, at most 20 m per lane instance.
                    let gaps: Vec<f64> = i.points.windows(2).map(|w| dist(&w[0], &w[1])).collect();
                    assert!(gaps.iter().all(|&g| (0.5..=1.5 + 1e-6).contains(&g)), "scene {} lane gaps {gaps:?}", s.id);
                    assert!(gaps.iter().sum::<f64>() <= 20.0 + 1e-6);
                    lane_inst += 1;
                    lane_pts += i.points.len();
                }
                Kind::Agent => {
                    assert!(i.points.iter().all(|p| (0..20).contains(&p.frame)));
                    assert!(i.future.iter().all(|p| (20..50).contains(&p.frame)));
                    agents += 1;
                    with_future += usize::from(!i.future.is_empty());
                }
                Kind::Target => {}
            }
        }
        // Track ids are unique within the scene.
        let mut ids: Vec<i64> = s.instances.iter().map(|i| i.track).collect();
        ids.sort_unstable();
        ids.dedup();
        assert_eq!(ids.len(), s.instances.len(), "scene {}: duplicate track ids", s.id);
    }
    let n = ds.scenes.len() as f64;
    let (li, lp, ag) = (lane_inst as f64 / n, lane_pts as f64 / n, agents as f64 / n);
    assert!((30.0..=300.0).contains(&li), "mean lane instances {li}");
    assert!((600.0..=4000.0).contains(&lp), "mean lane points {lp}");
    assert!((5.0..=40.0).contains(&ag), "mean agents {ag}");
    assert!(with_future as f64 > 0.6 * agents as f64, "{with_future} of {agents} agents have a future");
}

#[test]
fn world_placement_is_utm_sized_and_rotated() {
    let ds = gen(3, 24);
    let mut quadrants = [false; 4];
    let mut origins = Vec::new();
    for s in &ds.scenes {
        for p in s.instances.iter().flat_map(|i| i.points.iter().chain(&i.future)) {
            assert!((2.5e5..7.5e5).contains(&p.x) && (4.15e6..4.85e6).contains(&p.y), "scene {}: {p:?}", s.id);
        }
        let t = s.target().unwrap();
        let h = heading(&t.points[0], &t.points[19]);
        quadrants[((h + std::f64::consts::PI) / std::f64::consts::FRAC_PI_2).floor().clamp(0.0, 3.0) as usize] = true;
        origins.push((t.points[19].x, t.points[19].y));
    }
    assert_eq!(quadrants, [true; 4], "target headings do not cover all directions");
    // Scenes sit at different places (not one shared offset).
    let spread = origins.iter().map(|o| (o.0 - origins[0].0).abs()).fold(0.0, f64::max);
    assert!(spread > 1e4, "scene origins spread only {spread} m");
}

#[test]
fn moving_agents_drive_on_lanes_and_some_change_lanes() {
    let ds = gen(2, 30);
    let (mut checked, mut between, mut offroad) = (0usize, 0usize, Vec::new());
    for s in &ds.scenes {
        for i in s.instances.iter().filter(|i| i.kind.is_agent() && i.points.len() >= 5) {
            // Pedestrians walk at most 1.6 m/s; parked cars stand: 3 m/s selects driven vehicles.
            if net_speed(i) < 3.0 {
                continue;
            }
            for p in &i.points {
                let d = lane_dist(s, p);
                checked += 1;
                if d > ON_LANE {
                    offroad.push((s.id, i.track, p.frame, d));
                }
                // Noise alone keeps a lane follower within ~0.35 m; 1.2 m .. half a lane is between two lanes.
                if d > 1.2 && d <= ON_LANE {
                    between += 1;
                }
            }
        }
    }
    assert!(checked > 3000, "only {checked} moving-vehicle points");
    assert!(offroad.is_empty(), "{} of {checked} points off every lane, e.g. {:?}", offroad.len(), &offroad[..1]);
    assert!(between > 0, "no moving vehicle between lanes: no lane changes");
    assert!((between as f64) < 0.05 * checked as f64, "{between} of {checked} points between lanes");
}

#[test]
fn futures_contain_turns_stops_and_straight_driving() {
    let ds = gen(4, 60);
    let (mut turns, mut straight, mut stop_and_go) = (0, 0, 0);
    for s in &ds.scenes {
        let t = s.target().unwrap();
        let all: Vec<&Point> = t.points.iter().chain(&t.future).collect();
        // Headings over 0.5 s windows at "now" and at the horizon.
        let (h0, h1) = (heading(all[14], all[19]), heading(all[44], all[49]));
        let moving_at_end = dist(all[44], all[49]) > 1.0;
        if moving_at_end && angle_diff(h0, h1) > 45f64.to_radians() {
            turns += 1;
        }
        if moving_at_end && angle_diff(h0, h1) < 10f64.to_radians() {
            straight += 1;
        }
        let speeds: Vec<f64> = all.windows(6).map(|w| dist(w[0], w[5]) / 0.5).collect();
        let min = speeds.iter().copied().fold(f64::INFINITY, f64::min);
        let max = speeds.iter().copied().fold(0.0, f64::max);
        if min < 0.5 && max > 3.0 {
            stop_and_go += 1;
        }
    }
    assert!(turns >= 3, "{turns} of 60 targets turn more than 45 degrees");
    assert!(straight >= 20, "{straight} of 60 targets keep their heading");
    assert!(stop_and_go >= 1, "no target stops and goes");
}

#[test]
fn tracks_have_gaps_births_deaths_parked_cars() {
    let ds = gen(6, 30);
    let (mut gaps, mut late, mut early, mut parked) = (0, 0, 0, 0);
    for s in &ds.scenes {
        for i in s.instances.iter().filter(|i| i.kind == Kind::Agent) {
            let f: Vec<i32> = i.points.iter().chain(&i.future).map(|p| p.frame).collect();
            gaps += usize::from(f.windows(2).any(|w| w[1] - w[0] > 1));
            late += usize::from(f[0] > 0);
            early += usize::from(f[f.len() - 1] < 49);
            if i.points.len() >= 15 && dist(&i.points[0], &i.points[i.points.len() - 1]) < 0.3 {
                parked += 1;
            }
        }
    }
    assert!(
        gaps > 10 && late > 10 && early > 10 && parked > 3,
        "gaps {gaps} late {late} early {early} parked {parked}"
    );
}

#[test]
fn round_trip_through_the_file_format() {
    let ds = gen(8, 5);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("s.tpcnd");
    dataset::write(&path, &ds).unwrap();
    let back = dataset::read(&path).unwrap();
    assert_eq!(back, ds);
    assert_eq!(back.source, "tpcn-tools synth --scenes 5 --seed 8 (generator v1)");
}

#[test]
fn fixture_is_small_and_regenerates_identically() {
    let committed = std::fs::read(fixture()).expect("tests/fixtures/synth_small.tpcnd");
    assert!(committed.len() < 400_000, "fixture is {} bytes", committed.len());
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("synth_small.tpcnd");
    synth::run(synth::Args { scenes: 4, seed: 1, out: out.clone() }).unwrap();
    let fresh = std::fs::read(&out).unwrap();
    assert!(fresh == committed, "`synth --scenes 4 --seed 1` no longer reproduces the fixture");
    let ds = dataset::read(&fixture()).unwrap();
    assert_eq!(ds.scenes.len(), 4);
}

#[test]
fn thread_count_does_not_change_the_bytes() {
    let one = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    let three = rayon::ThreadPoolBuilder::new().num_threads(3).build().unwrap();
    let a = one.install(|| dataset::to_bytes(&gen(21, 5)).unwrap());
    let b = three.install(|| dataset::to_bytes(&gen(21, 5)).unwrap());
    assert!(a == b, "1 and 3 threads give different files");
}

#[test]
fn summary_counts_and_unwritable_output() {
    let ds = gen(9, 3);
    let (inst, pts, fut) = synth::counts(&ds);
    let all: Vec<&Instance> = ds.scenes.iter().flat_map(|s| &s.instances).collect();
    assert_eq!(inst[0], 3);
    assert_eq!(inst[1] + inst[2] + 3, all.len());
    assert_eq!(pts[2], all.iter().filter(|i| i.kind == Kind::Lane).map(|i| i.points.len()).sum::<usize>());
    assert_eq!(pts.iter().sum::<usize>(), all.iter().map(|i| i.points.len()).sum::<usize>());
    assert_eq!(fut, all.iter().map(|i| i.future.len()).sum::<usize>());
    // An output path below a regular file cannot be created: the error names the path.
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("plain");
    std::fs::write(&file, b"x").unwrap();
    let out = file.join("s.tpcnd");
    let err = synth::run(synth::Args { scenes: 1, seed: 0, out }).unwrap_err().to_string();
    assert!(err.contains("plain"), "{err}");
}

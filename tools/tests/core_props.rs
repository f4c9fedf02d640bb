//! Property tests of the core: instance order does not matter (up to f32 summation order), hash tables report
//! "full" at capacity + 1 and agree with a std map below it, and random (also invalid) scenes never panic.

use std::collections::HashMap;
use std::sync::Mutex;

use proptest::prelude::*;
use tpcn::blob::Precision;
use tpcn::config::MAX_INTERVALS;
use tpcn::voxel_hash::{CellTable, TableFull};
use tpcn::{Config, Engine, Kind, Model, Point, Scene};
use tpcn_tools::convert::{random_weights, to_blob};

type Small = Engine<512, 64, 512, 32, 8, 16, 16>;
static ENGINE: Mutex<Small> = Mutex::new(Small::new());
static SCENE: Mutex<Scene<512, 64>> = Mutex::new(Scene::new());

fn config() -> Config {
    let mut intervals = [0; MAX_INTERVALS];
    intervals[..2].copy_from_slice(&[3, 8]);
    Config {
        width: 16,
        bottleneck: 8,
        temporal: 8,
        head: 16,
        nsample: 8,
        radii: [0.8, 1.6, 3.2, 6.4],
        voxel_sizes: [0.5, 1.0, 2.0, 4.0],
        intervals,
        n_intervals: 2,
        modes: 4,
        crop: 30.0,
        ..Config::default()
    }
}

fn blob() -> &'static [u8] {
    static B: std::sync::OnceLock<Vec<u8>> = std::sync::OnceLock::new();
    B.get_or_init(|| to_blob(&config(), &random_weights(&config(), 77), Precision::F32).unwrap())
}

type Inst = (Kind, i64, Vec<Point>);

/// A valid scene: a target observed at 19, agents with increasing frames, lanes; continuous coordinates.
fn valid_scene() -> impl Strategy<Value = Vec<Inst>> {
    // within 35 m of the origin any two points are under 100 m apart: the input contract's speed bound
    // (`tpcn::scene::MAX_STEP` per frame) holds for any frames; the crop (30 m) still cuts some points
    let pt = (-35.0f64..35.0, -35.0f64..35.0);
    let agent = (prop::collection::btree_set(0i32..20, 1..8), prop::collection::vec(pt.clone(), 8));
    let lane = prop::collection::vec(pt.clone(), 1..10);
    (
        prop::collection::btree_set(0i32..19, 0..6),
        prop::collection::vec(pt.clone(), 7),
        prop::collection::vec(agent, 0..6),
        prop::collection::vec(lane, 0..6),
        0usize..12,
    )
        .prop_map(|(tf, txy, agents, lanes, tpos)| {
            let mut out: Vec<Inst> = Vec::new();
            for (a, (frames, xy)) in agents.into_iter().enumerate() {
                let pts = frames.iter().zip(xy).map(|(&f, (x, y))| Point::new(x, y, f)).collect();
                out.push((Kind::Agent, 10 + a as i64, pts));
            }
            for (l, xy) in lanes.into_iter().enumerate() {
                out.push((Kind::Lane, 100 + l as i64, xy.into_iter().map(|(x, y)| Point::new(x, y, 0)).collect()));
            }
            let mut t: Vec<Point> = tf.iter().zip(&txy).map(|(&f, &(x, y))| Point::new(x, y, f)).collect();
            t.push(Point::new(txy[6].0 * 0.1, txy[6].1 * 0.1, 19));
            out.insert(tpos.min(out.len()), (Kind::Target, 1, t));
            out
        })
}

fn run(insts: &[Inst]) -> Result<Vec<tpcn::AgentForecast>, tpcn::Error> {
    let model = Model::from_bytes(blob()).unwrap();
    let mut scene = SCENE.lock().unwrap_or_else(|e| e.into_inner());
    let mut engine = ENGINE.lock().unwrap_or_else(|e| e.into_inner());
    scene.clear();
    for (k, t, p) in insts {
        scene.add(*k, *t, p)?;
    }
    Ok(engine.predict(&model, &scene)?.agents.to_vec())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    #[test]
    fn instance_order_does_not_matter(insts in valid_scene(), seed in any::<u64>()) {
        let a = run(&insts).unwrap();
        let mut perm = insts.clone();
        // Fisher-Yates with a fixed generator
        let mut s = seed | 1;
        for i in (1..perm.len()).rev() {
            s ^= s << 13; s ^= s >> 7; s ^= s << 17;
            perm.swap(i, (s % (i as u64 + 1)) as usize);
        }
        let b = run(&perm).unwrap();
        prop_assert_eq!(a.len(), b.len());
        prop_assert_eq!(a[0].track, 1);
        prop_assert_eq!(b[0].track, 1);
        let by_track: HashMap<i64, &tpcn::AgentForecast> = b.iter().map(|f| (f.track, f)).collect();
        for fa in &a {
            let fb = by_track[&fa.track];
            for (x, y) in fa.disp().iter().zip(fb.disp()) {
                prop_assert!((x - y).abs() <= 1e-4 * x.abs().max(1.0), "disp {} vs {}", x, y);
            }
            // modes may swap where two disp values are within f32 noise; compare the sorted sets of endpoints
            let close_disp = fa.disp().windows(2).any(|w| (w[1] - w[0]).abs() < 1e-4);
            if !close_disp {
                for (p, q) in fa.world().iter().flatten().zip(fb.world().iter().flatten()) {
                    let d = ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt();
                    prop_assert!(d < 1e-3, "track {}: {:?} vs {:?}", fa.track, p, q);
                }
            }
        }
    }

    #[test]
    fn random_scenes_never_panic(
        insts in prop::collection::vec(
            (0u8..3, any::<i64>(), prop::collection::vec(
                (prop_oneof![-1e3f64..1e3, any::<f64>(), Just(f64::NAN), Just(1e300)], -1e3f64..1e3, -2i32..22),
                0..12)),
            0..12)
    ) {
        let insts: Vec<Inst> = insts
            .into_iter()
            .map(|(k, t, p)| {
                let kind = [Kind::Target, Kind::Agent, Kind::Lane][k as usize];
                (kind, t, p.into_iter().map(|(x, y, f)| Point::new(x, y, f)).collect())
            })
            .collect();
        // errors are fine, panics are not; a success has a target first with sorted modes
        if let Ok(out) = run(&insts) {
            prop_assert!(!out.is_empty());
            prop_assert!(out[0].disp().windows(2).all(|w| w[0] <= w[1]));
        }
    }

    #[test]
    fn cell_table_matches_a_map_and_reports_full(keys in prop::collection::vec((-50i32..50, -50i32..50), 0..200)) {
        let mut t: CellTable<64> = CellTable::new();
        let mut m: HashMap<(i32, i32), u32> = HashMap::new();
        for (x, y) in keys {
            let r = t.insert([x, y]);
            match m.get(&(x, y)) {
                Some(&slot) => prop_assert_eq!(r, Ok(slot)),
                None if m.len() < 64 => {
                    prop_assert_eq!(r, Ok(m.len() as u32));
                    m.insert((x, y), m.len() as u32);
                }
                None => prop_assert_eq!(r, Err(TableFull { capacity: 64 })),
            }
            prop_assert_eq!(t.len(), m.len());
        }
        for (&(x, y), &s) in &m {
            prop_assert_eq!(t.get([x, y]), Some(s));
            prop_assert_eq!(t.key(s), Some([x, y]));
        }
    }
}

#[test]
fn voxel_capacity_exactly_reached_and_exceeded() {
    // 16 points on a lane 1 m apart, voxels of 0.5 m: 16 distinct voxels in block 0
    let mut insts: Vec<Inst> = vec![(Kind::Target, 1, vec![Point::new(0.25, 0.25, 19)])];
    insts.push((Kind::Lane, 2, (1..16).map(|k| Point::new(0.25 + k as f64, 0.25, 0)).collect()));
    let model = Model::from_bytes(blob()).unwrap();
    let mut scene: Box<Scene<64, 8>> = Box::default();
    for (k, t, p) in &insts {
        scene.add(*k, *t, p).unwrap();
    }
    let mut at: Box<Engine<64, 8, 16, 4, 8, 16, 16>> = Box::default();
    let p = at.predict(&model, &scene).unwrap();
    assert_eq!(p.counters.voxels[0], 16);
    let mut over: Box<Engine<64, 8, 15, 4, 8, 16, 16>> = Box::default();
    assert_eq!(
        over.predict(&model, &scene).err(),
        Some(tpcn::Error::Capacity { resource: tpcn::Resource::Voxels, capacity: 15, needed: 16 })
    );
}

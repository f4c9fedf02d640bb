//! Bad and edge-case scenes on the model under test (docs/RELIABILITY.md): at and one past every capacity of the
//! scene and the engine, NaN and infinities in every field, frames out of range, out of order and repeated, empty
//! scenes and instances, a one-point target, everything but the target cropped, duplicate track ids, extreme
//! coordinates. Each gives its documented error or a valid forecast.

mod robust_common;

use std::sync::Mutex;

use robust_common::{fill, model_blob, street, Inst};
use tpcn::{Engine, Error, Kind, Model, Point, Resource, Scene, SceneError};

static ENGINE: Mutex<Engine> = Mutex::new(Engine::new());
static SCENE: Mutex<Scene> = Mutex::new(Scene::new());

fn model() -> Model<'static> {
    Model::from_bytes(model_blob()).unwrap()
}

/// A valid forecast: target first, `modes` modes, disp ascending, every value finite.
fn assert_valid(p: &tpcn::Prediction<'_>, scene_target: usize) {
    let t = p.agents.first().expect("the target is forecast");
    assert_eq!(t.instance as usize, scene_target);
    for a in p.agents {
        assert_eq!(a.modes, 6);
        assert!(a.disp().windows(2).all(|w| w[0] <= w[1]));
        assert!(a.disp().iter().all(|v| v.is_finite()));
        assert!(a.world().iter().flatten().flatten().all(|v| v.is_finite()), "world of {}", a.instance);
    }
}

fn predict(insts: &[Inst]) -> Result<Vec<tpcn::AgentForecast>, Error> {
    let mut scene = SCENE.lock().unwrap_or_else(|e| e.into_inner());
    let mut engine = ENGINE.lock().unwrap_or_else(|e| e.into_inner());
    scene.clear();
    for (k, t, p) in insts {
        scene.add(*k, *t, p)?;
    }
    let m = model();
    let p = engine.predict(&m, &scene)?;
    let target = insts.iter().position(|i| i.0 == Kind::Target).unwrap();
    assert_valid(&p, target);
    Ok(p.agents.to_vec())
}

/// `n` lane points on a square grid from (-20, -20), `spacing` apart (distinct voxels for spacing >= 0.2).
fn grid(n: usize, spacing: f64) -> Vec<Point> {
    let side = (n as f64).sqrt().ceil() as usize;
    (0..n).map(|k| Point::new(spacing * (k % side) as f64 - 20.0, spacing * (k / side) as f64 - 20.0, 0)).collect()
}

fn target() -> Inst {
    (Kind::Target, 1, vec![Point::new(-0.6, 0.0, 18), Point::new(0.0, 0.0, 19)])
}

#[test]
fn engine_capacities_at_and_one_past() {
    let m = model();
    // points surviving the crop: P = 32
    let mut e: Box<Engine<32, 16, 64, 8, 16, 32, 128>> = Box::new(Engine::new());
    let mut s: Scene<64, 16> = Scene::new();
    for (n, want) in [(30, None), (31, Some((Resource::Points, 32, 33)))] {
        fill(&mut s, &[target(), (Kind::Lane, 2, grid(n, 0.5))]);
        let got = e.predict(&m, &s).err();
        match want {
            None => assert_eq!(got, None, "{} points", n + 2),
            Some((resource, capacity, needed)) => assert_eq!(got, Some(Error::Capacity { resource, capacity, needed })),
        }
    }
    // instances: I = 4
    let mut e: Box<Engine<64, 4, 64, 8, 16, 32, 128>> = Box::new(Engine::new());
    let lane = |k: i64| (Kind::Lane, 10 + k, vec![Point::new(k as f64, 5.0, 0)]);
    fill(&mut s, &[target(), lane(0), lane(1), lane(2)]);
    assert!(e.predict(&m, &s).is_ok());
    fill(&mut s, &[target(), lane(0), lane(1), lane(2), lane(3)]);
    assert_eq!(
        e.predict(&m, &s).err(),
        Some(Error::Capacity { resource: Resource::Instances, capacity: 4, needed: 5 })
    );
    // forecast agents: A = 2 (needed reports the agents of the scene)
    let mut e: Box<Engine<64, 16, 64, 2, 16, 32, 128>> = Box::new(Engine::new());
    let agent = |k: i64| (Kind::Agent, 20 + k, vec![Point::new(k as f64 + 3.0, -3.0, 19)]);
    fill(&mut s, &[target(), agent(0)]);
    assert_eq!(e.predict(&m, &s).map(|p| p.agents.len()).ok(), Some(2));
    fill(&mut s, &[target(), agent(0), agent(1)]);
    assert_eq!(e.predict(&m, &s).err(), Some(Error::Capacity { resource: Resource::Agents, capacity: 2, needed: 3 }));
    // voxels of one block: V = 24; points 0.5 m apart are in distinct 0.2 m voxels in every block
    let mut e: Box<Engine<64, 16, 24, 8, 16, 32, 128>> = Box::new(Engine::new());
    fill(&mut s, &[target(), (Kind::Lane, 2, grid(22, 0.5))]);
    assert!(e.predict(&m, &s).is_ok());
    fill(&mut s, &[target(), (Kind::Lane, 2, grid(23, 0.5))]);
    assert_eq!(e.predict(&m, &s).err(), Some(Error::Capacity { resource: Resource::Voxels, capacity: 24, needed: 25 }));
    // model capacities (synthetic model: nsample 16, widest row 32, head 128), checked before anything else
    fill(&mut s, &[target()]);
    assert!(Engine::<64, 16, 64, 8, 16, 32, 128>::new().predict(&m, &s).is_ok());
    let cap = |r, c, n| Some(Error::Capacity { resource: r, capacity: c, needed: n });
    assert_eq!(Engine::<64, 16, 64, 8, 15, 32, 128>::new().predict(&m, &s).err(), cap(Resource::Nsample, 15, 16));
    assert_eq!(Engine::<64, 16, 64, 8, 16, 31, 128>::new().predict(&m, &s).err(), cap(Resource::Width, 31, 32));
    assert_eq!(Engine::<64, 16, 64, 8, 16, 32, 127>::new().predict(&m, &s).err(), cap(Resource::HeadWidth, 127, 128));
}

#[test]
fn default_scene_and_engine_full_to_capacity() {
    // 8192 points (the default scene and engine capacity), in distinct voxels inside the crop: forecasts
    let mut lanes: Vec<Inst> = vec![target()];
    let all = grid(8190, 0.45);
    for (k, chunk) in all.chunks(10).enumerate() {
        lanes.push((Kind::Lane, 100 + k as i64, chunk.to_vec()));
    }
    assert_eq!(lanes.len(), 820);
    let agents = predict(&lanes).unwrap();
    assert_eq!(agents.len(), 1);
    // one more point: the scene refuses it, naming the instance and the first point that does not fit
    let mut scene = SCENE.lock().unwrap_or_else(|e| e.into_inner());
    fill(&mut *scene, &lanes);
    assert_eq!(scene.point_count(), 8192);
    let two = [Point::new(1.0, 1.0, 0), Point::new(2.0, 1.0, 0)];
    assert_eq!(
        scene.add(Kind::Lane, 9, &two),
        Err(SceneError::TooManyPoints { instance: 820, point: 0, capacity: 8192 })
    );
    // 1024 instances: the 1025th is refused
    scene.clear();
    scene.add(Kind::Target, 1, &[Point::new(0.0, 0.0, 19)]).unwrap();
    for k in 1..1024 {
        scene.add(Kind::Agent, 1000 + k, &[Point::new(k as f64 * 0.001, 1.0, 19)]).unwrap();
    }
    assert_eq!(
        scene.add(Kind::Lane, 0, &two[..1]),
        Err(SceneError::TooManyInstances { instance: 1024, capacity: 1024 })
    );
    // and 1024 forecast agents exceed the engine's 256
    let mut engine = ENGINE.lock().unwrap_or_else(|e| e.into_inner());
    assert_eq!(
        engine.predict(&model(), &scene).err(),
        Some(Error::Capacity { resource: Resource::Agents, capacity: 256, needed: 1024 })
    );
}

#[test]
fn non_finite_values_in_every_field_and_position() {
    let base = street([10.0, -3.0]);
    for (ii, (kind, _, pts)) in base.iter().enumerate() {
        for point in [0, pts.len() / 2, pts.len() - 1] {
            for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY, -f64::NAN] {
                for coord in 0..2 {
                    let mut s = base.clone();
                    let p = &mut s[ii].2[point];
                    if coord == 0 {
                        p.x = bad
                    } else {
                        p.y = bad
                    }
                    assert_eq!(
                        predict(&s).err(),
                        Some(Error::Scene(SceneError::NonFinite { instance: ii, point })),
                        "{kind:?} instance {ii} point {point} coord {coord} = {bad}"
                    );
                }
            }
        }
    }
}

#[test]
fn frames_out_of_range_out_of_order_repeated() {
    let base = street([0.0, 0.0]);
    for (ii, (kind, _, pts)) in base.iter().enumerate() {
        let bad: &[i32] =
            if *kind == Kind::Lane { &[1, -1, 19, i32::MAX, i32::MIN] } else { &[20, -1, 50, i32::MAX, i32::MIN] };
        for &f in bad {
            let mut s = base.clone();
            let point = pts.len() - 1;
            s[ii].2[point].frame = f;
            assert_eq!(
                predict(&s).err(),
                Some(Error::Scene(SceneError::FrameOutOfRange { instance: ii, point, frame: f }))
            );
        }
        if kind.is_agent() && pts.len() >= 3 {
            let mut s = base.clone();
            s[ii].2.swap(1, 2);
            assert_eq!(predict(&s).err(), Some(Error::Scene(SceneError::FrameOutOfOrder { instance: ii, point: 2 })));
            let mut s = base.clone();
            s[ii].2[2].frame = s[ii].2[1].frame;
            assert_eq!(predict(&s).err(), Some(Error::Scene(SceneError::FrameDuplicated { instance: ii, point: 2 })));
        }
    }
    // the target not observed now
    let mut s = base.clone();
    s[1].2.pop();
    assert_eq!(predict(&s).err(), Some(Error::Scene(SceneError::TargetNotObservedNow { instance: 1 })));
}

#[test]
fn empty_scene_empty_instance_no_or_two_targets() {
    assert_eq!(predict(&[]).err(), Some(Error::Scene(SceneError::NoTarget)));
    let lanes_only: Vec<Inst> = street([0.0, 0.0]).into_iter().filter(|i| i.0 != Kind::Target).collect();
    assert_eq!(predict(&lanes_only).err(), Some(Error::Scene(SceneError::NoTarget)));
    let mut s = street([0.0, 0.0]);
    s.insert(2, (Kind::Agent, 5, vec![]));
    assert_eq!(predict(&s).err(), Some(Error::Scene(SceneError::EmptyInstance { instance: 2 })));
    let mut s = street([0.0, 0.0]);
    s.push(target());
    assert_eq!(predict(&s).err(), Some(Error::Scene(SceneError::TwoTargets { first: 1, second: 5 })));
}

#[test]
fn one_point_target_and_everything_else_cropped() {
    // a target of one point: heading falls back to the world axes (MODEL.md 2.2)
    let mut scene = SCENE.lock().unwrap_or_else(|e| e.into_inner());
    let mut engine = ENGINE.lock().unwrap_or_else(|e| e.into_inner());
    let m = model();
    fill(&mut *scene, &[(Kind::Target, 4, vec![Point::new(100.0, 200.0, 19)])]);
    let p = engine.predict(&m, &scene).unwrap();
    assert_valid(&p, 0);
    assert_eq!((p.frame.origin, p.frame.c, p.frame.s), ([100.0, 200.0], 1.0, 0.0));
    assert_eq!((p.agents.len(), p.counters.points_used, p.counters.points_cropped), (1, 1, 0));
    // every other point beyond the 48 m crop (one at exactly 48.0001 m): only the target is left
    let far = |dx: f64, dy: f64, t: i32| Point::new(100.0 + dx, 200.0 + dy, t);
    let insts: Vec<Inst> = vec![
        (Kind::Agent, 5, vec![far(48.0001, 0.0, 18), far(60.0, 0.0, 19)]),
        (Kind::Target, 4, vec![far(-150.0, 0.0, 17), far(0.0, 0.0, 19)]),
        (Kind::Lane, 6, vec![far(0.0, -49.0, 0), far(0.0, 49.0, 0), far(1e6, 1e6, 0)]),
    ];
    fill(&mut *scene, &insts);
    let p = engine.predict(&m, &scene).unwrap();
    assert_valid(&p, 1);
    assert_eq!((p.agents.len(), p.counters.instances), (1, 1));
    assert_eq!((p.counters.points_used, p.counters.points_cropped), (1, 6));
    assert_eq!(p.counters.agents_not_forecast, 1); // agent 5, cropped away
                                                   // exactly on the crop border (inclusive) survives
    fill(&mut *scene, &[(Kind::Target, 4, vec![far(0.0, 0.0, 19)]), (Kind::Agent, 5, vec![far(48.0, -48.0, 19)])]);
    let p = engine.predict(&m, &scene).unwrap();
    assert_eq!((p.agents.len(), p.counters.points_cropped), (2, 0));
}

#[test]
fn duplicate_agent_track_ids_are_refused_lanes_may_share() {
    // docs/ENGINE.md, "Input contract": agent track ids (target included) are unique, the error names both
    // instances; lanes may reuse any id
    let mut s = street([5.0, 5.0]);
    for i in &mut s {
        i.1 = 42;
    }
    let e = SceneError::DuplicateTrack { first: 0, second: 1, track: 42 };
    assert_eq!(predict(&s).err(), Some(Error::Scene(e)));
    let mut s = street([5.0, 5.0]);
    s[2].1 = 7; // lane 100 takes agent 7's id, lane 101 the target's
    s[4].1 = 1;
    let agents = predict(&s).unwrap();
    assert_eq!(agents.iter().map(|a| (a.track, a.instance)).collect::<Vec<_>>(), [(1, 1), (7, 0), (8, 3)]);
    // and any i64 is a valid id
    let mut s = street([5.0, 5.0]);
    s[0].1 = i64::MIN;
    s[1].1 = i64::MAX;
    let agents = predict(&s).unwrap();
    assert_eq!((agents[0].track, agents[1].track), (i64::MAX, i64::MIN));
}

#[test]
fn coordinates_within_1e7_m_give_the_same_forecast_beyond_are_refused() {
    // far from the world origin (UTM-like, up to the 1e7 m bound of docs/ENGINE.md "Input contract"): where
    // `p - origin` is exact, the local forecast is bit-identical and the world one is the same shifted
    let near = predict(&street([0.0, 0.0])).unwrap();
    for origin in [[4.5e6, -3.2e6], [-9.9e6, 9.9e6]] {
        let far = predict(&street(origin)).unwrap();
        for (a, b) in near.iter().zip(&far) {
            assert!(a.local == b.local, "local forecast at {origin:?}");
            for (p, q) in a.world().iter().flatten().zip(b.world().iter().flatten()) {
                assert!((p[0] + origin[0] - q[0]).abs() < 1e-6 * origin[0].abs(), "{p:?} vs {q:?}");
            }
        }
    }
    // beyond 1e7 m (what used to reach the overflow fallbacks of RELIABILITY.md F1): refused, naming the point
    let out = |instance, point| Some(Error::Scene(SceneError::CoordinateOutOfRange { instance, point }));
    let cases: Vec<(Vec<Inst>, Option<Error>)> = vec![
        (vec![(Kind::Target, 1, vec![Point::new(-1e308, 0.0, 18), Point::new(1e308, 0.0, 19)])], out(0, 0)),
        (vec![(Kind::Target, 1, vec![Point::new(0.0, 0.0, 18), Point::new(f64::MAX, f64::MAX, 19)])], out(0, 1)),
        (vec![(Kind::Target, 1, vec![Point::new(0.0, 1e200, 18), Point::new(0.0, -1e200, 19)])], out(0, 0)),
        (vec![(Kind::Target, 1, vec![Point::new(1e39, 0.0, 17), Point::new(0.0, 0.0, 19)])], out(0, 0)),
        (
            vec![
                (Kind::Target, 1, vec![Point::new(0.0, 0.0, 18), Point::new(1.0, 0.0, 19)]),
                (Kind::Agent, 2, vec![Point::new(2.0, 2.0, 3), Point::new(2.0, 2.0, 19)]),
                (Kind::Lane, 3, vec![Point::new(3.0, 3.0, 0), Point::new(1.0000001e7, 0.0, 0)]),
            ],
            out(2, 1),
        ),
    ];
    for (k, (c, want)) in cases.iter().enumerate() {
        assert_eq!(&predict(c).err(), want, "case {k}");
    }
    // the bound itself and subnormals: valid forecasts
    let ok: Vec<Vec<Inst>> = vec![
        vec![(Kind::Target, 1, vec![Point::new(1e7, -1e7, 18), Point::new(1e7, -1e7 + 1.0, 19)])],
        vec![(Kind::Target, 1, vec![Point::new(5e-324, -5e-324, 18), Point::new(0.0, 0.0, 19)])],
    ];
    for (k, c) in ok.iter().enumerate() {
        let r = predict(c);
        assert!(r.is_ok(), "case {k}: {:?}", r.err());
    }
}

#[test]
fn a_step_beyond_100_m_per_frame_is_refused() {
    // docs/ENGINE.md, "Input contract": agent 8 of the street jumps 1e300 m, then 250 m in 2 frames (over 200);
    // 200 m in 2 frames is accepted
    let with_step = |dx: f64| {
        let mut s = street([0.0, 0.0]);
        let p = &mut s[3].2; // agent 8: frames 3, 7, 12, 19
        p[2].x = p[1].x + dx; // frames 7 -> 12: 5 frames, 500 m allowed
        s
    };
    let too_fast = Some(Error::Scene(SceneError::TooFast { instance: 3, point: 2 }));
    assert_eq!(
        predict(&with_step(1e300)).err(),
        Some(Error::Scene(SceneError::CoordinateOutOfRange { instance: 3, point: 2 }))
    );
    assert_eq!(predict(&with_step(500.001)).err(), too_fast);
    assert!(predict(&with_step(480.0)).is_ok()); // the next step (12 -> 19, 7 frames) is 480 m back: within 700 m
}

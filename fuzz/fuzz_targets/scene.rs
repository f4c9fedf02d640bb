//! Scene building and predict from arbitrary instances (any floats, frames, counts), on an engine of tiny
//! capacities (so the fuzzer reaches every capacity error) or the default one. Oracles: `Scene::add` returns the
//! error an independent re-statement of the rules (docs: MODEL.md 1, scene.rs) predicts and leaves the scene
//! unchanged on error; a forecast satisfies `check_prediction`; a second forecast (after another scene) is
//! bit-identical; the tiny engine and the default engine agree bit for bit when both succeed. The model is the
//! shipped int8 one, so also: `Int8Engine` (int8 buffers) of the same capacities gives exactly `Engine`'s result
//! (the same forecast bits or the same error), and the default `Int8Engine` (fewer agents and voxels) gives the
//! default `Engine`'s forecast or a capacity error.
#![no_main]

use std::sync::Mutex;

use libfuzzer_sys::fuzz_target;
use tpcn::{Engine, Error, Int8Engine, Kind, Point, Resource, Scene, SceneError};
use tpcn_fuzz::{check_prediction, fingerprint, instances, model, Reader};

type SmallEngine = Engine<48, 12, 40, 6, 32, 64, 512>;
type SmallScene = Scene<64, 16>;

type SmallInt8 = Int8Engine<48, 12, 40, 6, 32, 64, 512>;

static SMALL: Mutex<SmallEngine> = Mutex::new(Engine::new());
static SMALL8: Mutex<SmallInt8> = Mutex::new(Int8Engine::new());
static BIG8: Mutex<Int8Engine> = Mutex::new(Int8Engine::new());
static BIG: Mutex<Engine> = Mutex::new(Engine::new());
static SCENE_S: Mutex<SmallScene> = Mutex::new(Scene::new());
static SCENE_B: Mutex<Scene> = Mutex::new(Scene::new());
static OTHER: Mutex<SmallScene> = Mutex::new(Scene::new());

/// The error `Scene::add` must return, restated from the documented rules (None: accepted).
#[allow(clippy::too_many_arguments)]
fn expected(
    n_inst: usize,
    n_points: usize,
    has_target: Option<usize>,
    agent_tracks: &[(usize, i64)],
    track: i64,
    cap: (usize, usize),
    kind: Kind,
    pts: &[Point],
) -> Option<SceneError> {
    let instance = n_inst;
    if instance >= cap.1 {
        return Some(SceneError::TooManyInstances { instance, capacity: cap.1 });
    }
    if pts.is_empty() {
        return Some(SceneError::EmptyInstance { instance });
    }
    if let (Kind::Target, Some(first)) = (kind, has_target) {
        return Some(SceneError::TwoTargets { first, second: instance });
    }
    if kind != Kind::Lane {
        if let Some(&(first, _)) = agent_tracks.iter().find(|a| a.1 == track) {
            return Some(SceneError::DuplicateTrack { first, second: instance, track });
        }
    }
    for (point, p) in pts.iter().enumerate() {
        if p.x.is_nan() || p.y.is_nan() || p.x.is_infinite() || p.y.is_infinite() {
            return Some(SceneError::NonFinite { instance, point });
        }
        if p.x.abs() > 1e7 || p.y.abs() > 1e7 {
            return Some(SceneError::CoordinateOutOfRange { instance, point });
        }
        let in_range = if kind == Kind::Lane { p.frame == 0 } else { p.frame >= 0 && p.frame <= 19 };
        if !in_range {
            return Some(SceneError::FrameOutOfRange { instance, point, frame: p.frame });
        }
        if kind != Kind::Lane && point > 0 {
            let q = pts[point - 1].frame;
            if p.frame < q {
                return Some(SceneError::FrameOutOfOrder { instance, point });
            }
            if p.frame == q {
                return Some(SceneError::FrameDuplicated { instance, point });
            }
            // docs/ENGINE.md: dx^2 + dy^2 <= (100 m * frame gap)^2, in f64
            let (o, g) = (pts[point - 1], f64::from(p.frame - q) * 100.0);
            if (p.x - o.x) * (p.x - o.x) + (p.y - o.y) * (p.y - o.y) > g * g {
                return Some(SceneError::TooFast { instance, point });
            }
        }
    }
    if n_points + pts.len() > cap.0 {
        return Some(SceneError::TooManyPoints { instance, point: cap.0 - n_points, capacity: cap.0 });
    }
    None
}

fn build<const P: usize, const I: usize>(scene: &mut Scene<P, I>, raw: &[tpcn_fuzz::RawInstance]) {
    scene.clear();
    let mut target = None;
    let mut agent_tracks = Vec::new();
    for r in raw {
        let before = (scene.instance_count(), scene.point_count());
        let want = expected(before.0, before.1, target, &agent_tracks, r.track, (P, I), r.kind, &r.points);
        let got = scene.add(r.kind, r.track, &r.points);
        match (got, want) {
            (Ok(i), None) => {
                assert_eq!(i, before.0);
                assert_eq!((scene.instance_count(), scene.point_count()), (before.0 + 1, before.1 + r.points.len()));
                if r.kind == Kind::Target {
                    target = Some(i);
                }
                if r.kind != Kind::Lane {
                    agent_tracks.push((i, r.track));
                }
            }
            (Err(e), Some(w)) => {
                assert_eq!(e, w);
                assert_eq!((scene.instance_count(), scene.point_count()), before, "a failed add changes nothing");
            }
            (g, w) => panic!("Scene::add gave {g:?}, the rules say {w:?}"),
        }
    }
}

fn check_error<const P: usize, const I: usize>(e: &Error, scene: &Scene<P, I>) {
    match e {
        Error::Scene(SceneError::NoTarget) => {
            assert!(scene.instances().iter().all(|i| i.kind != Kind::Target))
        }
        Error::Scene(SceneError::TargetNotObservedNow { instance }) => {
            let t = &scene.instances()[*instance];
            assert_eq!(t.kind, Kind::Target);
            assert_ne!(scene.frames(t).last(), Some(&19));
        }
        Error::Capacity { resource, capacity, needed } => {
            assert!(needed > capacity);
            assert!(matches!(resource, Resource::Points | Resource::Instances | Resource::Voxels | Resource::Agents));
        }
        e => panic!("predict returned {e:?}, which scene building should have caught"),
    }
}

fuzz_target!(|data: &[u8]| {
    let model = model();
    let mut r = Reader::new(data);
    let flags = r.u8();
    let raw = instances(&mut r, 24);
    let mut small = SMALL.lock().unwrap();
    let mut big = BIG.lock().unwrap();
    if flags & 1 == 0 {
        let mut scene = SCENE_S.lock().unwrap();
        build(&mut scene, &raw);
        let got = small.predict(model, &scene).map(|p| {
            check_prediction(&scene, model, &p);
            fingerprint(&p)
        });
        if model.is_int8() {
            let mut small8 = SMALL8.lock().unwrap();
            let got8 = small8.predict(model, &scene).map(|p| fingerprint(&p));
            assert!(got8 == got, "Int8Engine and Engine of the same capacities disagree");
        }
        let first = match got {
            Ok(f) => f,
            Err(e) => {
                check_error(&e, &scene);
                return;
            }
        };
        if flags & 2 != 0 {
            // another scene in between: no state leaks
            let mut other = OTHER.lock().unwrap();
            other.clear();
            let _ = other.add(Kind::Target, 1, &[Point::new(3.0, 4.0, 18), Point::new(4.0, 4.5, 19)]);
            let _ = other.add(Kind::Lane, 2, &[Point::new(0.0, 4.0, 0), Point::new(9.0, 4.0, 0)]);
            small.predict(model, &other).expect("the in-between scene predicts");
            let again = fingerprint(&small.predict(model, &scene).expect("the same scene predicts again"));
            assert!(first == again, "second forecast of the same scene differs");
        }
        if flags & 4 != 0 {
            let b = fingerprint(&big.predict(model, &scene).expect("what fits the small engine fits the default"));
            assert!(first == b, "the small and the default engine disagree");
        }
    } else {
        let mut scene = SCENE_B.lock().unwrap();
        build(&mut scene, &raw);
        let got = match big.predict(model, &scene) {
            Ok(p) => {
                check_prediction(&scene, model, &p);
                Some(fingerprint(&p))
            }
            Err(e) => {
                check_error(&e, &scene);
                None
            }
        };
        if let (true, Some(want)) = (model.is_int8(), got) {
            let mut big8 = BIG8.lock().unwrap();
            match big8.predict(model, &scene) {
                Ok(p) => assert!(fingerprint(&p) == want, "the default Int8Engine and Engine disagree"),
                Err(Error::Capacity { resource, capacity, needed }) => {
                    assert!(needed > capacity && matches!(resource, Resource::Agents | Resource::Voxels))
                }
                Err(e) => panic!("the default Int8Engine fails where Engine forecasts: {e:?}"),
            }
        }
    }
});

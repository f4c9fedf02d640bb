//! Determinism (docs/RELIABILITY.md): the same scene gives bit-identical output from run to run, after any other
//! scene (no state leaks between predictions, also after failed ones), in a fresh engine, and regardless of
//! instance order up to the documented rules (MODEL.md: order decides memory layout, the last ball-query tie rule
//! and f32 summation order only). Both the f32 model and the shipped int8 one (`models/default.tpcn`), the int8 one
//! through `Engine` (the C API's engine) and `Int8Engine`, which must agree bit for bit.

mod robust_common;

use std::sync::Mutex;

use robust_common::{bits, fill, int8_blob, model_blob, street, Inst, Rng};
use tpcn::{Engine, Int8Engine, Kind, Model, Point, Scene};

static ENGINE: Mutex<Engine> = Mutex::new(Engine::new());
static SCENE: Mutex<Scene> = Mutex::new(Scene::new());
static INT8: Mutex<Int8Engine> = Mutex::new(Int8Engine::new());

/// Scenes of the committed fixtures (AV1, AV2, synthetic), the first of each file.
fn fixture_scenes() -> Vec<Vec<Inst>> {
    let mut out = Vec::new();
    for f in ["av1_val.tpcnd", "synth_small.tpcnd", "av2_0a0a2bb7-c4f4-44cd-958a-9ee15cb34aca.tpcnd"] {
        let ds = tpcn_tools::dataset::read(&robust_common::root().join("tests/fixtures").join(f)).unwrap();
        for s in ds.scenes.iter().take(2) {
            out.push(
                s.instances
                    .iter()
                    .map(|i| {
                        let kind = match i.kind {
                            tpcn_tools::dataset::Kind::Target => Kind::Target,
                            tpcn_tools::dataset::Kind::Agent => Kind::Agent,
                            tpcn_tools::dataset::Kind::Lane => Kind::Lane,
                        };
                        (kind, i.track, i.points.iter().map(|p| Point::new(p.x, p.y, p.frame)).collect())
                    })
                    .collect(),
            );
        }
    }
    out
}

#[test]
fn same_scene_same_bits_after_any_other_scene() {
    no_leaks(model_blob());
}

#[test]
fn int8_same_scene_same_bits_after_any_other_scene() {
    no_leaks(int8_blob());
}

/// One `Int8Engine` over every ordered pair of scenes (and a failing scene between): each forecast is bit-identical
/// to `Engine`'s fresh-engine reference for the same scene.
#[test]
fn int8_engine_has_no_state_leaks_and_matches_engine() {
    let model = Model::from_bytes(int8_blob()).unwrap();
    assert!(model.is_int8());
    let mut engine = ENGINE.lock().unwrap();
    let mut int8 = INT8.lock().unwrap();
    let mut scene = SCENE.lock().unwrap();
    let mut scenes = fixture_scenes();
    scenes.push(street([3.0, 4.0]));
    let mut reference = Vec::new();
    for s in &scenes {
        fill(&mut *scene, s);
        reference.push(bits(&engine.predict(&model, &scene).unwrap()));
    }
    let bad: Vec<Inst> = vec![(Kind::Target, 1, vec![Point::new(0.0, 0.0, 18)])];
    for (a, sa) in scenes.iter().enumerate() {
        for (b, sb) in scenes.iter().enumerate() {
            fill(&mut *scene, sa);
            int8.predict(&model, &scene).unwrap();
            fill(&mut *scene, &bad);
            assert!(int8.predict(&model, &scene).is_err());
            fill(&mut *scene, sb);
            let got = bits(&int8.predict(&model, &scene).unwrap());
            assert!(got == reference[b], "Int8Engine: scene {b} after scene {a} differs from Engine");
        }
    }
}

fn no_leaks(blob: &[u8]) {
    let model = Model::from_bytes(blob).unwrap();
    let mut engine = ENGINE.lock().unwrap();
    let mut scene = SCENE.lock().unwrap();
    let mut scenes = fixture_scenes();
    scenes.push(street([3.0, 4.0]));
    // reference: each scene in a fresh engine of its own
    let mut reference = Vec::new();
    for s in &scenes {
        fill(&mut *scene, s);
        let sc: &Scene = &scene;
        // a new engine for each (built in a thread with room for it on the stack, then boxed)
        let b = std::thread::scope(|t| {
            std::thread::Builder::new()
                .stack_size(64 << 20)
                .spawn_scoped(t, || {
                    let mut fresh: Box<Engine> = Box::new(Engine::new());
                    bits(&fresh.predict(&model, sc).unwrap())
                })
                .unwrap()
                .join()
                .unwrap()
        });
        reference.push(b);
    }
    // then every scene after every other one (and after a failing scene) in one engine
    let bad: Vec<Inst> = vec![(Kind::Target, 1, vec![Point::new(0.0, 0.0, 18)])];
    for (a, sa) in scenes.iter().enumerate() {
        for (b, sb) in scenes.iter().enumerate() {
            fill(&mut *scene, sa);
            engine.predict(&model, &scene).unwrap();
            fill(&mut *scene, &bad);
            assert!(engine.predict(&model, &scene).is_err());
            fill(&mut *scene, sb);
            let got = bits(&engine.predict(&model, &scene).unwrap());
            assert!(got == reference[b], "scene {b} after scene {a} differs from a fresh engine");
        }
    }
}

/// Permuting instances: the same agents are forecast (matched by track id), within f32 summation-order rounding;
/// the output order is the documented one (target first, then agents in the new scene order).
#[test]
fn instance_order_changes_only_rounding() {
    permutations(model_blob(), 1e-3);
}

/// As above for the int8 model. Integer sums do not depend on order; what remains is the f32 preprocessing and
/// the ball-query tie rule (a tie between equidistant neighbours is broken by point index, which follows the
/// instance order), so the tolerance is the f32 one; `Int8Engine` gives `Engine`'s bits for every order.
#[test]
fn int8_instance_order_changes_only_rounding() {
    permutations(int8_blob(), 1e-3);
}

fn permutations(blob: &[u8], tol: f64) {
    let model = Model::from_bytes(blob).unwrap();
    let mut engine = ENGINE.lock().unwrap();
    let mut int8 = INT8.lock().unwrap();
    let mut scene = SCENE.lock().unwrap();
    let mut identical = 0;
    let mut rng = Rng(7);
    let mut worst = 0.0f64;
    for (si, base) in fixture_scenes().into_iter().enumerate() {
        // make track ids unique so that agents can be matched across orders
        let base: Vec<Inst> = base.into_iter().enumerate().map(|(k, (kd, _, p))| (kd, k as i64, p)).collect();
        fill(&mut *scene, &base);
        let want = engine.predict(&model, &scene).unwrap().agents.to_vec();
        for _ in 0..3 {
            let mut perm = base.clone();
            for k in (1..perm.len()).rev() {
                perm.swap(k, rng.below(k + 1));
            }
            fill(&mut *scene, &perm);
            let pred = engine.predict(&model, &scene).unwrap();
            if model.is_int8() {
                let want_bits = bits(&pred);
                assert!(bits(&int8.predict(&model, &scene).unwrap()) == want_bits, "Int8Engine != Engine");
            }
            let got = engine.predict(&model, &scene).unwrap().agents.to_vec();
            assert_eq!(got.len(), want.len());
            assert_eq!(got[0].track, want[0].track, "target first");
            let order: Vec<i64> = perm.iter().filter(|i| i.0 == Kind::Agent).map(|i| i.1).collect();
            let got_order: Vec<i64> = got[1..].iter().map(|a| a.track).collect();
            let kept: Vec<i64> = order.into_iter().filter(|t| got_order.contains(t)).collect();
            assert_eq!(got_order, kept, "agents in scene order");
            let mut same = true;
            for g in &got {
                let w = want.iter().find(|w| w.track == g.track).unwrap();
                for (p, q) in g.world().iter().flatten().zip(w.world().iter().flatten()) {
                    let d = (p[0] - q[0]).abs().max((p[1] - q[1]).abs());
                    worst = worst.max(d);
                    same &= d == 0.0;
                    assert!(d < tol, "scene {si} track {}: {p:?} vs {q:?}", g.track);
                }
            }
            identical += usize::from(same);
        }
    }
    let label = if model.is_int8() { "int8" } else { "f32" };
    println!("{label}: worst world difference over permutations: {worst:e} m; {identical} of the permuted scenes bit-identical");
}

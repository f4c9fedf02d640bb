//! A counting global allocator shows that `Engine::predict` (and `Model::from_bytes`, `Scene::add`) allocate
//! nothing. This file has its own test binary, so no other test's allocations interfere; the counter only counts
//! on the thread that armed it.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};

use tpcn::blob::{self, Precision, TensorSource};
use tpcn::{Config, Engine, Kind, Model, Point, Scene, TensorId};

struct Counting;
static ALLOCS: AtomicUsize = AtomicUsize::new(0);
thread_local! {
    static ARMED: Cell<bool> = const { Cell::new(false) };
}

// SAFETY: every method forwards to `System` with the caller's arguments unchanged; the only addition is a counter.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        if ARMED.with(|a| a.get()) {
            ALLOCS.fetch_add(1, Ordering::SeqCst);
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        // SAFETY: `p` was allocated by `System` with layout `l`.
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        if ARMED.with(|a| a.get()) {
            ALLOCS.fetch_add(1, Ordering::SeqCst);
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

struct W(Vec<(TensorId, Vec<f32>)>);
impl TensorSource for W {
    fn tensor(&self, id: TensorId) -> Option<&[f32]> {
        self.0.iter().find(|(i, _)| *i == id).map(|(_, v)| v.as_slice())
    }
}

fn counted<R>(f: impl FnOnce() -> R) -> (R, usize) {
    let before = ALLOCS.load(Ordering::SeqCst);
    ARMED.with(|a| a.set(true));
    let r = f();
    ARMED.with(|a| a.set(false));
    (r, ALLOCS.load(Ordering::SeqCst) - before)
}

#[test]
fn predict_allocates_nothing() {
    let cfg = Config::default();
    let mut k = 0u32;
    let w = W(TensorId::all(&cfg)
        .map(|(id, s)| {
            (
                id,
                (0..s.numel())
                    .map(|_| {
                        k = k.wrapping_mul(1_103_515_245).wrapping_add(12345);
                        ((k >> 9) as f32 / (1u32 << 23) as f32 - 0.5) * 0.2
                    })
                    .collect(),
            )
        })
        .collect());
    let mut bytes = vec![0u8; blob::encoded_len(&cfg, Precision::F32)];
    blob::write(&cfg, Precision::F32, &w, &mut bytes).unwrap();
    // the counter is live: a Vec allocates
    let (_, n) = counted(|| vec![1u8; 10]);
    assert_eq!(n, 1);

    static ENGINE: std::sync::Mutex<Engine> = std::sync::Mutex::new(Engine::new());
    static SCENE: std::sync::Mutex<Scene> = std::sync::Mutex::new(Scene::new());
    let mut engine = ENGINE.lock().unwrap();
    let mut scene = SCENE.lock().unwrap();
    let target: Vec<Point> = (0..20).map(|t| Point::new(t as f64 * 0.8, 0.1 * t as f64, t)).collect();
    let agent: Vec<Point> = (5..20).map(|t| Point::new(3.0 + t as f64 * 0.5, -4.0, t)).collect();
    let lane: Vec<Point> = (0..40).map(|k| Point::new(-10.0 + k as f64, 1.5, 0)).collect();
    let ((), n) = counted(|| {
        let model = Model::from_bytes(&bytes).unwrap();
        for round in 0..2 {
            scene.clear();
            scene.add(Kind::Agent, 2, &agent).unwrap();
            scene.add(Kind::Target, 1, &target).unwrap();
            scene.add(Kind::Lane, 3, &lane[round..]).unwrap();
            let p = engine.predict(&model, &scene).unwrap();
            assert_eq!(p.agents.len(), 2);
            assert_eq!(p.agents[0].track, 1);
            assert_eq!(p.counters.points_used, 20 + 15 + 40 - round);
        }
    });
    assert_eq!(n, 0, "allocations during from_bytes / scene building / predict");
}

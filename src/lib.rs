//! `tpcn`: TPCN motion forecasting core.
//!
//! `#![no_std]`, no `alloc`: every buffer has a capacity fixed at compile time, so the memory a forecast needs is
//! known before it runs. See `docs/MODEL.md` for the network this crate implements, `docs/FORMAT.md` for the model
//! blob and `docs/ENGINE.md` for the engine's memory.
//!
//! ```text
//! scene -> preprocess -> per block: geometry plan (voxel_hash, ball_query) -> backend (f32 or int8): spatial ->
//!          temporal -> head -> output
//! ```
//!
//! Use: [`Model::from_bytes`] once (validates everything), build a [`Scene`], call [`Engine::predict`]:
//!
//! ```
//! use std::sync::Mutex;
//! use tpcn::blob::{self, Precision, TensorSource};
//! use tpcn::{Config, Engine, Kind, Model, Point, Scene, TensorId};
//!
//! // A blob, normally from `tpcn-tools convert`; here every weight is 0.01.
//! struct Constant(Vec<f32>);
//! impl TensorSource for Constant {
//!     fn tensor(&self, id: TensorId) -> Option<&[f32]> {
//!         let n = id.shape(&Config::default())?.numel();
//!         self.0.get(..n)
//!     }
//! }
//! let cfg = Config::default();
//! let mut bytes = vec![0u8; blob::encoded_len(&cfg, Precision::F32)];
//! blob::write(&cfg, Precision::F32, &Constant(vec![0.01; 360 * 128]), &mut bytes).unwrap();
//! let model = Model::from_bytes(&bytes).unwrap();
//!
//! // Engine and scene are large: static memory (all zeros, `.bss`), never the stack.
//! static ENGINE: Mutex<Engine> = Mutex::new(Engine::new());
//! static SCENE: Mutex<Scene> = Mutex::new(Scene::new());
//! let (mut engine, mut scene) = (ENGINE.lock().unwrap(), SCENE.lock().unwrap());
//! let target: Vec<Point> = (0..20).map(|t| Point::new(100.0 + t as f64, 50.0, t)).collect();
//! scene.add(Kind::Target, 42, &target).unwrap();
//! scene.add(Kind::Lane, 7, &[Point::new(90.0, 48.0, 0), Point::new(130.0, 48.0, 0)]).unwrap();
//!
//! let p = engine.predict(&model, &scene).unwrap();
//! let t = p.target().unwrap();
//! assert_eq!((t.track, t.modes), (42, 6));
//! let _endpoint_of_best_mode: [f64; 2] = t.world[0][29]; // world coordinates, modes sorted by `disp`
//! assert_eq!(p.counters.points_used, 22);
//! ```
#![no_std]
#![deny(missing_docs)]
#![deny(unsafe_code)]

#[cfg(any(test, feature = "std"))]
extern crate std;

mod backend;
pub mod ball_query;
pub mod blob;
pub mod config;
pub mod engine;
pub(crate) mod error;
#[allow(unsafe_code)] // the C ABI: raw pointers from C, every unsafe block has a `// SAFETY:` comment
pub mod ffi;
mod float;
mod geometry;
pub(crate) mod head;
pub mod kernels;
pub(crate) mod observer;
pub mod output;
pub mod preprocess;
pub mod quant;
pub mod scatter;
pub mod scene;
pub mod spatial;
pub(crate) mod temporal;
pub mod voxel_hash;

pub use blob::{Model, ModelError, Precision, TensorId};
pub use config::Config;
pub use engine::{Engine, Int8Engine};
pub use error::{Error, Resource};
pub use observer::{NoObserver, Observer, Tap};
pub use output::{AgentForecast, Counters, Prediction};
pub use scene::{Kind, Point, Scene, SceneError};

/// The README's Rust program, compiled and run by `cargo test --doc -p tpcn`.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
pub struct ReadmeDoctests;

/// Crate version, from `Cargo.toml`.
pub const VERSION: &str = env!("CARGO_PKG_VERSION");

/// The panic handler of bare-metal builds. The predict path has no reachable panic (docs/RELIABILITY.md); this
/// exists because a `staticlib` must name one.
#[cfg(all(feature = "panic-handler", not(feature = "std"), not(test)))]
#[panic_handler]
fn panic(_info: &core::panic::PanicInfo) -> ! {
    #[cfg(feature = "panic-link-check")]
    {
        extern "C" {
            /// Defined nowhere: a binary that can still reach a panic fails to link (tests/nopanic).
            fn tpcn_panic_path_reachable() -> !;
        }
        #[allow(unsafe_code)]
        // SAFETY: never called in a binary that links; that is the check.
        unsafe {
            tpcn_panic_path_reachable()
        }
    }
    #[cfg(not(feature = "panic-link-check"))]
    loop {
        core::hint::spin_loop();
    }
}

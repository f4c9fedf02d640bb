//! `tpcn`: TPCN motion forecasting core.
//!
//! `#![no_std]`, no `alloc`: every buffer has a capacity fixed at compile time, so the memory a forecast needs is
//! known before it runs. See `docs/MODEL.md` for the network this crate implements, `docs/FORMAT.md` for the model
//! blob and `docs/ENGINE.md` for the engine's memory.
//!
//! ```text
//! scene -> preprocess -> per block: ball_query + voxel_hash + scatter -> spatial -> temporal -> head -> output
//! ```
//!
//! Use: [`Model::from_bytes`] once (validates everything), build a [`Scene`], call [`Engine::predict`].
#![no_std]
#![deny(missing_docs)]
#![deny(unsafe_code)]

#[cfg(any(test, feature = "std"))]
extern crate std;

pub mod ball_query;
pub mod blob;
pub mod config;
pub mod engine;
pub mod error;
#[allow(unsafe_code)] // the C ABI: raw pointers from C, every unsafe block has a `// SAFETY:` comment
pub mod ffi;
pub mod head;
pub mod kernels;
pub mod observer;
pub mod output;
pub mod preprocess;
pub mod scatter;
pub mod scene;
pub mod spatial;
pub mod temporal;
pub mod voxel_hash;

pub use blob::{Model, ModelError, Precision, TensorId};
pub use config::Config;
pub use engine::Engine;
pub use error::{Error, Resource};
pub use observer::{NoObserver, Observer, Tap};
pub use output::{AgentForecast, Counters, Prediction};
pub use scene::{Kind, Point, Scene, SceneError};

/// Crate version, from `Cargo.toml`.
pub const VERSION: &str = env!("CARGO_PKG_VERSION");

/// The panic handler of bare-metal builds. The predict path has no reachable panic (docs/RELIABILITY.md); this
/// exists because a `staticlib` must name one.
#[cfg(all(feature = "panic-handler", not(feature = "std"), not(test)))]
#[panic_handler]
fn panic(_info: &core::panic::PanicInfo) -> ! {
    loop {
        core::hint::spin_loop();
    }
}

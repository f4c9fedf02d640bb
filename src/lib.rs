//! `tpcn`: TPCN motion forecasting core.
//!
//! `#![no_std]`, no `alloc`: every buffer has a capacity fixed at compile time, so the memory a forecast needs is
//! known before it runs. See `docs/MODEL.md` for the network this crate implements.
#![no_std]
#![deny(missing_docs)]
#![forbid(unsafe_code)]

#[cfg(feature = "std")]
extern crate std;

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

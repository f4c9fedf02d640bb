//! Build script of the core: sets `cfg(tpcn_arm_dsp)` where the Arm target runs the DSP extension (`SMLAD`), so
//! that `kernels::Dsp` is compiled and chosen by `Native`. Stable Rust does not expose `target_feature = "dsp"`
//! to `cfg` (an unstable target feature), so this reads the target and the flags: every `thumbv7em-*` target
//! (Armv7E-M: Cortex-M4, M7), and any Arm target built with `-C target-feature=+dsp` or a `-C target-cpu` with
//! the extension (`cortex-m33`, ...); `-C target-feature=-dsp` turns it off. Nightly's `cfg` is honoured too.

use std::env;

/// Cortex-M CPUs whose `-C target-cpu` enables the DSP extension in LLVM.
const DSP_CPUS: &[&str] = &["cortex-m4", "cortex-m7", "cortex-m33", "cortex-m35p", "cortex-m55", "cortex-m85"];

fn main() {
    println!("cargo:rustc-check-cfg=cfg(tpcn_arm_dsp)");
    println!("cargo:rerun-if-changed=build.rs");
    for v in ["RUSTFLAGS", "CARGO_ENCODED_RUSTFLAGS", "CARGO_BUILD_RUSTFLAGS"] {
        println!("cargo:rerun-if-env-changed={v}");
    }
    if env::var("CARGO_CFG_TARGET_ARCH").as_deref() != Ok("arm") {
        return;
    }
    let target = env::var("TARGET").unwrap_or_default();
    let features = env::var("CARGO_CFG_TARGET_FEATURE").unwrap_or_default();
    let mut dsp = target.starts_with("thumbv7em") || features.split(',').any(|f| f == "dsp");
    // the flags in order (`-C target-cpu=X`, `-Ctarget-cpu=X`, `--codegen target-cpu=X`): a later one wins
    let flags = env::var("CARGO_ENCODED_RUSTFLAGS").unwrap_or_default();
    for arg in flags.split('\x1f') {
        if let Some(cpu) = arg.split_once("target-cpu=").map(|(_, c)| c) {
            dsp = DSP_CPUS.contains(&cpu);
        }
        if let Some(list) = arg.split_once("target-feature=").map(|(_, l)| l) {
            for f in list.split(',') {
                match f {
                    "+dsp" => dsp = true,
                    "-dsp" => dsp = false,
                    _ => {}
                }
            }
        }
    }
    if dsp {
        println!("cargo:rustc-cfg=tpcn_arm_dsp");
    }
}

//! Picks the linker script for the target (feature `rt`) and the model file the firmware links in.
//!
//! The model: `TPCN_FW_MODEL` (a path) if set, else `models/default.tpcn` of the repository.

use std::path::PathBuf;

fn main() {
    println!("cargo::rustc-check-cfg=cfg(fw_v8m)");
    println!("cargo::rerun-if-env-changed=TPCN_FW_MODEL");
    println!("cargo::rerun-if-changed=link");
    let dir = PathBuf::from(std::env::var("CARGO_MANIFEST_DIR").unwrap_or_default());
    let target = std::env::var("TARGET").unwrap_or_default();
    if target.starts_with("thumbv8m") {
        println!("cargo::rustc-cfg=fw_v8m");
    }
    if std::env::var_os("CARGO_FEATURE_RT").is_none() {
        return;
    }
    let model =
        std::env::var_os("TPCN_FW_MODEL").map(PathBuf::from).unwrap_or_else(|| dir.join("../../models/default.tpcn"));
    let model = std::fs::canonicalize(&model).unwrap_or(model);
    println!("cargo::rerun-if-changed={}", model.display());
    println!("cargo::rustc-env=TPCN_FW_MODEL={}", model.display());
    let script = match target.as_str() {
        "thumbv7em-none-eabihf" => "mps2-an386.ld",
        "thumbv8m.main-none-eabihf" => "mps2-an505.ld",
        "aarch64-unknown-none" => "virt-aarch64.ld",
        "riscv32imac-unknown-none-elf" => "virt-riscv32.ld",
        other => {
            println!("cargo::warning=no linker script for target {other}: the firmware will not link");
            return;
        }
    };
    println!("cargo::rustc-link-search={}", dir.join("link").display());
    println!("cargo::rustc-link-arg-bin=firmware=-T{script}");
}

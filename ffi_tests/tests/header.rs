//! `include/tpcn.h` is what cbindgen generates from `src/ffi/` with `cbindgen.toml`: this test regenerates it and
//! fails if the committed file differs. `TPCN_BLESS=1` writes the regenerated header instead.
//!
//! `TpcnStatus` is declared by a macro (`src/ffi/status.rs`: one table gives the enum, its list and its messages),
//! and cbindgen does not expand macros, so the enum cbindgen reads is rendered here as Rust source from that table
//! ([`TpcnStatus::ALL`], [`TpcnStatus::doc`]): the header's statuses come from the same single declaration.

use std::fmt::Write as _;
use std::path::Path;

use tpcn::ffi::TpcnStatus;

/// `TpcnStatus` as a plain Rust enum: its doc comment, `#[repr(i32)]` and every variant with its doc and value.
fn status_enum_source() -> String {
    let mut s = String::from("// Rendered from tpcn::ffi::TpcnStatus by ffi_tests/tests/header.rs for cbindgen.\n\n");
    for line in TpcnStatus::DOC.lines() {
        writeln!(s, "///{line}").unwrap();
    }
    s.push_str("#[repr(i32)]\npub enum TpcnStatus {\n");
    for st in TpcnStatus::ALL {
        for line in st.doc().lines() {
            writeln!(s, "    ///{line}").unwrap();
        }
        writeln!(s, "    {} = {},", st.name(), st as i32).unwrap();
    }
    s.push_str("}\n");
    s
}

#[test]
fn header_is_up_to_date() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let status = Path::new(env!("CARGO_TARGET_TMPDIR")).join("tpcn_status.rs");
    std::fs::write(&status, status_enum_source()).expect("write the rendered status enum");
    let config = cbindgen::Config::from_file(root.join("cbindgen.toml")).expect("cbindgen.toml");
    let bindings = cbindgen::Builder::new()
        .with_config(config)
        .with_src(&status)
        .with_src(root.join("src/ffi/mod.rs"))
        .generate()
        .expect("cbindgen could not generate the header");
    let mut generated = Vec::new();
    bindings.write(&mut generated);
    let generated = String::from_utf8(generated).expect("header is UTF-8");
    let path = root.join("include/tpcn.h");
    if std::env::var_os("TPCN_BLESS").is_some() {
        std::fs::write(&path, &generated).expect("write include/tpcn.h");
        return;
    }
    let committed = std::fs::read_to_string(&path).unwrap_or_default();
    if committed != generated {
        let line = committed.lines().zip(generated.lines()).position(|(a, b)| a != b);
        panic!(
            "include/tpcn.h is stale (first differing line: {}); regenerate with \
             `TPCN_BLESS=1 cargo test -p tpcn-ffi-tests --test header` and commit it",
            line.map_or("past the end of the shorter file".to_string(), |l| (l + 1).to_string())
        );
    }
}

//! `include/tpcn.h` is what cbindgen generates from `src/ffi.rs` with `cbindgen.toml`: this test regenerates it and
//! fails if the committed file differs. `TPCN_BLESS=1` writes the regenerated header instead.

use std::path::Path;

#[test]
fn header_is_up_to_date() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let config = cbindgen::Config::from_file(root.join("cbindgen.toml")).expect("cbindgen.toml");
    let bindings = cbindgen::Builder::new()
        .with_config(config)
        .with_src(root.join("src/ffi.rs"))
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

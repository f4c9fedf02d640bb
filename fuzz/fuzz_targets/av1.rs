//! The Argoverse 1 CSV importer of tpcn-tools (`import::av1::parse`, and `read_file` for bytes that are not UTF-8)
//! on arbitrary text. Oracle: an accepted file gives a scene that passes the dataset format's own validation
//! (`dataset::validate_scene`), i.e. the importer never writes what the reader would reject.
#![no_main]

use libfuzzer_sys::fuzz_target;
use tpcn_tools::dataset::validate_scene;
use tpcn_tools::import::av1;

fuzz_target!(|data: &[u8]| {
    let result = match std::str::from_utf8(data) {
        Ok(text) => av1::parse("fuzz.csv", 7, "fuzz", text).map(|(s, _)| s),
        Err(_) => {
            let dir = std::env::temp_dir().join(format!("tpcn-fuzz-av1-{}", std::process::id()));
            std::fs::create_dir_all(&dir).unwrap();
            let path = dir.join("7.csv");
            std::fs::write(&path, data).unwrap();
            let r = av1::read_file(&path);
            assert!(r.is_err(), "bytes that are not UTF-8 are rejected");
            r
        }
    };
    if let Ok(scene) = result {
        if let Err((instance, msg)) = validate_scene(&scene) {
            panic!("accepted scene fails validation: instance {instance:?}: {msg}");
        }
        assert_eq!(scene.id, 7);
    }
});

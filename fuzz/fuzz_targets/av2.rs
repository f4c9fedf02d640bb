//! The Argoverse 2 importer of tpcn-tools (`import::av2::read_scenario`) on an arbitrary scenario folder. Input:
//! a u32 length `n`, then `n` bytes of `scenario_<id>.parquet`, then the rest as `log_map_archive_<id>.json`.
//! Oracle: an accepted scenario passes `dataset::validate_scene`.
#![no_main]

use libfuzzer_sys::fuzz_target;
use tpcn_tools::dataset::validate_scene;
use tpcn_tools::import::av2;

thread_local! {
    static PARQUET_PANIC: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// The scenario id of the seed (the committed fixture), which the parquet's `scenario_id` column must match.
const ID: &str = "0a0a2bb7-c4f4-44cd-958a-9ee15cb34aca";

fuzz_target!(|data: &[u8]| {
    if data.len() < 4 {
        return;
    }
    let n = (u32::from_le_bytes([data[0], data[1], data[2], data[3]]) as usize).min(data.len() - 4);
    let (parquet, json) = data[4..].split_at(n);
    let dir = std::env::temp_dir().join(format!("tpcn-fuzz-av2-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join(format!("scenario_{ID}.parquet")), parquet).unwrap();
    std::fs::write(dir.join(format!("log_map_archive_{ID}.json")), json).unwrap();
    // A panic inside the parquet crate on a corrupt file is a known limitation (docs/RELIABILITY.md, finding F3):
    // counted and skipped here so that the importer's own code keeps being fuzzed; any other panic is a finding.
    let before = std::panic::take_hook();
    std::panic::set_hook(Box::new(|info| {
        let inside = info.location().is_some_and(|l| l.file().contains("/parquet-"));
        PARQUET_PANIC.with(|c| c.set(inside));
    }));
    let result = std::panic::catch_unwind(|| av2::read_scenario(&dir, 3));
    std::panic::set_hook(before);
    let result = match result {
        Ok(r) => r,
        Err(e) if PARQUET_PANIC.with(|c| c.get()) => {
            drop(e);
            return;
        }
        Err(e) => std::panic::resume_unwind(e),
    };
    if let Ok((scene, _)) = result {
        if let Err((instance, msg)) = validate_scene(&scene) {
            panic!("accepted scenario fails validation: instance {instance:?}: {msg}");
        }
        assert_eq!((scene.id, scene.name.as_str()), (3, ID));
    }
});

//! The firmware's scene dump `ffi_tests/firmware/scenes.bin` (docs/EMBEDDED.md, "Scene dump") is exactly the
//! listed fixture scenes (observed points only), and decodes back to them.
//!
//! Regenerate after a fixture change: `TPCN_WRITE_FIRMWARE_SCENES=1 cargo test -p tpcn-tools --test firmware_scenes`.

use std::path::{Path, PathBuf};

use tpcn_tools::dataset::{self, Instance, Kind, Point, Scene};

/// (fixture, scene index) of each dumped scene, in dump order.
const SCENES: &[(&str, usize)] = &[
    ("tests/fixtures/av1_val.tpcnd", 0),
    ("tests/fixtures/av1_val.tpcnd", 1),
    ("tests/fixtures/av2_0a0a2bb7-c4f4-44cd-958a-9ee15cb34aca.tpcnd", 0),
    ("tests/fixtures/synth_small.tpcnd", 0),
];

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn scenes() -> Vec<Scene> {
    SCENES
        .iter()
        .map(|(f, i)| {
            let ds = dataset::read(&root().join(f)).unwrap_or_else(|e| panic!("{f}: {e}"));
            ds.scenes.into_iter().nth(*i).unwrap_or_else(|| panic!("{f}: no scene {i}"))
        })
        .collect()
}

/// The dump: magic, u32 scene count; per scene u32 instance count; per instance u8 kind, i64 track, u32 point
/// count, then per point f64 x, f64 y, i32 frame (all little-endian).
fn encode(scenes: &[Scene]) -> Vec<u8> {
    let mut b = b"TPCNSCN1".to_vec();
    b.extend((scenes.len() as u32).to_le_bytes());
    for s in scenes {
        b.extend((s.instances.len() as u32).to_le_bytes());
        for inst in &s.instances {
            b.push(inst.kind as u8);
            b.extend(inst.track.to_le_bytes());
            b.extend((inst.points.len() as u32).to_le_bytes());
            for p in &inst.points {
                b.extend(p.x.to_le_bytes());
                b.extend(p.y.to_le_bytes());
                b.extend(p.frame.to_le_bytes());
            }
        }
    }
    b
}

/// An independent reader (cursor arithmetic, not the encoder's loop) for the round trip.
fn decode(b: &[u8]) -> Vec<Vec<Instance>> {
    let u32_at = |o: usize| u32::from_le_bytes(b[o..o + 4].try_into().unwrap()) as usize;
    assert_eq!(&b[..8], b"TPCNSCN1");
    let mut o = 12;
    let mut out = Vec::new();
    for _ in 0..u32_at(8) {
        let mut insts = Vec::new();
        let n = u32_at(o);
        o += 4;
        for _ in 0..n {
            let kind = Kind::from_u8(b[o]).expect("kind");
            let track = i64::from_le_bytes(b[o + 1..o + 9].try_into().unwrap());
            let np = u32_at(o + 9);
            o += 13;
            let points = (0..np)
                .map(|k| {
                    let q = o + 20 * k;
                    Point {
                        x: f64::from_le_bytes(b[q..q + 8].try_into().unwrap()),
                        y: f64::from_le_bytes(b[q + 8..q + 16].try_into().unwrap()),
                        frame: i32::from_le_bytes(b[q + 16..q + 20].try_into().unwrap()),
                    }
                })
                .collect();
            o += 20 * np;
            insts.push(Instance { kind, track, points, future: Vec::new() });
        }
        out.push(insts);
    }
    assert_eq!(o, b.len(), "trailing bytes");
    out
}

#[test]
fn dump_is_the_fixture_scenes() {
    let scenes = scenes();
    let bytes = encode(&scenes);
    let path = root().join("ffi_tests/firmware/scenes.bin");
    if std::env::var_os("TPCN_WRITE_FIRMWARE_SCENES").is_some() {
        std::fs::write(&path, &bytes).unwrap();
    }
    // the list of which fixture scene each dumped scene is (compare.py matches them with tests/golden/int8)
    let list: String = SCENES.iter().enumerate().map(|(k, (f, i))| format!("{k} {f} {i}\n")).collect();
    let list_path = root().join("ffi_tests/firmware/scenes.txt");
    if std::env::var_os("TPCN_WRITE_FIRMWARE_SCENES").is_some() {
        std::fs::write(&list_path, &list).unwrap();
    }
    assert_eq!(std::fs::read_to_string(&list_path).unwrap(), list, "{}", list_path.display());
    let committed = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert!(committed == bytes, "{} differs from the fixtures: regenerate it (see this file's doc)", path.display());

    let decoded = decode(&committed);
    assert_eq!(decoded.len(), SCENES.len());
    for (s, (d, (f, i))) in scenes.iter().zip(decoded.iter().zip(SCENES)) {
        let observed: Vec<Instance> =
            s.instances.iter().map(|x| Instance { future: Vec::new(), ..x.clone() }).collect();
        assert_eq!(d, &observed, "{f} scene {i}");
        assert_eq!(d.iter().filter(|x| x.kind == Kind::Target).count(), 1, "{f} scene {i}: one target");
    }
}

//! Writes the committed seed corpus `fuzz/corpus/<target>/` (docs/RELIABILITY.md) from the repository's fixtures:
//! `cargo run --manifest-path fuzz/Cargo.toml --example make_seeds`. Deterministic; rerun after a fixture or
//! format change.
use std::fs;
use std::path::Path;

use tpcn::blob::{self, Precision, TensorSource};
use tpcn::quant::{ActScales, BlockScales};
use tpcn::{Config, TensorId};
use tpcn_tools::dataset::{self, Kind};

/// A model of the smallest widths, deterministic weights: a blob of a few KB that reaches every check.
struct Tiny(Config);
impl TensorSource for Tiny {
    fn tensor(&self, id: TensorId) -> Option<&[f32]> {
        let n = id.shape(&self.0)?.numel();
        let v: Vec<f32> = (0..n).map(|k| ((k * 7 + id.0 as usize) % 13) as f32 / 13.0 - 0.45).collect();
        Some(Box::leak(v.into_boxed_slice()))
    }
}

fn tiny_config() -> Config {
    let mut c = Config { width: 4, bottleneck: 2, temporal: 2, head: 4, nsample: 4, modes: 2, ..Config::default() };
    c.intervals = [2, 8, 0, 0, 0, 0, 0, 0];
    c.n_intervals = 2;
    c
}

fn coord(out: &mut Vec<u8>, v: f64) {
    out.push(0xA0);
    out.extend(v.to_le_bytes());
}

/// A dataset scene in the `scene` target's encoding (raw f64 coordinates, given frames, at most 24 points per
/// instance: the last ones, so the target keeps t = 19).
fn encode_scene(flags: u8, s: &dataset::Scene, max_instances: usize) -> Vec<u8> {
    let mut out = vec![flags];
    for inst in s.instances.iter().take(max_instances) {
        out.push(match inst.kind {
            Kind::Target => 129,
            Kind::Agent => 130,
            Kind::Lane => 131,
        });
        out.extend(inst.track.to_le_bytes());
        let pts = &inst.points[inst.points.len().saturating_sub(24)..];
        out.push(pts.len() as u8);
        out.push(0);
        for p in pts {
            coord(&mut out, p.x);
            coord(&mut out, p.y);
            out.push(p.frame as u8);
        }
    }
    out
}

fn main() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let corpus = root.join("fuzz/corpus");
    for t in ["blob", "scene", "ffi", "av1", "av2"] {
        fs::create_dir_all(corpus.join(t)).unwrap();
    }
    // blob: a tiny valid model (mode 1: the target refreshes length and CRC), and the same blob truncated
    let cfg = tiny_config();
    let mut buf = vec![0u8; blob::encoded_len(&cfg, Precision::F32)];
    let n = blob::write(&cfg, Precision::F32, &Tiny(cfg), &mut buf).unwrap();
    buf.truncate(n);
    tpcn::Model::from_bytes(&buf).expect("the tiny seed model is valid");
    let mut mode0 = vec![0u8];
    mode0.extend(&buf);
    fs::write(corpus.join("blob/tiny_f32"), &mode0).unwrap();
    let mut half = vec![0u8; blob::encoded_len(&cfg, Precision::F16)];
    let n = blob::write(&cfg, Precision::F16, &Tiny(cfg), &mut half).unwrap();
    let mut mode1 = vec![1u8];
    mode1.extend(&half[..n]);
    fs::write(corpus.join("blob/tiny_f16_fixup"), &mode1).unwrap();
    fs::write(corpus.join("blob/tiny_truncated"), &mode0[..mode0.len() / 2]).unwrap();
    // the same tiny model in int8 (the shipped precision): int8 weights, int32 biases, quantization records
    let v = 0.05;
    let mut bs = BlockScales { proj: v, down: v, conv: v, vout: v, pv: v, spatial: v, out: v, ..Default::default() };
    bs.mil.iter_mut().take(cfg.n_intervals).for_each(|m| *m = v);
    let act = ActScales { format: tpcn::quant::ActFormat::A8, input: v, blocks: [bs; 4], h1: v, h2: v };
    let mut b8 = vec![0u8; tpcn::quant::encoded_len_int8(&cfg)];
    let n = tpcn::quant::write_int8(&cfg, &Tiny(cfg), &act, &mut b8).unwrap();
    tpcn::Model::from_bytes(&b8[..n]).expect("the tiny int8 seed model is valid");
    let mut mode8 = vec![0u8];
    mode8.extend(&b8[..n]);
    fs::write(corpus.join("blob/tiny_int8"), &mode8).unwrap();
    // and with 12-bit activations (the shipped format): the same weights, scales 16 times finer
    let act12 = ActScales { format: tpcn::quant::ActFormat::A12, ..act };
    let act12 = ActScales {
        input: v / 16.0,
        h1: v / 16.0,
        h2: v / 16.0,
        blocks: act12.blocks.map(|b| BlockScales {
            proj: b.proj / 16.0,
            down: b.down / 16.0,
            conv: b.conv / 16.0,
            vout: b.vout / 16.0,
            pv: b.pv / 16.0,
            spatial: b.spatial / 16.0,
            out: b.out / 16.0,
            mil: b.mil.map(|m| m / 16.0),
        }),
        ..act12
    };
    let n = tpcn::quant::write_int8(&cfg, &Tiny(cfg), &act12, &mut b8).unwrap();
    tpcn::Model::from_bytes(&b8[..n]).expect("the tiny 12-bit seed model is valid");
    let mut mode12 = vec![0u8];
    mode12.extend(&b8[..n]);
    fs::write(corpus.join("blob/tiny_int8_a12"), &mode12).unwrap();

    // scene: the first scene of each fixture dataset
    for (name, file, flags, max) in [
        ("av1_val", "av1_val.tpcnd", 1u8, 40),
        ("synth", "synth_small.tpcnd", 1, 40),
        ("av1_small_engine", "av1_val.tpcnd", 6, 3),
    ] {
        let ds = dataset::read(&root.join("tests/fixtures").join(file)).unwrap();
        fs::write(corpus.join("scene").join(name), encode_scene(flags, &ds.scenes[0], max)).unwrap();
    }

    // ffi: init, a target, an agent, a lane, predict, read every result form, errors, deinit, call after deinit
    let mut s: Vec<u8> = vec![0, 3, 0, 0];
    let add = |s: &mut Vec<u8>, kind: u8, track: i64, pts: &[(i8, i8)], start: u8| {
        s.extend([3, 3, kind]);
        s.extend(track.to_le_bytes());
        s.extend([pts.len() as u8, 1, start]);
        for &(x, y) in pts {
            s.extend([0, x as u8, 0, y as u8, 0]);
        }
        s.push(2);
    };
    add(&mut s, 0, 10, &[(0, 0), (10, 1), (20, 2), (30, 3), (40, 4)], 15);
    add(&mut s, 1, 11, &[(0, 20), (12, 20), (24, 20)], 17);
    add(&mut s, 2, 12, &[(-60, 8), (0, 8), (60, 8), (120, 8)], 0);
    s.extend([13, 3, 0, 5, 3, 6, 3, 0, 2, 7, 3, 0, 2, 8, 3, 1, 2, 9, 3, 0, 2, 9, 3, 7, 2, 10, 3, 2]);
    add(&mut s, 1, 13, &[(1, 1), (2, 2)], 19);
    s.extend([5, 3, 10, 3, 2, 12, 3, 70, 0, 0, 0, 11, 3, 1, 9, 0, 0, 0, 5, 1, 3, 5, 3, 6, 3, 0, 2]);
    fs::write(corpus.join("ffi/session"), &s).unwrap();
    fs::write(corpus.join("ffi/init_faults"), [0, 3, 3, 0, 3, 5, 0, 0, 3, 6, 0, 16, 0, 0, 3, 8, 0, 0, 3, 1, 0, 1, 3])
        .unwrap();

    // importers: the fixtures themselves
    for f in fs::read_dir(root.join("tests/fixtures/av1")).unwrap() {
        let p = f.unwrap().path();
        fs::copy(&p, corpus.join("av1").join(p.file_name().unwrap())).unwrap();
    }
    let dir = root.join("tests/fixtures/av2/0a0a2bb7-c4f4-44cd-958a-9ee15cb34aca");
    let pq = fs::read(dir.join("scenario_0a0a2bb7-c4f4-44cd-958a-9ee15cb34aca.parquet")).unwrap();
    let js = fs::read(dir.join("log_map_archive_0a0a2bb7-c4f4-44cd-958a-9ee15cb34aca.json")).unwrap();
    let mut v = (pq.len() as u32).to_le_bytes().to_vec();
    v.extend(&pq);
    v.extend(&js);
    fs::write(corpus.join("av2/fixture"), v).unwrap();
    println!("seeds written to {}", corpus.display());
}

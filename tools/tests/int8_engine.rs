//! The int8 path (docs/QUANTIZATION.md): the shipped int8 model `models/default.tpcn` against its f32 source
//! on the repo's fixtures (within the measured tolerance), run-to-run determinism, [`Int8Engine`] and [`Engine`]
//! bit-identical, the golden int8 outputs of `tests/golden/int8/` matched exactly (and every int8 kernel of the build
//! bit-identical to the portable one), int8 blob validation, and the int8 engine's memory.
//!
//! `TPCN_BLESS=1` rewrites the golden files (after a deliberate change of the model or the arithmetic).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use tpcn::blob::{self, ModelError, TensorFault};
use tpcn::quant::{self, ActScales, BlockScales};
use tpcn::{Config, Engine, Int8Engine, Kind, Model, Point, Scene, TensorId};
use tpcn_tools::convert::{random_weights, read_weights, to_blob};
use tpcn_tools::dataset;

static ENGINE: Mutex<Engine> = Mutex::new(Engine::new());
static ENGINE8: Mutex<Int8Engine> = Mutex::new(Int8Engine::new());
static SCENE: Mutex<Scene> = Mutex::new(Scene::new());

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The f32 source of the default model (docs/QUANTIZATION.md, "The shipped model").
const DEFAULT_SOURCE: &str = "models/av1-history.safetensors";

/// The fixtures the golden int8 outputs cover.
const FIXTURES: [&str; 3] = ["av1_val.tpcnd", "av2_0a0a2bb7-c4f4-44cd-958a-9ee15cb34aca.tpcnd", "synth_small.tpcnd"];

fn fixture(name: &str) -> Vec<dataset::Scene> {
    dataset::read(&repo().join("tests/fixtures").join(name)).unwrap().scenes
}

/// A fixture scene into the core's scene buffer (the library's loader).
fn load(s: &dataset::Scene, core: &mut Scene) {
    tpcn_tools::calib::load_core(s, core).unwrap();
}

fn default_blob() -> Vec<u8> {
    std::fs::read(repo().join("models/default.tpcn")).unwrap()
}

/// FNV-1a 64 over bytes.
fn fnv(h: &mut u64, bytes: &[u8]) {
    for &b in bytes {
        *h ^= b as u64;
        *h = h.wrapping_mul(0x0000_0100_0000_01B3);
    }
}
const FNV0: u64 = 0xcbf2_9ce4_8422_2325;

/// The hash of one prediction: per agent its track, modes, order, disp bits and local trajectory bits.
fn hash_prediction(p: &tpcn::Prediction<'_>) -> u64 {
    let mut h = FNV0;
    for a in p.agents {
        fnv(&mut h, &a.track.to_le_bytes());
        fnv(&mut h, &(a.modes as u32).to_le_bytes());
        fnv(&mut h, &a.order[..a.modes]);
        for d in a.disp().iter().chain(a.prob()) {
            fnv(&mut h, &d.to_bits().to_le_bytes());
        }
        for m in a.local() {
            for xy in m {
                fnv(&mut h, &xy[0].to_bits().to_le_bytes());
                fnv(&mut h, &xy[1].to_bits().to_le_bytes());
            }
        }
    }
    h
}

/// The golden text of one fixture under `model`: a line per scene (index, id, agents, hash, target's best
/// endpoint bits), then the hash of the lines.
fn golden_text(model: &Model<'_>, name: &str) -> String {
    let mut engine = ENGINE8.lock().unwrap_or_else(|e| e.into_inner());
    let mut core = SCENE.lock().unwrap_or_else(|e| e.into_inner());
    let mut out = String::new();
    writeln!(out, "# tpcn int8 golden: fixture tests/fixtures/{name}, model models/default.tpcn").unwrap();
    writeln!(
        out,
        "# scene id agents hash(track, modes, order, disp and prob bits, local bits; FNV-1a 64) best-endpoint-x-bits y-bits"
    )
    .unwrap();
    for (i, s) in fixture(name).iter().enumerate() {
        load(s, &mut core);
        let p = engine.predict(model, &core).unwrap();
        let t = p.target().unwrap();
        let e = t.local[0][29];
        writeln!(
            out,
            "{i} {} {} {:016x} {:08x} {:08x}",
            s.id,
            p.agents.len(),
            hash_prediction(&p),
            e[0].to_bits(),
            e[1].to_bits()
        )
        .unwrap();
    }
    let mut h = FNV0;
    fnv(&mut h, out.as_bytes());
    writeln!(out, "total {h:016x}").unwrap();
    out
}

/// The shipped models and their goldens: `default.tpcn` (12-bit activations) in `tests/golden/int8`, its 8-bit
/// conversion `default-a8.tpcn` (the small int8 kind's) in `tests/golden/int8-a8`.
#[test]
fn golden_int8_outputs_match_exactly() {
    for (file, golden, bits) in
        [("models/default.tpcn", "tests/golden/int8", 12), ("models/default-a8.tpcn", "tests/golden/int8-a8", 8)]
    {
        let bytes = std::fs::read(repo().join(file)).unwrap();
        let model = Model::from_bytes(&bytes).unwrap();
        assert!(model.is_int8());
        assert_eq!(model.act_format().bits(), bits, "{file}");
        golden_matches(&model, &repo().join(golden));
    }
}

fn golden_matches(model: &Model<'_>, dir: &Path) {
    let bless = std::env::var_os("TPCN_BLESS").is_some();
    for name in FIXTURES {
        let got = golden_text(model, name);
        let path = dir.join(format!("{}.txt", name.trim_end_matches(".tpcnd")));
        if bless {
            std::fs::create_dir_all(dir).unwrap();
            std::fs::write(&path, &got).unwrap();
            continue;
        }
        let want = std::fs::read_to_string(&path)
            .unwrap_or_else(|e| panic!("{}: {e} (TPCN_BLESS=1 writes it)", path.display()));
        if got != want {
            for (g, w) in got.lines().zip(want.lines()) {
                if g != w {
                    panic!("{}: first differing line\n  got  {g}\n  want {w}", path.display());
                }
            }
            panic!("{}: line count differs", path.display());
        }
        // run to run: the same bits again
        assert_eq!(golden_text(model, name), got, "{name}: second run differs");
    }
}

/// Every int8 kernel of this build and CPU (`Native`, which the goldens above run, the portable reference, SSE2 and
/// AVX2 on x86-64 where the CPU has it) gives the same bits on every fixture scene.
#[test]
fn int8_kernels_are_bit_identical() {
    use tpcn::kernels::{Native, Portable};
    use tpcn::NoObserver;
    let bytes = default_blob();
    let model = Model::from_bytes(&bytes).unwrap();
    let mut e8 = ENGINE8.lock().unwrap_or_else(|e| e.into_inner());
    let mut core = SCENE.lock().unwrap_or_else(|e| e.into_inner());
    let mut n = 0;
    for name in FIXTURES {
        for s in fixture(name) {
            load(&s, &mut core);
            let want = hash_prediction(&e8.predict_with(&Portable, &model, &core, &mut NoObserver).unwrap());
            let native = hash_prediction(&e8.predict_with(&Native, &model, &core, &mut NoObserver).unwrap());
            assert_eq!(native, want, "{name} scene {}: Native ({:?})", s.id, tpcn::kernels::Native::isa());
            #[cfg(target_arch = "x86_64")]
            {
                let sse2 = &tpcn::kernels::Sse2;
                let h = hash_prediction(&e8.predict_with(sse2, &model, &core, &mut NoObserver).unwrap());
                assert_eq!(h, want, "{name} scene {}: Sse2", s.id);
                if let Some(k) = tpcn::kernels::Avx2::new() {
                    let h = hash_prediction(&e8.predict_with(&k, &model, &core, &mut NoObserver).unwrap());
                    assert_eq!(h, want, "{name} scene {}: Avx2", s.id);
                }
            }
            n += 1;
        }
    }
    assert!(n >= 5, "{n} scenes");
}

#[test]
fn int8_engine_and_engine_are_bit_identical() {
    let bytes = default_blob();
    let model = Model::from_bytes(&bytes).unwrap();
    let mut e32 = ENGINE.lock().unwrap_or_else(|e| e.into_inner());
    let mut e8 = ENGINE8.lock().unwrap_or_else(|e| e.into_inner());
    let mut core = SCENE.lock().unwrap_or_else(|e| e.into_inner());
    let mut n = 0;
    for name in FIXTURES {
        for s in fixture(name) {
            load(&s, &mut core);
            let a = e32.predict(&model, &core).unwrap();
            let (ha, ca) = (hash_prediction(&a), a.counters);
            let b = e8.predict(&model, &core).unwrap();
            assert_eq!(hash_prediction(&b), ha, "{name} scene {}", s.id);
            assert_eq!(b.counters, ca);
            n += 1;
        }
    }
    assert!(n >= 5, "{n} scenes");
    // the int8 engine refuses a float model, naming the precision
    let (cfg, t) = read_weights(&std::fs::read(repo().join(DEFAULT_SOURCE)).unwrap()).unwrap();
    let f = to_blob(&cfg, &t, blob::Precision::F32).unwrap();
    let fm = Model::from_bytes(&f).unwrap();
    assert!(matches!(e8.check(&fm), Err(tpcn::Error::Capacity { resource: tpcn::Resource::Precision, .. })));
}

/// The int8 model against its f32 source on the fixtures: the target's trajectories (mode-matched by head index)
/// stay within 1.5 m on average and 3 m at worst per scene (the shipped av1-history weights: printed by the test,
/// `--nocapture`); docs/QUANTIZATION.md has the metric-level comparison on the full splits.
#[test]
fn int8_close_to_f32() {
    let q = default_blob();
    let qm = Model::from_bytes(&q).unwrap();
    let (cfg, t) = read_weights(&std::fs::read(repo().join(DEFAULT_SOURCE)).unwrap()).unwrap();
    let f = to_blob(&cfg, &t, blob::Precision::F32).unwrap();
    let fm = Model::from_bytes(&f).unwrap();
    let mut e = ENGINE.lock().unwrap_or_else(|e| e.into_inner());
    let mut core = SCENE.lock().unwrap_or_else(|e| e.into_inner());
    let (mut sum, mut n, mut worst) = (0.0f64, 0usize, 0.0f64);
    for name in FIXTURES {
        for s in fixture(name) {
            load(&s, &mut core);
            let a = *e.predict(&fm, &core).unwrap().target().unwrap();
            let b = *e.predict(&qm, &core).unwrap().target().unwrap();
            let mut d = 0.0;
            let mut k = 0;
            for (ra, m) in a.order[..a.modes].iter().enumerate() {
                let rb = b.order[..b.modes].iter().position(|x| x == m).unwrap();
                for (x, y) in a.local[ra].iter().zip(&b.local[rb]) {
                    d += ((x[0] - y[0]) as f64).hypot((x[1] - y[1]) as f64);
                    k += 1;
                }
            }
            let d = d / k as f64;
            worst = worst.max(d);
            sum += d;
            n += 1;
        }
    }
    let mean = sum / n as f64;
    println!("int8 vs f32 on {n} fixture scenes: mean {mean:.4} m, worst scene {worst:.4} m");
    assert!(mean < 1.5, "mean deviation {mean}");
    assert!(worst < 3.0, "worst deviation {worst}");
    assert!(mean > 0.0, "an int8 model identical to f32 is suspicious");
}

#[test]
fn int8_engine_memory() {
    // docs/ENGINE.md's formula for a 64-bit host: 2 W P + W V activation words of `s` bytes each, 53 P + 20 V + 24 I
    // of geometry and tables, 4408 A of outputs, under 64 bytes of padding and counters
    let (p, i, v, a, w) = (8192, 1024, 4096, 55, 64);
    let formula = |s: usize| (2 * w * p + w * v) * s + 53 * p + 20 * v + 24 * i + 4408 * a;
    // 8-bit words (8-bit models only): under 2 MiB
    type Argo8 = Int8Engine<8192, 1024, 4096, 55, 32, 64, 512, u8>;
    let m8 = Argo8::MEMORY_BYTES;
    println!("Int8Engine<8192, 1024, 4096, 55, 32, 64, 512, u8>: {m8} bytes");
    assert!(m8 <= 2 << 20, "{m8} bytes > 2 MiB");
    assert!(m8 >= formula(1) && m8 < formula(1) + 64, "{m8} vs formula {}", formula(1));
    // the default, 16-bit words (8- and 12-bit models)
    type Argo = Int8Engine<8192, 1024, 4096, 55, 32, 64, 512>;
    let m = Argo::MEMORY_BYTES;
    println!("Int8Engine<8192, 1024, 4096, 55, 32, 64, 512>: {m} bytes");
    assert_eq!(m, std::mem::size_of::<Int8Engine>());
    assert!(m >= formula(2) && m < formula(2) + 64, "{m} vs formula {}", formula(2));
}

fn small_cfg() -> Config {
    Config { width: 16, bottleneck: 8, temporal: 8, head: 16, ..Config::default() }
}

fn scales(cfg: &Config, v: f32) -> ActScales {
    let mut bs = BlockScales { proj: v, down: v, conv: v, vout: v, pv: v, spatial: v, out: v, ..Default::default() };
    for m in bs.mil.iter_mut().take(cfg.n_intervals) {
        *m = v;
    }
    ActScales { format: tpcn::quant::ActFormat::A8, input: v, blocks: [bs; 4], h1: v, h2: v }
}

fn int8(cfg: &Config, seed: u64) -> Vec<u8> {
    let t = random_weights(cfg, seed);
    let mut buf = vec![0u8; quant::encoded_len_int8(cfg)];
    let n = quant::write_int8(cfg, &t, &scales(cfg, 0.05), &mut buf).unwrap();
    assert_eq!(n, buf.len());
    buf
}

fn entry(bytes: &[u8], id: TensorId) -> usize {
    let count = u32::from_le_bytes(bytes[24..28].try_into().unwrap()) as usize;
    (0..count).map(|e| 160 + 32 * e).find(|&o| u16::from_le_bytes([bytes[o], bytes[o + 1]]) == id.0).unwrap()
}

fn recrc(b: &mut [u8]) {
    let c = blob::crc32(&b[20..]);
    b[16..20].copy_from_slice(&c.to_le_bytes());
}

#[test]
fn int8_blob_layout_and_values() {
    let cfg = small_cfg();
    let t = random_weights(&cfg, 3);
    let b = int8(&cfg, 3);
    let m = Model::from_bytes(&b).unwrap();
    assert!(m.is_int8());
    // deterministic
    assert_eq!(int8(&cfg, 3), b);
    // fc1 of the head: weight int8 per channel, bias int32 in accumulator units, the record's values
    let fc1 = &m.head.fc1;
    let w = &t.0[&TensorId(128)];
    let bias = &t.0[&TensorId(129)];
    let q = &fc1.q;
    assert_eq!((q.s_in(), q.s_out(), q.channels()), (0.05, 0.05, 16));
    for c in 0..16 {
        let row = &w[c * 16..(c + 1) * 16];
        let max = row.iter().fold(0f32, |a, v| a.max(v.abs())) as f64;
        let ws = max / 127.0;
        assert_eq!(q.w_scale(c), ws as f32, "channel {c}");
        for (k, v) in row.iter().enumerate() {
            assert_eq!(fc1.weight.get(c, k), (*v as f64 / ws).round().clamp(-127.0, 127.0) as f32);
        }
        // the largest weight of a row is exactly +-127
        assert!((0..16).any(|k| fc1.weight.get(c, k).abs() == 127.0));
        assert_eq!(fc1.bias.get_i32(c), (bias[c] as f64 / (ws * 0.05)).round() as i32);
        // multiplier: ws * s_in / s_out = ws
        let ch = q.channel(c);
        let back = ch.mult as f64 * 2f64.powi(ch.shift - 31);
        assert!((back / ws - 1.0).abs() < 1e-9, "channel {c}: {back} vs {ws}");
        assert_eq!(ch.geo, [0, 0]);
    }
    // the point layer of block 1 carries its two offset columns as accumulator-unit int32 weights
    let pl = &m.blocks[1].point;
    let wp = &t.0[&TensorId(32)];
    for c in 0..16 {
        let ws = pl.q.w_scale(c) as f64;
        let ch = pl.q.channel(c);
        for k in 0..2 {
            let want = (wp[c * 18 + k] as f64 / (127.0 * ws * 0.05)).round() as i32;
            assert!((ch.geo[k] - want).abs() <= 1, "channel {c} col {k}: {} vs {want}", ch.geo[k]);
        }
    }
    // block 0 on F_0: feature k's scale (1/127, or the calibrated 0.05 for features 2 and 3) is folded into the
    // weights, so the accumulator unit is the weight scale alone (geometry in units of 1/127 too)
    let pl = &m.blocks[0].point;
    let wp = &t.0[&TensorId(0)];
    for c in 0..16 {
        let fs = |k: usize| if k == 2 || k == 3 { 0.05f32 } else { 1.0 / 127.0 };
        let max = (0..8).map(|k| ((wp[c * 10 + 2 + k] as f64 * fs(k) as f64) as f32).abs()).fold(0f32, f32::max);
        let ws = max as f64 / 127.0;
        assert_eq!(pl.q.w_scale(c), ws as f32, "channel {c}");
        let want = (wp[c * 10] as f64 / (127.0 * ws)).round() as i32;
        assert!((pl.q.channel(c).geo[0] - want).abs() <= 1, "channel {c}");
    }
    // traj and disp are dequantized: output scale 0, multiplier 0
    assert_eq!(m.head.traj.q.s_out(), 0.0);
    assert_eq!(m.head.traj.q.channel(5).mult, 0);
    // the residual rescale of voxel.up: proj / vout = 1
    let (am, ash) = m.blocks[2].up.q.aux();
    assert_eq!((am, ash), (1 << 30, 1));
}

#[test]
fn int8_blob_faults() {
    let cfg = small_cfg();
    let good = int8(&cfg, 5);
    // a float tensor in an int8 blob: dtype mixing
    let mut b = good.clone();
    let e = entry(&b, TensorId(129));
    b[e + 2] = 0; // f32 bias: same byte length
    recrc(&mut b);
    assert_eq!(
        Model::from_bytes(&b).unwrap_err(),
        ModelError::Tensor { id: TensorId(129), fault: TensorFault::DType(0) }
    );
    // int32 for a weight is refused
    let mut b = good.clone();
    let e = entry(&b, TensorId(128));
    b[e + 2] = 3;
    recrc(&mut b);
    assert_eq!(
        Model::from_bytes(&b).unwrap_err(),
        ModelError::Tensor { id: TensorId(128), fault: TensorFault::DType(3) }
    );
    // an int8 weight whose record is too short, or has a negative weight scale
    let mut b = good.clone();
    let e = entry(&b, TensorId(130));
    let len = u32::from_le_bytes(b[e + 28..e + 32].try_into().unwrap());
    b[e + 28..e + 32].copy_from_slice(&(len - 20).to_le_bytes());
    recrc(&mut b);
    assert_eq!(
        Model::from_bytes(&b).unwrap_err(),
        ModelError::Tensor { id: TensorId(130), fault: TensorFault::Reserved }
    );
    let mut b = good.clone();
    let qo = u32::from_le_bytes(b[e + 24..e + 28].try_into().unwrap()) as usize;
    b[qo + 16..qo + 20].copy_from_slice(&(-1.0f32).to_le_bytes());
    recrc(&mut b);
    assert_eq!(
        Model::from_bytes(&b).unwrap_err(),
        ModelError::Tensor { id: TensorId(130), fault: TensorFault::QuantRecord }
    );
    // a shift outside -31..=31
    let mut b = good.clone();
    b[qo + 16 + 8..qo + 16 + 12].copy_from_slice(&40i32.to_le_bytes());
    recrc(&mut b);
    assert!(Model::from_bytes(&b).is_err());
    // record misaligned / out of bounds
    let mut b = good.clone();
    b[e + 24..e + 28].copy_from_slice(&((qo + 4) as u32).to_le_bytes());
    recrc(&mut b);
    assert_eq!(
        Model::from_bytes(&b).unwrap_err(),
        ModelError::Tensor { id: TensorId(130), fault: TensorFault::Misaligned }
    );
    let mut b = good.clone();
    b[e + 24..e + 28].copy_from_slice(&((good.len() - 64) as u32).to_le_bytes());
    recrc(&mut b);
    assert_eq!(
        Model::from_bytes(&b).unwrap_err(),
        ModelError::Tensor { id: TensorId(130), fault: TensorFault::OutOfBounds }
    );
    // bad activation scales are refused by the writer
    let t = random_weights(&cfg, 5);
    let mut buf = vec![0u8; quant::encoded_len_int8(&cfg)];
    let mut s = scales(&cfg, 0.05);
    s.blocks[1].mil[2] = f32::NAN;
    assert_eq!(quant::write_int8(&cfg, &t, &s, &mut buf), Err(quant::BAD_SCALES));
    s.blocks[1].mil[2] = 0.0;
    assert_eq!(quant::write_int8(&cfg, &t, &s, &mut buf), Err(quant::BAD_SCALES));
}

/// The point layer's feature-part cache (`Parts` in src/quant/net.rs, docs/PERFORMANCE.md "Scaling"): an engine
/// with room for fewer parts than points (the cache filled a tile at a time on a miss, and with no room for a tile,
/// each part recomputed per neighbour) gives the same bits as one that computes every part up front.
#[test]
fn int8_parts_cache_paths_are_bit_identical() {
    const SMALL: usize = 1024;
    static SMALL8: Mutex<Int8Engine<SMALL, 256, SMALL, 56>> = Mutex::new(Int8Engine::new());
    let bytes = default_blob();
    let model = Model::from_bytes(&bytes).unwrap();
    let mut big = ENGINE8.lock().unwrap_or_else(|e| e.into_inner());
    let mut small = SMALL8.lock().unwrap_or_else(|e| e.into_inner());
    let mut core = SCENE.lock().unwrap_or_else(|e| e.into_inner());
    let base = &fixture("av1_val.tpcnd")[0];
    let target = base.instances.iter().find(|i| i.kind == dataset::Kind::Target).unwrap();
    let now = target.points.iter().find(|p| p.frame == 19).unwrap();
    // free rows for parts in the small engine: (SMALL - n) * W words of 16 bits, 2 C words per part (C = 64): 50
    // spare points -> a ring of 25 slots (smaller than three grid rows of the lane below: hits, and misses
    // recomputed), 10 -> 5 slots (fewer than a tile: no ring, every part per neighbour) and 2 -> 1 slot (the same)
    for (want, path) in [(SMALL - 50, "ring of 25"), (SMALL - 10, "5 slots"), (SMALL - 2, "1 slot")] {
        load(base, &mut core);
        let n0 = big.predict(&model, &core).unwrap().counters.points_used;
        assert!(n0 < want, "{n0}");
        // one lane of points 0.3 m apart in rows 0.7 m apart around the target: neighbours within the lane
        let lane: Vec<Point> = (0..want - n0)
            .map(|k| Point::new(now.x + (k % 100) as f64 * 0.3 - 15.0, now.y + (k / 100) as f64 * 0.7 - 3.0, 0))
            .collect();
        core.add(Kind::Lane, 1_000_000, &lane).unwrap();
        let a = big.predict(&model, &core).unwrap();
        assert_eq!(a.counters.points_used, want, "{path}");
        let ha = hash_prediction(&a);
        let ca = a.counters;
        let b = small.predict(&model, &core).unwrap();
        assert_eq!(b.counters, ca, "{path}");
        assert_eq!(hash_prediction(&b), ha, "{path}: cache path differs from the up-front parts");
    }
}

/// Hashes every row an observer sees (tap, index, value bits) and counts the values.
struct Taps(u64, usize);
impl tpcn::Observer for Taps {
    fn row(&mut self, tap: tpcn::Tap, index: usize, values: &[f32]) {
        fnv(&mut self.0, format!("{tap:?} {index}").as_bytes());
        for v in values {
            fnv(&mut self.0, &v.to_bits().to_le_bytes());
        }
        self.1 += values.len();
    }
}

/// The activation word (`quant::ActWord`): an engine of `u8` words gives the same bits as the default `u16` one on
/// an 8-bit model, refuses a 12-bit model naming the activation bits, and the 12-bit conversion of the same weights
/// gives other (finer) results on the `u16` engine.
#[test]
fn activation_words_agree_on_8_bit_models_and_u8_refuses_12_bits() {
    static WORD8: Mutex<Int8Engine<8192, 1024, 4096, 55, 32, 64, 512, u8>> = Mutex::new(Int8Engine::new());
    let cfg = small_cfg();
    let t = random_weights(&cfg, 7);
    let blob_of = |s: &ActScales| {
        let mut buf = vec![0u8; quant::encoded_len_int8(&cfg)];
        let n = quant::write_int8(&cfg, &t, s, &mut buf).unwrap();
        buf.truncate(n);
        buf
    };
    let s8 = scales(&cfg, 0.05);
    let s12 = ActScales { format: quant::ActFormat::A12, ..scales(&cfg, 0.05 / 16.0) };
    let (b8, b12) = (blob_of(&s8), blob_of(&s12));
    // the header records the bits
    assert_eq!((b8[156], b12[156]), (8, 12));
    let (m8, m12) = (Model::from_bytes(&b8).unwrap(), Model::from_bytes(&b12).unwrap());
    assert_eq!((m8.act_format(), m12.act_format()), (quant::ActFormat::A8, quant::ActFormat::A12));
    let mut wide = ENGINE8.lock().unwrap_or_else(|e| e.into_inner());
    let mut narrow = WORD8.lock().unwrap_or_else(|e| e.into_inner());
    let mut core = SCENE.lock().unwrap_or_else(|e| e.into_inner());
    let (mut n, mut differ) = (0, 0);
    for name in FIXTURES {
        for s in fixture(name) {
            load(&s, &mut core);
            let a = wide.predict(&m8, &core).unwrap();
            let ha = hash_prediction(&a);
            let b = narrow.predict(&m8, &core).unwrap();
            assert_eq!(hash_prediction(&b), ha, "{name} scene {}", s.id);
            // every activation the observer sees (dequantized: block 0's signed voxel means included) is the same
            let (mut ow, mut on) = (Taps(FNV0, 0), Taps(FNV0, 0));
            wide.predict_observed(&m8, &core, &mut ow).unwrap();
            narrow.predict_observed(&m8, &core, &mut on).unwrap();
            assert!(ow.1 > 0 && (ow.0, ow.1) == (on.0, on.1), "{name} scene {}: observed activations differ", s.id);
            let c = wide.predict(&m12, &core).unwrap();
            differ += (hash_prediction(&c) != ha) as usize;
            n += 1;
        }
    }
    assert!(n >= 5 && differ == n, "{n} scenes, {differ} differ between 8 and 12 bits");
    assert_eq!(
        narrow.check(&m12),
        Err(tpcn::Error::Capacity { resource: tpcn::Resource::ActivationBits, capacity: 8, needed: 12 })
    );
    assert!(wide.check(&m12).is_ok());
    assert_eq!(
        (
            <Int8Engine<8192, 1024, 4096, 55, 32, 64, 512, u8>>::MAX_ACT_BITS,
            <Int8Engine>::MAX_ACT_BITS,
            <Engine>::MAX_ACT_BITS
        ),
        (8, 12, 12)
    );
}

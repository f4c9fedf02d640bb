//! Shared by the `robust_*` tests (docs/RELIABILITY.md): the model under test and a small xorshift generator.
#![allow(dead_code)]

use std::sync::OnceLock;

use tpcn::blob::Precision;
use tpcn::config::MAX_INTERVALS;
use tpcn::{Config, Kind, Point, Scene};

/// The f32 model blob under test, converted once from `models/synthetic.safetensors` (the int8 one is
/// [`int8_blob`]).
pub fn model_blob() -> &'static [u8] {
    static B: OnceLock<Vec<u8>> = OnceLock::new();
    B.get_or_init(|| {
        let weights = std::fs::read(root().join("models/synthetic.safetensors")).unwrap();
        tpcn_tools::convert::convert_bytes(&weights, Precision::F32).unwrap()
    })
}

/// The shipped int8 model `models/default.tpcn`, read once (committed, so present in every clone). Tests compare
/// against values they compute, never against outputs of these particular weights (the lead may replace them).
pub fn int8_blob() -> &'static [u8] {
    static B: OnceLock<Vec<u8>> = OnceLock::new();
    B.get_or_init(|| std::fs::read(root().join("models/default.tpcn")).expect("models/default.tpcn"))
}

/// The repository root.
pub fn root() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The smallest config the format allows to be interesting (every tensor kind present): a 12,608-byte f32 blob,
/// small enough for tens of thousands of full validations in a debug test.
pub fn tiny_config() -> Config {
    let mut intervals = [0; MAX_INTERVALS];
    intervals[..2].copy_from_slice(&[2, 8]);
    Config {
        width: 4,
        bottleneck: 2,
        temporal: 2,
        head: 4,
        nsample: 4,
        modes: 2,
        intervals,
        n_intervals: 2,
        ..Config::default()
    }
}

/// A tiny blob with random weights.
pub fn tiny_blob(precision: Precision) -> Vec<u8> {
    let cfg = tiny_config();
    tpcn_tools::convert::to_blob(&cfg, &tpcn_tools::convert::random_weights(&cfg, 5), precision).unwrap()
}

/// xorshift64*: a fixed, dependency-free stream for fault positions.
pub struct Rng(pub u64);
impl Rng {
    /// Next value.
    pub fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    /// Uniform in `0..n` (n > 0; the modulo bias is irrelevant here).
    pub fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
}

/// An instance as the tests build it.
pub type Inst = (Kind, i64, Vec<Point>);

/// A realistic scene: a target moving along +x for 20 frames ending at `origin`, two agents, two lanes. Offsets
/// from `origin` are dyadic, so that `p - origin` is exact in f64 for any `origin` below 2^30 m.
pub fn street(origin: [f64; 2]) -> Vec<Inst> {
    let [ox, oy] = origin;
    let target = (0..20).map(|t| Point::new(ox - 1.25 * (19 - t) as f64, oy + 0.015625 * t as f64, t)).collect();
    let a1 = (5..20).map(|t| Point::new(ox + 8.0 + 1.0 * t as f64, oy + 3.5, t)).collect();
    let a2 = [3, 7, 12, 19].iter().map(|&t| Point::new(ox - 6.0, oy - 4.0 - 0.25 * t as f64, t)).collect();
    let lane = |y: f64| (0..30).map(|k| Point::new(ox - 40.0 + 3.0 * k as f64, oy + y, 0)).collect();
    vec![
        (Kind::Agent, 7, a1),
        (Kind::Target, 1, target),
        (Kind::Lane, 100, lane(0.0)),
        (Kind::Agent, 8, a2),
        (Kind::Lane, 101, lane(3.5)),
    ]
}

/// Fills `scene` with `insts`; panics on a scene error.
pub fn fill<const P: usize, const I: usize>(scene: &mut Scene<P, I>, insts: &[Inst]) {
    scene.clear();
    for (k, t, p) in insts {
        scene.add(*k, *t, p).unwrap();
    }
}

/// Every output bit of a prediction.
pub fn bits(p: &tpcn::Prediction<'_>) -> Vec<u64> {
    let mut v = vec![p.agents.len() as u64, p.counters.points_used as u64, p.counters.points_cropped as u64];
    for a in p.agents {
        v.extend([a.track as u64, u64::from(a.instance), a.modes as u64]);
        v.extend(a.disp().iter().map(|x| u64::from(x.to_bits())));
        v.extend(a.world().iter().flatten().flatten().map(|x| x.to_bits()));
        v.extend(a.local().iter().flatten().flatten().map(|x| u64::from(x.to_bits())));
    }
    v
}

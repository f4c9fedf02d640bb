//! The whole engine on random weights, against a second, naive implementation of docs/MODEL.md written here from
//! the spec (quadratic ball query with a full sort, hash maps for voxels and instance-time keys, concatenated
//! inputs), plus blob validation and reuse.
#![allow(clippy::needless_range_loop)]

use std::collections::{BTreeMap, HashMap};

use tpcn::blob::{self, ModelError, Precision, TensorFault, TensorSource};
use tpcn::config::{HORIZON, MAX_INTERVALS};
use tpcn::{Config, Engine, Kind, Model, Point, Scene, TensorId};

// ------------------------------------------------------------------------------------------------------------
// random weights and scenes
// ------------------------------------------------------------------------------------------------------------

struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
    fn range(&mut self, a: f64, b: f64) -> f64 {
        a + (b - a) * self.next()
    }
}

struct Weights(BTreeMap<TensorId, Vec<f32>>);
impl TensorSource for Weights {
    fn tensor(&self, id: TensorId) -> Option<&[f32]> {
        self.0.get(&id).map(|v| v.as_slice())
    }
}

fn random_weights(cfg: &Config, seed: u64, scale: f64) -> Weights {
    let mut r = Rng(seed | 1);
    let mut m = BTreeMap::new();
    for (id, s) in TensorId::all(cfg) {
        let fan = if s.rank == 1 { 16 } else { s.numel() / s.dims[0] };
        let b = scale / (fan as f64).sqrt();
        m.insert(id, (0..s.numel()).map(|_| r.range(-b, b) as f32).collect());
    }
    Weights(m)
}

fn small_config() -> Config {
    let mut intervals = [0; MAX_INTERVALS];
    intervals[..3].copy_from_slice(&[2, 5, 16]);
    Config {
        width: 16,
        bottleneck: 8,
        temporal: 8,
        head: 24,
        nsample: 6,
        radii: [0.5, 1.0, 2.0, 4.0],
        voxel_sizes: [0.5, 1.0, 1.0, 2.0],
        intervals,
        n_intervals: 3,
        modes: 3,
        crop: 20.0,
        ..Config::default()
    }
}

fn blob_of(cfg: &Config, w: &Weights, p: Precision) -> Vec<u8> {
    let mut buf = vec![0u8; blob::encoded_len(cfg, p)];
    let n = blob::write(cfg, p, w, &mut buf).unwrap();
    assert_eq!(n, buf.len());
    buf
}

type Inst = (Kind, i64, Vec<Point>);

/// A scene: target driving along a curve with a jittery start, agents (one sparse, one far), lanes, points
/// outside the crop and coincident lane points.
fn random_scene(seed: u64) -> Vec<Inst> {
    let mut r = Rng(seed * 7919 + 3);
    let mut out = Vec::new();
    let (x0, y0, hd) = (r.range(-500.0, 500.0), r.range(-500.0, 500.0), r.range(-3.1, 3.1));
    let speed = r.range(0.2, 1.5);
    let first = (r.next() * 6.0) as i32;
    let target: Vec<Point> = (first..20)
        .map(|t| {
            let s = speed * t as f64;
            let h = hd + 0.01 * t as f64;
            Point::new(x0 + s * h.cos() + r.range(-0.02, 0.02), y0 + s * h.sin(), t)
        })
        .collect();
    let na = 2 + (r.next() * 5.0) as usize;
    for a in 0..na {
        let (ax, ay) = (x0 + r.range(-25.0, 25.0), y0 + r.range(-25.0, 25.0));
        let (vx, vy) = (r.range(-1.0, 1.0), r.range(-1.0, 1.0));
        let pts: Vec<Point> = (0..20)
            .filter(|_| r.next() < if a == 0 { 0.3 } else { 0.9 })
            .map(|t| Point::new(ax + vx * t as f64, ay + vy * t as f64, t))
            .collect();
        if !pts.is_empty() {
            out.push((Kind::Agent, 100 + a as i64, pts));
        }
        if a == 1 {
            out.push((Kind::Target, 7, target.clone()));
        }
    }
    for l in 0..(3 + (r.next() * 4.0) as usize) {
        let (lx, ly, lh) = (x0 + r.range(-30.0, 30.0), y0 + r.range(-30.0, 30.0), r.range(-3.1, 3.1));
        let mut pts: Vec<Point> =
            (0..15).map(|k| Point::new(lx + 0.9 * k as f64 * lh.cos(), ly + 0.9 * k as f64 * lh.sin(), 0)).collect();
        if l == 0 {
            let p = pts[3];
            pts.insert(4, p); // zero-length segment, coincident points
        }
        out.push((Kind::Lane, 1000 + l as i64, pts));
    }
    out
}

fn build<const P: usize, const I: usize>(insts: &[Inst], s: &mut Scene<P, I>) {
    s.clear();
    for (k, t, p) in insts {
        s.add(*k, *t, p).unwrap();
    }
}

// ------------------------------------------------------------------------------------------------------------
// naive reference of MODEL.md
// ------------------------------------------------------------------------------------------------------------

struct Naive<'a> {
    cfg: &'a Config,
    w: &'a Weights,
}

/// Per block: `S_b` and `F_{b+1}`, per point.
type BlockOut = (Vec<Vec<f32>>, Vec<Vec<f32>>);

struct NaiveOut {
    track: i64,
    disp: Vec<f32>,
    world: Vec<Vec<[f64; 2]>>,
    blocks: Vec<BlockOut>,
}

impl Naive<'_> {
    fn t(&self, name: &str) -> &[f32] {
        let id = TensorId::all(self.cfg).find(|(id, _)| id.to_string() == name).unwrap().0;
        self.w.0.get(&id).unwrap()
    }
    fn lin(&self, layer: &str, x: &[f32], relu: bool) -> Vec<f32> {
        let w = self.t(&format!("{layer}.weight"));
        let b = self.t(&format!("{layer}.bias"));
        let n = x.len();
        assert_eq!(w.len(), b.len() * n, "{layer}");
        (0..b.len())
            .map(|o| {
                let mut acc = 0.0f32;
                for i in 0..n {
                    acc += w[o * n + i] * x[i];
                }
                let v = acc + b[o];
                if relu {
                    v.max(0.0)
                } else {
                    v
                }
            })
            .collect()
    }

    fn run(&self, insts: &[Inst]) -> Vec<NaiveOut> {
        let cfg = self.cfg;
        let crop = cfg.crop;
        // frame
        let tgt = insts.iter().find(|i| i.0 == Kind::Target).unwrap();
        let o = *tgt.2.last().unwrap();
        let mut h = (1.0f64, 0.0f64);
        let mut found = false;
        for q in tgt.2.iter().rev().skip(1) {
            let (dx, dy) = (o.x - q.x, o.y - q.y);
            if (dx * dx + dy * dy).sqrt() >= 0.5 {
                h = (dx, dy);
                found = true;
                break;
            }
        }
        let (c, s) = if found {
            let n = (h.0 * h.0 + h.1 * h.1).sqrt();
            (h.0 / n, h.1 / n)
        } else {
            (1.0, 0.0)
        };
        let local = |p: &Point| {
            let (dx, dy) = (p.x - o.x, p.y - o.y);
            [(c * dx + s * dy) as f32, (-s * dx + c * dy) as f32]
        };
        // points
        let (mut pos, mut feat, mut ins, mut kt, mut kinds, mut tracks) =
            (vec![], vec![], vec![], vec![], vec![], vec![]);
        let mut last = vec![];
        for (kind, track, pts) in insts {
            let loc: Vec<[f32; 2]> = pts.iter().map(local).collect();
            let n = loc.len();
            let mut any = false;
            for k in 0..n {
                let l = loc[k];
                if l[0].abs() > crop || l[1].abs() > crop {
                    continue;
                }
                let raw = if *kind == Kind::Lane {
                    if n < 2 {
                        [0.0, 0.0]
                    } else {
                        let (a, b) = if k + 1 < n { (k, k + 1) } else { (k - 1, k) };
                        let sg = [loc[b][0] - loc[a][0], loc[b][1] - loc[a][1]];
                        let nn = (sg[0] * sg[0] + sg[1] * sg[1]).sqrt();
                        if nn > 0.0 {
                            [sg[0] / nn, sg[1] / nn]
                        } else {
                            [0.0, 0.0]
                        }
                    }
                } else if k == 0 {
                    [0.0, 0.0]
                } else {
                    let dt = (pts[k].frame - pts[k - 1].frame) as f32;
                    [(l[0] - loc[k - 1][0]) / dt, (l[1] - loc[k - 1][1]) / dt]
                };
                let t = if *kind == Kind::Lane { 0 } else { pts[k].frame };
                let mut f = vec![l[0] / crop, l[1] / crop, raw[0], raw[1], 0.0, 0.0, 0.0, 0.0];
                if *kind != Kind::Lane {
                    f[4] = (t as f32 - 19.0) / 19.0;
                }
                f[5 + *kind as usize] = 1.0;
                if !any {
                    kinds.push(*kind);
                    tracks.push(*track);
                    last.push(0);
                    any = true;
                }
                let id = kinds.len() - 1;
                last[id] = pos.len();
                pos.push(l);
                feat.push(f);
                ins.push(id);
                kt.push(t);
            }
        }
        let n = pos.len();
        let ni = kinds.len();
        let mut f = feat;
        let mut blocks = vec![];
        for b in 0..4 {
            let r = cfg.radii[b];
            let sz = cfg.voxel_sizes[b];
            let pre = format!("blocks.{b}");
            // point branch
            let pt: Vec<Vec<f32>> = (0..n)
                .map(|i| {
                    let mut cand: Vec<(f32, f32, f32, usize, f32, f32)> = (0..n)
                        .filter_map(|j| {
                            let ex = pos[j][0] - pos[i][0];
                            let ey = pos[j][1] - pos[i][1];
                            let d2 = ex * ex + ey * ey;
                            (d2 <= r * r).then_some((d2, pos[j][0], pos[j][1], j, ex, ey))
                        })
                        .collect();
                    cand.sort_by(|a, b| (a.0, a.1, a.2, a.3).partial_cmp(&(b.0, b.1, b.2, b.3)).unwrap());
                    cand.truncate(cfg.nsample);
                    let mut m = vec![f32::NEG_INFINITY; cfg.width];
                    for &(_, _, _, j, ex, ey) in &cand {
                        let mut x = vec![ex / r, ey / r];
                        x.extend_from_slice(&f[j]);
                        for (a, v) in m.iter_mut().zip(self.lin(&format!("{pre}.point"), &x, true)) {
                            *a = a.max(v);
                        }
                    }
                    m
                })
                .collect();
            // voxel branch
            let key = |p: [f32; 2]| ((p[0] / sz).floor() as i32, (p[1] / sz).floor() as i32);
            let mut vox: HashMap<(i32, i32), Vec<usize>> = HashMap::new();
            for i in 0..n {
                vox.entry(key(pos[i])).or_default().push(i);
            }
            let mut v1: HashMap<(i32, i32), Vec<f32>> = HashMap::new();
            for (k, members) in &vox {
                let cin = f[0].len();
                let mut m = vec![0.0f32; cin];
                for &i in members {
                    for q in 0..cin {
                        m[q] += f[i][q];
                    }
                }
                for q in &mut m {
                    *q /= members.len() as f32;
                }
                v1.insert(*k, self.lin(&format!("{pre}.voxel.proj"), &m, true));
            }
            let u: HashMap<(i32, i32), Vec<f32>> =
                v1.iter().map(|(k, v)| (*k, self.lin(&format!("{pre}.voxel.down"), v, true))).collect();
            let wc = self.t(&format!("{pre}.voxel.conv.weight"));
            let bc = self.t(&format!("{pre}.voxel.conv.bias"));
            let cb = cfg.bottleneck;
            let mut v2: HashMap<(i32, i32), Vec<f32>> = HashMap::new();
            for (k, v) in &v1 {
                let mut acc = vec![0.0f32; cb];
                for dy in -1..=1i32 {
                    for dx in -1..=1i32 {
                        let kk = ((dy + 1) * 3 + (dx + 1)) as usize;
                        if let Some(un) = u.get(&(k.0 + dx, k.1 + dy)) {
                            for oo in 0..cb {
                                for ii in 0..cb {
                                    acc[oo] += wc[(kk * cb + oo) * cb + ii] * un[ii];
                                }
                            }
                        }
                    }
                }
                let w2: Vec<f32> = acc.iter().zip(bc).map(|(a, b)| (a + b).max(0.0)).collect();
                let z = self.lin(&format!("{pre}.voxel.up"), &w2, false);
                v2.insert(*k, v.iter().zip(&z).map(|(a, b)| (a + b).max(0.0)).collect());
            }
            let sfeat: Vec<Vec<f32>> = (0..n)
                .map(|i| {
                    let q = [pos[i][0] / sz, pos[i][1] / sz];
                    let e = [2.0 * (q[0] - q[0].floor()) - 1.0, 2.0 * (q[1] - q[1].floor()) - 1.0];
                    let mut x = v2[&key(pos[i])].clone();
                    x.extend_from_slice(&e);
                    let vx = self.lin(&format!("{pre}.voxel.to_point"), &x, true);
                    let mut y = pt[i].clone();
                    y.extend_from_slice(&vx);
                    self.lin(&format!("{pre}.fuse"), &y, true)
                })
                .collect();
            // temporal
            let mut o = sfeat.clone();
            for (j, &t) in cfg.intervals().iter().enumerate() {
                let ft: Vec<Vec<f32>> =
                    o.iter().map(|x| self.lin(&format!("{pre}.temporal.mil.{j}"), x, true)).collect();
                let mut g: HashMap<(usize, u32), (Vec<f32>, usize)> = HashMap::new();
                for i in 0..n {
                    let e = g.entry((ins[i], kt[i] as u32 / t)).or_insert((vec![0.0; cfg.temporal], 0));
                    for q in 0..cfg.temporal {
                        e.0[q] += ft[i][q];
                    }
                    e.1 += 1;
                }
                o = (0..n)
                    .map(|i| {
                        let (sum, cnt) = &g[&(ins[i], kt[i] as u32 / t)];
                        let mut row: Vec<f32> = sum.iter().map(|v| v / *cnt as f32).collect();
                        row.extend_from_slice(&ft[i]);
                        row
                    })
                    .collect();
            }
            let mut qm = vec![vec![f32::NEG_INFINITY; 2 * cfg.temporal]; ni];
            for i in 0..n {
                for q in 0..2 * cfg.temporal {
                    qm[ins[i]][q] = qm[ins[i]][q].max(o[i][q]);
                }
            }
            f = (0..n)
                .map(|i| {
                    let mut x = qm[ins[i]].clone();
                    x.extend_from_slice(&o[i]);
                    self.lin(&format!("{pre}.temporal.out"), &x, true)
                })
                .collect();
            blocks.push((sfeat, f.clone()));
        }
        // head
        let mut order: Vec<usize> = (0..ni).filter(|&q| kinds[q] == Kind::Target).collect();
        order.extend((0..ni).filter(|&q| kinds[q] == Kind::Agent));
        order
            .iter()
            .map(|&q| {
                let members: Vec<usize> = (0..n).filter(|&i| ins[i] == q).collect();
                let mut g = vec![0.0f32; cfg.width];
                for &i in &members {
                    for c in 0..cfg.width {
                        g[c] += f[i][c];
                    }
                }
                for v in &mut g {
                    *v /= members.len() as f32;
                }
                let h1 = self.lin("head.fc1", &g, true);
                let h2 = self.lin("head.fc2", &h1, true);
                let traj = self.lin("head.traj", &h2, false);
                let disp = self.lin("head.disp", &h2, false);
                let mut idx: Vec<usize> = (0..cfg.modes).collect();
                idx.sort_by(|&a, &b| disp[a].partial_cmp(&disp[b]).unwrap());
                let anchor = pos[last[q]];
                let world = idx
                    .iter()
                    .map(|&m| {
                        (0..HORIZON)
                            .map(|t| {
                                let lx = (anchor[0] + traj[(m * HORIZON + t) * 2]) as f64;
                                let ly = (anchor[1] + traj[(m * HORIZON + t) * 2 + 1]) as f64;
                                [o.x + (c * lx - s * ly), o.y + (s * lx + c * ly)]
                            })
                            .collect()
                    })
                    .collect();
                NaiveOut {
                    track: tracks[q],
                    disp: idx.iter().map(|&m| disp[m]).collect(),
                    world,
                    blocks: if q == order[0] { blocks.clone() } else { vec![] },
                }
            })
            .collect()
    }
}

// ------------------------------------------------------------------------------------------------------------
// observer collecting block outputs
// ------------------------------------------------------------------------------------------------------------

#[derive(Default)]
struct Collect(HashMap<tpcn::Tap, BTreeMap<usize, Vec<f32>>>);
impl tpcn::Observer for Collect {
    fn row(&mut self, tap: tpcn::Tap, index: usize, values: &[f32]) {
        self.0.entry(tap).or_default().insert(index, values.to_vec());
    }
}

fn close(a: f32, b: f32, rel: f32, abs: f32) -> bool {
    (a - b).abs() <= abs + rel * a.abs().max(b.abs())
}

type SmallEngine = Engine<1024, 64, 1024, 16, 16, 32, 32>;

#[test]
fn engine_matches_naive_reference() {
    let cfg = small_config();
    let w = random_weights(&cfg, 42, 1.5);
    let bytes = blob_of(&cfg, &w, Precision::F32);
    let model = Model::from_bytes(&bytes).unwrap();
    let mut engine: Box<SmallEngine> = Box::default();
    let mut scene: Box<Scene<1024, 64>> = Box::default();
    let naive = Naive { cfg: &cfg, w: &w };
    let mut worst = 0.0f64;
    for seed in 0..4 {
        let insts = random_scene(seed);
        build(&insts, &mut scene);
        let want = naive.run(&insts);
        let mut obs = Collect::default();
        let got = engine.predict_observed(&model, &scene, &mut obs).unwrap();
        assert_eq!(got.agents.len(), want.len(), "scene {seed}");
        assert!(got.counters.points_cropped > 0, "scene {seed} should crop something");
        for b in 0..4u8 {
            for (tap, wantb) in [
                (tpcn::Tap::Spatial(b), &want[0].blocks[b as usize].0),
                (tpcn::Tap::Temporal(b), &want[0].blocks[b as usize].1),
            ] {
                let rows = &obs.0[&tap];
                assert_eq!(rows.len(), wantb.len());
                for (i, wr) in wantb.iter().enumerate() {
                    for (q, (&a, &e)) in rows[&i].iter().zip(wr).enumerate() {
                        assert!(close(a, e, 1e-4, 1e-5), "scene {seed} {tap:?} point {i} ch {q}: {a} vs {e}");
                    }
                }
            }
        }
        for (g, e) in got.agents.iter().zip(&want) {
            assert_eq!(g.track, e.track);
            for (a, b) in g.disp().iter().zip(&e.disp) {
                assert!(close(*a, *b, 1e-4, 1e-5), "disp {a} vs {b}");
            }
            for (gm, em) in g.world().iter().zip(&e.world) {
                for (p, q) in gm.iter().zip(em) {
                    let d = ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt();
                    worst = worst.max(d);
                    assert!(d < 1e-3, "scene {seed} track {}: {p:?} vs {q:?}", g.track);
                }
            }
        }
    }
    println!("worst world distance to the naive reference: {worst:.3e} m");
}

#[test]
fn engine_is_reusable_and_f16_is_close() {
    let cfg = small_config();
    let w = random_weights(&cfg, 7, 1.0);
    let b32 = blob_of(&cfg, &w, Precision::F32);
    let b16 = blob_of(&cfg, &w, Precision::F16);
    assert!(b16.len() < b32.len());
    let m32 = Model::from_bytes(&b32).unwrap();
    let m16 = Model::from_bytes(&b16).unwrap();
    let mut engine: Box<SmallEngine> = Box::default();
    let mut scene: Box<Scene<1024, 64>> = Box::default();
    build(&random_scene(11), &mut scene);
    let first: Vec<_> = engine.predict(&m32, &scene).unwrap().agents.to_vec();
    build(&random_scene(12), &mut scene);
    let other: Vec<_> = engine.predict(&m32, &scene).unwrap().agents.to_vec();
    assert_ne!(first[0].world, other[0].world);
    build(&random_scene(11), &mut scene);
    let again: Vec<_> = engine.predict(&m32, &scene).unwrap().agents.to_vec();
    assert_eq!(first, again, "a scene in between must not change the result");
    let half: Vec<_> = engine.predict(&m16, &scene).unwrap().agents.to_vec();
    let mut worst = 0.0f64;
    for (a, b) in first.iter().zip(&half) {
        for (p, q) in a.world().iter().flatten().zip(b.world().iter().flatten()) {
            worst = worst.max(((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt());
        }
    }
    println!("f16 weights: worst world distance to f32 {worst:.3e} m");
    assert!(worst > 0.0 && worst < 0.05, "{worst}");
}

#[test]
fn default_capacity_engine_in_static_memory() {
    static ENGINE: std::sync::Mutex<Engine> = std::sync::Mutex::new(Engine::new());
    static SCENE: std::sync::Mutex<Scene> = std::sync::Mutex::new(Scene::new());
    let cfg = Config::default();
    let w = random_weights(&cfg, 3, 1.0);
    let bytes = blob_of(&cfg, &w, Precision::F32);
    assert_eq!(bytes.len(), 1_112_768);
    assert_eq!(blob::encoded_len(&cfg, Precision::F16), 564_416);
    // the whole forecast (blob validation, scene building, predict) runs on a 48 KiB thread stack (test build): the
    // engine's memory is all in the static
    let t = std::thread::Builder::new()
        .stack_size(48 << 10)
        .spawn(move || {
            let model = Model::from_bytes(&bytes).unwrap();
            let mut scene = SCENE.lock().unwrap();
            build(&random_scene(5), &mut scene);
            let mut e = ENGINE.lock().unwrap();
            let p = e.predict(&model, &scene).unwrap();
            assert_eq!(p.agents[0].track, 7);
            assert_eq!(p.agents[0].modes, 6);
            assert!(p.agents[0].disp().windows(2).all(|d| d[0] <= d[1]));
        })
        .unwrap();
    t.join().unwrap();
    // docs/ENGINE.md, "Memory": 12 W (P + V) + 4 W P + 2 W V (int8 rows of 16-bit words) + 53 P + 20 V + 24 I
    // + 4408 A + 16 W + 8 H, plus < 64 bytes
    let formula = |p: usize, v: usize, i: usize, a: usize, w: usize, h: usize| {
        12 * w * (p + v) + 4 * w * p + 2 * w * v + 53 * p + 20 * v + 24 * i + 4408 * a + 16 * w + 8 * h
    };
    for (size, f) in [
        (<Engine>::MEMORY_BYTES, formula(8192, 8192, 1024, 256, 64, 512)),
        (<Engine<4096, 512, 4096, 64, 16, 64, 128>>::MEMORY_BYTES, 8_459_776),
        (<Engine<2048, 256, 2048, 32, 16, 64, 128>>::MEMORY_BYTES, 4_230_912),
        (<Engine<4096, 512, 4096, 64, 16, 64, 128>>::MEMORY_BYTES, formula(4096, 4096, 512, 64, 64, 128)),
    ] {
        assert!(size >= f && size < f + 64, "{size} vs {f}");
    }
    assert_eq!(<Engine>::MEMORY_BYTES, 17_484_840);
    println!("Engine (defaults) = {} bytes; Scene = {} bytes", <Engine>::MEMORY_BYTES, std::mem::size_of::<Scene>());
}

#[test]
fn capacities_are_errors() {
    let cfg = small_config();
    let w = random_weights(&cfg, 1, 1.0);
    let bytes = blob_of(&cfg, &w, Precision::F32);
    let model = Model::from_bytes(&bytes).unwrap();
    let mut scene: Box<Scene<1024, 64>> = Box::default();
    build(&random_scene(2), &mut scene);
    let n = scene.point_count();
    // too few points
    let mut e: Box<Engine<16, 64, 1024, 16, 16, 32, 32>> = Box::default();
    assert!(
        matches!(
            e.predict(&model, &scene),
            Err(tpcn::Error::Capacity { resource: tpcn::Resource::Points, capacity: 16, needed: 17 })
        ),
        "{n}"
    );
    // too few voxels
    let mut e: Box<Engine<1024, 64, 8, 16, 16, 32, 32>> = Box::default();
    assert_eq!(
        e.predict(&model, &scene).err(),
        Some(tpcn::Error::Capacity { resource: tpcn::Resource::Voxels, capacity: 8, needed: 9 })
    );
    // too narrow
    let mut e: Box<Engine<1024, 64, 1024, 16, 16, 8, 32>> = Box::default();
    assert_eq!(
        e.predict(&model, &scene).err(),
        Some(tpcn::Error::Capacity { resource: tpcn::Resource::Width, capacity: 8, needed: 16 })
    );
    // too few agents
    let mut e: Box<Engine<1024, 64, 1024, 1, 16, 32, 32>> = Box::default();
    assert!(matches!(
        e.predict(&model, &scene),
        Err(tpcn::Error::Capacity { resource: tpcn::Resource::Agents, capacity: 1, .. })
    ));
    // nsample
    let mut e: Box<Engine<1024, 64, 1024, 16, 4, 32, 32>> = Box::default();
    assert_eq!(
        e.predict(&model, &scene).err(),
        Some(tpcn::Error::Capacity { resource: tpcn::Resource::Nsample, capacity: 4, needed: 6 })
    );
    // head too wide
    let mut e: Box<Engine<1024, 64, 1024, 16, 16, 32, 8>> = Box::default();
    assert_eq!(
        e.predict(&model, &scene).err(),
        Some(tpcn::Error::Capacity { resource: tpcn::Resource::HeadWidth, capacity: 8, needed: 24 })
    );
    // too few instances survive
    let mut e: Box<Engine<1024, 2, 1024, 16, 16, 32, 32>> = Box::default();
    assert_eq!(
        e.predict(&model, &scene).err(),
        Some(tpcn::Error::Capacity { resource: tpcn::Resource::Instances, capacity: 2, needed: 3 })
    );
    // a failed call leaves nothing behind: after failing on the large scene, an engine forecasts a small one
    // exactly as a fresh engine does
    let mut used: Box<Engine<16, 64, 1024, 16, 16, 32, 32>> = Box::default();
    assert!(used.predict(&model, &scene).is_err());
    let mut small: Box<Scene<1024, 64>> = Box::default();
    let t: Vec<Point> = (10..20).map(|f| Point::new(f as f64, 0.5 * f as f64, f)).collect();
    small.add(Kind::Target, 1, &t).unwrap();
    small.add(Kind::Agent, 2, &t[..4]).unwrap();
    let after = used.predict(&model, &small).unwrap().agents.to_vec();
    let mut fresh: Box<Engine<16, 64, 1024, 16, 16, 32, 32>> = Box::default();
    assert_eq!(after, fresh.predict(&model, &small).unwrap().agents.to_vec());
    // invalid scene
    scene.clear();
    let mut e: Box<SmallEngine> = Box::default();
    assert_eq!(e.predict(&model, &scene).err(), Some(tpcn::Error::Scene(tpcn::SceneError::NoTarget)));
}

// ------------------------------------------------------------------------------------------------------------
// blob validation
// ------------------------------------------------------------------------------------------------------------

fn reseal(b: &mut [u8]) {
    let crc = blob::crc32(&b[blob::CRC_START..]);
    b[blob::CRC_OFFSET..blob::CRC_OFFSET + 4].copy_from_slice(&crc.to_le_bytes());
}

#[test]
fn crc32_known_value() {
    // the standard check value of CRC-32/ISO-HDLC
    assert_eq!(blob::crc32(b"123456789"), 0xCBF4_3926);
    assert_eq!(blob::crc32(b""), 0);
}

#[test]
fn blob_corruption_is_rejected() {
    let cfg = small_config();
    let w = random_weights(&cfg, 9, 1.0);
    let good = blob_of(&cfg, &w, Precision::F32);
    let m = Model::from_bytes(&good).unwrap();
    assert_eq!(m.config(), &cfg);

    let mut b = good.clone();
    b[0] = b'X';
    assert_eq!(Model::from_bytes(&b).err(), Some(ModelError::BadMagic));
    let mut b = good.clone();
    // version 1 (signed int8 ReLU activations), 2 (no head switches), 3 (no activation bits) and a future version 5
    // are refused
    for v in [1u8, 2, 3, 5] {
        b[8] = v;
        assert_eq!(Model::from_bytes(&b).err(), Some(ModelError::Version { found: v as u32 }));
    }
    let b = &good[..good.len() - 64];
    assert_eq!(Model::from_bytes(b).err(), Some(ModelError::Length { header: good.len(), actual: good.len() - 64 }));
    assert_eq!(Model::from_bytes(&good[..100]).err(), Some(ModelError::TooShort { len: 100 }));
    let mut b = good.clone();
    let last = b.len() - 1;
    b[last - 100] ^= 0x10;
    assert!(matches!(Model::from_bytes(&b), Err(ModelError::Checksum { .. })));

    // config value, resealed
    let mut b = good.clone();
    b[60..64].copy_from_slice(&7u32.to_le_bytes()); // modes = 7
    reseal(&mut b);
    assert!(matches!(Model::from_bytes(&b), Err(ModelError::Config(e)) if e.key == "modes"));
    // act_bits: 0 in a float blob
    let mut b = good.clone();
    b[156..160].copy_from_slice(&8u32.to_le_bytes());
    reseal(&mut b);
    assert!(matches!(Model::from_bytes(&b), Err(ModelError::Config(e)) if e.key == "act_bits"));

    // first table entry: blocks.0.point.weight
    let e0 = blob::HEADER_LEN;
    let id0 = TensorId(0);
    assert_eq!(id0.to_string(), "blocks.0.point.weight");
    let tensor_err = |b: &[u8]| match Model::from_bytes(b) {
        Err(ModelError::Tensor { id, fault }) => (id, fault),
        other => panic!("{other:?}"),
    };
    let mut b = good.clone();
    b[e0 + 4..e0 + 8].copy_from_slice(&17u32.to_le_bytes());
    reseal(&mut b);
    assert_eq!(tensor_err(&b), (id0, TensorFault::Shape));
    let mut b = good.clone();
    let off = u32::from_le_bytes(b[e0 + 16..e0 + 20].try_into().unwrap());
    b[e0 + 16..e0 + 20].copy_from_slice(&(off + 4).to_le_bytes());
    reseal(&mut b);
    assert_eq!(tensor_err(&b), (id0, TensorFault::Misaligned));
    let mut b = good.clone();
    b[e0 + 16..e0 + 20].copy_from_slice(&(good.len() as u32).to_le_bytes());
    reseal(&mut b);
    assert_eq!(tensor_err(&b), (id0, TensorFault::OutOfBounds));
    let mut b = good.clone();
    b[e0 + 20..e0 + 24].copy_from_slice(&8u32.to_le_bytes());
    reseal(&mut b);
    assert_eq!(tensor_err(&b), (id0, TensorFault::Length));
    let mut b = good.clone();
    b[e0 + 2] = 2; // int8 without its quantization record (docs/QUANTIZATION.md)
    reseal(&mut b);
    assert_eq!(tensor_err(&b), (id0, TensorFault::Reserved));
    let mut b = good.clone();
    b[e0 + 2 + 32 * 2] = 2; // an int8 weight in a float blob
    reseal(&mut b);
    assert_eq!(tensor_err(&b).1, TensorFault::DType(2));
    let mut b = good.clone();
    b[off as usize..off as usize + 4].copy_from_slice(&f32::NAN.to_le_bytes());
    reseal(&mut b);
    assert_eq!(tensor_err(&b), (id0, TensorFault::NonFinite));
    // second entry claims to be the first: duplicate
    let mut b = good.clone();
    b[e0 + 32..e0 + 34].copy_from_slice(&0u16.to_le_bytes());
    reseal(&mut b);
    assert_eq!(tensor_err(&b), (id0, TensorFault::Duplicate));
    // an id no config has
    let mut b = good.clone();
    b[e0..e0 + 2].copy_from_slice(&999u16.to_le_bytes());
    reseal(&mut b);
    assert_eq!(tensor_err(&b), (TensorId(999), TensorFault::Unknown));
    // an id for a MIL interval this config lacks (j = 3 of 3)
    let mut b = good.clone();
    b[e0..e0 + 2].copy_from_slice(&(16u16 + 6).to_le_bytes());
    reseal(&mut b);
    assert_eq!(tensor_err(&b), (TensorId(22), TensorFault::Unknown));
    // one tensor fewer in the table: the last (head.disp.bias) is missing
    let mut b = good.clone();
    let count = u32::from_le_bytes(b[24..28].try_into().unwrap());
    b[24..28].copy_from_slice(&(count - 1).to_le_bytes());
    reseal(&mut b);
    assert_eq!(tensor_err(&b), (TensorId(135), TensorFault::Missing));
    assert_eq!(TensorId(135).to_string(), "head.disp.bias");
}

#[test]
fn tensor_names_and_shapes_follow_model_md() {
    let cfg = Config::default();
    let all: Vec<(String, Vec<usize>)> =
        TensorId::all(&cfg).map(|(id, s)| (id.to_string(), s.dims().to_vec())).collect();
    // 4 blocks x (7 layers + 5 MIL + out) x 2 + head 4 x 2
    assert_eq!(all.len(), 4 * 13 * 2 + 8);
    let get = |n: &str| all.iter().find(|(m, _)| m == n).map(|x| x.1.clone()).unwrap();
    assert_eq!(get("blocks.0.point.weight"), [64, 10]);
    assert_eq!(get("blocks.1.point.weight"), [64, 66]);
    assert_eq!(get("blocks.0.voxel.proj.weight"), [64, 8]);
    assert_eq!(get("blocks.2.voxel.conv.weight"), [9, 32, 32]);
    assert_eq!(get("blocks.3.voxel.to_point.weight"), [64, 66]);
    assert_eq!(get("blocks.0.fuse.weight"), [64, 128]);
    assert_eq!(get("blocks.0.temporal.mil.0.weight"), [32, 64]);
    assert_eq!(get("blocks.0.temporal.mil.4.weight"), [32, 64]);
    assert_eq!(get("blocks.0.temporal.out.weight"), [64, 128]);
    assert_eq!(get("head.traj.weight"), [360, 128]);
    assert_eq!(get("head.traj.bias"), [360]);
    assert_eq!(get("head.disp.weight"), [6, 128]);
}

#[test]
fn one_point_scene() {
    // the smallest valid scene: a target seen once. Per block 1 neighbour (itself) and 1 voxel; its forecast
    // starts from its own position: world = o + rotation(anchor + traj) with anchor 0 and the identity rotation
    let cfg = small_config();
    let w = random_weights(&cfg, 2, 1.0);
    let bytes = blob_of(&cfg, &w, Precision::F32);
    let model = Model::from_bytes(&bytes).unwrap();
    let mut scene: Box<Scene<1024, 64>> = Box::default();
    scene.add(Kind::Target, 1, &[Point::new(3.0, 4.0, 19)]).unwrap();
    let mut e: Box<SmallEngine> = Box::default();
    let p = e.predict(&model, &scene).unwrap();
    assert_eq!(p.counters.voxels, [1; 4]);
    assert_eq!(p.counters.neighbours, [1; 4]);
    assert_eq!((p.counters.points_used, p.counters.points_cropped, p.counters.instances), (1, 0, 1));
    let t = p.agents[0];
    assert_eq!(t.anchor, [0.0, 0.0]);
    assert_eq!((p.frame.origin, p.frame.c, p.frame.s), ([3.0, 4.0], 1.0, 0.0));
    for (l, w) in t.local().iter().flatten().zip(t.world().iter().flatten()) {
        assert_eq!(*w, [3.0 + l[0] as f64, 4.0 + l[1] as f64]);
    }
}

#[test]
fn observer_sees_every_activation_once_per_row() {
    #[derive(Default)]
    struct Shapes(HashMap<tpcn::Tap, (std::collections::BTreeSet<usize>, std::collections::BTreeSet<usize>)>);
    impl tpcn::Observer for Shapes {
        fn row(&mut self, tap: tpcn::Tap, index: usize, values: &[f32]) {
            let e = self.0.entry(tap).or_default();
            assert!(e.0.insert(index), "{tap:?} row {index} twice");
            e.1.insert(values.len());
            assert!(values.iter().all(|v| v.is_finite()), "{tap:?}");
        }
    }
    let cfg = small_config();
    let w = random_weights(&cfg, 4, 1.0);
    let bytes = blob_of(&cfg, &w, Precision::F32);
    let model = Model::from_bytes(&bytes).unwrap();
    let mut scene: Box<Scene<1024, 64>> = Box::default();
    build(&random_scene(8), &mut scene);
    let mut e: Box<SmallEngine> = Box::default();
    let mut obs = Shapes::default();
    let p = e.predict_observed(&model, &scene, &mut obs).unwrap();
    let c = p.counters;
    let (n, na, k) = (c.points_used, c.agents, cfg.modes);
    let (cc, cb, cm, h) = (cfg.width, cfg.bottleneck, cfg.temporal, cfg.head);
    use tpcn::Tap::*;
    let mut want: Vec<(tpcn::Tap, usize, usize)> = vec![
        (Input, n, 8),
        (HeadMean, na, cc),
        (HeadHidden1, na, h),
        (HeadHidden2, na, h),
        (HeadDisp, na, k),
        (HeadTraj, na * k, 60),
    ];
    for b in 0..4u8 {
        let v = c.voxels[b as usize];
        let cin = if b == 0 { 8 } else { cc };
        want.extend([
            (PointBranch(b), n, cc),
            (VoxelMean(b), v, cin),
            (VoxelProj(b), v, cc),
            (VoxelDown(b), v, cb),
            (VoxelConv(b), v, cb),
            (VoxelOut(b), v, cc),
            (VoxelToPoint(b), n, cc),
            (Spatial(b), n, cc),
            (Pool(b), c.instances, 2 * cm),
            (Temporal(b), n, cc),
        ]);
        for j in 0..cfg.n_intervals as u8 {
            want.push((Mil(b, j), n, cm));
        }
    }
    assert_eq!(obs.0.len(), want.len());
    for (tap, rows, width) in want {
        let (idx, widths) = &obs.0[&tap];
        assert_eq!(idx.len(), rows, "{tap:?}");
        assert_eq!(idx.iter().next_back().copied(), Some(rows - 1), "{tap:?}");
        assert_eq!(widths.iter().copied().collect::<Vec<_>>(), [width], "{tap:?}");
    }
}

#[test]
fn agents_cropped_away_are_counted_not_forecast() {
    // crop 20 m around the target at the origin heading +x: agent 11 is inside, agent 12 has one point inside
    // (x = 19) and is forecast, agents 13 and 14 lie wholly outside (x = 25..27 and y = -40): 2 not forecast.
    // The lane outside is no agent and not counted.
    let cfg = small_config();
    let bytes = blob_of(&cfg, &random_weights(&cfg, 4, 1.0), Precision::F32);
    let model = Model::from_bytes(&bytes).unwrap();
    let mut scene: Box<Scene<1024, 64>> = Box::default();
    scene.add(Kind::Target, 1, &[Point::new(-1.0, 0.0, 18), Point::new(0.0, 0.0, 19)]).unwrap();
    scene.add(Kind::Agent, 11, &[Point::new(5.0, 5.0, 18), Point::new(6.0, 5.0, 19)]).unwrap();
    scene.add(Kind::Agent, 12, &[Point::new(19.0, 0.0, 17), Point::new(21.0, 0.0, 19)]).unwrap();
    scene.add(Kind::Agent, 13, &[Point::new(25.0, 0.0, 0), Point::new(27.0, 0.0, 2)]).unwrap();
    scene.add(Kind::Agent, 14, &[Point::new(0.0, -40.0, 19)]).unwrap();
    scene.add(Kind::Lane, 15, &[Point::new(0.0, 30.0, 0), Point::new(5.0, 30.0, 0)]).unwrap();
    let mut e: Box<SmallEngine> = Box::default();
    let p = e.predict(&model, &scene).unwrap();
    let tracks: Vec<i64> = p.agents.iter().map(|a| a.track).collect();
    assert_eq!(tracks, [1, 11, 12]);
    assert_eq!((p.counters.agents, p.counters.agents_not_forecast), (3, 2));
    // cropped points: agent 12's x = 21, agents 13 and 14 (3 points), the lane (2)
    assert_eq!(p.counters.points_cropped, 6);
    // a scene whose agents are all inside: 0
    scene.clear();
    scene.add(Kind::Target, 1, &[Point::new(0.0, 0.0, 19)]).unwrap();
    scene.add(Kind::Agent, 2, &[Point::new(1.0, 0.0, 19)]).unwrap();
    assert_eq!(e.predict(&model, &scene).unwrap().counters.agents_not_forecast, 0);
}

//! Cross-layer equalization and bias correction of the int8 converter (`tools/src/calib/equalize.rs`,
//! docs/QUANTIZATION.md): equalization leaves the f32 network's outputs unchanged (the core's f32 path run on both
//! weight sets), it does make the channel ranges equal, and bias correction reduces the int8 model's mean output
//! error against f32.

use std::path::{Path, PathBuf};
use std::sync::Mutex;

use tpcn::blob::Precision;
use tpcn::{Engine, Model, Observer, Scene, Tap};
use tpcn_tools::calib::equalize::{
    apply_head_fit, channel_ranges, correct_biases, equalize, fit_head, mean_errors, EqOptions,
};
use tpcn_tools::calib::{int8_blob, scales, Method};
use tpcn_tools::convert::{random_weights, read_weights, to_blob, Tensors};
use tpcn_tools::dataset;

static ENGINE: Mutex<Engine> = Mutex::new(Engine::new());
static SCENE: Mutex<Scene> = Mutex::new(Scene::new());

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn scenes() -> Vec<dataset::Scene> {
    let mut s = dataset::read(&repo().join("tests/fixtures/av1_val.tpcnd")).unwrap().scenes;
    s.extend(dataset::read(&repo().join("tests/fixtures/synth_small.tpcnd")).unwrap().scenes.into_iter().take(3));
    s
}

/// A fixture scene into the core's scene buffer (the library's loader).
fn load(s: &dataset::Scene, core: &mut Scene) {
    tpcn_tools::calib::load_core(s, core).unwrap();
}

/// Every agent's local trajectories and displacements (in head order: `order` ranks them) of one scene.
fn outputs(m: &Model<'_>, s: &dataset::Scene) -> Vec<f32> {
    let mut e = ENGINE.lock().unwrap_or_else(|e| e.into_inner());
    let mut core = SCENE.lock().unwrap_or_else(|e| e.into_inner());
    load(s, &mut core);
    let p = e.predict(m, &core).unwrap();
    let mut out = Vec::new();
    for a in p.agents {
        for r in 0..a.modes {
            out.push(a.disp[r]);
            out.extend(a.local[r].iter().flatten());
        }
    }
    out
}

/// Largest factor between any element of the equalized and the original weights (how much equalization moved).
fn largest_change(a: &Tensors, b: &Tensors) -> f64 {
    let mut m: f64 = 1.0;
    for (id, x) in &a.0 {
        for (u, v) in x.iter().zip(&b.0[id]) {
            if u.abs() > 1e-6 && v.abs() > 1e-6 {
                m = m.max((*u as f64 / *v as f64).abs()).max((*v as f64 / *u as f64).abs());
            }
        }
    }
    m
}

fn check_function_kept(t: &Tensors, cfg: &tpcn::Config, opt: EqOptions) {
    let sc = scenes();
    let f = to_blob(cfg, t, Precision::F32).unwrap();
    let fm = Model::from_bytes(&f).unwrap();
    let ranges = channel_ranges(&fm, &sc).unwrap();
    let eq = equalize(cfg, t, &ranges, opt).unwrap();
    // the transformation is not the identity: some weight moved by more than 4x
    let moved = largest_change(t, &eq);
    assert!(moved > 4.0, "equalization changed weights by at most {moved}x");
    let g = to_blob(cfg, &eq, Precision::F32).unwrap();
    let gm = Model::from_bytes(&g).unwrap();
    let mut worst: f64 = 0.0;
    for s in &sc {
        let (a, b) = (outputs(&fm, s), outputs(&gm, s));
        assert_eq!(a.len(), b.len());
        let scale = a.iter().fold(0f32, |m, v| m.max(v.abs())).max(1e-3) as f64;
        for (x, y) in a.iter().zip(&b) {
            worst = worst.max((*x as f64 - *y as f64).abs() / scale);
        }
    }
    assert!(worst <= 1e-4, "equalized f32 outputs differ by {worst:e} relative");
}

#[test]
fn equalization_keeps_the_f32_function_trained_weights() {
    let st = std::fs::read(repo().join("models/av1-agents.safetensors")).unwrap();
    let (cfg, t) = read_weights(&st).unwrap();
    check_function_kept(&t, &cfg, EqOptions { alpha: 1.0, min_factor: 1e-3 });
    check_function_kept(&t, &cfg, EqOptions { alpha: 0.5, min_factor: 1.0 / 64.0 });
}

#[test]
fn equalization_keeps_the_f32_function_random_weights() {
    let cfg = tpcn::Config::default();
    let t = random_weights(&cfg, 11);
    check_function_kept(&t, &cfg, EqOptions { alpha: 1.0, min_factor: 1e-3 });
}

#[test]
fn full_equalization_makes_channel_ranges_equal() {
    let st = std::fs::read(repo().join("models/av1-agents.safetensors")).unwrap();
    let (cfg, t) = read_weights(&st).unwrap();
    let sc = scenes();
    let f = to_blob(&cfg, &t, Precision::F32).unwrap();
    let fm = Model::from_bytes(&f).unwrap();
    let before = channel_ranges(&fm, &sc).unwrap();
    let eq = equalize(&cfg, &t, &before, EqOptions { alpha: 1.0, min_factor: 1e-6 }).unwrap();
    let g = to_blob(&cfg, &eq, Precision::F32).unwrap();
    let after = channel_ranges(&Model::from_bytes(&g).unwrap(), &sc).unwrap();
    // single-tap sites: every live channel now reaches the tap's largest range (the same scenes measure both)
    let taps =
        [Tap::VoxelDown(1), Tap::VoxelConv(2), Tap::Spatial(0), Tap::Mil(1, 3), Tap::Temporal(2), Tap::HeadHidden1];
    for tap in taps {
        let (b, a) = (&before[&tap], &after[&tap]);
        let m = a.iter().copied().fold(0.0, f64::max);
        let spread_before = b.iter().copied().filter(|&v| v > 0.0).fold(f64::INFINITY, f64::min)
            / b.iter().copied().fold(0.0, f64::max);
        for (ch, (&x, &y)) in b.iter().zip(a).enumerate() {
            if x > 0.0 {
                assert!((y - m).abs() <= 1e-3 * m, "{tap:?} channel {ch}: range {y} vs {m}");
            } else {
                assert_eq!(y, 0.0, "{tap:?} channel {ch} was dead");
            }
        }
        assert!(spread_before < 0.5, "{tap:?}: ranges already even ({spread_before})");
    }
}

/// Per-channel |mean error| of the int8 head trajectories against f32, summed, over the scenes.
#[derive(Default)]
struct Rows(Vec<(Tap, usize, Vec<f32>)>);
impl Observer for Rows {
    fn row(&mut self, tap: Tap, index: usize, values: &[f32]) {
        if tap == Tap::HeadTraj {
            self.0.push((tap, index, values.to_vec()));
        }
    }
}

fn traj_mean_error(f: &Model<'_>, q: &Model<'_>, sc: &[dataset::Scene]) -> f64 {
    let mut e = ENGINE.lock().unwrap_or_else(|e| e.into_inner());
    let mut core = SCENE.lock().unwrap_or_else(|e| e.into_inner());
    let mut sum = vec![0f64; 6 * 60];
    let mut n = 0usize;
    for s in sc {
        load(s, &mut core);
        let (mut a, mut b) = (Rows::default(), Rows::default());
        e.predict_observed(f, &core, &mut a).unwrap();
        e.predict_observed(q, &core, &mut b).unwrap();
        for ((_, i, x), (_, j, y)) in a.0.iter().zip(&b.0) {
            assert_eq!(i, j);
            for (k, (u, v)) in x.iter().zip(y).enumerate() {
                sum[(i % 6) * 60 + k] += (*v - *u) as f64;
            }
            n += 1;
        }
    }
    sum.iter().map(|s| (s / (n as f64 / 6.0)).abs()).sum::<f64>() / sum.len() as f64
}

#[test]
fn bias_correction_reduces_the_mean_output_error() {
    let st = std::fs::read(repo().join("models/av1-agents.safetensors")).unwrap();
    let (cfg, mut t) = read_weights(&st).unwrap();
    let sc = scenes();
    let f = to_blob(&cfg, &t, Precision::F32).unwrap();
    let fm = Model::from_bytes(&f).unwrap();
    let s = scales(&fm, &sc, &[Method::Max], tpcn::quant::ActFormat::A8).unwrap().remove(0);
    let q0 = int8_blob(&cfg, &t, &s).unwrap();
    let before = traj_mean_error(&fm, &Model::from_bytes(&q0).unwrap(), &sc);
    // the head's traj bias alone: no downstream layer, so one correction removes the mean error
    let errs = mean_errors(&cfg, &fm, &Model::from_bytes(&q0).unwrap(), &sc, &[Tap::HeadTraj], false).unwrap();
    assert_eq!(errs.len(), 1);
    // the traj bias's correction is the measured per-element mean error itself (no ReLU on the head output)
    assert_eq!(errs["head.traj.bias"].len(), 360);
    correct_biases(&cfg, &mut t, &errs, 1.0).unwrap();
    let q1 = int8_blob(&cfg, &t, &s).unwrap();
    let after = traj_mean_error(&fm, &Model::from_bytes(&q1).unwrap(), &sc);
    assert!(after < 0.1 * before, "mean |error| of traj {before} m -> {after} m");
}

/// Mean squared error of the int8 head trajectories against f32 over the scenes (every agent, mode, element).
fn traj_mse(f: &Model<'_>, q: &Model<'_>, sc: &[dataset::Scene]) -> f64 {
    let mut e = ENGINE.lock().unwrap_or_else(|e| e.into_inner());
    let mut core = SCENE.lock().unwrap_or_else(|e| e.into_inner());
    let (mut s, mut n) = (0.0, 0usize);
    for scene in sc {
        load(scene, &mut core);
        let (mut a, mut b) = (Rows::default(), Rows::default());
        e.predict_observed(f, &core, &mut a).unwrap();
        e.predict_observed(q, &core, &mut b).unwrap();
        for ((_, _, x), (_, _, y)) in a.0.iter().zip(&b.0) {
            for (u, v) in x.iter().zip(y) {
                s += ((*v - *u) as f64).powi(2);
                n += 1;
            }
        }
    }
    s / n.max(1) as f64
}

#[test]
fn head_fit_removes_the_mean_error_and_lowers_the_squared_error() {
    let st = std::fs::read(repo().join("models/av1-agents.safetensors")).unwrap();
    let (cfg, mut t) = read_weights(&st).unwrap();
    let sc = scenes();
    let f = to_blob(&cfg, &t, Precision::F32).unwrap();
    let fm = Model::from_bytes(&f).unwrap();
    let s = scales(&fm, &sc, &[Method::Max], tpcn::quant::ActFormat::A8).unwrap().remove(0);
    let q0 = int8_blob(&cfg, &t, &s).unwrap();
    let qm = Model::from_bytes(&q0).unwrap();
    let (mean0, mse0) = (traj_mean_error(&fm, &qm, &sc), traj_mse(&fm, &qm, &sc));
    let fit = fit_head(&cfg, &fm, &qm, &sc).unwrap();
    assert_eq!(fit["head.traj"].len(), 360);
    assert_eq!(fit["head.disp"].len(), 6);
    // not the identity: some element's gain moved by more than 1 %
    assert!(fit["head.traj"].iter().any(|(a, _)| (a - 1.0).abs() > 0.01));
    apply_head_fit(&cfg, &mut t, &fit).unwrap();
    let q1 = int8_blob(&cfg, &t, &s).unwrap();
    let qm1 = Model::from_bytes(&q1).unwrap();
    let (mean1, mse1) = (traj_mean_error(&fm, &qm1, &sc), traj_mse(&fm, &qm1, &sc));
    // the least-squares fit on these scenes: the mean error vanishes (up to the int32 bias rounding) and the
    // squared error cannot grow
    assert!(mean1 < 0.1 * mean0, "mean |error| {mean0} -> {mean1}");
    assert!(mse1 <= mse0 * 1.0001, "mse {mse0} -> {mse1}");
}

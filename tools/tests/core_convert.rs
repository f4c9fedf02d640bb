//! `tpcn-tools convert`: safetensors -> blob, and every naming/shape fault reported by tensor name.

use tpcn::blob::Precision;
use tpcn::{Config, Model, TensorId};
use tpcn_tools::convert::{convert_bytes, random_weights, read_weights, to_safetensors, ConfigJson, Tensors};

fn name_of(n: &str, cfg: &Config) -> TensorId {
    TensorId::all(cfg).find(|(id, _)| id.to_string() == n).unwrap().0
}

#[test]
fn round_trip_keeps_every_value() {
    let cfg = Config::default();
    let w = random_weights(&cfg, 5);
    let st = to_safetensors(&cfg, &w).unwrap();
    let (cfg2, w2) = read_weights(&st).unwrap();
    assert_eq!(cfg2, cfg);
    assert_eq!(w2.0, w.0);
    let blob = convert_bytes(&st, Precision::F32).unwrap();
    let m = Model::from_bytes(&blob).unwrap();
    assert_eq!(m.config(), &cfg);
    // spot checks through the core's views: [out, in] row-major, conv [k, out, in]
    let pw = &w.0[&name_of("blocks.1.point.weight", &cfg)];
    assert_eq!(m.blocks[1].point.weight.get(3, 7), pw[3 * 66 + 7]);
    let cw = &w.0[&name_of("blocks.2.voxel.conv.weight", &cfg)];
    assert_eq!(m.blocks[2].conv.weight.row_block(5 * 32, 32).get(4, 9), cw[(5 * 32 + 4) * 32 + 9]);
    let tb = &w.0[&name_of("head.traj.bias", &cfg)];
    assert_eq!(m.head.traj.bias.iter().nth(359), Some(tb[359]));
    // f16: every weight within half an f16 ulp, biases exact
    let b16 = convert_bytes(&st, Precision::F16).unwrap();
    assert!(b16.len() < blob.len() * 6 / 10);
    let m16 = Model::from_bytes(&b16).unwrap();
    let v = m16.blocks[1].point.weight.get(3, 7);
    let x = pw[3 * 66 + 7];
    assert!(v != x && (v - x).abs() <= x.abs() / 2048.0, "{v} vs {x}");
    assert_eq!(m16.head.traj.bias.iter().nth(359), Some(tb[359]));
}

fn err_of(cfg: &Config, w: &Tensors) -> String {
    let st = to_safetensors(cfg, w).unwrap();
    format!("{:#}", convert_bytes(&st, Precision::F32).unwrap_err())
}

#[test]
fn missing_extra_misshapen_are_named() {
    let cfg = Config::default();
    let base = random_weights(&cfg, 1);
    let mut w = Tensors(base.0.clone());
    w.0.remove(&name_of("blocks.3.temporal.mil.2.bias", &cfg));
    let e = err_of(&cfg, &w);
    assert!(e.contains("missing tensor `blocks.3.temporal.mil.2.bias`"), "{e}");

    // an extra tensor: a sixth MIL interval that the config does not have
    let mut more = cfg;
    more.intervals[5] = 32;
    more.n_intervals = 6;
    let w6 = random_weights(&more, 1);
    let st = to_safetensors(&more, &w6).unwrap();
    let mut w = Tensors(base.0.clone());
    let extra = name_of("blocks.0.temporal.mil.5.weight", &more);
    w.0.insert(extra, w6.0[&extra].clone());
    let e = err_of(&cfg, &w);
    assert!(e.contains("unexpected tensor `blocks.0.temporal.mil.5.weight`"), "{e}");
    assert!(convert_bytes(&st, Precision::F32).is_ok());

    // misshapen: the safetensors header declares [64, 10] for blocks.0.point.weight; give it 2 x 320
    let mut st = to_safetensors(&cfg, &base).unwrap();
    let header_len = u64::from_le_bytes(st[..8].try_into().unwrap()) as usize;
    let header = std::str::from_utf8(&st[8..8 + header_len]).unwrap().to_owned();
    let at = header.find("\"blocks.0.point.weight\"").unwrap();
    let shape_at = 8 + at + header[at..].find("[64,10]").unwrap();
    st[shape_at..shape_at + 7].copy_from_slice(b"[32,20]");
    let e = format!("{:#}", convert_bytes(&st, Precision::F32).unwrap_err());
    assert!(e.contains("tensor `blocks.0.point.weight` has shape [32, 20], expected [64, 10]"), "{e}");
}

#[test]
fn config_json_is_checked() {
    let cfg = Config::default();
    let j = serde_json::to_string(&ConfigJson::from_config(&cfg)).unwrap();
    assert!(j.contains("\"intervals\":[2,4,6,8,16]"), "{j}");
    let cj: ConfigJson = serde_json::from_str(&j).unwrap();
    assert_eq!(cj.to_config().unwrap(), cfg);
    // unknown key, missing key, bad value
    let extra = j.replacen('{', "{\"dropout\":0.1,", 1);
    assert!(serde_json::from_str::<ConfigJson>(&extra).is_err());
    let missing = j.replace("\"nsample\":16,", "");
    assert!(serde_json::from_str::<ConfigJson>(&missing).is_err());
    let mut bad = cj.clone();
    bad.radii = vec![0.2, 0.4, 0.8];
    assert!(format!("{:#}", bad.to_config().unwrap_err()).contains("radii"));
    let mut bad = cj;
    bad.horizon = 20;
    assert!(format!("{:#}", bad.to_config().unwrap_err()).contains("horizon"));
}

#[test]
fn cli_converts_a_file_and_names_a_bad_one() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = Config::default();
    let st = to_safetensors(&cfg, &random_weights(&cfg, 3)).unwrap();
    let w = dir.path().join("w.safetensors");
    std::fs::write(&w, &st).unwrap();
    let out = dir.path().join("m.tpcn");
    let exe = env!("CARGO_BIN_EXE_tpcn-tools");
    let r = std::process::Command::new(exe)
        .args(["convert", "--weights", w.to_str().unwrap(), "--out", out.to_str().unwrap(), "--precision", "f16"])
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let blob = std::fs::read(&out).unwrap();
    assert_eq!(blob.len(), tpcn::blob::encoded_len(&cfg, Precision::F16));
    assert!(Model::from_bytes(&blob).is_ok());
    // a file that is not safetensors: the error names the file
    let bad = dir.path().join("bad.safetensors");
    std::fs::write(&bad, b"not a tensor file").unwrap();
    let r = std::process::Command::new(exe)
        .args(["convert", "--weights", bad.to_str().unwrap(), "--out", out.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(!r.status.success());
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(err.contains("bad.safetensors") && err.contains("not a safetensors file"), "{err}");
}

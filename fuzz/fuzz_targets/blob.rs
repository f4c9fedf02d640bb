//! The model blob parser, `Model::from_bytes`, on arbitrary bytes. The first input byte is a mode: with bit 0 set
//! the target rewrites the length and CRC-32 fields of the rest before parsing, so that mutations reach the config,
//! table and tensor checks behind the checksum. A blob that is accepted must carry a config that validates, and a
//! model that fits the engine must then forecast a small valid scene (its outputs' values are not checked: a blob
//! may hold any finite weights).
#![no_main]

use std::sync::Mutex;

use libfuzzer_sys::fuzz_target;
use tpcn::blob::{crc32, CRC_OFFSET, CRC_START};
use tpcn::{Engine, Kind, Model, Point, Scene};

static ENGINE: Mutex<Engine<64, 8, 64, 4, 32, 64, 128>> = Mutex::new(Engine::new());

fuzz_target!(|data: &[u8]| {
    let Some((&mode, rest)) = data.split_first() else { return };
    let mut bytes = rest.to_vec();
    if mode & 1 != 0 && bytes.len() >= 20 {
        let n = bytes.len() as u32;
        bytes[12..16].copy_from_slice(&n.to_le_bytes());
        let crc = crc32(&bytes[CRC_START..]);
        bytes[CRC_OFFSET..CRC_OFFSET + 4].copy_from_slice(&crc.to_le_bytes());
    }
    let Ok(model) = Model::from_bytes(&bytes) else { return };
    // accepted: the config is valid and every tensor the config needs is present with its shape
    model.config().validate().expect("an accepted blob has a valid config");
    for (id, shape) in tpcn::TensorId::all(model.config()) {
        assert!(id.shape(model.config()) == Some(shape));
    }
    let mut engine = ENGINE.lock().unwrap();
    if engine.check(&model).is_err() {
        return;
    }
    let mut scene: Scene<16, 4> = Scene::new();
    scene
        .add(Kind::Target, 1, &[Point::new(1.0, 2.0, 17), Point::new(1.5, 2.2, 18), Point::new(2.0, 2.4, 19)])
        .unwrap();
    scene.add(Kind::Agent, 2, &[Point::new(4.0, 0.0, 18), Point::new(4.1, 0.2, 19)]).unwrap();
    scene.add(Kind::Lane, 3, &[Point::new(0.0, 2.0, 0), Point::new(3.0, 2.0, 0), Point::new(6.0, 2.0, 0)]).unwrap();
    let p = engine.predict(&model, &scene).expect("a valid model that fits forecasts a valid scene");
    // the target always; the agent unless the model's crop (any value in 0..=1000 m) removes it
    assert!(matches!(p.agents.len(), 1 | 2) && p.agents[0].track == 1, "{} agents", p.agents.len());
    assert!(p.agents.iter().all(|a| a.modes == model.config().modes));
});

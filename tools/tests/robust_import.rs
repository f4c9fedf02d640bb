//! Reproducers of the importer fuzz findings (docs/RELIABILITY.md), rebuilt from the committed fixtures.

use tpcn_tools::import::av2;

const ID: &str = "0a0a2bb7-c4f4-44cd-958a-9ee15cb34aca";

/// Finding F3: these 24 byte changes (offsets into the fuzz input: a u32 parquet length, the parquet file, the map
/// JSON) make the `parquet` crate panic (`encodings/rle.rs:485`). The importer reports a format error instead.
#[test]
fn corrupt_parquet_is_an_error_not_a_panic() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures/av2").join(ID);
    let pq = std::fs::read(root.join(format!("scenario_{ID}.parquet"))).unwrap();
    let js = std::fs::read(root.join(format!("log_map_archive_{ID}.json"))).unwrap();
    let mut input = (pq.len() as u32).to_le_bytes().to_vec();
    input.extend(&pq);
    input.extend(&js);
    let changes: [(usize, u8); 24] = [
        (7672, 68),
        (29661, 41),
        (69885, 173),
        (69886, 85),
        (69887, 85),
        (69888, 122),
        (166903, 52),
        (166905, 54),
        (166906, 50),
        (166907, 56),
        (166908, 49),
        (166909, 51),
        (166910, 51),
        (170744, 34),
        (170745, 105),
        (170746, 34),
        (170747, 32),
        (170748, 32),
        (170749, 100),
        (170750, 58),
        (173149, 49),
        (173150, 50),
        (173152, 32),
        (190813, 193),
    ];
    for (at, v) in changes {
        input[at] = v;
    }
    let n = pq.len();
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join(format!("scenario_{ID}.parquet")), &input[4..4 + n]).unwrap();
    std::fs::write(dir.path().join(format!("log_map_archive_{ID}.json")), &input[4 + n..]).unwrap();
    let err = av2::read_scenario(dir.path(), 0).expect_err("a corrupt parquet file is rejected");
    let msg = err.to_string();
    assert!(msg.contains("the parquet reader panicked"), "{msg}");
    // and the intact fixture still reads
    assert!(av2::read_scenario(&root, 0).is_ok());
}

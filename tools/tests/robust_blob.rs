//! Fault injection into the model blob (docs/RELIABILITY.md): every truncation length, trailing bytes, 10,000+
//! single-bit flips and 10,000+ byte overwrites, each rejected with the exact error FORMAT.md's validation order
//! predicts (never accepted, never a panic); then flips with the length and CRC fields rewritten, which test the
//! validation behind the checksum field by field.

mod robust_common;

use robust_common::{model_blob, tiny_blob, Rng};
use tpcn::blob::{crc32, Precision, TensorFault, CRC_OFFSET, CRC_START, HEADER_LEN};
use tpcn::{Model, ModelError};

fn u32_at(b: &[u8], o: usize) -> u32 {
    u32::from_le_bytes(b[o..o + 4].try_into().unwrap())
}

/// The error a raw (checksum not rewritten) change of byte `at` to `new` must give (FORMAT.md, validation 1-3). A
/// CRC-32 detects every burst of up to 32 bits, so one changed byte past the CRC field is always a checksum error.
fn expected_raw(orig: &[u8], at: usize, changed: &[u8]) -> ModelError {
    match at {
        0..=7 => ModelError::BadMagic,
        8..=11 => ModelError::Version { found: u32_at(changed, 8) },
        12..=15 => ModelError::Length { header: u32_at(changed, 12) as usize, actual: orig.len() },
        16..=19 => ModelError::Checksum { stored: u32_at(changed, 16), computed: u32_at(orig, 16) },
        _ => ModelError::Checksum { stored: u32_at(orig, 16), computed: crc32(&changed[CRC_START..]) },
    }
}

#[test]
fn every_truncation_and_trailing_bytes_are_rejected_by_length() {
    for blob in [model_blob(), &tiny_blob(Precision::F16)[..]] {
        assert!(Model::from_bytes(blob).is_ok());
        for len in 0..blob.len() {
            let want = if len < HEADER_LEN {
                ModelError::TooShort { len }
            } else {
                ModelError::Length { header: blob.len(), actual: len }
            };
            assert_eq!(Model::from_bytes(&blob[..len]).err(), Some(want), "truncated to {len} bytes");
        }
        let mut long = blob.to_vec();
        for extra in 1..=70 {
            long.push(0);
            let want = ModelError::Length { header: blob.len(), actual: blob.len() + extra };
            assert_eq!(Model::from_bytes(&long).err(), Some(want), "{extra} trailing bytes");
        }
    }
}

fn flips_and_overwrites(blob: &[u8], n: usize, seed: u64) -> usize {
    let mut rng = Rng(seed);
    let mut b = blob.to_vec();
    let mut caught = 0;
    for k in 0..2 * n {
        let at = if k % 10 == 0 { rng.below(HEADER_LEN) } else { rng.below(b.len()) };
        let old = b[at];
        b[at] = if k < n {
            old ^ (1 << rng.below(8))
        } else {
            // any other byte value
            old ^ (1 + rng.below(255)) as u8
        };
        let want = expected_raw(blob, at, &b);
        assert_eq!(Model::from_bytes(&b).err(), Some(want), "byte {at}: {old:#04x} -> {:#04x}", b[at]);
        caught += 1;
        b[at] = old;
    }
    caught
}

#[test]
fn ten_thousand_bit_flips_and_byte_overwrites_on_the_tiny_blob() {
    let blob = tiny_blob(Precision::F32);
    assert_eq!(flips_and_overwrites(&blob, 10_000, 0x1234_5678), 20_000);
}

#[test]
fn bit_flips_and_byte_overwrites_on_the_model_blob() {
    // the real model: 1,000 of each (every one costs a CRC over ~480 KB)
    assert_eq!(flips_and_overwrites(model_blob(), 1_000, 0xfeed), 2_000);
}

/// One tensor table entry as FORMAT.md lays it out (read independently of the core).
struct Entry {
    at: usize,
    id: u16,
    offset: usize,
    length: usize,
}

fn entries(b: &[u8]) -> Vec<Entry> {
    (0..u32_at(b, 24) as usize)
        .map(|e| {
            let at = HEADER_LEN + 32 * e;
            Entry {
                at,
                id: u16::from_le_bytes([b[at], b[at + 1]]),
                offset: u32_at(b, at + 16) as usize,
                length: u32_at(b, at + 20) as usize,
            }
        })
        .collect()
}

fn fix(b: &mut [u8]) {
    let n = b.len() as u32;
    b[12..16].copy_from_slice(&n.to_le_bytes());
    let c = crc32(&b[CRC_START..]);
    b[CRC_OFFSET..CRC_OFFSET + 4].copy_from_slice(&c.to_le_bytes());
}

/// Flips with the length and CRC fields rewritten: what validation steps 4-7 must catch. Per region of the blob
/// (FORMAT.md layout): tensor table fields give the named fault of the entry hit; a weight stays accepted if it is
/// still finite (a different but valid model) and is `NonFinite` otherwise.
#[test]
fn flips_behind_the_checksum_hit_the_named_check() {
    let blob = tiny_blob(Precision::F32);
    let table = entries(&blob);
    let mut rng = Rng(99);
    let (mut rejected, mut accepted_weight, mut accepted_other) = (0, 0, 0);
    let (mut accepted_config, mut accepted_unread) = (0, 0);
    let table_end = HEADER_LEN + 32 * table.len();
    let mut b = blob.clone();
    for _ in 0..20_000 {
        let at = 20 + rng.below(blob.len() - 20);
        let bit = 1u8 << rng.below(8);
        b[at] ^= bit;
        fix(&mut b);
        let got = Model::from_bytes(&b);
        let entry = table.iter().find(|e| (e.at..e.at + 32).contains(&at));
        let tensor = table.iter().find(|e| (e.offset..e.offset + e.length).contains(&at));
        match (entry, tensor) {
            (Some(e), _) => {
                let field = at - e.at;
                let err = got.as_ref().err().copied();
                let fault = match err {
                    Some(ModelError::Tensor { fault, .. }) => Some(fault),
                    _ => None,
                };
                match field {
                    // another id: unknown, listed twice, or (listed later) of another shape
                    0 | 1 => assert!(
                        matches!(fault, Some(TensorFault::Unknown | TensorFault::Duplicate | TensorFault::Shape)),
                        "id flip of entry {}: {err:?}",
                        e.id
                    ),
                    2 => assert!(
                        matches!(fault, Some(TensorFault::DType(_) | TensorFault::Length)),
                        "dtype flip of entry {}: {err:?}",
                        e.id
                    ),
                    3..=15 => assert_eq!(fault, Some(TensorFault::Shape), "rank/shape flip of entry {}", e.id),
                    16 if bit < 64 => assert_eq!(fault, Some(TensorFault::Misaligned), "offset flip of {}", e.id),
                    24..=31 => assert_eq!(fault, Some(TensorFault::Reserved), "reserved flip of entry {}", e.id),
                    _ => {} // offset or length: OutOfBounds, Length, or (moved onto other finite data) accepted
                }
                if got.is_ok() {
                    assert!((16..24).contains(&field), "accepted a flip in field {field} of entry {}", e.id);
                    accepted_other += 1;
                } else {
                    rejected += 1;
                }
            }
            (None, Some(e)) => {
                let w = (at - e.offset) / 4 * 4 + e.offset;
                let v = f32::from_le_bytes(b[w..w + 4].try_into().unwrap());
                if v.is_finite() {
                    assert!(got.is_ok(), "a finite weight of {} rejected: {:?}", e.id, got.err());
                    accepted_weight += 1;
                } else {
                    let want = ModelError::Tensor { id: tpcn::TensorId(e.id), fault: TensorFault::NonFinite };
                    assert_eq!(got.err(), Some(want));
                    rejected += 1;
                }
            }
            (None, None) => {
                // header fields 20..160 or padding
                match got {
                    Err(_) => rejected += 1,
                    Ok(m) => {
                        m.config().validate().unwrap();
                        if (32..148).contains(&at) {
                            // a config value still in range (crop, radii, voxel sizes, nsample, intervals)
                            accepted_config += 1;
                        } else if (148..HEADER_LEN).contains(&at) || at >= table_end {
                            // reserved header bytes and zero padding: not read by the core, not checked
                            accepted_unread += 1;
                        } else {
                            panic!("accepted a flip at {at}");
                        }
                    }
                }
            }
        }
        b.copy_from_slice(&blob);
    }
    println!(
        "behind the checksum: {rejected} rejected; accepted: {accepted_weight} finite weight changes, {accepted_config} \
         config values in range, {accepted_unread} unread reserved/padding bytes, {accepted_other} moved offsets"
    );
    assert!(rejected > 1000 && accepted_weight > 1000);
}

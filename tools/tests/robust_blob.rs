//! Fault injection into the model blob (docs/RELIABILITY.md): every truncation length, trailing bytes, 10,000+
//! single-bit flips and 10,000+ byte overwrites (of a tiny f32 blob and of the shipped int8 `models/default.tpcn`),
//! each rejected with the exact error FORMAT.md's validation order predicts (never accepted, never a panic); then
//! flips with the length and CRC fields rewritten, which test the validation behind the checksum field by field
//! (f32 and int8), reserved and padding bytes included.

mod robust_common;

use robust_common::{int8_blob, model_blob, tiny_blob, Rng};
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
    for blob in [model_blob(), int8_blob(), &tiny_blob(Precision::F16)[..]] {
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
    // the f32 model: 1,000 of each (every one costs a CRC over ~480 KB)
    assert_eq!(flips_and_overwrites(model_blob(), 1_000, 0xfeed), 2_000);
}

#[test]
fn bit_flips_and_byte_overwrites_on_the_int8_default_model() {
    // the shipped int8 model: 2,000 of each (every one costs a CRC over the whole blob, ~800 KB; the tiny blob takes
    // 10,000 of each)
    let blob = int8_blob();
    assert!(Model::from_bytes(blob).is_ok_and(|m| m.is_int8()));
    assert_eq!(flips_and_overwrites(blob, 2_000, 0x0bad_cafe), 4_000);
}

/// One tensor table entry as FORMAT.md lays it out (read independently of the core).
struct Entry {
    at: usize,
    id: u16,
    offset: usize,
    length: usize,
    q_off: usize,
    q_len: usize,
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
                q_off: u32_at(b, at + 24) as usize,
                q_len: u32_at(b, at + 28) as usize,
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
    let (mut accepted_config, mut rejected_padding) = (0, 0);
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
                // header fields 20..160 (config, head switches, act_bits) or padding
                match got {
                    Ok(m) => {
                        m.config().validate().unwrap();
                        if (32..156).contains(&at) {
                            // a config value still in range (crop, radii, voxel sizes, nsample, intervals)
                            accepted_config += 1;
                        } else {
                            panic!("accepted a flip at {at}");
                        }
                    }
                    Err(e) if (156..HEADER_LEN).contains(&at) => {
                        // act_bits: 0 in a float blob
                        assert!(matches!(e, ModelError::Config(c) if c.key == "act_bits"), "flip of act_bits: {e:?}");
                        rejected += 1;
                    }
                    Err(e) if at >= table_end => {
                        // the gap before the data and the padding: each must be zero
                        assert_eq!(e, ModelError::Padding { offset: at }, "flip of reserved/padding byte {at}");
                        rejected_padding += 1;
                    }
                    Err(_) => rejected += 1,
                }
            }
        }
        b.copy_from_slice(&blob);
    }
    println!(
        "behind the checksum (f32): {rejected} rejected, {rejected_padding} reserved/padding bytes rejected; \
         accepted: {accepted_weight} finite weight changes, {accepted_config} config values in range, \
         {accepted_other} moved offsets"
    );
    assert!(rejected > 1000 && accepted_weight > 1000 && rejected_padding > 1000);
}

/// Whether an int8 quantization record stays usable after its byte `r` changed (FORMAT.md's record layout and
/// validation, restated): scales positive and finite (`s_out` may be 0), multipliers >= 0, shifts in -31..=31;
/// the geometry words may hold anything.
fn record_field_ok(rec: &[u8], r: usize) -> bool {
    let f = |o: usize| f32::from_le_bytes(rec[o..o + 4].try_into().unwrap());
    let i = |o: usize| i32::from_le_bytes(rec[o..o + 4].try_into().unwrap());
    let w = r / 4 * 4;
    match r {
        0..=3 => f(0).is_finite() && f(0) > 0.0,
        4..=7 => f(4).is_finite() && f(4) >= 0.0,
        8..=11 => i(8) >= 0,
        12..=15 => (-31..=31).contains(&i(12)),
        _ => match (r - 16) % 20 {
            0..=3 => f(w).is_finite() && f(w) > 0.0,
            4..=7 => i(w) >= 0,
            8..=11 => (-31..=31).contains(&i(w)),
            _ => true,
        },
    }
}

/// As above on the shipped int8 model: every byte region of an int8 blob (header, table, int8 weights, int32
/// biases, quantization records, padding). Positions are drawn a third each from the whole blob, from the header
/// and table, and from the records, so the small regions are hit thousands of times.
#[test]
fn int8_flips_behind_the_checksum_hit_the_named_check() {
    let blob = int8_blob();
    let table = entries(blob);
    let data = u32_at(blob, 28) as usize;
    let records: Vec<&Entry> = table.iter().filter(|e| e.q_len > 0).collect();
    assert_eq!(records.len() * 2, table.len(), "every int8 weight has its record, no bias has one");
    let mut rng = Rng(0x1e8);
    let mut b = blob.to_vec();
    let (mut rejected, mut rejected_padding, mut rejected_record) = (0, 0, 0);
    let (mut accepted_value, mut accepted_record, mut accepted_config, mut accepted_other) = (0, 0, 0, 0);
    let n = 4_000;
    for k in 0..n {
        let at = match k % 3 {
            0 => 20 + rng.below(blob.len() - 20),
            1 => 20 + rng.below(data - 20),
            _ => {
                let e = records[rng.below(records.len())];
                e.q_off + rng.below(e.q_len)
            }
        };
        let bit = 1u8 << rng.below(8);
        b[at] ^= bit;
        fix(&mut b);
        let got = Model::from_bytes(&b).map(|m| m.is_int8());
        let entry = table.iter().find(|e| (e.at..e.at + 32).contains(&at));
        let tensor = table.iter().find(|e| (e.offset..e.offset + e.length).contains(&at));
        let record = table.iter().find(|e| (e.q_off..e.q_off + e.q_len).contains(&at));
        match (entry, tensor, record) {
            (Some(e), _, _) => {
                let field = at - e.at;
                let err = got.as_ref().err().copied();
                let fault = match err {
                    Some(ModelError::Tensor { fault, .. }) => Some(fault),
                    _ => None,
                };
                let bias = e.id % 2 == 1;
                match field {
                    // another id: unknown, listed twice, of another shape, or a weight's id on a bias (dtype)
                    0 | 1 => assert!(
                        matches!(
                            fault,
                            Some(
                                TensorFault::Unknown
                                    | TensorFault::Duplicate
                                    | TensorFault::Shape
                                    | TensorFault::DType(_)
                                    | TensorFault::Reserved
                            )
                        ),
                        "id flip of entry {}: {err:?}",
                        e.id
                    ),
                    2 => assert!(
                        matches!(fault, Some(TensorFault::DType(_) | TensorFault::Length | TensorFault::Reserved)),
                        "dtype flip of entry {}: {err:?}",
                        e.id
                    ),
                    3..=15 => assert_eq!(fault, Some(TensorFault::Shape), "rank/shape flip of entry {}", e.id),
                    16 if bit < 64 => assert_eq!(fault, Some(TensorFault::Misaligned), "offset flip of {}", e.id),
                    24..=31 if bias => {
                        assert_eq!(fault, Some(TensorFault::Reserved), "record words of bias {}", e.id)
                    }
                    24 if bit < 64 => assert_eq!(fault, Some(TensorFault::Misaligned), "record offset of {}", e.id),
                    28..=31 => assert!(
                        matches!(fault, Some(TensorFault::Reserved | TensorFault::OutOfBounds)),
                        "record length flip of {}: {err:?}",
                        e.id
                    ),
                    _ => {} // an offset or length: OutOfBounds, Length, Reserved, Padding, or accepted
                }
                if got.is_ok() {
                    assert!((16..28).contains(&field), "accepted a flip in field {field} of entry {}", e.id);
                    accepted_other += 1;
                } else {
                    rejected += 1;
                }
            }
            (None, Some(e), _) => {
                // any int8 weight and any int32 bias is a valid value: a different, valid model
                assert_eq!(got, Ok(true), "a value of tensor {} changed", e.id);
                accepted_value += 1;
            }
            (None, None, Some(e)) => {
                let r = at - e.q_off;
                if record_field_ok(&b[e.q_off..e.q_off + e.q_len], r) {
                    assert_eq!(got, Ok(true), "record byte {r} of tensor {}", e.id);
                    accepted_record += 1;
                } else {
                    let want = ModelError::Tensor { id: tpcn::TensorId(e.id), fault: TensorFault::QuantRecord };
                    assert_eq!(got.err(), Some(want), "record byte {r} of tensor {}", e.id);
                    rejected_record += 1;
                }
            }
            (None, None, None) if at < 32 => {
                // table offset, tensor count, data offset: the table no longer reads as written
                assert!(got.is_err(), "accepted a flip of header word {}", at / 4 * 4);
                rejected += 1;
            }
            (None, None, None) if (32..HEADER_LEN).contains(&at) => match got {
                Ok(_) => accepted_config += 1, // a config value still in range (act_bits 12 -> 8 too)
                Err(_) => rejected += 1,
            },
            (None, None, None) => {
                // the gap before the data, padding between tensors and records
                assert_eq!(got.err(), Some(ModelError::Padding { offset: at }), "flip of reserved/padding byte {at}");
                rejected_padding += 1;
            }
        }
        b.copy_from_slice(blob);
    }
    println!(
        "behind the checksum (int8, {n} flips): {rejected} header/table rejected, {rejected_record} record values \
         rejected, {rejected_padding} reserved/padding bytes rejected; accepted: {accepted_value} weight/bias \
         values, {accepted_record} record values still valid, {accepted_config} config values in range, \
         {accepted_other} moved offsets"
    );
    assert!(rejected > 300 && rejected_record > 100 && rejected_padding > 10 && accepted_value > 100);
}

/// Every padding byte of the int8 default model and of the tiny f32 blob (the coverage computed here
/// from FORMAT.md's layout, independently of the reader), set to a non-zero value with the length and CRC fields
/// rewritten: each is `Padding { offset }` naming that byte (validation step 8, finding F4).
#[test]
fn every_reserved_and_padding_byte_must_be_zero() {
    for blob in [int8_blob(), &tiny_blob(Precision::F32)[..]] {
        let table = entries(blob);
        let mut covered = vec![false; blob.len()];
        covered[..HEADER_LEN].iter_mut().for_each(|c| *c = true); // fixed header fields and config
        for e in &table {
            for r in [e.at..e.at + 32, e.offset..e.offset + e.length, e.q_off..e.q_off + e.q_len] {
                covered[r].iter_mut().for_each(|c| *c = true);
            }
        }
        let free: Vec<usize> = (0..blob.len()).filter(|&i| !covered[i]).collect();
        assert!(free.iter().all(|&i| blob[i] == 0), "the writer leaves padding zero");
        assert!(free.len() >= 4, "padding between the table and the data at least");
        let mut b = blob.to_vec();
        for (k, &at) in free.iter().enumerate() {
            b[at] = 1 + (k % 255) as u8;
            fix(&mut b);
            assert_eq!(Model::from_bytes(&b).err(), Some(ModelError::Padding { offset: at }), "byte {at}");
            b.copy_from_slice(blob);
        }
        println!("{} reserved/padding bytes of a {}-byte blob, each rejected", free.len(), blob.len());
    }
}

//! Robustness of the parser and the executor against corrupted blobs.
//!
//! - every truncation and every single-bit flip of a valid blob is rejected (the length check
//!   catches the truncations, the CRC the flips);
//! - the CRC is not the only defence: bit flips and random field mutations *with the CRC fixed
//!   up* must either be rejected with an error or give a model that runs without panicking and
//!   without an internal error.
//!
//! Uses the committed fixtures (the golden blobs and two minimal blobs, all written by the blob
//! writer), so it needs no crate feature.

use coordinet_core::blob::format::{self, HEADER_LEN, SECTION_ENTRY_LEN, SectionKind, header, section};
use coordinet_core::blob::{BlobError, Model};
use coordinet_core::model::{self, RunError};
use coordinet_tests::golden;
use proptest::prelude::*;

static MINI_F32: &[u8] = include_bytes!("fixtures/mini_f32.cnb");
static MINI_I8: &[u8] = include_bytes!("fixtures/mini_i8.cnb");

/// A 16-byte aligned, mutable copy of a blob.
struct Aligned {
    words: Vec<u128>,
    len: usize,
}

impl Aligned {
    fn new(bytes: &[u8]) -> Self {
        let mut a = Aligned { words: vec![0u128; bytes.len().div_ceil(16) + 1], len: bytes.len() };
        a.bytes_mut().copy_from_slice(bytes);
        a
    }
    fn offset(all: &[u8]) -> usize {
        (16 - all.as_ptr() as usize % 16) % 16
    }
    fn bytes(&self) -> &[u8] {
        let all: &[u8] = bytemuck::cast_slice(&self.words);
        let off = Self::offset(all);
        &all[off..off + self.len]
    }
    fn bytes_mut(&mut self) -> &mut [u8] {
        let len = self.len;
        let all: &mut [u8] = bytemuck::cast_slice_mut(&mut self.words);
        let off = Self::offset(all);
        &mut all[off..off + len]
    }
}

fn fix_crc(b: &mut [u8]) {
    let crc = format::blob_crc(b);
    b[header::CRC..header::CRC + 4].copy_from_slice(&crc.to_le_bytes());
}

/// `(offset, len)` of every section, from the (valid) section table.
fn sections(b: &[u8]) -> Vec<(u32, usize, usize)> {
    let count = u16::from_le_bytes([b[header::SECTION_COUNT], b[header::SECTION_COUNT + 1]]) as usize;
    (0..count)
        .map(|i| {
            let e = HEADER_LEN + i * SECTION_ENTRY_LEN;
            let rd = |o: usize| u32::from_le_bytes(b[e + o..e + o + 4].try_into().unwrap());
            (rd(section::KIND), rd(section::OFFSET) as usize, rd(section::LEN) as usize)
        })
        .collect()
}

/// Parses; if the blob parses, runs it on a golden input with an exactly sized arena. Panics
/// (failing the test) only if running reports an internal error.
fn parse_and_run(bytes: &[u8]) -> Result<(), BlobError> {
    let m = Model::parse(bytes)?;
    let [h, w, c] = m.metadata().input_hwc.map(|d| d as usize);
    let input: Vec<f32> = (0..h * w * c).map(|i| (i * 37 % 255) as f32).collect();
    let mut arena = vec![0u128; m.arena_bytes().div_ceil(16)];
    let arena: &mut [u8] = bytemuck::cast_slice_mut(&mut arena);
    match model::run(&m, &input, arena) {
        Err(RunError::Internal { op }) => panic!("internal error at op {op} on a parsed model"),
        _ => Ok(()),
    }
}

#[test]
fn fixtures_parse_and_run() {
    for blob in [golden::GOLDEN_F32, golden::GOLDEN_I8, MINI_F32, MINI_I8] {
        let a = Aligned::new(blob);
        parse_and_run(a.bytes()).expect("fixture parses");
    }
}

#[test]
fn every_truncation_is_rejected() {
    for blob in [MINI_F32, MINI_I8, golden::GOLDEN_I8, golden::GOLDEN_F32] {
        let a = Aligned::new(blob);
        for len in 0..blob.len() {
            assert!(Model::parse(&a.bytes()[..len]).is_err(), "prefix of {len} bytes accepted");
        }
    }
}

#[test]
fn every_bit_flip_is_rejected() {
    // Exhaustive on the minimal blobs; on the int8 golden blob every bit of every 5th byte.
    for (blob, step) in [(MINI_F32, 1), (MINI_I8, 1), (golden::GOLDEN_I8, 5)] {
        let mut a = Aligned::new(blob);
        for byte in (0..a.len).step_by(step) {
            for bit in 0..8 {
                a.bytes_mut()[byte] ^= 1 << bit;
                let rejected = Model::parse(a.bytes()).is_err();
                a.bytes_mut()[byte] ^= 1 << bit;
                assert!(rejected, "flip of bit {bit} of byte {byte} accepted");
            }
        }
    }
}

#[test]
fn bit_flips_with_fixed_crc_never_panic() {
    // Every bit flipped one at a time with the CRC recomputed: all bytes of the minimal blobs;
    // the header, section table, metadata, tensor table, op list and plan of the int8 golden blob.
    for (blob, whole) in [(MINI_F32, true), (MINI_I8, true), (golden::GOLDEN_I8, false)] {
        let mut a = Aligned::new(blob);
        let data = sections(a.bytes()).into_iter().find(|s| s.0 == SectionKind::Data as u32).map(|s| s.1).unwrap();
        let end = if whole { a.len } else { data };
        let (mut accepted, mut rejected) = (0usize, 0usize);
        for byte in (0..end).filter(|b| !(header::CRC..header::CRC + 4).contains(b)) {
            for bit in 0..8 {
                a.bytes_mut()[byte] ^= 1 << bit;
                fix_crc(a.bytes_mut());
                match parse_and_run(a.bytes()) {
                    Ok(()) => accepted += 1,
                    Err(_) => rejected += 1,
                }
                a.bytes_mut()[byte] ^= 1 << bit;
            }
        }
        fix_crc(a.bytes_mut());
        // Accepted flips are in values the format cannot judge (weights, names, means, scales);
        // what matters is that none of them panicked or made the executor report an internal error.
        println!("{} bytes: {rejected} re-CRC'd flips rejected, {accepted} accepted and ran", blob.len());
        assert!(rejected > 0);
    }
}

#[test]
fn specific_faults_are_named() {
    let blob = golden::GOLDEN_I8;
    let mut a = Aligned::new(blob);
    assert!(matches!(Model::parse(&a.bytes()[..10]), Err(BlobError::TooShort { .. })));
    a.bytes_mut()[0] = b'X';
    assert_eq!(Model::parse(a.bytes()).err(), Some(BlobError::BadMagic));
    a.bytes_mut()[0] = b'C';
    a.bytes_mut()[header::MAJOR] = 2;
    assert!(matches!(Model::parse(a.bytes()), Err(BlobError::UnsupportedVersion { major: 2, .. })));
    a.bytes_mut()[header::MAJOR] = 1;
    a.bytes_mut()[100] ^= 1;
    assert!(matches!(Model::parse(a.bytes()), Err(BlobError::CrcMismatch { .. })));
    a.bytes_mut()[100] ^= 1;
    // A newer minor version is accepted.
    a.bytes_mut()[header::MINOR] = 7;
    fix_crc(a.bytes_mut());
    assert!(Model::parse(a.bytes()).is_ok());
    // Misaligned start.
    let mut big = vec![0u128; blob.len() / 16 + 2];
    let bytes: &mut [u8] = bytemuck::cast_slice_mut(&mut big);
    let off = (16 - bytes.as_ptr() as usize % 16) % 16 + 4;
    bytes[off..off + blob.len()].copy_from_slice(blob);
    assert!(matches!(Model::parse(&bytes[off..off + blob.len()]), Err(BlobError::Misaligned { misalignment: 4 })));
    // Trailing bytes.
    let mut longer = blob.to_vec();
    longer.extend_from_slice(&[0; 16]);
    let total = longer.len() as u32;
    longer[header::TOTAL_LEN..header::TOTAL_LEN + 4].copy_from_slice(&total.to_le_bytes());
    let mut l = Aligned::new(&longer);
    fix_crc(l.bytes_mut());
    assert!(matches!(Model::parse(l.bytes()), Err(BlobError::LengthMismatch { .. })));
    // An unknown op code.
    let ops = sections(blob).into_iter().find(|s| s.0 == SectionKind::Ops as u32).unwrap().1;
    let mut o = Aligned::new(blob);
    o.bytes_mut()[ops + format::TABLE_HEADER_LEN + format::OP_LEN + format::op::CODE] = 99;
    fix_crc(o.bytes_mut());
    assert_eq!(
        Model::parse(o.bytes()).err(),
        Some(BlobError::BadOp { index: 1, fault: coordinet_core::blob::OpFault::UnknownCode(99) })
    );
}

#[test]
fn overlapping_plan_is_rejected() {
    let blob = golden::GOLDEN_I8;
    let a = Aligned::new(blob);
    let m = Model::parse(a.bytes()).unwrap();
    // Op 1's input and output are live together: give the output the input's offset.
    let op = m.op(1).unwrap();
    let input_off = m.arena_offset(op.inputs()[0] as usize).unwrap() as u32;
    let plan = sections(blob).into_iter().find(|s| s.0 == SectionKind::Plan as u32).unwrap().1;
    let entry = plan + format::TABLE_HEADER_LEN + op.output as usize * format::PLAN_ENTRY_LEN;
    let mut b = Aligned::new(blob);
    b.bytes_mut()[entry..entry + 4].copy_from_slice(&input_off.to_le_bytes());
    fix_crc(b.bytes_mut());
    assert!(
        matches!(
            Model::parse(b.bytes()),
            Err(BlobError::BadPlan { fault: coordinet_core::blob::PlanFault::Overlap(..) })
        ),
        "{:?}",
        Model::parse(b.bytes()).err()
    );
}

#[test]
fn run_checks_caller_errors_on_entry() {
    let a = Aligned::new(golden::GOLDEN_I8);
    let m = Model::parse(a.bytes()).unwrap();
    let n = 16 * 24 * 3;
    let input = vec![100.0f32; n];
    let mut arena = vec![0u128; m.arena_bytes() / 16 + 1];
    let arena: &mut [u8] = bytemuck::cast_slice_mut(&mut arena);
    let off = (16 - arena.as_ptr() as usize % 16) % 16;
    let arena = &mut arena[off..];
    assert!(matches!(model::run(&m, &input, &mut arena[..m.arena_bytes() - 16]), Err(RunError::ArenaTooSmall { .. })));
    assert!(matches!(model::run(&m, &input[1..], arena), Err(RunError::InputLength { .. })));
    let mut nan = input.clone();
    nan[5] = f32::NAN;
    assert_eq!(model::run(&m, &nan, arena).err(), Some(RunError::InputNotFinite { index: 5 }));
    assert!(model::run(&m, &input, arena).is_ok());
    // A misaligned arena with 15 bytes of slack works and gives the same answer.
    let want = model::run(&m, &input, arena).unwrap();
    let got = model::run(&m, &input, &mut arena[1..]);
    assert!(matches!(got, Err(RunError::ArenaTooSmall { .. })) || got == Ok(want));
    // Pre-quantised input.
    let q = vec![3i8; n];
    assert!(model::run_i8(&m, &q, arena).is_ok());
    let f = Aligned::new(golden::GOLDEN_F32);
    let mf = Model::parse(f.bytes()).unwrap();
    let mut arena = vec![0u128; mf.arena_bytes() / 16];
    assert_eq!(model::run_i8(&mf, &q, bytemuck::cast_slice_mut(&mut arena)).err(), Some(RunError::InputType));
}

/// One field mutation: where, and what little-endian value of which width to write.
#[derive(Debug, Clone)]
struct Mutation {
    at: usize,
    width: usize,
    value: u32,
}

fn mutation(len: usize) -> impl Strategy<Value = Mutation> {
    let value = prop_oneof![
        Just(0u32),
        Just(1),
        Just(2),
        Just(3),
        Just(7),
        Just(16),
        Just(0xFF),
        Just(0xFFFF),
        Just(0xFFFF_FFFF),
        Just(0x8000_0000),
        Just(0x7FFF_FFFF),
        0u32..64,
        any::<u32>(),
    ];
    // Offsets are 2-aligned (every multi-byte field is), biased to the structured first 8 KiB.
    let at = prop_oneof![3 => 0usize..len.min(8192), 1 => 0usize..len].prop_map(|a| a & !1);
    (at, prop_oneof![Just(1usize), Just(2), Just(4)], value).prop_map(|(at, width, value)| Mutation {
        at,
        width,
        value,
    })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn random_field_mutations_never_panic(
        muts in proptest::collection::vec(mutation(golden::GOLDEN_I8.len()), 1..4),
        f32_model in any::<bool>(),
    ) {
        let blob = if f32_model { golden::GOLDEN_F32 } else { golden::GOLDEN_I8 };
        let mut a = Aligned::new(blob);
        for m in &muts {
            let b = a.bytes_mut();
            let end = (m.at + m.width).min(b.len());
            let v = m.value.to_le_bytes();
            b[m.at..end].copy_from_slice(&v[..end - m.at]);
        }
        fix_crc(a.bytes_mut());
        let _ = parse_and_run(a.bytes());
    }
}

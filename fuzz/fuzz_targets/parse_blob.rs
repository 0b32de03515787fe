//! Fuzz target for the blob parser and, for every blob that parses, the executor.
//!
//! Each input is tried twice: as given (exercising the header, length and CRC checks), and with
//! the total-length and CRC fields patched to be consistent (so mutations reach the section
//! table, metadata, tensor table, op list and memory plan checks behind the CRC). A blob that
//! parses is run with an arena of exactly `model.arena_bytes()`; the executor reporting
//! `RunError::Internal` — an invariant the parser should have guaranteed — is a crash.
#![no_main]

use coordinet_core::blob::format::{self, header};
use coordinet_core::blob::{AlignedBuf, Model};
use coordinet_core::model::{self, RunError};
use libfuzzer_sys::fuzz_target;

/// Skip running models whose arena or input is huge (they are still parsed).
const MAX_ARENA: usize = 16 << 20;
const MAX_INPUT: usize = 1 << 20;

fn parse_and_run(bytes: &[u8]) {
    let Ok(m) = Model::parse(bytes) else { return };
    let [h, w, c] = m.metadata().input_hwc.map(|d| d as usize);
    let n = h.saturating_mul(w).saturating_mul(c);
    if m.arena_bytes() > MAX_ARENA || n > MAX_INPUT {
        return;
    }
    let input: Vec<f32> = (0..n).map(|i| (i * 37 % 256) as f32).collect();
    let mut arena = AlignedBuf::from_bytes(&vec![0u8; m.arena_bytes()]);
    match model::run(&m, &input, arena.as_bytes_mut()) {
        Err(RunError::Internal { op }) => panic!("executor internal error at op {op} on a parsed model"),
        Err(RunError::ArenaTooSmall { .. } | RunError::InputLength { .. }) => {
            panic!("caller error reported for a correctly sized call")
        }
        _ => {}
    }
}

fuzz_target!(|data: &[u8]| {
    let mut buf = AlignedBuf::from_bytes(data);
    parse_and_run(buf.as_bytes());
    let b = buf.as_bytes_mut();
    if b.len() >= format::HEADER_LEN {
        let len = b.len() as u32;
        b[header::TOTAL_LEN..header::TOTAL_LEN + 4].copy_from_slice(&len.to_le_bytes());
        let crc = format::blob_crc(b);
        b[header::CRC..header::CRC + 4].copy_from_slice(&crc.to_le_bytes());
        parse_and_run(buf.as_bytes());
    }
});

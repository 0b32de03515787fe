//! Flash images of a model blob for the model region: raw bytes (`bin`), or Intel HEX
//! (`ihex`) that places the bytes at the region's address.
//!
//! The Intel HEX file is I32HEX: an extended linear address record (type 04) gives the upper 16
//! bits of the address at the start and whenever a 64 KiB boundary is crossed, data records
//! (type 00) carry 16 bytes each and never cross a 64 KiB boundary, and one end-of-file record
//! (type 01) closes it. Every vendor flasher and `probe-rs download --binary-format hex` reads it.

use std::fmt;

/// Data bytes per Intel HEX data record (the common choice; the format allows 255).
pub const IHEX_RECORD_BYTES: usize = 16;

/// Why an image cannot be made.
#[derive(Debug, Clone, PartialEq, Eq)]
#[non_exhaustive]
pub enum ImageError {
    /// The bytes do not fit below 4 GiB from the address.
    AddressRange {
        /// Start address.
        address: u32,
        /// Bytes to place.
        len: usize,
    },
    /// The Intel HEX writer refused the records.
    Ihex(String),
}

impl fmt::Display for ImageError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ImageError::AddressRange { address, len } => {
                write!(f, "{len} bytes at {address:#010x} run past the 32-bit address space")
            }
            ImageError::Ihex(m) => write!(f, "Intel HEX: {m}"),
        }
    }
}

impl std::error::Error for ImageError {}

/// The Intel HEX records placing `bytes` at `address`.
pub fn ihex_records(address: u32, bytes: &[u8]) -> Result<Vec<ihex::Record>, ImageError> {
    let end = u64::from(address) + bytes.len() as u64;
    if end > 1 << 32 {
        return Err(ImageError::AddressRange { address, len: bytes.len() });
    }
    let mut records = Vec::with_capacity(bytes.len() / IHEX_RECORD_BYTES + 4);
    let mut upper: Option<u16> = None;
    let mut pos = 0usize;
    while pos < bytes.len() {
        let at = u64::from(address) + pos as u64;
        let (hi, lo) = ((at >> 16) as u16, (at & 0xFFFF) as u16);
        if upper != Some(hi) {
            records.push(ihex::Record::ExtendedLinearAddress(hi));
            upper = Some(hi);
        }
        let to_boundary = 0x1_0000 - usize::from(lo);
        let n = IHEX_RECORD_BYTES.min(to_boundary).min(bytes.len() - pos);
        records.push(ihex::Record::Data { offset: lo, value: bytes[pos..pos + n].to_vec() });
        pos += n;
    }
    records.push(ihex::Record::EndOfFile);
    Ok(records)
}

/// `bytes` at `address` as Intel HEX text (lines end with `\n`).
pub fn ihex_text(address: u32, bytes: &[u8]) -> Result<String, ImageError> {
    let records = ihex_records(address, bytes)?;
    ihex::create_object_file_representation(&records).map_err(|e| ImageError::Ihex(e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Reads Intel HEX back into `(address, byte)` pairs with the `ihex` reader.
    fn read_back(text: &str) -> Vec<(u32, u8)> {
        let mut upper = 0u32;
        let mut out = Vec::new();
        let mut eof = false;
        for r in ihex::Reader::new(text) {
            match r.unwrap() {
                ihex::Record::ExtendedLinearAddress(hi) => upper = u32::from(hi) << 16,
                ihex::Record::Data { offset, value } => {
                    for (i, b) in value.into_iter().enumerate() {
                        out.push((upper + u32::from(offset) + i as u32, b));
                    }
                }
                ihex::Record::EndOfFile => eof = true,
                other => panic!("unexpected {other:?}"),
            }
        }
        assert!(eof);
        out
    }

    #[test]
    fn round_trips_across_64k_boundaries() {
        let bytes: Vec<u8> = (0..150_000u32).map(|i| (i * 7 + i / 251) as u8).collect();
        for address in [0x0800_0000u32, 0x0803_FFF9, 0x2000_0001, 0] {
            let text = ihex_text(address, &bytes).unwrap();
            let back = read_back(&text);
            let expected: Vec<(u32, u8)> = bytes.iter().enumerate().map(|(i, &b)| (address + i as u32, b)).collect();
            assert_eq!(back, expected, "{address:#x}");
            let ela = text.lines().filter(|l| l.starts_with(":02000004")).count();
            assert_eq!(ela, ((address as usize + bytes.len() - 1) >> 16) - (address as usize >> 16) + 1);
        }
    }

    #[test]
    fn refuses_the_end_of_the_address_space() {
        assert_eq!(ihex_text(0xFFFF_FFF0, &[0; 16]).map(|_| ()), Ok(()));
        assert_eq!(
            ihex_text(0xFFFF_FFF1, &[0; 16]).unwrap_err(),
            ImageError::AddressRange { address: 0xFFFF_FFF1, len: 16 }
        );
    }
}

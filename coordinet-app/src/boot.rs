//! The model region check at boot, and the fault codes.

use coordinet_core::blob::format::{FORMAT_MAJOR, HEADER_LEN, MAGIC, header};
use coordinet_core::blob::{BlobError, Model};

/// Why the application refused to start or stopped. The numeric code (`code()`) is what the fault
/// record carries and what `coordinet-fw` turns into its exit code; codes are stable.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum FaultCode {
    /// The model region is erased (all `0xFF`) or blank (all `0x00`): no model was flashed.
    ModelRegionEmpty,
    /// The region does not start with the blob magic.
    ModelBadMagic,
    /// The blob's format version is not one this firmware reads.
    ModelVersion,
    /// The blob says it is longer than the region.
    ModelTooLarge,
    /// The blob's CRC-32 does not match its bytes.
    ModelCrc,
    /// The blob failed validation (detail: the parser's error code).
    ModelInvalid,
    /// The model's input shape is not the one the camera pipeline was configured for.
    ModelShapeMismatch,
    /// The model needs a larger arena than the firmware reserved (detail: bytes needed).
    ArenaTooSmall,
    /// The camera configuration is invalid (zero size, odd YUYV width, unsupported channels).
    CameraConfig,
    /// The EKF configuration is invalid.
    FilterConfig,
    /// The frame source failed.
    FrameSource,
    /// A frame did not have the configured size.
    FrameSize,
    /// The output link failed.
    Output,
}

impl FaultCode {
    /// Every code, in code order.
    pub const ALL: [FaultCode; 13] = [
        FaultCode::ModelRegionEmpty,
        FaultCode::ModelBadMagic,
        FaultCode::ModelVersion,
        FaultCode::ModelTooLarge,
        FaultCode::ModelCrc,
        FaultCode::ModelInvalid,
        FaultCode::ModelShapeMismatch,
        FaultCode::ArenaTooSmall,
        FaultCode::CameraConfig,
        FaultCode::FilterConfig,
        FaultCode::FrameSource,
        FaultCode::FrameSize,
        FaultCode::Output,
    ];

    /// The code on the wire (`docs/pose-record.md`).
    pub const fn code(self) -> u8 {
        match self {
            FaultCode::ModelRegionEmpty => 0x10,
            FaultCode::ModelBadMagic => 0x11,
            FaultCode::ModelVersion => 0x12,
            FaultCode::ModelTooLarge => 0x13,
            FaultCode::ModelCrc => 0x14,
            FaultCode::ModelInvalid => 0x15,
            FaultCode::ModelShapeMismatch => 0x16,
            FaultCode::ArenaTooSmall => 0x17,
            FaultCode::CameraConfig => 0x20,
            FaultCode::FilterConfig => 0x21,
            FaultCode::FrameSource => 0x30,
            FaultCode::FrameSize => 0x31,
            FaultCode::Output => 0x40,
        }
    }

    /// The fault with wire code `code`.
    pub fn from_code(code: u8) -> Option<Self> {
        Self::ALL.into_iter().find(|f| f.code() == code)
    }

    /// A short name (`model-region-empty`, …) for logs and the host decoder.
    pub const fn name(self) -> &'static str {
        match self {
            FaultCode::ModelRegionEmpty => "model-region-empty",
            FaultCode::ModelBadMagic => "model-bad-magic",
            FaultCode::ModelVersion => "model-version",
            FaultCode::ModelTooLarge => "model-too-large",
            FaultCode::ModelCrc => "model-crc",
            FaultCode::ModelInvalid => "model-invalid",
            FaultCode::ModelShapeMismatch => "model-shape-mismatch",
            FaultCode::ArenaTooSmall => "arena-too-small",
            FaultCode::CameraConfig => "camera-config",
            FaultCode::FilterConfig => "filter-config",
            FaultCode::FrameSource => "frame-source",
            FaultCode::FrameSize => "frame-size",
            FaultCode::Output => "output",
        }
    }
}

/// A fault and its code-specific detail (see [`FaultCode`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Fault {
    /// What went wrong.
    pub code: FaultCode,
    /// A code-specific number (bytes found or needed, the parser's error code); 0 if none.
    pub detail: u32,
}

impl Fault {
    /// A fault without detail.
    pub const fn new(code: FaultCode) -> Self {
        Fault { code, detail: 0 }
    }

    /// A fault with a detail.
    pub const fn with_detail(code: FaultCode, detail: u32) -> Self {
        Fault { code, detail }
    }
}

impl core::fmt::Display for Fault {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "fault {:#04x} {} (detail {})", self.code.code(), self.code.name(), self.detail)
    }
}

impl core::error::Error for Fault {}

/// Checks a model region and parses the blob at its start. The region is the linker-defined
/// flash area (`coordinet-fw`'s `MODEL` region) or any slice in tests; it must start on a 16-byte
/// boundary. In order: blank/erased ([`FaultCode::ModelRegionEmpty`]), magic, format major version,
/// declared length against the region, CRC-32, then every other check of [`Model::parse`]
/// ([`FaultCode::ModelInvalid`], detail from [`blob_error_detail`]).
///
/// # Errors
/// The first check that failed, as a [`Fault`].
pub fn check_model_region(region: &[u8]) -> Result<Model<'_>, Fault> {
    let head = region.get(..HEADER_LEN).ok_or(Fault::with_detail(FaultCode::ModelTooLarge, region.len() as u32))?;
    if head.iter().all(|&b| b == 0xFF) || head.iter().all(|&b| b == 0x00) {
        return Err(Fault::new(FaultCode::ModelRegionEmpty));
    }
    if head.get(..MAGIC.len()) != Some(&MAGIC[..]) {
        return Err(Fault::new(FaultCode::ModelBadMagic));
    }
    let major = u16::from_le_bytes([head[header::MAJOR], head[header::MAJOR + 1]]);
    if major != FORMAT_MAJOR {
        return Err(Fault::with_detail(FaultCode::ModelVersion, u32::from(major)));
    }
    let total = u32::from_le_bytes([
        head[header::TOTAL_LEN],
        head[header::TOTAL_LEN + 1],
        head[header::TOTAL_LEN + 2],
        head[header::TOTAL_LEN + 3],
    ]);
    let blob = region.get(..total as usize).ok_or(Fault::with_detail(FaultCode::ModelTooLarge, total))?;
    Model::parse(blob).map_err(|e| match e {
        BlobError::CrcMismatch { computed, .. } => Fault::with_detail(FaultCode::ModelCrc, computed),
        BlobError::BadMagic => Fault::new(FaultCode::ModelBadMagic),
        BlobError::UnsupportedVersion { major, .. } => Fault::with_detail(FaultCode::ModelVersion, u32::from(major)),
        other => Fault::with_detail(FaultCode::ModelInvalid, blob_error_detail(&other)),
    })
}

/// A number for a parser error, for the fault record: the variant in the top byte (1 misaligned, 2
/// too short, 3 length mismatch, 4 header field, 5 section, 6 missing section, 7 metadata, 8
/// tensor, 9 op, 10 plan, 0 other) and the index or offset it names in the low 24 bits.
pub fn blob_error_detail(e: &BlobError) -> u32 {
    let (variant, index) = match *e {
        BlobError::Misaligned { misalignment } => (1, misalignment),
        BlobError::TooShort { needed, .. } => (2, needed),
        BlobError::LengthMismatch { actual, .. } => (3, actual),
        BlobError::BadHeaderField { offset } => (4, offset),
        BlobError::BadSection { index, .. } => (5, index),
        BlobError::MissingSection { kind } => (6, kind as usize),
        BlobError::BadMeta { offset } => (7, offset),
        BlobError::BadTensor { index, .. } => (8, index),
        BlobError::BadOp { index, .. } => (9, index),
        BlobError::BadPlan { .. } => (10, 0),
        _ => (0, 0),
    };
    (variant << 24) | (index.min(0xFF_FFFF) as u32)
}

#[cfg(test)]
mod tests {
    use super::*;
    use coordinet_core::blob::AlignedBuf;
    use coordinet_tests::golden;

    fn region(bytes: &[u8], size: usize, fill: u8) -> AlignedBuf {
        let mut v = std::vec![fill; size];
        v[..bytes.len()].copy_from_slice(bytes);
        AlignedBuf::from_bytes(&v)
    }

    fn code(r: &AlignedBuf) -> Result<(), FaultCode> {
        check_model_region(r.as_bytes()).map(|_| ()).map_err(|f| f.code)
    }

    #[test]
    fn a_golden_blob_in_a_larger_region_is_accepted() {
        for fill in [0x00, 0xFF] {
            let r = region(golden::GOLDEN_I8, golden::GOLDEN_I8.len() + 4096, fill);
            let model = check_model_region(r.as_bytes()).unwrap();
            assert_eq!(model.bytes().len(), golden::GOLDEN_I8.len());
        }
    }

    #[test]
    fn every_fault_of_a_region_has_its_own_code() {
        let n = golden::GOLDEN_I8.len();
        assert_eq!(code(&region(&[], 1 << 16, 0xFF)), Err(FaultCode::ModelRegionEmpty));
        assert_eq!(code(&region(&[], 1 << 16, 0x00)), Err(FaultCode::ModelRegionEmpty));
        assert_eq!(code(&region(&[], 16, 0x00)), Err(FaultCode::ModelTooLarge));
        let mut bad = golden::GOLDEN_I8.to_vec();
        bad[0] ^= 1;
        assert_eq!(code(&region(&bad, n, 0)), Err(FaultCode::ModelBadMagic));
        let mut bad = golden::GOLDEN_I8.to_vec();
        bad[header::MAJOR] = 9;
        assert_eq!(code(&region(&bad, n, 0)), Err(FaultCode::ModelVersion));
        assert_eq!(code(&region(&golden::GOLDEN_I8[..n - 16], n - 16, 0)), Err(FaultCode::ModelTooLarge));
        let mut bad = golden::GOLDEN_I8.to_vec();
        bad[n / 2] ^= 0x40;
        assert_eq!(code(&region(&bad, n, 0)), Err(FaultCode::ModelCrc));
    }

    #[test]
    fn a_misaligned_region_is_invalid_not_a_panic() {
        let r = region(golden::GOLDEN_I8, golden::GOLDEN_I8.len() + 16, 0);
        let shifted = &r.as_bytes()[1..];
        let f = check_model_region(shifted).unwrap_err();
        assert!(matches!(f.code, FaultCode::ModelBadMagic | FaultCode::ModelInvalid), "{f}");
    }

    #[test]
    fn fault_codes_are_distinct_and_round_trip() {
        for (i, a) in FaultCode::ALL.iter().enumerate() {
            assert_eq!(FaultCode::from_code(a.code()), Some(*a));
            for b in &FaultCode::ALL[i + 1..] {
                assert_ne!(a.code(), b.code());
                assert_ne!(a.name(), b.name());
            }
        }
    }
}

//! The model region check at boot, and the fault codes.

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

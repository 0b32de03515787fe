//! Why a [`super::Preprocessor`] could not be built, and why a frame was refused.

use core::fmt;

use crate::camera::CameraConfig;

/// Why [`super::Preprocessor::new`] refused its configuration.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum PreprocessError {
    /// The camera configuration is invalid (zero size, or an odd width for YUYV).
    Camera(CameraConfig),
    /// The model input has a channel count other than 1 (gray) or 3 (RGB).
    Channels {
        /// The model's `C`.
        got: u32,
    },
    /// The model input is empty (`H` or `W` zero) or wider than [`super::MAX_INPUT_WIDTH`].
    InputSize {
        /// The model's `H`.
        height: u32,
        /// The model's `W`.
        width: u32,
    },
    /// The model input is larger than the camera's centre crop (the preprocessor does not upscale).
    Upscale {
        /// The model's `H`.
        height: u32,
        /// The model's `W`.
        width: u32,
        /// Height of the centre crop (the model's aspect ratio cut out of the camera frame).
        crop_height: u32,
        /// Width of the centre crop.
        crop_width: u32,
    },
    /// A channel's mean is NaN or infinite.
    Mean {
        /// Channel index.
        channel: usize,
        /// The value given.
        mean: f32,
    },
    /// A channel's std is NaN, infinite, not positive, or so small that a normalised pixel overflows.
    Std {
        /// Channel index.
        channel: usize,
        /// The value given.
        std: f32,
    },
    /// The input quantisation has a non-positive or non-finite scale, or a zero point outside int8.
    Quant {
        /// The scale given.
        scale: f32,
        /// The zero point given.
        zero_point: i32,
    },
}

impl fmt::Display for PreprocessError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Self::Camera(c) => write!(f, "invalid camera configuration {:?} {}x{}", c.format, c.width, c.height),
            Self::Channels { got } => write!(f, "model input has {got} channels, expected 1 or 3"),
            Self::InputSize { height, width } => {
                write!(f, "model input {width}x{height} is empty or wider than {}", super::MAX_INPUT_WIDTH)
            }
            Self::Upscale { height, width, crop_height, crop_width } => {
                write!(f, "model input {width}x{height} is larger than the camera crop {crop_width}x{crop_height}")
            }
            Self::Mean { channel, mean } => write!(f, "mean of channel {channel} is not finite ({mean})"),
            Self::Std { channel, std } => {
                write!(f, "std of channel {channel} is not a usable positive number ({std})")
            }
            Self::Quant { scale, zero_point } => {
                write!(f, "invalid input quantisation: scale {scale}, zero point {zero_point}")
            }
        }
    }
}

impl core::error::Error for PreprocessError {}

/// Why [`super::Preprocessor::run_i8`] or [`super::Preprocessor::run_f32`] refused a frame. Nothing
/// is written to the output when a frame is refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum FrameError {
    /// The frame does not have `CameraConfig::frame_bytes()` bytes.
    FrameLength {
        /// Bytes expected.
        expected: usize,
        /// Bytes given.
        got: usize,
    },
    /// The output slice does not have `H * W * C` elements.
    OutputLength {
        /// Elements expected.
        expected: usize,
        /// Elements given.
        got: usize,
    },
    /// `run_i8` on a preprocessor built without quantisation parameters (an f32 model).
    NotQuantized,
    /// `run_f32` on a preprocessor built with quantisation parameters (an int8 model).
    Quantized,
}

impl fmt::Display for FrameError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Self::FrameLength { expected, got } => write!(f, "frame has {got} bytes, camera delivers {expected}"),
            Self::OutputLength { expected, got } => {
                write!(f, "output has {got} elements, model input has {expected}")
            }
            Self::NotQuantized => write!(f, "int8 input requested from a preprocessor without quantisation"),
            Self::Quantized => write!(f, "f32 input requested from a preprocessor built for an int8 model"),
        }
    }
}

impl core::error::Error for FrameError {}

//! Camera frame → the model's input tensor, in one pass (HELPER B fills this module).
//!
//! API the rest of the crate codes against (keep these signatures):
//! - `Preprocessor::new(camera: CameraConfig, input_hwc: [u32; 3], mean: [f32; 4], std: [f32; 4],
//!    quant: Option<coordinet_core::nn::QuantParams>) -> Result<Preprocessor, PreprocessError>`
//! - `Preprocessor::run_i8(&self, frame: &[u8], out: &mut [i8]) -> Result<(), FrameError>`
//! - `Preprocessor::run_f32(&self, frame: &[u8], out: &mut [f32]) -> Result<(), FrameError>`

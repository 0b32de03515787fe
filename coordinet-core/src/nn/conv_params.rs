//! Per-call parameters of the convolution kernels (everything but the geometry and the tensors).

use crate::nn::activation::Activation;
use crate::nn::requant::Requant;
use crate::nn::shape::{Conv2dGeometry, ShapeError, check_len};

/// Parameters of an f32 convolution.
#[derive(Debug, Clone, Copy)]
pub struct ConvF32Params<'a> {
    /// Fused activation, applied after bias and position bias.
    pub activation: Activation,
    /// Optional position-dependent bias `[out_h][out_w][out_c]` (CoordConv, see
    /// [`crate::nn::coordconv`]), added to every output before the activation.
    pub position_bias: Option<&'a [f32]>,
}

impl ConvF32Params<'_> {
    /// No activation, no position bias.
    pub const PLAIN: ConvF32Params<'static> = ConvF32Params { activation: Activation::None, position_bias: None };

    /// Checks the position-bias length against the geometry.
    pub fn validate(&self, g: &Conv2dGeometry) -> Result<(), ShapeError> {
        if let Some(pb) = self.position_bias {
            check_len("position_bias", g.bias_map_len(), pb.len())?;
        }
        Ok(())
    }
}

/// Parameters of an int8 convolution (TFLite int8 scheme).
///
/// Output value `o` at position `p`:
/// `acc = bias[o] + position_bias[p][o] + sum w * (x - input_zero_point)` over the taps inside
/// the input (padding contributes exactly 0, as a real zero-padded input quantised with the same
/// zero point would), then `y = clamp(output_zero_point + requant[o].apply(acc), act_min, act_max)`,
/// then `y = lut[y + 128]` if a table is given. Additions with the biases wrap (a validated
/// geometry keeps the product sum itself exact).
#[derive(Debug, Clone, Copy)]
pub struct ConvI8Params<'a> {
    /// Input zero point, `[-128, 127]`.
    pub input_zero_point: i32,
    /// Output zero point, `[-128, 127]`.
    pub output_zero_point: i32,
    /// Per output channel multiplier `in_scale * w_scale[o] / out_scale`, `out_c` entries.
    pub requant: &'a [Requant],
    /// Lower clamp of the output (fused ReLU/ReLU6/clip), int8.
    pub act_min: i8,
    /// Upper clamp of the output, int8, `>= act_min`.
    pub act_max: i8,
    /// Optional 256-entry activation table (SiLU, sigmoid, hard-swish) applied after the clamp.
    pub lut: Option<&'a [i8; 256]>,
    /// Optional position-dependent int32 bias `[out_h][out_w][out_c]` at scale
    /// `in_scale * w_scale[o]` (CoordConv).
    pub position_bias: Option<&'a [i32]>,
}

impl ConvI8Params<'_> {
    /// Checks ranges and lengths against the geometry.
    pub fn validate(&self, g: &Conv2dGeometry) -> Result<(), ShapeError> {
        if !(-128..=127).contains(&self.input_zero_point)
            || !(-128..=127).contains(&self.output_zero_point)
            || self.act_min > self.act_max
            || !self.requant.iter().all(Requant::is_valid)
        {
            return Err(ShapeError::BadQuantization);
        }
        check_len("requant", g.out_c, self.requant.len())?;
        if let Some(pb) = self.position_bias {
            check_len("position_bias", g.bias_map_len(), pb.len())?;
        }
        Ok(())
    }

    /// The int8 output of one accumulator for output channel `o` (requant, clamp, table).
    #[inline(always)]
    pub(crate) fn finish(&self, acc: i32, requant: Requant) -> i8 {
        let y = crate::nn::requant::requantize_to_i8(acc, requant, self.output_zero_point, self.act_min, self.act_max);
        match self.lut {
            Some(t) => crate::nn::activation::lut_lookup(t, y),
            None => y,
        }
    }
}

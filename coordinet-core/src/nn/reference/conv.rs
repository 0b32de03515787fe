//! Reference convolutions: one output value at a time, every tap checked against the input
//! bounds, f32 accumulated in f64.

use crate::nn::conv_params::{ConvF32Params, ConvI8Params};
use crate::nn::pack::packed_weight_index;
use crate::nn::shape::{Conv2dGeometry, ShapeError};

/// Input pixel index `(iy, ix)` of output `(oy, ox)` and tap `(ky, kx)`, or `None` in padding.
#[inline(always)]
fn tap_position(g: &Conv2dGeometry, oy: usize, ox: usize, ky: usize, kx: usize) -> Option<(usize, usize)> {
    let iy = (oy * g.stride_h + ky * g.dilation_h).checked_sub(g.pad_top)?;
    let ix = (ox * g.stride_w + kx * g.dilation_w).checked_sub(g.pad_left)?;
    (iy < g.in_h && ix < g.in_w).then_some((iy, ix))
}

/// Visits every (output index, output channel, list of (input index, weight index)) reduction.
#[inline(always)]
fn for_each_product(g: &Conv2dGeometry, oy: usize, ox: usize, o: usize, mut f: impl FnMut(usize, usize)) {
    let group = o / g.out_per_group();
    for ky in 0..g.k_h {
        for kx in 0..g.k_w {
            if let Some((iy, ix)) = tap_position(g, oy, ox, ky, kx) {
                for i in 0..g.in_per_group() {
                    let ic = group * g.in_per_group() + i;
                    f((iy * g.in_w + ix) * g.in_c + ic, packed_weight_index(g, o, ky, kx, i));
                }
            }
        }
    }
}

/// Reference f32 convolution (sums in f64, rounded once). Slice lengths: `input`
/// `g.input_len()`, `weights` `g.weight_len()` (packed), `bias` `g.out_c`, `output`
/// `g.output_len()`.
pub fn conv2d_f32(
    g: &Conv2dGeometry,
    params: &ConvF32Params<'_>,
    input: &[f32],
    weights: &[f32],
    bias: &[f32],
    output: &mut [f32],
) -> Result<(), ShapeError> {
    g.validate_operands(input.len(), weights.len(), bias.len(), output.len())?;
    params.validate(g)?;
    for oy in 0..g.out_h {
        for ox in 0..g.out_w {
            for (o, &b) in bias.iter().enumerate() {
                let idx = (oy * g.out_w + ox) * g.out_c + o;
                let mut acc = f64::from(b);
                if let Some(pb) = params.position_bias {
                    acc += f64::from(pb[idx]);
                }
                for_each_product(g, oy, ox, o, |x, w| acc += f64::from(input[x]) * f64::from(weights[w]));
                output[idx] = params.activation.apply_f64(acc) as f32;
            }
        }
    }
    Ok(())
}

/// Reference int8 convolution, semantics as documented on [`ConvI8Params`]. Slice lengths as
/// [`conv2d_f32`]; `bias` is int32.
pub fn conv2d_i8(
    g: &Conv2dGeometry,
    params: &ConvI8Params<'_>,
    input: &[i8],
    weights: &[i8],
    bias: &[i32],
    output: &mut [i8],
) -> Result<(), ShapeError> {
    g.validate_operands(input.len(), weights.len(), bias.len(), output.len())?;
    params.validate(g)?;
    for oy in 0..g.out_h {
        for ox in 0..g.out_w {
            for (o, (&b, &rq)) in bias.iter().zip(params.requant).enumerate() {
                let idx = (oy * g.out_w + ox) * g.out_c + o;
                let mut acc = b;
                if let Some(pb) = params.position_bias {
                    acc = acc.wrapping_add(pb[idx]);
                }
                let mut sum = 0i32;
                for_each_product(g, oy, ox, o, |x, w| {
                    sum += (i32::from(input[x]) - params.input_zero_point) * i32::from(weights[w]);
                });
                output[idx] = params.finish(acc.wrapping_add(sum), rq);
            }
        }
    }
    Ok(())
}

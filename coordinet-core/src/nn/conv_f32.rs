//! Optimised f32 convolution: valid tap ranges computed once per output pixel (no per-value
//! bounds tests), contiguous dot products over HWC input and OHWI weights with four partial
//! sums, and a channel-vectorised depthwise loop over HWO weights. Within a stated tolerance of
//! [`crate::nn::reference::conv2d_f32`] (which sums in f64). No scratch.

use crate::nn::conv_params::ConvF32Params;
use crate::nn::shape::{Conv2dGeometry, ShapeError, check_len, valid_taps};

/// Dot product with four independent partial sums (vectorises, bounded error growth).
#[inline(always)]
fn dot(a: &[f32], b: &[f32]) -> f32 {
    let (a4, at) = a.as_chunks::<4>();
    let (b4, bt) = b.as_chunks::<4>();
    let mut s = [0.0f32; 4];
    for (x, y) in a4.iter().zip(b4) {
        for l in 0..4 {
            s[l] += x[l] * y[l];
        }
    }
    let mut t = (s[0] + s[1]) + (s[2] + s[3]);
    for (x, y) in at.iter().zip(bt) {
        t += x * y;
    }
    t
}

/// Optimised f32 convolution. Lengths as [`crate::nn::reference::conv2d_f32`]: `input`
/// `g.input_len()`, `weights` `g.weight_len()` (packed), `bias` `g.out_c`, `output`
/// `g.output_len()`. No scratch.
pub fn conv2d_f32(
    g: &Conv2dGeometry,
    params: &ConvF32Params<'_>,
    input: &[f32],
    weights: &[f32],
    bias: &[f32],
    output: &mut [f32],
) -> Result<(), ShapeError> {
    g.validate()?;
    check_len("input", g.input_len(), input.len())?;
    check_len("weights", g.weight_len(), weights.len())?;
    check_len("bias", g.bias_len(), bias.len())?;
    check_len("output", g.output_len(), output.len())?;
    params.validate(g)?;
    let ipg = g.in_per_group();
    let opg = g.out_per_group();
    let k = g.reduction_len();
    for oy in 0..g.out_h {
        let (ky0, ky1) = valid_taps(oy, g.stride_h, g.dilation_h, g.pad_top, g.k_h, g.in_h);
        for ox in 0..g.out_w {
            let (kx0, kx1) = valid_taps(ox, g.stride_w, g.dilation_w, g.pad_left, g.k_w, g.in_w);
            let p = oy * g.out_w + ox;
            let out_px = &mut output[p * g.out_c..(p + 1) * g.out_c];
            out_px.copy_from_slice(bias);
            if let Some(pb) = params.position_bias {
                for (y, b) in out_px.iter_mut().zip(&pb[p * g.out_c..(p + 1) * g.out_c]) {
                    *y += b;
                }
            }
            for ky in ky0..ky1 {
                let iy = oy * g.stride_h + ky * g.dilation_h - g.pad_top;
                for kx in kx0..kx1 {
                    let ix = ox * g.stride_w + kx * g.dilation_w - g.pad_left;
                    let px = &input[(iy * g.in_w + ix) * g.in_c..(iy * g.in_w + ix + 1) * g.in_c];
                    let tap = ky * g.k_w + kx;
                    if g.is_depthwise() {
                        let wt = &weights[tap * g.out_c..(tap + 1) * g.out_c];
                        if opg == 1 {
                            for ((y, w), x) in out_px.iter_mut().zip(wt).zip(px) {
                                *y += w * x;
                            }
                        } else {
                            for (o, (y, w)) in out_px.iter_mut().zip(wt).enumerate() {
                                *y += w * px[o / opg];
                            }
                        }
                    } else {
                        for (o, y) in out_px.iter_mut().enumerate() {
                            let grp = o / opg;
                            let w = &weights[o * k + tap * ipg..o * k + (tap + 1) * ipg];
                            *y += dot(w, &px[grp * ipg..(grp + 1) * ipg]);
                        }
                    }
                }
            }
            for y in out_px.iter_mut() {
                *y = params.activation.apply(*y);
            }
        }
    }
    Ok(())
}

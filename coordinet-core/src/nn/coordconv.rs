//! CoordConv without materialised coordinate channels.
//!
//! A CoordConv is a convolution over `[real channels..., x, y]` where the appended channels are
//! constants: `x[iy][ix] = linspace(x_min, x_max, in_w)[ix]`, `y[iy][ix] =
//! linspace(y_min, y_max, in_h)[iy]` (default `[-1, 1]`, order `[x, y]`, as
//! `torch.linspace`). Their contribution to output `(oy, ox, o)` depends only on the position, so
//! it is precomputed once (export time) into a bias map `[out_h][out_w][out_c]`:
//!
//! `map[oy][ox][o] = sum over in-bounds taps (ky, kx) of sum_c w_coord[o][c][ky][kx] * coord_c(iy, ix)`
//!
//! Taps that fall into the padding contribute nothing, exactly as a real convolution over the
//! zero-padded concatenated input. The device then runs the plain convolution over the real
//! channels with `position_bias = Some(map)` ([`crate::nn::ConvF32Params`],
//! [`crate::nn::ConvI8Params`]). Cost: `out_h * out_w * out_c` bias values (4 bytes each) of flash
//! and one add per output, instead of `2 * k_h * k_w` MACs per output.
//!
//! int8: the map is int32 at scale `in_scale * w_scale[o]` (like the ordinary bias), computed
//! from the real (float) coordinates and coordinate weights, i.e. the coordinate channels are
//! not quantised to the input's int8 grid (more accurate than a materialised int8 CoordConv).
//! CoordConv requires `groups == 1`.

use crate::nn::pack::oihw_index;
use crate::nn::shape::{Conv2dGeometry, ShapeError, check_len, valid_taps};

/// Order of the two appended coordinate channels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum CoordOrder {
    /// `[x, y]`: x (varies along the width) first (CoordiNet / Liu et al.).
    XY,
    /// `[y, x]`.
    YX,
}

/// Definition of the coordinate channels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CoordSpec {
    /// x at column 0.
    pub x_min: f64,
    /// x at the last column.
    pub x_max: f64,
    /// y at row 0.
    pub y_min: f64,
    /// y at the last row.
    pub y_max: f64,
    /// Channel order.
    pub order: CoordOrder,
}

impl Default for CoordSpec {
    /// `linspace(-1, 1, W)`, `linspace(-1, 1, H)`, order `[x, y]`.
    fn default() -> Self {
        Self { x_min: -1.0, x_max: 1.0, y_min: -1.0, y_max: 1.0, order: CoordOrder::XY }
    }
}

/// `torch.linspace(lo, hi, n)[i]` (symmetric evaluation as PyTorch; `n == 1` gives `lo`).
pub fn linspace_at(lo: f64, hi: f64, n: usize, i: usize) -> f64 {
    if n <= 1 {
        return lo;
    }
    let step = (hi - lo) / (n - 1) as f64;
    if i < n / 2 { lo + step * i as f64 } else { hi - step * (n - 1 - i) as f64 }
}

/// Computes the map in f64, calling `emit(index, value, o)` for every output.
fn bias_map(
    g: &Conv2dGeometry,
    spec: &CoordSpec,
    coord_w: &[f32],
    mut emit: impl FnMut(usize, f64, usize),
) -> Result<(), ShapeError> {
    g.validate()?;
    if g.groups != 1 {
        return Err(ShapeError::Unsupported);
    }
    // The coordinate weights as an OIHW block with 2 input channels.
    let cg = Conv2dGeometry { in_c: 2, ..*g };
    check_len("coord_weights", g.out_c * 2 * g.k_h * g.k_w, coord_w.len())?;
    let (cx, cy) = match spec.order {
        CoordOrder::XY => (0, 1),
        CoordOrder::YX => (1, 0),
    };
    for oy in 0..g.out_h {
        let (ky0, ky1) = valid_taps(oy, g.stride_h, g.dilation_h, g.pad_top, g.k_h, g.in_h);
        for ox in 0..g.out_w {
            let (kx0, kx1) = valid_taps(ox, g.stride_w, g.dilation_w, g.pad_left, g.k_w, g.in_w);
            for o in 0..g.out_c {
                let mut acc = 0.0f64;
                for ky in ky0..ky1 {
                    let iy = oy * g.stride_h + ky * g.dilation_h - g.pad_top;
                    let yv = linspace_at(spec.y_min, spec.y_max, g.in_h, iy);
                    for kx in kx0..kx1 {
                        let ix = ox * g.stride_w + kx * g.dilation_w - g.pad_left;
                        let xv = linspace_at(spec.x_min, spec.x_max, g.in_w, ix);
                        acc += f64::from(coord_w[oihw_index(&cg, o, ky, kx, cx)]) * xv;
                        acc += f64::from(coord_w[oihw_index(&cg, o, ky, kx, cy)]) * yv;
                    }
                }
                emit((oy * g.out_w + ox) * g.out_c + o, acc, o);
            }
        }
    }
    Ok(())
}

/// Host side: the f32 bias map. `g` is the geometry of the plain convolution over the real
/// channels; `coord_w` the coordinate-channel weights in PyTorch order `[out_c][2][k_h][k_w]`
/// (`weight[:, in_c:in_c + 2]`); `out` has `g.bias_map_len()` values.
pub fn coordconv_bias_map_f32(
    g: &Conv2dGeometry,
    spec: &CoordSpec,
    coord_w: &[f32],
    out: &mut [f32],
) -> Result<(), ShapeError> {
    check_len("out", g.bias_map_len(), out.len())?;
    bias_map(g, spec, coord_w, |i, v, _| out[i] = v as f32)
}

/// Host side: the int32 bias map for an int8 convolution: `round(map / bias_scale[o])`
/// (saturated to i32), with `bias_scale[o] = in_scale * w_scale[o]` (`g.out_c` values, > 0).
pub fn coordconv_bias_map_i32(
    g: &Conv2dGeometry,
    spec: &CoordSpec,
    coord_w: &[f32],
    bias_scale: &[f32],
    out: &mut [i32],
) -> Result<(), ShapeError> {
    check_len("out", g.bias_map_len(), out.len())?;
    check_len("bias_scale", g.out_c, bias_scale.len())?;
    if !bias_scale.iter().all(|s| s.is_finite() && *s > 0.0) {
        return Err(ShapeError::BadQuantization);
    }
    bias_map(g, spec, coord_w, |i, v, o| {
        let q = libm::round(v / f64::from(bias_scale[o]));
        out[i] = q.clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i32;
    })
}

/// Host side: splits PyTorch CoordConv weights `[out_c][in_c + 2][k_h][k_w]` into the real part
/// `[out_c][in_c][k_h][k_w]` (pack it with [`crate::nn::pack_conv_weights_f32`]) and the
/// coordinate part `[out_c][2][k_h][k_w]`. `g` is the real-channel geometry (`groups == 1`).
pub fn split_coordconv_weights(
    g: &Conv2dGeometry,
    full: &[f32],
    real: &mut [f32],
    coord: &mut [f32],
) -> Result<(), ShapeError> {
    g.validate()?;
    if g.groups != 1 {
        return Err(ShapeError::Unsupported);
    }
    let taps = g.k_h * g.k_w;
    check_len("full", g.out_c * (g.in_c + 2) * taps, full.len())?;
    check_len("real", g.weight_len(), real.len())?;
    check_len("coord", g.out_c * 2 * taps, coord.len())?;
    for o in 0..g.out_c {
        let src = &full[o * (g.in_c + 2) * taps..(o + 1) * (g.in_c + 2) * taps];
        real[o * g.in_c * taps..(o + 1) * g.in_c * taps].copy_from_slice(&src[..g.in_c * taps]);
        coord[o * 2 * taps..(o + 1) * 2 * taps].copy_from_slice(&src[g.in_c * taps..]);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use crate::nn::ConvF32Params;
    use crate::nn::pack::pack_conv_weights_f32;
    use crate::nn::reference::conv2d_f32;

    #[test]
    fn linspace_matches_torch() {
        assert_eq!(linspace_at(-1.0, 1.0, 5, 0), -1.0);
        assert_eq!(linspace_at(-1.0, 1.0, 5, 2), 0.0);
        assert_eq!(linspace_at(-1.0, 1.0, 5, 4), 1.0);
        assert_eq!(linspace_at(-1.0, 1.0, 1, 0), -1.0);
    }

    /// The bias-map CoordConv equals a real convolution over the materialised concatenation.
    fn check_equivalence(g: Conv2dGeometry, spec: CoordSpec) {
        let gc = Conv2dGeometry { in_c: g.in_c + 2, ..g };
        let taps = g.k_h * g.k_w;
        let full: std::vec::Vec<f32> =
            (0..g.out_c * (g.in_c + 2) * taps).map(|i| ((i * 37 % 23) as f32 - 11.0) / 7.0).collect();
        let input: std::vec::Vec<f32> = (0..g.input_len()).map(|i| ((i * 13 % 17) as f32 - 8.0) / 5.0).collect();
        let bias: std::vec::Vec<f32> = (0..g.out_c).map(|o| o as f32 * 0.25).collect();
        // Materialised.
        let mut cat = std::vec![0f32; gc.input_len()];
        for iy in 0..g.in_h {
            for ix in 0..g.in_w {
                let p = iy * g.in_w + ix;
                cat[p * gc.in_c..p * gc.in_c + g.in_c].copy_from_slice(&input[p * g.in_c..(p + 1) * g.in_c]);
                let xv = linspace_at(spec.x_min, spec.x_max, g.in_w, ix) as f32;
                let yv = linspace_at(spec.y_min, spec.y_max, g.in_h, iy) as f32;
                let (a, b) = if spec.order == CoordOrder::XY { (xv, yv) } else { (yv, xv) };
                cat[p * gc.in_c + g.in_c] = a;
                cat[p * gc.in_c + g.in_c + 1] = b;
            }
        }
        let mut packed_full = std::vec![0f32; gc.weight_len()];
        pack_conv_weights_f32(&gc, &full, &mut packed_full).unwrap();
        let mut want = std::vec![0f32; g.output_len()];
        conv2d_f32(&gc, &ConvF32Params::PLAIN, &cat, &packed_full, &bias, &mut want).unwrap();
        // Bias map.
        let mut real = std::vec![0f32; g.weight_len()];
        let mut coord = std::vec![0f32; g.out_c * 2 * taps];
        split_coordconv_weights(&g, &full, &mut real, &mut coord).unwrap();
        let mut packed = std::vec![0f32; g.weight_len()];
        pack_conv_weights_f32(&g, &real, &mut packed).unwrap();
        let mut map = std::vec![0f32; g.bias_map_len()];
        coordconv_bias_map_f32(&g, &spec, &coord, &mut map).unwrap();
        let mut got = std::vec![0f32; g.output_len()];
        let params = ConvF32Params { position_bias: Some(&map), ..ConvF32Params::PLAIN };
        conv2d_f32(&g, &params, &input, &packed, &bias, &mut got).unwrap();
        for (a, b) in got.iter().zip(&want) {
            assert!((a - b).abs() <= 1e-5 * (1.0 + b.abs()), "{a} vs {b}");
        }
    }

    #[test]
    fn bias_map_equals_materialised_coordconv() {
        check_equivalence(Conv2dGeometry::simple(5, 7, 3, 4, 3, 1, 1), CoordSpec::default());
        check_equivalence(Conv2dGeometry::simple(6, 5, 2, 3, 3, 2, 1), CoordSpec::default());
        let mut g = Conv2dGeometry::simple(9, 8, 1, 2, 3, 1, 2);
        g.dilation_h = 2;
        g.dilation_w = 2;
        g.out_h = 9;
        g.out_w = 8;
        check_equivalence(g, CoordSpec { x_min: 0.0, x_max: 1.0, y_min: 0.0, y_max: 2.0, order: CoordOrder::YX });
        check_equivalence(Conv2dGeometry::simple(1, 1, 1, 1, 1, 1, 0), CoordSpec::default());
    }

    #[test]
    fn int8_bias_map_scales() {
        let g = Conv2dGeometry::simple(1, 2, 1, 1, 1, 1, 0);
        // x weight 1, y weight 0: map = x = [-1, 1] / scale 0.5 = [-2, 2]
        let mut out = [0i32; 2];
        coordconv_bias_map_i32(&g, &CoordSpec::default(), &[1.0, 0.0], &[0.5], &mut out).unwrap();
        assert_eq!(out, [-2, 2]);
        assert!(
            coordconv_bias_map_i32(&g.with_groups(1), &CoordSpec::default(), &[1.0, 0.0], &[0.0], &mut out).is_err()
        );
    }
}

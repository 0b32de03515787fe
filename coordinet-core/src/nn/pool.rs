//! Pooling: max, average and global average, f32 and int8.
//!
//! Padding semantics (PyTorch): max pooling ignores padded positions; average pooling divides by
//! the full window `k_h * k_w` when `count_include_pad` (padded positions count as zeros,
//! PyTorch's default) and by the number of in-bounds positions otherwise. int8 average pooling
//! keeps the input quantisation (as TFLite): `y = zp + round(sum(x - zp) / count)`, rounding half
//! away from zero in integer arithmetic (a padded zero is `x = zp`).

use crate::nn::activation::QuantParams;
use crate::nn::requant::Requant;
use crate::nn::shape::{PoolGeometry, ShapeError, check_len, elements, valid_taps};
use core::num::NonZeroUsize;

fn check(g: &PoolGeometry, input: usize, output: usize) -> Result<(), ShapeError> {
    g.validate()?;
    check_len("input", g.input_len(), input)?;
    check_len("output", g.output_len(), output)
}

/// The error of an index outside a slice whose length was checked (so never returned for a
/// validated geometry; it replaces the bounds-check panic).
fn out_of_range(what: &'static str, expected: usize, actual: usize) -> ShapeError {
    ShapeError::LengthMismatch { what, expected, actual }
}

/// Calls `f(out_index_base, in_pixel_indices)` style: for every output pixel, the in-bounds
/// window rows `[y0, y1)` and columns `[x0, x1)`; stops at the first error of `f`.
#[inline(always)]
fn windows(
    g: &PoolGeometry,
    mut f: impl FnMut(usize, (usize, usize), (usize, usize)) -> Result<(), ShapeError>,
) -> Result<(), ShapeError> {
    for oy in 0..g.out_h {
        let (ty0, ty1) = valid_taps(oy, g.stride_h, 1, g.pad_top, g.k_h, g.in_h);
        let y0 = oy * g.stride_h + ty0 - g.pad_top;
        let y1 = oy * g.stride_h + ty1 - g.pad_top;
        for ox in 0..g.out_w {
            let (tx0, tx1) = valid_taps(ox, g.stride_w, 1, g.pad_left, g.k_w, g.in_w);
            let x0 = ox * g.stride_w + tx0 - g.pad_left;
            let x1 = ox * g.stride_w + tx1 - g.pad_left;
            f((oy * g.out_w + ox) * g.channels, (y0, y1), (x0, x1))?;
        }
    }
    Ok(())
}

/// Max pooling over `T`. With `SELECT`, each update stores `v` or the kept value back (the same
/// values: a select, which LLVM vectorises into compare-and-blend); without, it stores only when
/// `v` wins (a conditional store, which LLVM leaves as a compare and a branch per lane). The
/// host's f32 pooling selects (ResNet-18's stem pooling took 2 ms of 20 with branches); the
/// embedded targets and int8 keep the branches (their code does not change).
fn max_pool<T: Copy + PartialOrd, const SELECT: bool>(
    g: &PoolGeometry,
    input: &[T],
    output: &mut [T],
) -> Result<(), ShapeError> {
    check(g, input.len(), output.len())?;
    let (n_in, n_out, c) = (input.len(), output.len(), g.channels);
    let row = |y: usize, x: usize| {
        let at = (y * g.in_w + x) * c;
        input.get(at..at + c).ok_or(out_of_range("input", g.input_len(), n_in))
    };
    windows(g, |base, (y0, y1), (x0, x1)| {
        let out = output.get_mut(base..base + c).ok_or(out_of_range("output", g.output_len(), n_out))?;
        // The first tap's pixel, then every tap in (y, x) order, channels innermost (contiguous
        // rows, so the compiler can vectorise the update).
        for (o, &v) in out.iter_mut().zip(row(y0, x0)?) {
            *o = v;
        }
        for y in y0..y1 {
            for x in x0..x1 {
                for (o, &v) in out.iter_mut().zip(row(y, x)?) {
                    // NaN propagates as in PyTorch (a NaN is never replaced).
                    let wins = v > *o || v.partial_cmp(&v).is_none();
                    if SELECT {
                        *o = if wins { v } else { *o };
                    } else if wins {
                        *o = v;
                    }
                }
            }
        }
        Ok(())
    })
}

/// Max pooling, f32. Lengths: `input` `g.input_len()`, `output` `g.output_len()`.
pub fn max_pool_f32(g: &PoolGeometry, input: &[f32], output: &mut [f32]) -> Result<(), ShapeError> {
    max_pool::<f32, { cfg!(all(feature = "std", target_arch = "x86_64")) }>(g, input, output)
}

/// Max pooling, int8 (output quantisation = input quantisation). Lengths as [`max_pool_f32`].
pub fn max_pool_i8(g: &PoolGeometry, input: &[i8], output: &mut [i8]) -> Result<(), ShapeError> {
    max_pool::<i8, false>(g, input, output)
}

fn window_count(g: &PoolGeometry, count_include_pad: bool, y: (usize, usize), x: (usize, usize)) -> usize {
    if count_include_pad { g.k_h * g.k_w } else { (y.1 - y.0) * (x.1 - x.0) }
}

/// Average pooling, f32 (sums in f64). Lengths as [`max_pool_f32`].
pub fn avg_pool_f32(
    g: &PoolGeometry,
    count_include_pad: bool,
    input: &[f32],
    output: &mut [f32],
) -> Result<(), ShapeError> {
    check(g, input.len(), output.len())?;
    let (n_in, n_out) = (input.len(), output.len());
    let at = |i: usize| input.get(i).copied().ok_or(out_of_range("input", g.input_len(), n_in));
    windows(g, |base, y, x| {
        let n = window_count(g, count_include_pad, y, x) as f64;
        let out = output.get_mut(base..base + g.channels).ok_or(out_of_range("output", g.output_len(), n_out))?;
        for (c, o) in out.iter_mut().enumerate() {
            let mut s = 0.0f64;
            for yy in y.0..y.1 {
                for xx in x.0..x.1 {
                    s += f64::from(at((yy * g.in_w + xx) * g.channels + c)?);
                }
            }
            *o = (s / n) as f32;
        }
        Ok(())
    })
}

/// Average pooling, int8, quantisation kept; `zero_point` is the tensor's zero point. Lengths
/// as [`max_pool_f32`].
pub fn avg_pool_i8(
    g: &PoolGeometry,
    count_include_pad: bool,
    zero_point: i32,
    input: &[i8],
    output: &mut [i8],
) -> Result<(), ShapeError> {
    check(g, input.len(), output.len())?;
    if !(-128..=127).contains(&zero_point) {
        return Err(ShapeError::BadQuantization);
    }
    // A window has at most MAX_DIM^2 elements of |x - zp| <= 255: use i64 to stay exact.
    let (n_in, n_out) = (input.len(), output.len());
    let at = |i: usize| input.get(i).copied().ok_or(out_of_range("input", g.input_len(), n_in));
    windows(g, |base, y, x| {
        // A window overlaps the input (validated), so `n >= 1`.
        let n = window_count(g, count_include_pad, y, x) as i64;
        let out = output.get_mut(base..base + g.channels).ok_or(out_of_range("output", g.output_len(), n_out))?;
        for (c, o) in out.iter_mut().enumerate() {
            let mut s = 0i64;
            for yy in y.0..y.1 {
                for xx in x.0..x.1 {
                    s += i64::from(at((yy * g.in_w + xx) * g.channels + c)?) - i64::from(zero_point);
                }
            }
            let q = if s >= 0 { (s + n / 2).checked_div(n) } else { (s - n / 2).checked_div(n) };
            let q = q.ok_or(ShapeError::ZeroDimension)?;
            *o = (q + i64::from(zero_point)).clamp(-128, 127) as i8;
        }
        Ok(())
    })
}

/// Validates a global pooling shape: `positions = h * w`, `channels`; returns the (non-zero)
/// channel count.
fn check_global(positions: usize, channels: usize, input: usize, output: usize) -> Result<NonZeroUsize, ShapeError> {
    elements(&[positions, channels])?;
    check_len("input", positions * channels, input)?;
    check_len("output", channels, output)?;
    NonZeroUsize::new(channels).ok_or(ShapeError::ZeroDimension)
}

/// Global average pooling, f32: `[positions, channels] -> [channels]` (sums in f64).
pub fn global_avg_pool_f32(
    positions: usize,
    channels: usize,
    input: &[f32],
    output: &mut [f32],
) -> Result<(), ShapeError> {
    let step = check_global(positions, channels, input.len(), output.len())?;
    let n_in = input.len();
    for (c, out) in output.iter_mut().enumerate() {
        // Channel `c < channels` of every position: `input[p * channels + c]`, `p < positions`.
        let column = input.get(c..).ok_or(out_of_range("input", positions * channels, n_in))?;
        let s: f64 = column.iter().step_by(step.get()).map(|&x| f64::from(x)).sum();
        *out = (s / positions as f64) as f32;
    }
    Ok(())
}

/// Global average pooling of an int8 tensor into f32 (the dequantising head of an int8 model):
/// `out[c] = scale * (sum(x - zp) / positions)`.
pub fn global_avg_pool_i8_to_f32(
    positions: usize,
    channels: usize,
    quant: QuantParams,
    input: &[i8],
    output: &mut [f32],
) -> Result<(), ShapeError> {
    let step = check_global(positions, channels, input.len(), output.len())?;
    quant.validate()?;
    let n_in = input.len();
    for (c, out) in output.iter_mut().enumerate() {
        // `input[p * channels + c]` for `p < positions`, as in `global_avg_pool_f32`.
        let column = input.get(c..).ok_or(out_of_range("input", positions * channels, n_in))?;
        let s: i64 = column.iter().step_by(step.get()).map(|&x| i64::from(x) - i64::from(quant.zero_point)).sum();
        *out = (f64::from(quant.scale) * s as f64 / positions as f64) as f32;
    }
    Ok(())
}

/// Global average pooling int8 -> int8, integer only:
/// `out[c] = clamp(zp_out + requant.apply(sum(x - zp_in)), -128, 127)` with `requant` the
/// multiplier `in_scale / (out_scale * positions)` (TFLite's quantised mean). `positions` is at
/// most 2^23 so the sum (|x - zp| <= 255) stays exact in i32.
pub fn global_avg_pool_i8(
    positions: usize,
    channels: usize,
    input_zero_point: i32,
    output_zero_point: i32,
    requant: Requant,
    input: &[i8],
    output: &mut [i8],
) -> Result<(), ShapeError> {
    let step = check_global(positions, channels, input.len(), output.len())?;
    if positions > (1 << 23)
        || !(-128..=127).contains(&input_zero_point)
        || !(-128..=127).contains(&output_zero_point)
        || !requant.is_valid()
    {
        return Err(ShapeError::BadQuantization);
    }
    let n_in = input.len();
    for (c, out) in output.iter_mut().enumerate() {
        // `input[p * channels + c]` for `p < positions`, as in `global_avg_pool_f32`.
        let column = input.get(c..).ok_or(out_of_range("input", positions * channels, n_in))?;
        let s: i32 = column.iter().step_by(step.get()).map(|&x| i32::from(x) - input_zero_point).sum();
        *out = crate::nn::requant::requantize_to_i8(s, requant, output_zero_point, -128, 127);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    extern crate std;

    use super::*;

    #[test]
    fn max_and_avg_pool_small() {
        // 1 channel 3x3, 2x2 window stride 1 pad 0
        let g = PoolGeometry::simple(3, 3, 1, 2, 1, 0);
        let x = [1.0f32, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0];
        let mut y = [0.0f32; 4];
        max_pool_f32(&g, &x, &mut y).unwrap();
        assert_eq!(y, [5.0, 6.0, 8.0, 9.0]);
        avg_pool_f32(&g, true, &x, &mut y).unwrap();
        assert_eq!(y, [3.0, 4.0, 6.0, 7.0]);
        // padding 1, 3x3 window stride 2: corners see 4 inputs
        let g = PoolGeometry::simple(3, 3, 1, 3, 2, 1);
        avg_pool_f32(&g, true, &x, &mut y).unwrap();
        assert_eq!(y[0], 12.0 / 9.0);
        avg_pool_f32(&g, false, &x, &mut y).unwrap();
        assert_eq!(y[0], 3.0);
        max_pool_f32(&g, &x, &mut y).unwrap();
        assert_eq!(y, [5.0, 6.0, 8.0, 9.0]);
    }

    /// The select form of the max pooling gives the branch form's bits, NaNs (propagated),
    /// signed zeros and infinities included, over windows with and without padding.
    #[test]
    fn max_pool_select_equals_branch() {
        let mut rng = crate::nn::test_support::Xorshift::new(11);
        let specials = [f32::NAN, -f32::NAN, 0.0, -0.0, f32::INFINITY, f32::NEG_INFINITY, 1.0, -1.0];
        for (h, w, c, k, stride, pad) in
            [(7, 9, 5, 3, 2, 1), (4, 4, 17, 2, 1, 0), (5, 6, 3, 3, 1, 1), (8, 3, 8, 3, 3, 1)]
        {
            let g = PoolGeometry::simple(h, w, c, k, stride, pad);
            let x: std::vec::Vec<f32> = (0..g.input_len())
                .map(|_| match rng.next_u64() % 4 {
                    0 => specials[(rng.next_u64() % 8) as usize],
                    _ => (rng.next_u64() >> 40) as f32 / (1u64 << 23) as f32 - 1.0,
                })
                .collect();
            let (mut a, mut b) = (std::vec![1f32; g.output_len()], std::vec![2f32; g.output_len()]);
            max_pool::<f32, true>(&g, &x, &mut a).unwrap();
            max_pool::<f32, false>(&g, &x, &mut b).unwrap();
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<std::vec::Vec<_>>();
            assert_eq!(bits(&a), bits(&b), "{g:?}");
        }
    }

    #[test]
    fn int8_avg_pool_golden() {
        let g = PoolGeometry::simple(3, 3, 1, 3, 2, 1);
        let x = [-128i8, -100, 0, 5, 7, 127, -1, 2, 3];
        let mut y = [0i8; 4];
        avg_pool_i8(&g, true, -3, &x, &mut y).unwrap();
        assert_eq!(y, [-26, 2, 0, 14]);
        avg_pool_i8(&g, false, -3, &x, &mut y).unwrap();
        assert_eq!(y, [-54, 9, 3, 35]);
        max_pool_i8(&g, &x, &mut y).unwrap();
        assert_eq!(y, [7, 127, 7, 127]);
    }

    #[test]
    fn global_pools() {
        let x = [1i8, 10, 3, -10, 5, 20];
        let mut y = [0f32; 2];
        global_avg_pool_i8_to_f32(3, 2, QuantParams { scale: 0.5, zero_point: 1 }, &x, &mut y).unwrap();
        assert_eq!(y[0], 1.0);
        assert!((y[1] - 17.0 / 6.0).abs() < 1e-6);
        let mut q = [0i8; 2];
        global_avg_pool_i8(3, 2, 1, 0, Requant::from_real(1.0 / 3.0).unwrap(), &x, &mut q).unwrap();
        assert_eq!(q, [2, 6]);
        let mut f = [0f32; 2];
        global_avg_pool_f32(3, 2, &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0], &mut f).unwrap();
        assert_eq!(f, [3.0, 4.0]);
        assert!(global_avg_pool_f32(3, 2, &[1.0], &mut f).is_err());
    }
}

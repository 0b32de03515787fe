//! Shapes and geometries of the kernels, validated once.
//!
//! Every kernel takes a small `Copy` geometry struct from here. The blob parser calls
//! `validate()` once per op; after that a kernel given that geometry and slices of the lengths
//! the geometry's `*_len()` methods state cannot index out of bounds, overflow or panic. Kernels
//! still re-check slice lengths (a handful of comparisons per call) and return
//! [`ShapeError::LengthMismatch`] instead of panicking if the caller got them wrong.
//!
//! Limits (checked by `validate`): every dimension is at least 1 and at most [`MAX_DIM`], every
//! tensor has at most [`MAX_ELEMENTS`] elements, and a convolution reduces over at most
//! [`MAX_REDUCTION`] products per output, which keeps every int8 accumulator (|x - zp| <= 255,
//! |w| <= 128) inside `i32` with room for the bias.

use core::fmt;
use core::num::NonZeroUsize;

/// Largest accepted size of any single dimension.
pub const MAX_DIM: usize = 65_535;
/// Largest accepted number of elements of any tensor (activation, weights, bias map).
pub const MAX_ELEMENTS: usize = 1 << 28;
/// Largest accepted reduction length `k_h * k_w * in_c / groups` of a convolution (keeps the int8
/// accumulator, at most 255 * 128 * 65 536 < 2^31, exact in `i32`).
pub const MAX_REDUCTION: usize = 65_536;

/// Why a geometry or a slice handed to a kernel was rejected.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum ShapeError {
    /// A dimension, stride, dilation or group count is zero.
    ZeroDimension,
    /// A dimension exceeds [`MAX_DIM`] or a tensor exceeds [`MAX_ELEMENTS`].
    TooLarge,
    /// The reduction length of a convolution exceeds [`MAX_REDUCTION`].
    ReductionTooLong,
    /// `groups` does not divide both `in_c` and `out_c`.
    GroupsMismatch,
    /// The stated output height or width is not the one the input, kernel, stride, padding and
    /// dilation produce (floor rounding, as PyTorch with `ceil_mode=False`).
    OutputSizeMismatch,
    /// A pooling padding is not smaller than the kernel (some window would see no input).
    PaddingTooLarge,
    /// A channel range (slice, concat, CWAP channel) lies outside its tensor.
    ChannelOutOfRange,
    /// An operation needs a geometry it does not support (e.g. CoordConv with `groups > 1`).
    Unsupported,
    /// A quantisation parameter is out of range (zero point outside int8, shift outside
    /// [-31, 30], negative multiplier, `act_min > act_max`).
    BadQuantization,
    /// An f32 input or result is NaN or infinite where a finite value is required.
    NonFinite,
    /// A slice handed to a kernel does not have the length the geometry states.
    LengthMismatch {
        /// Which argument.
        what: &'static str,
        /// Length the geometry requires.
        expected: usize,
        /// Length given.
        actual: usize,
    },
}

impl fmt::Display for ShapeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::ZeroDimension => f.write_str("a dimension, stride, dilation or group count is zero"),
            Self::TooLarge => f.write_str("a dimension or tensor exceeds the supported size"),
            Self::ReductionTooLong => f.write_str("convolution reduction length exceeds 65536"),
            Self::GroupsMismatch => f.write_str("groups does not divide the channel counts"),
            Self::OutputSizeMismatch => f.write_str("output size inconsistent with input, kernel, stride and padding"),
            Self::PaddingTooLarge => f.write_str("pooling padding not smaller than the kernel"),
            Self::ChannelOutOfRange => f.write_str("channel range outside the tensor"),
            Self::Unsupported => f.write_str("geometry not supported by this operation"),
            Self::BadQuantization => f.write_str("quantisation parameter out of range"),
            Self::NonFinite => f.write_str("non-finite value"),
            Self::LengthMismatch { what, expected, actual } => {
                write!(f, "slice `{what}` has length {actual}, expected {expected}")
            }
        }
    }
}

impl core::error::Error for ShapeError {}

/// Returns `Err(LengthMismatch)` unless `actual == expected`.
pub(crate) fn check_len(what: &'static str, expected: usize, actual: usize) -> Result<(), ShapeError> {
    if expected == actual { Ok(()) } else { Err(ShapeError::LengthMismatch { what, expected, actual }) }
}

/// `a * b * c` with the [`MAX_ELEMENTS`] limit.
pub(crate) fn elements(dims: &[usize]) -> Result<usize, ShapeError> {
    let mut n: usize = 1;
    for &d in dims {
        if d == 0 {
            return Err(ShapeError::ZeroDimension);
        }
        if d > MAX_DIM {
            return Err(ShapeError::TooLarge);
        }
        n = n.checked_mul(d).ok_or(ShapeError::TooLarge)?;
        if n > MAX_ELEMENTS {
            return Err(ShapeError::TooLarge);
        }
    }
    Ok(n)
}

/// Output size of a sliding window along one axis, floor rounding (PyTorch `ceil_mode=False`):
/// `(in + pad_lo + pad_hi - dilation * (k - 1) - 1) / stride + 1`, or `None` if the window does
/// not fit at all.
pub fn window_output_size(
    input: usize,
    kernel: usize,
    stride: usize,
    dilation: usize,
    pad_lo: usize,
    pad_hi: usize,
) -> Option<usize> {
    let padded = input.checked_add(pad_lo)?.checked_add(pad_hi)?;
    let extent = dilation.checked_mul(kernel.checked_sub(1)?)?.checked_add(1)?;
    let span = padded.checked_sub(extent)?;
    Some(span / stride.max(1) + 1)
}

/// The window of a sliding op (convolution, max and average pooling): kernel size, stride and
/// padding, as the blob records it. [`Conv2dGeometry::from_window`] and
/// [`PoolGeometry::from_window`] turn it into a kernel geometry.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Window {
    /// Kernel `[h, w]`.
    pub kernel: [usize; 2],
    /// Stride `[h, w]`.
    pub stride: [usize; 2],
    /// Padding `[top, left, bottom, right]`.
    pub pad: [usize; 4],
}

impl Window {
    /// Square kernel `k`, stride `s`, symmetric padding `p`.
    pub fn new(k: usize, s: usize, p: usize) -> Self {
        Window { kernel: [k, k], stride: [s, s], pad: [p; 4] }
    }

    /// The `[out_h, out_w]` this window produces over an `[in_h, in_w]` input with dilation
    /// `[h, w]` ([`window_output_size`] per axis), 0 along an axis where it does not fit (which
    /// `validate` then rejects).
    pub fn output_size(&self, [in_h, in_w]: [usize; 2], [dilation_h, dilation_w]: [usize; 2]) -> [usize; 2] {
        let Window { kernel: [k_h, k_w], stride: [s_h, s_w], pad: [top, left, bottom, right] } = *self;
        [
            window_output_size(in_h, k_h, s_h, dilation_h, top, bottom).unwrap_or(0),
            window_output_size(in_w, k_w, s_w, dilation_w, left, right).unwrap_or(0),
        ]
    }
}

/// Geometry of a 2-D convolution over an HWC (NHWC, batch 1) tensor.
///
/// Input `[in_h, in_w, in_c]`, output `[out_h, out_w, out_c]`, `groups` groups of
/// `in_c / groups` input and `out_c / groups` output channels (depthwise: `groups == in_c`).
/// Weights are in the packed layout of [`crate::nn::pack`]: OHWI `[out_c][k_h][k_w][in_c/groups]`,
/// or HWO `[k_h][k_w][out_c]` when `in_c / groups == 1` (depthwise and its channel multipliers).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Conv2dGeometry {
    /// Input height.
    pub in_h: usize,
    /// Input width.
    pub in_w: usize,
    /// Input channels.
    pub in_c: usize,
    /// Output height.
    pub out_h: usize,
    /// Output width.
    pub out_w: usize,
    /// Output channels.
    pub out_c: usize,
    /// Kernel height.
    pub k_h: usize,
    /// Kernel width.
    pub k_w: usize,
    /// Vertical stride.
    pub stride_h: usize,
    /// Horizontal stride.
    pub stride_w: usize,
    /// Zero rows added above the input.
    pub pad_top: usize,
    /// Zero columns added left of the input.
    pub pad_left: usize,
    /// Zero rows added below the input.
    pub pad_bottom: usize,
    /// Zero columns added right of the input.
    pub pad_right: usize,
    /// Vertical dilation (1 = dense).
    pub dilation_h: usize,
    /// Horizontal dilation (1 = dense).
    pub dilation_w: usize,
    /// Number of groups (1 = dense, `in_c` = depthwise).
    pub groups: usize,
}

impl Conv2dGeometry {
    /// A dense (groups 1, dilation 1) convolution with symmetric padding `pad`, output size
    /// derived from the input (floor rounding). Does not validate; call [`Self::validate`].
    // Written out rather than through `from_window`: that form compiles differently in the set-up
    // of `coordinet-fw`'s kernel_bench and would move its executed-instruction counts.
    pub fn simple(in_h: usize, in_w: usize, in_c: usize, out_c: usize, k: usize, stride: usize, pad: usize) -> Self {
        let out = |i| window_output_size(i, k, stride, 1, pad, pad).unwrap_or(0);
        Self {
            in_h,
            in_w,
            in_c,
            out_h: out(in_h),
            out_w: out(in_w),
            out_c,
            k_h: k,
            k_w: k,
            stride_h: stride,
            stride_w: stride,
            pad_top: pad,
            pad_left: pad,
            pad_bottom: pad,
            pad_right: pad,
            dilation_h: 1,
            dilation_w: 1,
            groups: 1,
        }
    }

    /// The convolution of `window` with dilation `[h, w]` and `groups` groups from an
    /// `[in_h, in_w, in_c]` input to an `[out_h, out_w, out_c]` output. Does not validate; call
    /// [`Self::validate`].
    pub fn from_window(
        [in_h, in_w, in_c]: [usize; 3],
        [out_h, out_w, out_c]: [usize; 3],
        window: Window,
        [dilation_h, dilation_w]: [usize; 2],
        groups: usize,
    ) -> Self {
        let Window {
            kernel: [k_h, k_w],
            stride: [stride_h, stride_w],
            pad: [pad_top, pad_left, pad_bottom, pad_right],
        } = window;
        Self {
            in_h,
            in_w,
            in_c,
            out_h,
            out_w,
            out_c,
            k_h,
            k_w,
            stride_h,
            stride_w,
            pad_top,
            pad_left,
            pad_bottom,
            pad_right,
            dilation_h,
            dilation_w,
            groups,
        }
    }

    /// The same geometry with `groups` groups.
    pub fn with_groups(mut self, groups: usize) -> Self {
        self.groups = groups;
        self
    }

    /// Checks every invariant the kernels rely on.
    pub fn validate(&self) -> Result<(), ShapeError> {
        let g = self;
        for v in [g.k_h, g.k_w, g.stride_h, g.stride_w, g.dilation_h, g.dilation_w, g.groups] {
            if v == 0 {
                return Err(ShapeError::ZeroDimension);
            }
            if v > MAX_DIM {
                return Err(ShapeError::TooLarge);
            }
        }
        for v in [g.pad_top, g.pad_left, g.pad_bottom, g.pad_right] {
            if v > MAX_DIM {
                return Err(ShapeError::TooLarge);
            }
        }
        elements(&[g.in_h, g.in_w, g.in_c])?;
        elements(&[g.out_h, g.out_w, g.out_c])?;
        if !g.in_c.is_multiple_of(g.groups) || !g.out_c.is_multiple_of(g.groups) {
            return Err(ShapeError::GroupsMismatch);
        }
        // `groups` is non-zero (checked above); `checked_div` states it without a panic path.
        let in_per_group = g.in_c.checked_div(g.groups).ok_or(ShapeError::ZeroDimension)?;
        let red = elements(&[g.k_h, g.k_w, in_per_group])?;
        if red > MAX_REDUCTION {
            return Err(ShapeError::ReductionTooLong);
        }
        elements(&[g.out_c, red])?;
        let oh = window_output_size(g.in_h, g.k_h, g.stride_h, g.dilation_h, g.pad_top, g.pad_bottom);
        let ow = window_output_size(g.in_w, g.k_w, g.stride_w, g.dilation_w, g.pad_left, g.pad_right);
        if oh != Some(g.out_h) || ow != Some(g.out_w) {
            return Err(ShapeError::OutputSizeMismatch);
        }
        Ok(())
    }

    /// [`Self::validate`], then the lengths of a convolution's slices against the geometry:
    /// `input` [`Self::input_len`], `weights` [`Self::weight_len`], `bias` [`Self::bias_len`],
    /// `output` [`Self::output_len`] (the check every convolution entry point starts with).
    pub(crate) fn validate_operands(
        &self,
        input: usize,
        weights: usize,
        bias: usize,
        output: usize,
    ) -> Result<(), ShapeError> {
        self.validate()?;
        check_len("input", self.input_len(), input)?;
        check_len("weights", self.weight_len(), weights)?;
        check_len("bias", self.bias_len(), bias)?;
        check_len("output", self.output_len(), output)
    }

    /// Input channels per group.
    pub fn in_per_group(&self) -> usize {
        self.in_c / self.groups.max(1)
    }

    /// Output channels per group.
    pub fn out_per_group(&self) -> usize {
        self.out_c / self.groups.max(1)
    }

    /// Products summed per output value: `k_h * k_w * in_c / groups`.
    pub fn reduction_len(&self) -> usize {
        self.k_h * self.k_w * self.in_per_group()
    }

    /// Length of the input slice: `in_h * in_w * in_c`.
    pub fn input_len(&self) -> usize {
        self.in_h * self.in_w * self.in_c
    }

    /// Length of the output slice: `out_h * out_w * out_c`.
    pub fn output_len(&self) -> usize {
        self.out_h * self.out_w * self.out_c
    }

    /// Length of the packed weight slice: `out_c * k_h * k_w * in_c / groups`.
    pub fn weight_len(&self) -> usize {
        self.out_c * self.reduction_len()
    }

    /// Length of the bias slice: `out_c`.
    pub fn bias_len(&self) -> usize {
        self.out_c
    }

    /// Length of a position-dependent bias map (CoordConv): `out_h * out_w * out_c`.
    pub fn bias_map_len(&self) -> usize {
        self.output_len()
    }

    /// `true` when each group has exactly one input channel (depthwise, possibly with a channel
    /// multiplier); such weights are packed HWO.
    pub fn is_depthwise(&self) -> bool {
        self.in_per_group() == 1
    }

    /// `true` for a 1x1, stride-1, unpadded, dense convolution (a matrix product).
    pub fn is_pointwise(&self) -> bool {
        self.k_h == 1
            && self.k_w == 1
            && self.stride_h == 1
            && self.stride_w == 1
            && self.pad_top == 0
            && self.pad_left == 0
            && self.pad_bottom == 0
            && self.pad_right == 0
            && self.groups == 1
    }
}

/// Geometry of a max or average pooling window over an HWC tensor (channels unchanged).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct PoolGeometry {
    /// Input height.
    pub in_h: usize,
    /// Input width.
    pub in_w: usize,
    /// Channels (input and output).
    pub channels: usize,
    /// Output height.
    pub out_h: usize,
    /// Output width.
    pub out_w: usize,
    /// Window height.
    pub k_h: usize,
    /// Window width.
    pub k_w: usize,
    /// Vertical stride.
    pub stride_h: usize,
    /// Horizontal stride.
    pub stride_w: usize,
    /// Padding rows above.
    pub pad_top: usize,
    /// Padding columns left.
    pub pad_left: usize,
    /// Padding rows below.
    pub pad_bottom: usize,
    /// Padding columns right.
    pub pad_right: usize,
}

impl PoolGeometry {
    /// A square window with symmetric padding, output size derived (floor rounding). Does not
    /// validate.
    pub fn simple(in_h: usize, in_w: usize, channels: usize, k: usize, stride: usize, pad: usize) -> Self {
        let window = Window::new(k, stride, pad);
        Self::from_window([in_h, in_w, channels], window.output_size([in_h, in_w], [1, 1]), window)
    }

    /// Pooling `window` over an `[in_h, in_w, channels]` input to an `[out_h, out_w]` output.
    /// Does not validate.
    pub fn from_window([in_h, in_w, channels]: [usize; 3], [out_h, out_w]: [usize; 2], window: Window) -> Self {
        Self {
            in_h,
            in_w,
            channels,
            out_h,
            out_w,
            k_h: window.kernel[0],
            k_w: window.kernel[1],
            stride_h: window.stride[0],
            stride_w: window.stride[1],
            pad_top: window.pad[0],
            pad_left: window.pad[1],
            pad_bottom: window.pad[2],
            pad_right: window.pad[3],
        }
    }

    /// Checks every invariant: sizes, floor-rounded output size and every padding smaller than
    /// the window (so every window overlaps the input).
    pub fn validate(&self) -> Result<(), ShapeError> {
        let g = self;
        for v in [g.k_h, g.k_w, g.stride_h, g.stride_w] {
            if v == 0 {
                return Err(ShapeError::ZeroDimension);
            }
            if v > MAX_DIM {
                return Err(ShapeError::TooLarge);
            }
        }
        elements(&[g.in_h, g.in_w, g.channels])?;
        elements(&[g.out_h, g.out_w, g.channels])?;
        if g.pad_top >= g.k_h || g.pad_bottom >= g.k_h || g.pad_left >= g.k_w || g.pad_right >= g.k_w {
            return Err(ShapeError::PaddingTooLarge);
        }
        let oh = window_output_size(g.in_h, g.k_h, g.stride_h, 1, g.pad_top, g.pad_bottom);
        let ow = window_output_size(g.in_w, g.k_w, g.stride_w, 1, g.pad_left, g.pad_right);
        if oh != Some(g.out_h) || ow != Some(g.out_w) {
            return Err(ShapeError::OutputSizeMismatch);
        }
        Ok(())
    }

    /// Length of the input slice: `in_h * in_w * channels`.
    pub fn input_len(&self) -> usize {
        self.in_h * self.in_w * self.channels
    }

    /// Length of the output slice: `out_h * out_w * channels`.
    pub fn output_len(&self) -> usize {
        self.out_h * self.out_w * self.channels
    }
}

/// The valid range `[lo, hi)` of kernel taps along one axis for output coordinate `o`, i.e. the
/// taps `t` with `0 <= o * stride + t * dilation - pad < input`. Total: a dilation of 0 (which
/// validated geometries never have) puts every tap at the same place, so all or none are valid.
pub(crate) fn valid_taps(
    o: usize,
    stride: usize,
    dilation: usize,
    pad: usize,
    kernel: usize,
    input: usize,
) -> (usize, usize) {
    let origin = o * stride; // input coordinate + pad of tap 0
    let Some(dilation) = NonZeroUsize::new(dilation) else {
        return if origin >= pad && origin < input + pad { (0, kernel) } else { (0, 0) };
    };
    // tap t is valid iff pad <= origin + t * dilation < input + pad
    let lo = if origin >= pad { 0 } else { div_ceil(pad - origin, dilation) };
    let limit = input + pad; // origin + t * d < limit
    let hi = if origin >= limit { 0 } else { ((limit - origin - 1) / dilation + 1).min(kernel) };
    (lo.min(hi), hi)
}

/// `a.div_ceil(d)` for a non-zero `d` (core's `usize::div_ceil` takes a plain `usize` and keeps
/// a division-by-zero panic path).
fn div_ceil(a: usize, d: NonZeroUsize) -> usize {
    a / d + usize::from(a % d != 0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn simple_conv_validates_and_sizes() {
        let g = Conv2dGeometry::simple(16, 28, 32, 32, 3, 1, 1);
        assert_eq!(g.validate(), Ok(()));
        assert_eq!((g.out_h, g.out_w), (16, 28));
        assert_eq!(g.weight_len(), 32 * 9 * 32);
        let g2 = Conv2dGeometry::simple(7, 7, 4, 8, 3, 2, 0);
        assert_eq!((g2.out_h, g2.out_w), (3, 3));
    }

    #[test]
    fn bad_geometries_rejected() {
        let mut g = Conv2dGeometry::simple(8, 8, 6, 4, 3, 1, 1);
        g.groups = 4;
        assert_eq!(g.validate(), Err(ShapeError::GroupsMismatch));
        let mut g = Conv2dGeometry::simple(8, 8, 4, 4, 3, 1, 1);
        g.out_w = 9;
        assert_eq!(g.validate(), Err(ShapeError::OutputSizeMismatch));
        let mut g = Conv2dGeometry::simple(8, 8, 4, 4, 3, 1, 1);
        g.stride_h = 0;
        assert_eq!(g.validate(), Err(ShapeError::ZeroDimension));
        let mut g = Conv2dGeometry::simple(2, 2, 4, 4, 5, 1, 0);
        assert_eq!(g.validate(), Err(ShapeError::ZeroDimension)); // kernel larger than input
        (g.out_h, g.out_w) = (1, 1);
        assert_eq!(g.validate(), Err(ShapeError::OutputSizeMismatch));
        let g = Conv2dGeometry::simple(64, 64, 8000, 4, 3, 1, 1);
        assert_eq!(g.validate(), Err(ShapeError::ReductionTooLong));
        let mut p = PoolGeometry::simple(8, 8, 3, 2, 2, 2);
        assert_eq!(p.validate(), Err(ShapeError::PaddingTooLarge));
        p = PoolGeometry::simple(8, 8, 3, 3, 2, 1);
        assert_eq!(p.validate(), Ok(()));
    }

    #[test]
    fn valid_taps_match_brute_force() {
        for input in 1..7 {
            for kernel in 1..5 {
                for stride in 1..4 {
                    for dil in 0..3 {
                        for pad in 0..4 {
                            for o in 0..8 {
                                let (lo, hi) = valid_taps(o, stride, dil, pad, kernel, input);
                                for t in 0..kernel {
                                    let pos = (o * stride + t * dil) as isize - pad as isize;
                                    let valid = pos >= 0 && (pos as usize) < input;
                                    assert_eq!(
                                        valid,
                                        t >= lo && t < hi,
                                        "{input} {kernel} {stride} {dil} {pad} {o} {t}"
                                    );
                                }
                            }
                        }
                    }
                }
            }
        }
    }
}

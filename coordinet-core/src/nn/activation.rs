//! Fused activations: f32 functions, int8 clamps and int8 lookup tables.
//!
//! In f32 every activation is evaluated directly ([`Activation::apply`]). In int8, `None`,
//! `Relu`, `Relu6` and `Clip` become the clamp `[act_min, act_max]` of the requantised output
//! ([`Activation::int8_clamp`]); the smooth ones (SiLU, sigmoid, hard-swish) are a 256-entry
//! table `int8 -> int8` built at export time by [`build_lut_i8`] and applied after the clamp, so the
//! device's int8 path stays float-free.

use crate::nn::shape::ShapeError;

/// An activation fused into the op that produces its input.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum Activation {
    /// Identity.
    None,
    /// `max(x, 0)`.
    Relu,
    /// `clamp(x, 0, 6)`.
    Relu6,
    /// `clamp(x, min, max)` (`min <= max`).
    Clip {
        /// Lower bound.
        min: f32,
        /// Upper bound.
        max: f32,
    },
    /// `x * sigmoid(x)`.
    Silu,
    /// `1 / (1 + exp(-x))`.
    Sigmoid,
    /// `x * relu6(x + 3) / 6`.
    HardSwish,
}

/// Logistic function, stable for large |x|.
#[inline]
pub fn sigmoid_f32(x: f32) -> f32 {
    if x >= 0.0 {
        1.0 / (1.0 + libm::expf(-x))
    } else {
        let e = libm::expf(x);
        e / (1.0 + e)
    }
}

/// Logistic function in f64 (reference and table building).
#[inline]
pub fn sigmoid_f64(x: f64) -> f64 {
    if x >= 0.0 {
        1.0 / (1.0 + libm::exp(-x))
    } else {
        let e = libm::exp(x);
        e / (1.0 + e)
    }
}

impl Activation {
    /// Applies the activation in f32.
    #[inline]
    pub fn apply(self, x: f32) -> f32 {
        match self {
            Self::None => x,
            Self::Relu => x.max(0.0),
            Self::Relu6 => x.clamp(0.0, 6.0),
            Self::Clip { min, max } => x.max(min).min(max),
            Self::Silu => x * sigmoid_f32(x),
            Self::Sigmoid => sigmoid_f32(x),
            Self::HardSwish => x * (x + 3.0).clamp(0.0, 6.0) / 6.0,
        }
    }

    /// Applies the activation in f64 (the reference for tolerance tests and table building).
    pub fn apply_f64(self, x: f64) -> f64 {
        match self {
            Self::None => x,
            Self::Relu => x.max(0.0),
            Self::Relu6 => x.clamp(0.0, 6.0),
            Self::Clip { min, max } => x.max(f64::from(min)).min(f64::from(max)),
            Self::Silu => x * sigmoid_f64(x),
            Self::Sigmoid => sigmoid_f64(x),
            Self::HardSwish => x * (x + 3.0).clamp(0.0, 6.0) / 6.0,
        }
    }

    /// `true` for activations that int8 implements as a clamp (None, ReLU, ReLU6, Clip).
    pub fn is_clamp(self) -> bool {
        matches!(self, Self::None | Self::Relu | Self::Relu6 | Self::Clip { .. })
    }

    /// Host side: the int8 clamp `[act_min, act_max]` for a clamp activation on an output with
    /// quantisation `(scale, zero_point)`, as TFLite's `CalculateActivationRangeQuantized`
    /// (`round(v / scale) + zp`, clipped to int8). Smooth activations return the full range
    /// (their table is applied separately). `None` for an invalid scale or zero point.
    pub fn int8_clamp(self, scale: f32, zero_point: i32) -> Option<(i8, i8)> {
        if !(scale.is_finite() && scale > 0.0 && (-128..=127).contains(&zero_point)) {
            return None;
        }
        let q = |v: f32| -> i32 {
            let r = libm::round(f64::from(v) / f64::from(scale)) + f64::from(zero_point);
            r.clamp(-128.0, 127.0) as i32
        };
        let (lo, hi) = match self {
            Self::Relu => (q(0.0), 127),
            Self::Relu6 => (q(0.0), q(6.0)),
            Self::Clip { min, max } => (q(min), q(max)),
            _ => (-128, 127),
        };
        if lo > hi {
            return None;
        }
        Some((lo as i8, hi as i8))
    }
}

/// Quantisation of one int8 tensor: `real = scale * (q - zero_point)`.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct QuantParams {
    /// Scale (> 0).
    pub scale: f32,
    /// Zero point in `[-128, 127]`.
    pub zero_point: i32,
}

impl QuantParams {
    /// Checks scale finite and positive and the zero point within int8.
    pub fn validate(&self) -> Result<(), ShapeError> {
        if self.scale.is_finite() && self.scale > 0.0 && (-128..=127).contains(&self.zero_point) {
            Ok(())
        } else {
            Err(ShapeError::BadQuantization)
        }
    }

    /// `scale * (q - zero_point)`.
    #[inline]
    pub fn dequantize(&self, q: i8) -> f32 {
        self.scale * (i32::from(q) - self.zero_point) as f32
    }

    /// `clamp(round(x / scale) + zero_point, -128, 127)` (host side / f32 heads).
    #[inline]
    pub fn quantize(&self, x: f32) -> i8 {
        let r = libm::roundf(x / self.scale) + self.zero_point as f32;
        r.clamp(-128.0, 127.0) as i8
    }
}

/// Host side: the 256-entry table `out[q + 128] = quantize_out(act(dequantize_in(q)))` for
/// an int8 activation (evaluated in f64, rounded half away from zero). The table is what the
/// blob stores; [`apply_lut_i8`] is what the device runs.
pub fn build_lut_i8(act: Activation, input: QuantParams, output: QuantParams) -> Result<[i8; 256], ShapeError> {
    input.validate()?;
    output.validate()?;
    let mut lut = [0i8; 256];
    for (i, slot) in lut.iter_mut().enumerate() {
        let q = i as i32 - 128;
        let x = f64::from(input.scale) * f64::from(q - input.zero_point);
        let y = act.apply_f64(x);
        let r = libm::round(y / f64::from(output.scale)) + f64::from(output.zero_point);
        *slot = r.clamp(-128.0, 127.0) as i8;
    }
    Ok(lut)
}

/// Table lookup `lut[q + 128]` (never out of bounds: `q + 128` is in `[0, 255]`).
#[inline(always)]
pub fn lut_lookup(lut: &[i8; 256], q: i8) -> i8 {
    lut[(i32::from(q) + 128) as u8 as usize]
}

/// Applies a table in place.
pub fn apply_lut_i8(lut: &[i8; 256], data: &mut [i8]) {
    for v in data {
        *v = lut_lookup(lut, *v);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn f32_activations() {
        assert_eq!(Activation::Relu.apply(-2.0), 0.0);
        assert_eq!(Activation::Relu6.apply(7.0), 6.0);
        assert_eq!(Activation::Clip { min: -1.0, max: 1.0 }.apply(-3.0), -1.0);
        assert!((Activation::Sigmoid.apply(0.0) - 0.5).abs() < 1e-7);
        assert!((Activation::Silu.apply(1.0) - 0.731_058_6).abs() < 1e-6);
        assert_eq!(Activation::HardSwish.apply(-4.0), 0.0);
        assert_eq!(Activation::HardSwish.apply(4.0), 4.0);
        assert!(Activation::Sigmoid.apply(-200.0) >= 0.0);
        assert!(Activation::Sigmoid.apply(200.0) <= 1.0);
    }

    #[test]
    fn int8_clamps() {
        assert_eq!(Activation::Relu.int8_clamp(0.1, -10), Some((-10, 127)));
        assert_eq!(Activation::Relu6.int8_clamp(0.05, -128), Some((-128, -8)));
        assert_eq!(Activation::Silu.int8_clamp(0.05, 3), Some((-128, 127)));
        assert_eq!(Activation::Relu.int8_clamp(0.0, 0), None);
    }

    #[test]
    fn lut_golden() {
        let qi = QuantParams { scale: 0.05, zero_point: 0 };
        let qo = QuantParams { scale: 1.0 / 256.0, zero_point: -128 };
        let lut = build_lut_i8(Activation::Sigmoid, qi, qo).unwrap();
        assert_eq!(lut_lookup(&lut, 0), 0); // sigmoid(0) = 0.5 -> 128 - 128
        assert_eq!(lut_lookup(&lut, 127), 127); // saturates
        assert_eq!(lut_lookup(&lut, -128), -128); // sigmoid(-6.4) * 256 = 0.42 -> 0 - 128
        let mut data = [0i8, 127, -128];
        apply_lut_i8(&lut, &mut data);
        assert_eq!(data, [0, 127, -128]);
    }
}

//! The output stage every int8 convolution kernel shares, after requantisation and the output
//! zero point: the clamp to `[act_min, act_max]` (fused ReLU, ReLU6 or clip) and the optional
//! 256-entry activation table (SiLU, sigmoid, hard-swish).

/// Evaluates `$body` with `$finish: Fn(i32) -> i8` bound to the output stage of `$params` and
/// `$full: bool` telling whether the clamp is the whole int8 range (which lets a kernel saturate
/// in assembly instead). One arm per kind, so the kernel loop in `$body` is compiled once per
/// epilogue and the per-value work is one clamp (and one table load).
macro_rules! with_epilogue {
    ($params:expr, |$finish:ident, $full:ident| $body:expr) => {{
        let (lo, hi) = (i32::from($params.act_min), i32::from($params.act_max));
        match $params.lut {
            None if lo == -128 && hi == 127 => {
                let ($finish, $full) = (|v: i32| v.clamp(-128, 127) as i8, true);
                $body
            }
            None => {
                let ($finish, $full) = (move |v: i32| v.max(lo).min(hi) as i8, false);
                $body
            }
            Some(t) => {
                let ($finish, $full) =
                    (move |v: i32| crate::nn::activation::lut_lookup(t, v.max(lo).min(hi) as i8), false);
                $body
            }
        }
    }};
}

pub(super) use with_epilogue;

//! Reference kernels: naive, obviously right, always compiled.
//!
//! Every optimised kernel of [`crate::nn`] is tested against the function of the same name here
//! (int8: bit-exact; f32: within tolerance, these sum in f64). Ops without an optimised variant
//! (pooling, element-wise, heads) are used directly from here by the executor.

mod conv;
mod elementwise;
mod head;
mod pool;

pub use conv::{conv2d_f32, conv2d_i8};
pub use elementwise::{
    AddI8Params, ConcatInput, MulI8Params, add_f32, add_i8, concat_channels, mul_channel_broadcast_f32,
    mul_channel_broadcast_i8, requantize_i8, slice_channels,
};
pub use head::{CwapGeometry, CwapWeighting, cwap_f32, cwap_i8, normalize_quaternion};
pub use pool::{
    avg_pool_f32, avg_pool_i8, global_avg_pool_f32, global_avg_pool_i8, global_avg_pool_i8_to_f32, max_pool_f32,
    max_pool_i8,
};

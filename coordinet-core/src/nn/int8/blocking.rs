//! The blocking every int8 convolution kernel shares: output pixels per block, words per
//! reduction group in the im2col block, and how many output channels one weight chunk holds.

use crate::nn::dsp::{DOT_COLS, DOT_PIXELS};
use crate::nn::shape::Conv2dGeometry;

/// Output pixels per im2col block (accumulators per weight pair).
pub const PIXELS_PER_BLOCK: usize = DOT_PIXELS;
pub(super) const N: usize = PIXELS_PER_BLOCK;
/// Words per reduction group of 4 in one block.
pub(super) const COLS: usize = DOT_COLS;
/// Scratch budget (words) for expanded weights; a chunk holds as many output channels as fit
/// (at least one).
pub const WEIGHT_CHUNK_WORDS: usize = 8192;

/// Output channels per weight chunk.
pub(super) fn chunk_channels(g: &Conv2dGeometry) -> usize {
    let per_channel = 2 * g.reduction_len().div_ceil(4);
    (WEIGHT_CHUNK_WORDS / per_channel.max(1)).clamp(1, g.out_per_group().max(1))
}

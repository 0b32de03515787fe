//! The dense convolution weights of a model, packed once for the host paths
//! ([`F32Convolutions::HostPacked`](super::F32Convolutions::HostPacked)): f32 weights for the
//! f32 GEMM (`nn::x86_avx2::gemm_f32`), int8 weights widened and interleaved for the packed int8
//! tile (`nn::x86_avx2::conv_i8_packed`, the same bits as the other int8 kernels).
//!
//! Both multiply the im2col matrix by panels of 16 output channels; packing the OHWI weights into
//! that order on every call costs as much as the product on the deep, small layers.
//! [`HostConvWeights::new`] packs them once per model. Each packed op remembers the address and
//! length of the weights it came from and is used only for the same slice, which the `'m` borrow
//! of the blob keeps alive and unmoved: weights packed from another model are never taken for
//! this one's (those ops pack per call, or run the unpacked int8 kernel).

use core::marker::PhantomData;
use std::vec::Vec;

use crate::blob::Model;

/// The packed weights of every dense f32 and int8 convolution of a model (nothing on CPUs other
/// than x86-64).
#[derive(Debug, Clone)]
pub struct HostConvWeights<'m> {
    #[cfg(target_arch = "x86_64")]
    ops: Vec<Option<PackedOp>>,
    blob: PhantomData<&'m [u8]>,
}

#[cfg(target_arch = "x86_64")]
#[derive(Debug, Clone)]
struct PackedOp {
    /// Address and length (bytes) of the weights packed.
    source: (usize, usize),
    packed: Packed,
}

#[cfg(target_arch = "x86_64")]
#[derive(Debug, Clone)]
enum Packed {
    F32(crate::nn::x86_avx2::gemm_f32::PackedWeights),
    I8(crate::nn::x86_avx2::conv_i8_packed::PackedI8Weights),
}

#[cfg(target_arch = "x86_64")]
fn source<T>(weights: &[T]) -> (usize, usize) {
    (weights.as_ptr() as usize, core::mem::size_of_val(weights))
}

impl<'m> HostConvWeights<'m> {
    /// Packs the weights of `model`'s dense f32 and int8 convolutions that the host paths take
    /// (f32 ones only in an f32 blob: an int8 blob's f32 heads run the exact kernels).
    pub fn new(model: &Model<'m>) -> Self {
        #[cfg(target_arch = "x86_64")]
        {
            use crate::blob::bind::{Kernel, bind};
            use crate::nn::x86_avx2::{conv, conv_f32, conv_i8_packed::PackedI8Weights, gemm_f32::PackedWeights};
            let f32_host = super::exec::takes_host_f32(model);
            let ops = (0..model.op_count())
                .map(|index| match bind(model, index).ok()?.kernel {
                    Kernel::ConvF32 { g, weights, .. } if f32_host && conv_f32::handles(&g) => Some(PackedOp {
                        source: source(weights),
                        packed: Packed::F32(PackedWeights::new(weights, g.out_c, g.reduction_len())?),
                    }),
                    Kernel::ConvI8 { g, weights, .. } if conv::handles(&g) => Some(PackedOp {
                        source: source(weights),
                        packed: Packed::I8(PackedI8Weights::new(weights, g.out_c, g.reduction_len())?),
                    }),
                    _ => None,
                })
                .collect();
            HostConvWeights { ops, blob: PhantomData }
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            let _ = model;
            HostConvWeights { blob: PhantomData }
        }
    }

    /// Number of ops with packed weights.
    pub fn packed_ops(&self) -> usize {
        #[cfg(target_arch = "x86_64")]
        return self.ops.iter().flatten().count();
        #[cfg(not(target_arch = "x86_64"))]
        0
    }

    /// Op `index`'s packed weights if they were packed from exactly `weights`.
    #[cfg(target_arch = "x86_64")]
    fn packed<T>(&self, index: usize, weights: &[T]) -> Option<&Packed> {
        let op = self.ops.get(index)?.as_ref()?;
        (op.source == source(weights)).then_some(&op.packed)
    }

    /// Op `index`'s packed f32 weights if they were packed from exactly `weights`.
    #[cfg(target_arch = "x86_64")]
    pub(crate) fn f32_for_op(&self, index: usize, weights: &[f32]) -> Option<&crate::nn::HostPackedWeights> {
        match self.packed(index, weights)? {
            Packed::F32(w) => Some(w),
            Packed::I8(_) => None,
        }
    }

    /// Op `index`'s packed int8 weights if they were packed from exactly `weights`.
    #[cfg(target_arch = "x86_64")]
    pub(crate) fn i8_for_op(&self, index: usize, weights: &[i8]) -> Option<&crate::nn::HostPackedI8Weights> {
        match self.packed(index, weights)? {
            Packed::I8(w) => Some(w),
            Packed::F32(_) => None,
        }
    }
}

//! The dense f32 convolution weights of a model, packed once for the host GEMM
//! ([`F32Convolutions::HostPacked`](super::F32Convolutions::HostPacked)).
//!
//! The host path multiplies the im2col matrix by panels of 16 output channels
//! (`nn::x86_avx2::gemm_f32`); packing the OHWI weights into that order on every call cost about
//! as much as the GEMM's packing did. [`HostConvWeights::new`] packs them once per model. Each
//! packed op remembers the address and length of the weights it came from and is used only for
//! the same slice, which the `'m` borrow of the blob keeps alive and unmoved: weights packed from
//! another model are never taken for this one's (those ops pack per call instead).

use core::marker::PhantomData;
use std::vec::Vec;

use crate::blob::Model;

/// The packed weights of every dense f32 convolution of a model (nothing on CPUs other than
/// x86-64).
#[derive(Debug, Clone)]
pub struct HostConvWeights<'m> {
    #[cfg(target_arch = "x86_64")]
    ops: Vec<Option<PackedOp>>,
    blob: PhantomData<&'m [u8]>,
}

#[cfg(target_arch = "x86_64")]
#[derive(Debug, Clone)]
struct PackedOp {
    source: (usize, usize),
    packed: crate::nn::x86_avx2::gemm_f32::PackedWeights,
}

impl<'m> HostConvWeights<'m> {
    /// Packs the weights of `model`'s dense f32 convolutions (the ones the host path takes).
    pub fn new(model: &Model<'m>) -> Self {
        #[cfg(target_arch = "x86_64")]
        {
            use crate::blob::bind::{Kernel, bind};
            use crate::nn::x86_avx2::{conv_f32, gemm_f32::PackedWeights};
            let ops = (0..model.op_count())
                .map(|index| match bind(model, index).ok()?.kernel {
                    Kernel::ConvF32 { g, weights, .. } if conv_f32::handles(&g) => Some(PackedOp {
                        source: (weights.as_ptr() as usize, weights.len()),
                        packed: PackedWeights::new(weights, g.out_c, g.reduction_len())?,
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
    pub(crate) fn for_op(
        &self,
        index: usize,
        weights: &[f32],
    ) -> Option<&crate::nn::x86_avx2::gemm_f32::PackedWeights> {
        let op = self.ops.get(index)?.as_ref()?;
        (op.source == (weights.as_ptr() as usize, weights.len())).then_some(&op.packed)
    }
}

//! The validated model: a [`Model`] borrows its blob and owns nothing; its accessors re-decode
//! records from the (validated) bytes on demand. [`Model::parse`] (module `parse`) is the only
//! way to make one.

use super::bytes::slice;
use super::error::TensorFault;
use super::format::{OP_LEN, TENSOR_LEN};
use super::plan;
use super::record::{self, OpRecord};
use super::tensor::{self, TensorInfo};

/// Order of the four quaternion values in the raw pose output.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum QuatOrder {
    /// `[x, y, z, w]` (the project convention).
    Xyzw,
    /// `[w, x, y, z]`.
    Wxyz,
}

/// The decoded metadata section.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Metadata<'a> {
    /// Input `[H, W, C]` (HWC layout, batch 1).
    pub input_hwc: [u32; 3],
    /// Per-channel pixel mean (entries past C are 0).
    pub mean: [f32; 4],
    /// Per-channel pixel standard deviation, positive (entries past C are 0).
    pub std: [f32; 4],
    /// Translation scale: `t = raw * scale + offset`.
    pub t_scale: [f32; 3],
    /// Translation offset.
    pub t_offset: [f32; 3],
    /// Quaternion order of the raw pose output.
    pub quat_order: QuatOrder,
    /// Per-axis variance calibration factors (Tx, Ty, Tz, R): `sigma^2 = k * exp(s)`.
    pub calibration: [f32; 4],
    /// Source model name (UTF-8).
    pub source_name: &'a str,
    /// SHA-256 of the source model (zero if unknown).
    pub source_hash: [u8; 32],
    /// Tensor id of the input.
    pub input_tensor: u16,
    /// Tensor id of the 7-value pose output.
    pub pose_tensor: u16,
    /// Tensor id of the 4-value log-variance output.
    pub logvar_tensor: u16,
}

/// A validated model, borrowing its blob. Obtain one with [`Model::parse`].
#[derive(Debug, Clone, Copy)]
pub struct Model<'a> {
    pub(super) bytes: &'a [u8],
    pub(super) meta: Metadata<'a>,
    pub(super) tensors: &'a [u8],
    pub(super) ops: &'a [u8],
    pub(super) plan: &'a [u8],
    pub(super) data: &'a [u8],
    pub(super) n_tensors: usize,
    pub(super) n_ops: usize,
    pub(super) activation_bytes: usize,
    pub(super) scratch_bytes: usize,
}

impl<'a> Model<'a> {
    /// Tensor record `index < n_tensors` (the table length was checked by `parse`).
    pub(super) fn decode_tensor(&self, index: usize) -> Result<TensorInfo<'a>, TensorFault> {
        debug_assert!(index < self.n_tensors && self.tensors.len() >= self.n_tensors * TENSOR_LEN);
        let rec = slice(self.tensors, index * TENSOR_LEN, TENSOR_LEN).unwrap_or(&[]);
        tensor::decode(rec, self.data)
    }

    /// Op record `index < n_ops` (the table length was checked by `parse`).
    pub(super) fn op_bytes(&self, index: usize) -> &'a [u8] {
        debug_assert!(index < self.n_ops && self.ops.len() >= self.n_ops * OP_LEN);
        slice(self.ops, index * OP_LEN, OP_LEN).unwrap_or(&[])
    }

    /// The whole blob.
    pub fn bytes(&self) -> &'a [u8] {
        self.bytes
    }

    /// The metadata.
    pub fn metadata(&self) -> &Metadata<'a> {
        &self.meta
    }

    /// Number of tensors.
    pub fn tensor_count(&self) -> usize {
        self.n_tensors
    }

    /// Number of ops.
    pub fn op_count(&self) -> usize {
        self.n_ops
    }

    /// Tensor `id` (`None` only for an id out of range: every record was validated by `parse`).
    pub fn tensor(&self, id: usize) -> Option<TensorInfo<'a>> {
        if id >= self.n_tensors {
            return None;
        }
        self.decode_tensor(id).ok()
    }

    /// Op `index` in execution order (`None` only for an index out of range).
    pub fn op(&self, index: usize) -> Option<OpRecord> {
        if index >= self.n_ops {
            return None;
        }
        record::decode(self.op_bytes(index), self.n_tensors).ok()
    }

    /// Arena offset of tensor `id` (`None` for constants and ids out of range).
    pub fn arena_offset(&self, id: usize) -> Option<usize> {
        plan::entry(self.plan, id).and_then(|e| e.offset)
    }

    /// Bytes of the arena holding activations.
    pub fn activation_bytes(&self) -> usize {
        self.activation_bytes
    }

    /// Scratch bytes (after the activations).
    pub fn scratch_bytes(&self) -> usize {
        self.scratch_bytes
    }

    /// The arena [`crate::model::run`] needs: activations plus scratch, 16-byte aligned.
    pub fn arena_bytes(&self) -> usize {
        self.activation_bytes + self.scratch_bytes
    }

    /// The largest sum of sizes of arena tensors live at the same op: no memory plan for this op
    /// list can use fewer activation bytes (compare with [`Self::activation_bytes`]).
    pub fn arena_lower_bound(&self) -> usize {
        (0..=self.n_ops)
            .map(|op| {
                (0..self.n_tensors)
                    .filter(|&t| self.live_range(t).is_some_and(|(first, last)| first <= op && op <= last))
                    .filter_map(|t| self.tensor(t).map(|info| info.byte_len()))
                    .sum::<usize>()
            })
            .max()
            .unwrap_or(0)
    }

    /// Live range `(first_op, last_op)` of arena tensor `id`, as recorded in the (checked) plan.
    pub fn live_range(&self, id: usize) -> Option<(usize, usize)> {
        plan::entry(self.plan, id).filter(|e| e.offset.is_some()).map(|e| (e.first, e.last))
    }
}

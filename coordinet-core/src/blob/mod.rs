//! # The model blob: one validated, zero-copy file format for f32 and int8 CoordiNets
//!
//! A blob (`.cnb`) is what the exporter writes and the ECU flashes: a little-endian container of
//! 16-byte aligned sections (metadata, tensor table, op list, memory plan, constant data) behind a
//! header with magic, version, total length and a CRC-32. `docs/blob-format.md` is the spec;
//! [`format`](mod@self::format) is the single definition of every offset and code, shared by the parser and the
//! writer.
//!
//! [`Model::parse`] validates *everything* once, up front: bounds, alignment, every code and
//! reserved field, every tensor's shape and quantisation, every op's geometry (through the
//! kernels' own `validate()`), the consistency of shapes and types from op to op, the
//! requantisation multipliers against the scales they derive from, and the memory plan (no two
//! simultaneously live tensors share bytes, all inside the recorded arena). A [`Model`] exists
//! only for bytes that passed; the executor ([`crate::model`]) relies on it.
//!
//! ## Reading numbers without `unsafe`
//! Scalars are decoded with `from_le_bytes` on copied chunks. Constant arrays the kernels read in
//! place (f32 weights, i32 biases and requantisation tables) are reinterpreted with
//! `bytemuck::try_cast_slice`, which checks length and alignment: the format aligns every
//! constant to 16 bytes within a blob that must itself start 16-byte aligned ([`AlignedBlob`],
//! [`crate::include_blob!`], `AlignedBuf`), so the cast never copies and never fails for a valid
//! blob. We chose bytemuck over decoding element by element because the kernels take `&[f32]` /
//! `&[i32]` slices straight from flash; the format being little-endian, a `compile_error!`
//! refuses big-endian targets.
//!
//! ## Writing
//! With the `alloc` feature, `writer::ModelBuilder` builds blobs (tensors, ops, weights packed by
//! the kernels' own packing functions, requantisation derived once) and `planner` assigns arena
//! offsets.

mod align;
pub(crate) mod bind;
mod bytes;
pub mod error;
pub mod format;
mod parse;
mod plan;
mod plan_check;
#[cfg(feature = "alloc")]
pub mod planner;
pub mod record;
pub mod tensor;
mod view;
#[cfg(feature = "alloc")]
pub mod writer;

#[cfg(feature = "alloc")]
pub use align::AlignedBuf;
pub use align::{AlignedArena, AlignedBlob};
pub use error::{BlobError, OpFault, PlanFault, SectionFault, TensorFault};
pub use record::OpRecord;
pub use tensor::{Quant, Shape, TensorInfo};
pub use view::{Metadata, Model, QuatOrder};

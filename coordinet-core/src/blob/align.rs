//! Getting blob bytes onto a 16-byte boundary without `unsafe`.
//!
//! The parser requires the blob to start 16-byte aligned, so that constants (which the format
//! aligns to 16 within the blob) can be handed to kernels as `&[f32]` / `&[i32]` in place. Two
//! helpers provide such bytes:
//! - [`AlignedBlob`] and [`crate::include_blob!`] for blobs compiled into flash;
//! - [`AlignedBuf`] (`alloc` feature) for blobs read from a file on the host.

/// A `#[repr(C, align(16))]` wrapper: `&AlignedBlob([u8; N])` coerces to `&AlignedBlob<[u8]>`,
/// whose `.0` is a 16-byte aligned `[u8]`. Normally used through [`crate::include_blob!`].
#[repr(C, align(16))]
pub struct AlignedBlob<B: ?Sized>(pub B);

/// `include_bytes!`, but 16-byte aligned: expands to a `&'static [u8]` suitable for
/// [`crate::blob::Model::parse`]. The path is relative to the file that invokes the macro.
///
/// ```ignore
/// static BLOB: &[u8] = coordinet_core::include_blob!("model.cnb");
/// ```
#[macro_export]
macro_rules! include_blob {
    ($path:expr) => {{
        static ALIGNED: &$crate::blob::AlignedBlob<[u8]> = &$crate::blob::AlignedBlob(*include_bytes!($path));
        &ALIGNED.0
    }};
}

/// An owned, 16-byte aligned byte buffer (backed by `u128` words; on the 64-bit hosts this type
/// is meant for `u128` is 16-byte aligned, and [`crate::blob::Model::parse`] re-checks anyway).
#[cfg(feature = "alloc")]
#[derive(Clone, Debug, Default)]
pub struct AlignedBuf {
    words: alloc::vec::Vec<u128>,
    len: usize,
}

#[cfg(feature = "alloc")]
impl AlignedBuf {
    /// Copies `bytes` into a fresh aligned buffer.
    pub fn from_bytes(bytes: &[u8]) -> Self {
        let mut words = alloc::vec![0u128; bytes.len().div_ceil(16)];
        let dst: &mut [u8] = bytemuck::cast_slice_mut(&mut words);
        if let Some(d) = dst.get_mut(..bytes.len()) {
            d.copy_from_slice(bytes);
        }
        AlignedBuf { words, len: bytes.len() }
    }

    /// The bytes.
    pub fn as_bytes(&self) -> &[u8] {
        let all: &[u8] = bytemuck::cast_slice(&self.words);
        debug_assert!(self.len <= all.len()); // the words hold at least `len` bytes by construction
        all.get(..self.len).unwrap_or(&[])
    }

    /// Mutable access to the bytes (e.g. to corrupt them in tests).
    pub fn as_bytes_mut(&mut self) -> &mut [u8] {
        let all: &mut [u8] = bytemuck::cast_slice_mut(&mut self.words);
        debug_assert!(self.len <= all.len());
        all.get_mut(..self.len).unwrap_or(&mut [])
    }

    /// Length in bytes.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
}

/// A 16-byte aligned arena of `N` bytes for [`crate::model::run`], e.g. in a `static`.
#[repr(C, align(16))]
pub struct AlignedArena<const N: usize>(pub [u8; N]);

impl<const N: usize> AlignedArena<N> {
    /// A zeroed arena.
    pub const fn new() -> Self {
        AlignedArena([0; N])
    }
}

impl<const N: usize> Default for AlignedArena<N> {
    fn default() -> Self {
        Self::new()
    }
}

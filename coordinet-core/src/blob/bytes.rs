//! Bounds-checked little-endian field reads. Every read returns `Option`; nothing here can panic.
//!
//! Scalars are read with `from_le_bytes` on copied chunks (no alignment needed). Bulk arrays that
//! kernels read in place (weights, biases) are reinterpreted with `bytemuck::try_cast_slice`, which
//! checks alignment and length; see [`cast_f32`] and [`cast_i32`].

/// Reads `N` bytes at `off`.
#[inline]
pub(crate) fn array<const N: usize>(bytes: &[u8], off: usize) -> Option<[u8; N]> {
    let end = off.checked_add(N)?;
    bytes.get(off..end)?.try_into().ok()
}

/// Reads a `u8` at `off`.
#[inline]
pub(crate) fn u8_at(bytes: &[u8], off: usize) -> Option<u8> {
    bytes.get(off).copied()
}

/// Reads a little-endian `u16` at `off`.
#[inline]
pub(crate) fn u16_at(bytes: &[u8], off: usize) -> Option<u16> {
    array(bytes, off).map(u16::from_le_bytes)
}

/// Reads a little-endian `u32` at `off`.
#[inline]
pub(crate) fn u32_at(bytes: &[u8], off: usize) -> Option<u32> {
    array(bytes, off).map(u32::from_le_bytes)
}

/// Reads a little-endian `i32` at `off`.
#[inline]
pub(crate) fn i32_at(bytes: &[u8], off: usize) -> Option<i32> {
    array(bytes, off).map(i32::from_le_bytes)
}

/// Reads a little-endian `f32` at `off`.
#[inline]
pub(crate) fn f32_at(bytes: &[u8], off: usize) -> Option<f32> {
    array(bytes, off).map(f32::from_le_bytes)
}

/// Reads `N` consecutive little-endian `f32` starting at `off`.
pub(crate) fn f32s_at<const N: usize>(bytes: &[u8], off: usize) -> Option<[f32; N]> {
    let mut out = [0.0f32; N];
    for (i, v) in out.iter_mut().enumerate() {
        *v = f32_at(bytes, off.checked_add(i.checked_mul(4)?)?)?;
    }
    Some(out)
}

/// The sub-slice `[off, off + len)`, if in bounds.
#[inline]
pub(crate) fn slice(bytes: &[u8], off: usize, len: usize) -> Option<&[u8]> {
    bytes.get(off..off.checked_add(len)?)
}

/// True when every byte of `bytes[off..off+len]` exists and is zero.
pub(crate) fn all_zero(bytes: &[u8], off: usize, len: usize) -> bool {
    slice(bytes, off, len).is_some_and(|s| s.iter().all(|&b| b == 0))
}

// The format is little-endian and these casts reinterpret bytes in native order.
#[cfg(target_endian = "big")]
compile_error!("the blob format is little-endian; zero-copy casts need a little-endian target");

/// Reinterprets little-endian bytes as `f32` in place (None if misaligned or not a multiple of 4).
#[inline]
pub(crate) fn cast_f32(bytes: &[u8]) -> Option<&[f32]> {
    bytemuck::try_cast_slice(bytes).ok()
}

/// Reinterprets little-endian bytes as `i32` in place (None if misaligned or not a multiple of 4).
#[inline]
pub(crate) fn cast_i32(bytes: &[u8]) -> Option<&[i32]> {
    bytemuck::try_cast_slice(bytes).ok()
}

/// Reinterprets bytes as `i8` (always succeeds: alignment 1).
#[inline]
pub(crate) fn cast_i8(bytes: &[u8]) -> &[i8] {
    bytemuck::cast_slice(bytes)
}

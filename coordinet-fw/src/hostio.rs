//! The three Arm semihosting calls the firmware uses for host I/O: `SYS_OPEN` (0x01),
//! `SYS_WRITE` (0x05) and `SYS_READ` (0x06), on top of `cortex_m::asm::semihosting_syscall`,
//! with no path that can panic (the `semihosting` crate's `Write::write` and `read_exact` have
//! some, which the localizer's no-panic link check would see). The `semihosting` crate is still
//! used for `SYS_EXIT_EXTENDED`.
//!
//! Semihosting halts the core for the host debugger (QEMU: `-semihosting-config enable=on`); on a
//! board without a debugger attached it faults. Only QEMU builds and test harnesses use it.
#![allow(unsafe_code)]

use core::ffi::CStr;

const SYS_OPEN: u32 = 0x01;
const SYS_WRITE: u32 = 0x05;
const SYS_READ: u32 = 0x06;

/// `SYS_OPEN` mode `"r"` (binary: `"rb"` is 1).
const MODE_READ_BINARY: u32 = 1;
/// `SYS_OPEN` mode `"w"`: on `":tt"`, the host's standard output.
const MODE_WRITE: u32 = 4;

/// A host file handle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct HostFile(u32);

fn call(nr: u32, block: &[u32]) -> u32 {
    // SAFETY: a semihosting call with a parameter block that lives for the duration of the call;
    // the calls used here read the block and the buffers it points to (SYS_READ writes at most
    // `len` bytes into the buffer, which the caller lends mutably).
    unsafe { cortex_m::asm::semihosting_syscall(nr, block.as_ptr() as u32) }
}

fn open(path: &CStr, mode: u32) -> Option<HostFile> {
    let len = path.to_bytes().len() as u32;
    let handle = call(SYS_OPEN, &[path.as_ptr() as u32, mode, len]);
    (handle as i32 >= 0).then_some(HostFile(handle))
}

impl HostFile {
    /// The host's standard output (`":tt"` opened for writing).
    pub fn stdout() -> Option<Self> {
        open(c":tt", MODE_WRITE)
    }

    /// `path` (relative to the host's working directory) opened for reading.
    pub fn open_read(path: &CStr) -> Option<Self> {
        open(path, MODE_READ_BINARY)
    }

    /// Writes all of `bytes`; `false` if the host stopped taking them.
    pub fn write_all(self, mut bytes: &[u8]) -> bool {
        while !bytes.is_empty() {
            let not_written = call(SYS_WRITE, &[self.0, bytes.as_ptr() as u32, bytes.len() as u32]) as usize;
            match bytes.len().checked_sub(not_written) {
                Some(n) if n > 0 => bytes = bytes.get(n..).unwrap_or(&[]),
                _ => return false,
            }
        }
        true
    }

    /// Fills all of `buf`; `false` if the file ended first or the read failed.
    pub fn read_exact(self, mut buf: &mut [u8]) -> bool {
        while !buf.is_empty() {
            let not_read = call(SYS_READ, &[self.0, buf.as_mut_ptr() as u32, buf.len() as u32]) as usize;
            match buf.len().checked_sub(not_read) {
                Some(n) if n > 0 => buf = buf.get_mut(n..).unwrap_or(&mut []),
                _ => return false,
            }
        }
        true
    }
}

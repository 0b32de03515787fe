//! Camera frames from a frame-sequence file on the host, read through Arm semihosting (QEMU's
//! `-semihosting-config enable=on,target=native`): the QEMU stand-in for the camera DMA. Each call
//! reads the next frame into the back buffer of a [`DoubleBuffer`] and swaps, as a DMA completion
//! would. The file layout is `coordinet_app::frame_file` (`docs/pose-record.md`).

use coordinet_app::camera::CameraConfig;
use coordinet_app::frame_file::{FrameFileError, FrameFileHeader};
use coordinet_app::seams::{DoubleBuffer, Frame, FrameSource};

use crate::hostio::HostFile;

/// Why the frame file could not be read.
#[derive(Debug, Clone, Copy, PartialEq, Eq, defmt::Format)]
#[non_exhaustive]
pub enum FrameFileReadError {
    /// The file could not be opened.
    Open,
    /// Reading failed or the file ended inside a frame.
    Read,
    /// The header is invalid.
    Header(FrameFileError),
    /// The file's camera is not the configured one.
    Camera,
    /// The buffers are smaller than two frames.
    Buffers,
}

/// A frame file read frame by frame into two buffers.
pub struct SemihostingFrames<'a> {
    file: HostFile,
    camera: CameraConfig,
    remaining: u32,
    buffers: DoubleBuffer<'a>,
}

impl<'a> SemihostingFrames<'a> {
    /// Opens `path` (a NUL-terminated host path, relative to QEMU's working directory), checks its
    /// header against `camera`, and carves two frame buffers from `storage`.
    ///
    /// # Errors
    /// See [`FrameFileReadError`].
    pub fn open(
        path: &core::ffi::CStr,
        camera: CameraConfig,
        storage: &'a mut [u8],
    ) -> Result<Self, FrameFileReadError> {
        let file = HostFile::open_read(path).ok_or(FrameFileReadError::Open)?;
        let mut head = [0u8; 16];
        if !file.read_exact(&mut head) {
            return Err(FrameFileReadError::Read);
        }
        let header = FrameFileHeader::parse(&head).map_err(FrameFileReadError::Header)?;
        if header.camera() != camera {
            return Err(FrameFileReadError::Camera);
        }
        let size = camera.frame_bytes().ok_or(FrameFileReadError::Camera)?;
        let buffers = DoubleBuffer::new(storage, size).ok_or(FrameFileReadError::Buffers)?;
        Ok(SemihostingFrames { file, camera, remaining: header.count(), buffers })
    }
}

impl FrameSource for SemihostingFrames<'_> {
    type Error = FrameFileReadError;

    fn camera(&self) -> CameraConfig {
        self.camera
    }

    fn next_frame(&mut self) -> Result<Option<Frame<'_>>, Self::Error> {
        if self.remaining == 0 {
            return Ok(None);
        }
        self.remaining -= 1;
        let mut stamp = [0u8; 8];
        let (buf, timestamp) = self.buffers.back_mut();
        if !(self.file.read_exact(&mut stamp) && self.file.read_exact(buf)) {
            return Err(FrameFileReadError::Read);
        }
        *timestamp = u64::from_le_bytes(stamp);
        self.buffers.swap();
        Ok(Some(self.buffers.front()))
    }
}

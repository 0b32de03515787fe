//! The hardware seams the application is written against: where frames come from and what time it
//! is. (Output goes through [`embedded_io::Write`] and the status pin through
//! [`embedded_hal::digital::OutputPin`]; embedded-hal has no camera or clock trait.)
//!
//! [`FrameSource`] is shaped like a camera DMA interface with two buffers: while the application
//! works on the *front* buffer the camera fills the *back* one; [`FrameSource::next_frame`] waits for
//! the back buffer, swaps, and lends the new front buffer until the next call. The borrow checker
//! enforces the hand-over: a [`Frame`] cannot outlive the call that returns the next one.
//! [`DoubleBuffer`] is the bookkeeping an implementation needs; [`SliceFrames`] serves frames from
//! memory (host tests, frames linked into flash).

use crate::camera::CameraConfig;

/// One camera frame, lent by a [`FrameSource`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Frame<'a> {
    /// Capture time (µs, the camera's clock).
    pub timestamp_us: u64,
    /// The pixels, rows packed, in the source's [`CameraConfig`].
    pub bytes: &'a [u8],
}

/// A camera: a sequence of frames of one [`CameraConfig`].
pub trait FrameSource {
    /// Why a frame could not be delivered.
    type Error: core::fmt::Debug;

    /// The format and size of every frame.
    fn camera(&self) -> CameraConfig;

    /// Waits for the next complete frame and lends it until the next call; `Ok(None)` when the
    /// sequence has ended (a camera never ends; a file or a test does).
    ///
    /// # Errors
    /// The source failed (a DMA or read error, a short file).
    fn next_frame(&mut self) -> Result<Option<Frame<'_>>, Self::Error>;
}

/// A monotonic cycle counter, wrapping at `u32`: durations are `end.wrapping_sub(start)` and must
/// be shorter than one wrap (7.1 s at 600 MHz).
pub trait Clock {
    /// The current count.
    fn now(&mut self) -> u32;
}

/// A clock that always reads 0 (every duration is 0), for targets without a counter.
#[derive(Debug, Clone, Copy, Default)]
pub struct NoClock;

impl Clock for NoClock {
    fn now(&mut self) -> u32 {
        0
    }
}

/// Two frame buffers and which one is in front: the bookkeeping of a double-buffered camera.
#[derive(Debug)]
pub struct DoubleBuffer<'a> {
    a: (&'a mut [u8], u64),
    b: (&'a mut [u8], u64),
    /// `b` is in front.
    b_in_front: bool,
}

impl<'a> DoubleBuffer<'a> {
    /// Two buffers of `frame_bytes` each, carved from `storage` (at least `2 * frame_bytes`).
    /// `None` if `storage` is too small.
    pub fn new(storage: &'a mut [u8], frame_bytes: usize) -> Option<Self> {
        let storage = storage.get_mut(..frame_bytes.checked_mul(2)?)?;
        let (a, b) = storage.split_at_mut_checked(frame_bytes)?;
        Some(DoubleBuffer { a: (a, 0), b: (b, 0), b_in_front: false })
    }

    /// The buffer the camera fills now, to be stamped with `timestamp_us` once full.
    pub fn back_mut(&mut self) -> (&mut [u8], &mut u64) {
        let back = if self.b_in_front { &mut self.a } else { &mut self.b };
        (&mut *back.0, &mut back.1)
    }

    /// Makes the back buffer the front one (the camera continues into the other).
    pub fn swap(&mut self) {
        self.b_in_front = !self.b_in_front;
    }

    /// The frame in front.
    pub fn front(&self) -> Frame<'_> {
        let front = if self.b_in_front { &self.b } else { &self.a };
        Frame { timestamp_us: front.1, bytes: &*front.0 }
    }
}

/// Frames from memory: `frames` holds `count` frames of the camera's size back to back, with their
/// times in `timestamps_us`.
#[derive(Debug, Clone)]
pub struct SliceFrames<'a> {
    camera: CameraConfig,
    frames: &'a [u8],
    timestamps_us: &'a [u64],
    next: usize,
}

/// Why [`SliceFrames::new`] refused its input.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum SliceFramesError {
    /// The camera configuration is invalid ([`CameraConfig::frame_bytes`] is `None`).
    Camera,
    /// The bytes are not `timestamps_us.len()` frames.
    Length {
        /// Bytes expected.
        expected: usize,
        /// Bytes given.
        got: usize,
    },
}

impl<'a> SliceFrames<'a> {
    /// A source over `frames` (`timestamps_us.len()` frames of `camera`).
    ///
    /// # Errors
    /// An invalid camera configuration, or `frames` not exactly that many frames.
    pub fn new(camera: CameraConfig, frames: &'a [u8], timestamps_us: &'a [u64]) -> Result<Self, SliceFramesError> {
        let size = camera.frame_bytes().ok_or(SliceFramesError::Camera)?;
        let expected = size.saturating_mul(timestamps_us.len());
        if frames.len() != expected {
            return Err(SliceFramesError::Length { expected, got: frames.len() });
        }
        Ok(SliceFrames { camera, frames, timestamps_us, next: 0 })
    }
}

impl FrameSource for SliceFrames<'_> {
    type Error = core::convert::Infallible;

    fn camera(&self) -> CameraConfig {
        self.camera
    }

    fn next_frame(&mut self) -> Result<Option<Frame<'_>>, Self::Error> {
        let size = self.camera.frame_bytes().unwrap_or(0);
        let Some(&timestamp_us) = self.timestamps_us.get(self.next) else { return Ok(None) };
        let start = self.next * size;
        self.next += 1;
        Ok(self.frames.get(start..start + size).map(|bytes| Frame { timestamp_us, bytes }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::PixelFormat;

    const CAM: CameraConfig = CameraConfig { format: PixelFormat::Gray8, width: 2, height: 2 };

    #[test]
    fn slice_frames_in_order_then_end() {
        let bytes = [1, 1, 1, 1, 2, 2, 2, 2];
        let mut s = SliceFrames::new(CAM, &bytes, &[10, 20]).unwrap();
        assert_eq!(s.next_frame().unwrap(), Some(Frame { timestamp_us: 10, bytes: &[1; 4] }));
        assert_eq!(s.next_frame().unwrap(), Some(Frame { timestamp_us: 20, bytes: &[2; 4] }));
        assert_eq!(s.next_frame().unwrap(), None);
        assert_eq!(s.next_frame().unwrap(), None);
    }

    #[test]
    fn slice_frames_refuse_a_wrong_length_or_camera() {
        assert_eq!(
            SliceFrames::new(CAM, &[0; 7], &[1, 2]).unwrap_err(),
            SliceFramesError::Length { expected: 8, got: 7 }
        );
        let bad = CameraConfig { width: 0, ..CAM };
        assert_eq!(SliceFrames::new(bad, &[], &[]).unwrap_err(), SliceFramesError::Camera);
    }

    #[test]
    fn double_buffer_alternates() {
        let mut storage = [0u8; 9];
        let mut d = DoubleBuffer::new(&mut storage, 4).unwrap();
        for (i, t) in [(1u8, 100u64), (2, 200), (3, 300)] {
            let (buf, ts) = d.back_mut();
            buf.fill(i);
            *ts = t;
            d.swap();
            assert_eq!(d.front(), Frame { timestamp_us: t, bytes: &[i; 4] });
        }
        assert!(DoubleBuffer::new(&mut [0u8; 7], 4).is_none());
    }
}

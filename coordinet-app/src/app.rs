//! The application: boot, then the frame loop.
//!
//! [`boot`] checks the model region and builds the [`Localizer`]; it sends a boot record, or a
//! fault record and raises the status pin. [`run`] then takes frames from the
//! [`FrameSource`] until it ends, sends one [`PoseRecord`] per frame and toggles the status pin
//! after each (a heartbeat a watchdog can check). A fault stops the loop: a fault record is sent
//! (best effort: the link may be what failed), the pin is held high and no further inference runs.

use embedded_hal::digital::OutputPin;
use embedded_io::Write;

use crate::boot::{Fault, FaultCode, check_model_region};
use crate::localizer::{Localizer, LocalizerConfig};
use crate::seams::{Clock, FrameSource};
use crate::wire::{FaultRecord, PoseRecord, Record, write_record};
use coordinet_core::model::OpHook;

/// The heartbeat/fault pin: toggled after every frame, held high after a fault. Pin errors are
/// ignored (a pin that cannot be driven cannot report anything either).
#[derive(Debug)]
pub struct StatusPin<P> {
    pin: P,
    level: bool,
}

impl<P: OutputPin> StatusPin<P> {
    /// Takes the pin and drives it low.
    pub fn new(mut pin: P) -> Self {
        let _ = pin.set_low();
        StatusPin { pin, level: false }
    }

    /// Flips the level.
    pub fn heartbeat(&mut self) {
        self.level = !self.level;
        let _ = if self.level { self.pin.set_high() } else { self.pin.set_low() };
    }

    /// Drives the pin high for good.
    pub fn fault(&mut self) {
        self.level = true;
        let _ = self.pin.set_high();
    }

    /// Gives the pin back.
    pub fn release(self) -> P {
        self.pin
    }
}

/// Sends the fault record (best effort) and raises the pin; returns the fault. [`boot`] and [`run`]
/// call it on their own faults; firmware calls it for a fault of its own (a camera that cannot be
/// opened), so that every stop looks the same on the link and the pin.
pub fn report_fault<W: Write, P: OutputPin>(fault: Fault, frames: u32, out: &mut W, pin: &mut StatusPin<P>) -> Fault {
    let record = FaultRecord { code: fault.code, detail: fault.detail, frames };
    let _ = write_record(out, &Record::Fault(record)).and_then(|()| out.flush());
    pin.fault();
    fault
}

/// What the firmware is, for the boot record.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Firmware {
    /// Version `[major, minor, patch]`.
    pub version: [u8; 3],
}

/// Checks the model region and builds the pipeline: sends the boot record, or on a fault the fault
/// record (and raises the pin).
///
/// Not inlined: its temporaries (the pipeline is 6.5 KiB, built and moved a few times) stay in
/// its own stack frame, which is gone when the frame loop runs, instead of in the caller's.
///
/// # Errors
/// The [`Fault`] that stopped the boot: the model region's ([`check_model_region`]) or the
/// configuration's ([`Localizer::new`]), or [`FaultCode::Output`] if the boot record could not be
/// sent.
#[inline(never)]
pub fn boot<'a, W: Write, P: OutputPin>(
    firmware: Firmware,
    region: &'a [u8],
    arena: &'a mut [u8],
    config: &LocalizerConfig,
    out: &mut W,
    pin: &mut StatusPin<P>,
) -> Result<Localizer<'a>, Fault> {
    let localizer = check_model_region(region)
        .and_then(|model| Localizer::new(model, arena, config))
        .map_err(|f| report_fault(f, 0, out, pin))?;
    let record = localizer.boot_record(firmware.version, region.len(), config.camera);
    write_record(out, &Record::Boot(record))
        .and_then(|()| out.flush())
        .map_err(|_| report_fault(Fault::new(FaultCode::Output), 0, out, pin))?;
    Ok(localizer)
}

/// Per-frame callbacks of [`run`] (logging, per-op timing); all default to nothing.
pub trait Observer {
    /// The network's op hook for the next frame.
    fn op_hook(&mut self) -> impl OpHook;
    /// A record was sent.
    fn record_sent(&mut self, record: &PoseRecord) {
        let _ = record;
    }
}

/// The observer that observes nothing.
#[derive(Debug, Clone, Copy, Default)]
pub struct NoObserver;

impl Observer for NoObserver {
    fn op_hook(&mut self) -> impl OpHook {
        coordinet_core::model::NoHook
    }
}

/// Runs the frame loop until the source ends; returns the frames processed.
///
/// # Errors
/// The [`Fault`] that stopped the loop (after its record was sent and the pin raised):
/// [`FaultCode::CameraConfig`] if the source's camera is not the configured one,
/// [`FaultCode::FrameSource`], [`FaultCode::FrameSize`] or [`FaultCode::Output`].
pub fn run<S: FrameSource, W: Write, P: OutputPin>(
    localizer: &mut Localizer<'_>,
    config: &LocalizerConfig,
    source: &mut S,
    out: &mut W,
    pin: &mut StatusPin<P>,
    clock: &mut impl Clock,
    observer: &mut impl Observer,
) -> Result<u32, Fault> {
    if source.camera() != config.camera {
        return Err(report_fault(Fault::new(FaultCode::CameraConfig), 0, out, pin));
    }
    let mut output_cycles = 0;
    loop {
        let frames = localizer.frames();
        let frame = match source.next_frame() {
            Ok(Some(frame)) => frame,
            Ok(None) => return Ok(frames),
            Err(_) => return Err(report_fault(Fault::new(FaultCode::FrameSource), frames, out, pin)),
        };
        let len = frame.bytes.len() as u32;
        let record = localizer
            .process_with_hook(frame, clock, output_cycles, &mut observer.op_hook())
            .map_err(|_| report_fault(Fault::with_detail(FaultCode::FrameSize, len), frames, out, pin))?;
        let start = clock.now();
        write_record(out, &Record::Pose(record))
            .and_then(|()| out.flush())
            .map_err(|_| report_fault(Fault::new(FaultCode::Output), frames, out, pin))?;
        output_cycles = clock.now().wrapping_sub(start);
        observer.record_sent(&record);
        pin.heartbeat();
    }
}

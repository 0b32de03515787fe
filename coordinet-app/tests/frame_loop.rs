//! The frame loop on the host: boot, frames from memory, records into an in-memory writer, the
//! status pin checked transaction by transaction with embedded-hal-mock.

use coordinet_app::LocalizerConfig;
use coordinet_app::app::{self, Firmware, NoObserver, StatusPin};
use coordinet_app::boot::{Fault, FaultCode};
use coordinet_app::camera::{CameraConfig, PixelFormat};
use coordinet_app::seams::{NoClock, SliceFrames};
use coordinet_app::wire::{Decoder, Outcome, Record};
use coordinet_core::blob::AlignedBuf;
use coordinet_tests::golden;
use embedded_hal_mock::eh1::digital::{Mock as PinMock, State, Transaction as Pin};

const CAM: CameraConfig = CameraConfig { format: PixelFormat::Rgb888, width: 24, height: 16 };
const FIRMWARE: Firmware = Firmware { version: [0, 1, 0] };

fn config() -> LocalizerConfig {
    LocalizerConfig::road_vehicle(CAM, [16, 24, 3])
}

fn frames(n: usize) -> (Vec<u8>, Vec<u64>) {
    let bytes = (0..n * 16 * 24 * 3).map(|i| (i * 31 % 253) as u8).collect();
    let times = (0..n as u64).map(|i| 1_000_000 + i * 62_500).collect();
    (bytes, times)
}

/// The records of a capture, decoded (every frame must decode).
fn decode(out: &[u8]) -> Vec<Record> {
    let mut decoder = Decoder::new();
    out.iter().filter_map(|&b| decoder.push(b)).map(|r| r.expect("a valid frame")).collect()
}

fn records(out: &[u8]) -> usize {
    decode(out).len()
}

/// The status pin of a run that ends in a fault: low at boot, raised by the fault, nothing else.
fn pin_raised_by_a_fault() -> StatusPin<PinMock> {
    StatusPin::new(PinMock::new(&[Pin::set(State::Low), Pin::set(State::High)]))
}

/// Boots the golden int8 model (its boot record into `boot_out`), then runs `source` into `out`
/// until the loop stops with a fault: that fault and the frames processed by then. The status pin
/// is checked to go low at boot and high at the fault.
fn run_until_fault(
    source: &mut SliceFrames<'_>,
    boot_out: &mut Vec<u8>,
    out: &mut impl embedded_io::Write,
) -> (Fault, u32) {
    let region = AlignedBuf::from_bytes(golden::GOLDEN_I8);
    let mut arena = vec![0u8; 64 * 1024];
    let mut pin = pin_raised_by_a_fault();
    let mut loc = app::boot(FIRMWARE, region.as_bytes(), &mut arena, &config(), boot_out, &mut pin).unwrap();
    let fault = app::run(&mut loc, &config(), source, out, &mut pin, &mut NoClock, &mut NoObserver).err().unwrap();
    pin.release().done();
    (fault, loc.frames())
}

#[test]
fn boot_then_one_record_per_frame_and_a_heartbeat_each() {
    let region = AlignedBuf::from_bytes(&[golden::GOLDEN_I8, &[0xFF; 4096][..]].concat());
    let mut arena = vec![0u8; 64 * 1024];
    let mut expectations = vec![Pin::set(State::Low)];
    for i in 0..3 {
        expectations.push(Pin::set(if i % 2 == 0 { State::High } else { State::Low }));
    }
    let mut pin = StatusPin::new(PinMock::new(&expectations));
    let mut out = Vec::new();
    let mut loc = app::boot(FIRMWARE, region.as_bytes(), &mut arena, &config(), &mut out, &mut pin).unwrap();
    assert_eq!(records(&out), 1, "the boot record");
    let (bytes, times) = frames(3);
    let mut source = SliceFrames::new(CAM, &bytes, &times).unwrap();
    let n = app::run(&mut loc, &config(), &mut source, &mut out, &mut pin, &mut NoClock, &mut NoObserver).unwrap();
    assert_eq!(n, 3);
    let recs = decode(&out);
    assert_eq!(recs.len(), 4);
    let Record::Boot(boot) = recs[0] else { panic!("{:?}", recs[0]) };
    assert_eq!((boot.input_hwc, boot.ops, boot.int8), ([16, 24, 3], 21, true));
    for (i, r) in recs[1..].iter().enumerate() {
        let Record::Pose(p) = r else { panic!("{r:?}") };
        assert_eq!((p.frame, p.timestamp_us), (i as u32, times[i]));
        assert_eq!(p.outcome == Outcome::Initialised, i == 0, "{p:?}");
    }
    pin.release().done();
}

#[test]
fn an_empty_region_sends_a_fault_record_and_raises_the_pin() {
    let region = AlignedBuf::from_bytes(&[0xFF; 8192]);
    let mut arena = vec![0u8; 64 * 1024];
    let mut pin = pin_raised_by_a_fault();
    let mut out = Vec::new();
    let fault = app::boot(FIRMWARE, region.as_bytes(), &mut arena, &config(), &mut out, &mut pin).err().unwrap();
    assert_eq!(fault.code, FaultCode::ModelRegionEmpty);
    match decode(&out)[..] {
        [Record::Fault(f)] => assert_eq!((f.code, f.frames), (FaultCode::ModelRegionEmpty, 0)),
        ref other => panic!("{other:?}"),
    }
    pin.release().done();
}

#[test]
fn a_source_with_another_camera_is_a_fault_before_any_inference() {
    let other = CameraConfig { format: PixelFormat::Gray8, ..CAM };
    let bytes = vec![0u8; 16 * 24];
    let mut source = SliceFrames::new(other, &bytes, &[1]).unwrap();
    let (mut boot_out, mut out) = (Vec::new(), Vec::new());
    let (fault, processed) = run_until_fault(&mut source, &mut boot_out, &mut out);
    assert_eq!(fault.code, FaultCode::CameraConfig);
    assert_eq!(processed, 0);
    assert_eq!((records(&boot_out), records(&out)), (1, 1), "boot and fault");
}

/// A writer that takes `limit` bytes, then fails.
struct FailingWriter {
    limit: usize,
}

impl embedded_io::ErrorType for FailingWriter {
    type Error = embedded_io::ErrorKind;
}

impl embedded_io::Write for FailingWriter {
    fn write(&mut self, buf: &[u8]) -> Result<usize, Self::Error> {
        if self.limit == 0 {
            return Err(embedded_io::ErrorKind::BrokenPipe);
        }
        let n = buf.len().min(self.limit);
        self.limit -= n;
        Ok(n)
    }
    fn flush(&mut self) -> Result<(), Self::Error> {
        Ok(())
    }
}

#[test]
fn a_broken_link_stops_the_loop_with_an_output_fault() {
    let (bytes, times) = frames(2);
    let mut source = SliceFrames::new(CAM, &bytes, &times).unwrap();
    let mut out = FailingWriter { limit: 10 };
    let (fault, processed) = run_until_fault(&mut source, &mut Vec::new(), &mut out);
    assert_eq!(fault.code, FaultCode::Output);
    assert_eq!(processed, 1, "the frame was processed, its record not sent");
}

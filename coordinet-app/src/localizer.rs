//! One camera frame through the whole pipeline: preprocessing, CoordiNet, the EKF.
//!
//! # The measurement, exactly as the host builds it
//! `coordinet replay` (host) and the firmware must agree: the int8 network output bit for bit, the
//! filter as closely as two `libm`s allow. So the measurement is built with the same operations as
//! `host-tools`' `replay`/`filter` path, in the same precision:
//! - pose: the network's `t` and `q` widened to `f64`, [`Pose::from_xyz_xyzw`] (normalises `q`);
//! - variances: the *learned* `σ² = exp(ln σ²) / k` in `f64` (the blob's factors `k` divided out),
//!   with the filter in [`CovarianceMode::Calibrated`] mode multiplying them by `k` again (f32);
//! - a local origin: the first measurement's position (`f64`), subtracted before the `f32` filter
//!   and added back to its output, so that an `f32` state resolves millimetres far from the world
//!   origin;
//! - time: `timestamp_us as f64 * 1e-6` s.
//!
//! The only operation that is not the same code on both sides is `f64` `exp` (here the `libm` crate,
//! on the host the platform's), and inside the filter the `f32` trigonometry (`libm` against the
//! platform's): each correctly rounded or within an ulp, which is why the poses are compared with a
//! stated tolerance and the network output bit for bit.

use coordinet_core::blob::Model;
use coordinet_core::blob::format::{DType, header};
use coordinet_core::geom::{Pose, quat_to_xyzw};
use coordinet_core::model::{Input, NoHook, OpHook, Output, run_with_hook};
use coordinet_core::nn::QuantParams;
use coordinet_ekf::{CoordinetEkf, CoordinetMeasurement, CovarianceMode, FilterConfig, UpdateOutcome};

use crate::boot::{Fault, FaultCode};
use crate::camera::CameraConfig;
use crate::preprocess::{FrameError, Preprocessor};
use crate::seams::{Clock, Frame};
use crate::wire::{BootRecord, Outcome, PoseRecord, StageCycles};

/// How the application is set up.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct LocalizerConfig {
    /// What the camera delivers.
    pub camera: CameraConfig,
    /// The model input `[H, W, C]` the camera pipeline was built for: a blob with another input is
    /// refused at boot ([`FaultCode::ModelShapeMismatch`]).
    pub model_input: [u32; 3],
    /// The filter. With [`LocalizerConfig::blob_calibration`] its covariance mode is replaced.
    pub filter: FilterConfig<f32>,
    /// Filter with the network's variances times the blob's calibration factors (paper §3.3):
    /// [`CovarianceMode::Calibrated`] with the blob's factors. Otherwise `filter.covariance` as given.
    pub blob_calibration: bool,
}

impl LocalizerConfig {
    /// The road-vehicle filter profile for camera poses ([`FilterConfig::road_vehicle_camera`]: the
    /// network's poses are in the camera's optical frame) with the blob's calibration.
    pub fn road_vehicle(camera: CameraConfig, model_input: [u32; 3]) -> Self {
        LocalizerConfig { camera, model_input, filter: FilterConfig::road_vehicle_camera(), blob_calibration: true }
    }
}

/// The model's input tensor, inside the caller's arena.
enum InputTensor<'a> {
    I8(&'a mut [i8]),
    F32(&'a mut [f32]),
}

/// The localisation pipeline, built once at boot. See the [module docs](self).
pub struct Localizer<'a> {
    model: Model<'a>,
    preprocessor: Preprocessor,
    input: InputTensor<'a>,
    arena: &'a mut [u8],
    arena_reserved: usize,
    ekf: CoordinetEkf<f32>,
    calibration: [f32; 4],
    origin: Option<[f64; 3]>,
    frames: u32,
}

const ALIGN: usize = 16;

fn round_up(n: usize) -> usize {
    n.div_ceil(ALIGN) * ALIGN
}

/// Bytes of input tensor, `[H·W·C]` values of the input's type.
fn input_bytes(model: &Model<'_>) -> Option<(usize, bool)> {
    let t = model.tensor(model.metadata().input_tensor as usize)?;
    Some((t.byte_len(), t.dtype == DType::I8))
}

/// The arena a [`Localizer`] needs for `model`, from any start address: the input tensor and the
/// executor's arena, each 16-byte aligned.
pub fn arena_bytes_needed(model: &Model<'_>) -> usize {
    let input = input_bytes(model).map_or(0, |(n, _)| n);
    (ALIGN - 1) + round_up(input) + model.arena_bytes()
}

impl<'a> Localizer<'a> {
    /// Checks the model against the configuration and sets everything up. `model` comes from
    /// [`crate::boot::check_model_region`]; `arena` must hold [`arena_bytes_needed`] bytes.
    ///
    /// # Errors
    /// [`FaultCode::ModelShapeMismatch`], [`FaultCode::CameraConfig`],
    /// [`FaultCode::ArenaTooSmall`] (detail: bytes needed) or [`FaultCode::FilterConfig`].
    pub fn new(model: Model<'a>, arena: &'a mut [u8], config: &LocalizerConfig) -> Result<Self, Fault> {
        let meta = *model.metadata();
        if meta.input_hwc != config.model_input {
            let [h, w, c] = meta.input_hwc;
            return Err(Fault::with_detail(FaultCode::ModelShapeMismatch, (h << 20) | (w << 8) | c));
        }
        let (in_bytes, int8) = input_bytes(&model).ok_or(Fault::new(FaultCode::ModelInvalid))?;
        let quant = match int8 {
            true => {
                let t = model.tensor(meta.input_tensor as usize).ok_or(Fault::new(FaultCode::ModelInvalid))?;
                let (scale, zero_point) = t.scale_zero_point().ok_or(Fault::new(FaultCode::ModelInvalid))?;
                Some(QuantParams { scale, zero_point })
            }
            false => None,
        };
        let preprocessor = Preprocessor::new(config.camera, meta.input_hwc, meta.mean, meta.std, quant)
            .map_err(|_| Fault::new(FaultCode::CameraConfig))?;
        let arena_reserved = arena.len();
        let needed = arena_bytes_needed(&model);
        let too_small = Fault::with_detail(FaultCode::ArenaTooSmall, needed as u32);
        let skip = (ALIGN - arena.as_ptr() as usize % ALIGN) % ALIGN;
        let arena = arena.get_mut(skip..).ok_or(too_small)?;
        if arena.len() < round_up(in_bytes) + model.arena_bytes() {
            return Err(too_small);
        }
        let (input, arena) = arena.split_at_mut_checked(round_up(in_bytes)).ok_or(too_small)?;
        let input = input.get_mut(..in_bytes).ok_or(too_small)?;
        let input = match int8 {
            true => InputTensor::I8(bytemuck::cast_slice_mut(input)),
            false => InputTensor::F32(bytemuck::try_cast_slice_mut(input).map_err(|_| too_small)?),
        };
        let mut filter = config.filter;
        if config.blob_calibration {
            let k = meta.calibration;
            filter.covariance =
                CovarianceMode::Calibrated { translation_factors: [k[0], k[1], k[2]], rotation_factor: k[3] };
        }
        let ekf = CoordinetEkf::new(filter).map_err(|_| Fault::new(FaultCode::FilterConfig))?;
        Ok(Localizer {
            model,
            preprocessor,
            input,
            arena,
            arena_reserved,
            ekf,
            calibration: meta.calibration,
            origin: None,
            frames: 0,
        })
    }

    /// The model.
    pub fn model(&self) -> &Model<'a> {
        &self.model
    }

    /// The filter.
    pub fn filter(&self) -> &CoordinetEkf<f32> {
        &self.ekf
    }

    /// Frames processed since boot.
    pub fn frames(&self) -> u32 {
        self.frames
    }

    /// The boot summary for this model, in a region of `region_bytes`.
    pub fn boot_record(&self, firmware: [u8; 3], region_bytes: usize, camera: CameraConfig) -> BootRecord {
        let bytes = self.model.bytes();
        let field = |o: usize| bytes.get(o..o + 4).map_or(0, |b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]));
        let version = field(header::MAJOR);
        let [h, w, c] = self.model.metadata().input_hwc;
        BootRecord {
            firmware,
            blob_version: [version as u16, (version >> 16) as u16],
            model_bytes: bytes.len() as u32,
            model_crc: field(header::CRC),
            region_bytes: region_bytes as u32,
            input_hwc: [h as u16, w as u16, c as u16],
            int8: matches!(self.input, InputTensor::I8(_)),
            ops: self.model.op_count() as u16,
            arena_needed: arena_bytes_needed(&self.model) as u32,
            arena_reserved: self.arena_reserved as u32,
            calibration: self.calibration,
            camera: [u16::from(camera.format.code()), camera.width, camera.height],
        }
    }

    /// Processes one frame. `output_cycles` is what writing the previous record cost (it goes into
    /// this record's [`StageCycles::output`]).
    ///
    /// # Errors
    /// Only a frame of the wrong size ([`FrameError`]); every other problem of a frame (a network
    /// output that is not finite, a measurement the filter refuses) is reported in the record.
    pub fn process(
        &mut self,
        frame: Frame<'_>,
        clock: &mut impl Clock,
        output_cycles: u32,
    ) -> Result<PoseRecord, FrameError> {
        self.process_with_hook(frame, clock, output_cycles, &mut NoHook)
    }

    /// [`Localizer::process`], with `hook` called around every network op (per-op timing).
    ///
    /// # Errors
    /// As [`Localizer::process`].
    pub fn process_with_hook(
        &mut self,
        frame: Frame<'_>,
        clock: &mut impl Clock,
        output_cycles: u32,
        hook: &mut impl OpHook,
    ) -> Result<PoseRecord, FrameError> {
        let t0 = clock.now();
        let input = match &mut self.input {
            InputTensor::I8(buf) => {
                self.preprocessor.run_i8(frame.bytes, buf)?;
                Input::Quantized(buf)
            }
            InputTensor::F32(buf) => {
                self.preprocessor.run_f32(frame.bytes, buf)?;
                Input::Normalized(buf)
            }
        };
        let t1 = clock.now();
        let output = run_with_hook(&self.model, input, self.arena, hook).ok().filter(all_finite);
        let t2 = clock.now();
        let time = micros_to_seconds(frame.timestamp_us);
        let mut record = empty_record(self.frames, frame.timestamp_us, output);
        match output {
            Some(out) => self.update(time, &out, &mut record),
            None => {
                // A failed prediction leaves the filter as it was; the record says what happened.
                let _ = self.ekf.predict(time);
            }
        }
        self.fill_state(&mut record);
        let t3 = clock.now();
        record.cycles = StageCycles {
            preprocess: t1.wrapping_sub(t0),
            network: t2.wrapping_sub(t1),
            ekf: t3.wrapping_sub(t2),
            output: output_cycles,
        };
        self.frames = self.frames.wrapping_add(1);
        Ok(record)
    }

    /// The EKF update with the network's output (see the module docs for the exact construction).
    fn update(&mut self, time: f64, out: &Output, record: &mut PoseRecord) {
        let pose = Pose::from_xyz_xyzw(out.t.map(f64::from), out.q.map(f64::from)).unwrap_or_else(Pose::identity);
        let k = self.calibration.map(f64::from);
        let var = out.log_var.map(|s| libm::exp(f64::from(s)));
        let p = pose.translation;
        let origin = *self.origin.get_or_insert([p.x, p.y, p.z]);
        let local = [p.x - origin[0], p.y - origin[1], p.z - origin[2]];
        let m = CoordinetMeasurement::new(
            time,
            local.map(|v| v as f32),
            quat_to_xyzw(&pose.rotation).map(|v| v as f32),
            [var[0] / k[0], var[1] / k[1], var[2] / k[2]].map(|v| v as f32),
            (var[3] / k[3]) as f32,
        );
        match self.ekf.update_coordinet(&m) {
            Ok(report) => {
                record.outcome = match report.outcome {
                    UpdateOutcome::Initialised => Outcome::Initialised,
                    UpdateOutcome::Accepted => Outcome::Accepted,
                    UpdateOutcome::Rejected => Outcome::RejectedGate,
                    _ => Outcome::Uninformative,
                };
                record.d2 = report.mahalanobis_sq.unwrap_or(f32::NAN);
                record.gate_threshold = report.gate_threshold.unwrap_or(f32::NAN);
                record.variances_adjusted = report.variance_adjustments.any();
            }
            Err(_) => {
                record.outcome = Outcome::RejectedInvalid;
                let _ = self.ekf.predict(time);
            }
        }
    }

    /// The filter's pose and covariance into `record` (NaN before initialisation).
    fn fill_state(&self, record: &mut PoseRecord) {
        let (Some(pose), Some(origin)) = (self.ekf.pose(), self.origin) else { return };
        let t = pose.translation;
        record.position = [f64::from(t.x) + origin[0], f64::from(t.y) + origin[1], f64::from(t.z) + origin[2]];
        record.orientation = quat_to_xyzw(&pose.rotation);
        let cov = self.ekf.pose_covariance();
        let upper = (0..6).flat_map(|r| (r..6).map(move |c| (r, c)));
        for (slot, (r, c)) in record.pose_covariance.iter_mut().zip(upper) {
            *slot = cov.get((r, c)).copied().unwrap_or(f32::NAN);
        }
    }
}

fn all_finite(out: &Output) -> bool {
    out.t.iter().chain(&out.q).chain(&out.log_var).all(|v| v.is_finite())
}

/// Seconds from camera microseconds, as the host tools convert (`us as f64 * 1e-6`).
pub fn micros_to_seconds(us: u64) -> f64 {
    us as f64 * 1e-6
}

fn empty_record(frame: u32, timestamp_us: u64, output: Option<Output>) -> PoseRecord {
    let (net_t, net_q, net_log_var) = match output {
        Some(o) => (o.t, o.q, o.log_var),
        None => ([f32::NAN; 3], [f32::NAN; 4], [f32::NAN; 4]),
    };
    PoseRecord {
        frame,
        timestamp_us,
        outcome: Outcome::NetworkFailed,
        variances_adjusted: false,
        d2: f32::NAN,
        gate_threshold: f32::NAN,
        position: [f64::NAN; 3],
        orientation: [f32::NAN; 4],
        pose_covariance: [f32::NAN; 21],
        net_t,
        net_q,
        net_log_var,
        cycles: StageCycles::default(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::boot::check_model_region;
    use crate::camera::PixelFormat;
    use coordinet_core::blob::AlignedBuf;
    use coordinet_core::model::run;
    use coordinet_tests::golden;
    use std::vec;
    use std::vec::Vec;

    const CAM: CameraConfig = CameraConfig { format: PixelFormat::Rgb888, width: 24, height: 16 };
    const INPUT: [u32; 3] = [16, 24, 3];

    fn config() -> LocalizerConfig {
        LocalizerConfig::road_vehicle(CAM, INPUT)
    }

    /// Deterministic frames: a gradient that moves with `i`.
    fn frame(i: usize) -> Vec<u8> {
        (0..16 * 24 * 3).map(|p| ((p * 7 + i * 13) % 251) as u8).collect()
    }

    fn blob(bytes: &[u8]) -> AlignedBuf {
        AlignedBuf::from_bytes(bytes)
    }

    /// A golden blob and an arena for a localizer of it: the bytes it needs plus `spare`.
    struct GoldenSetup {
        blob: AlignedBuf,
        arena: Vec<u8>,
    }

    impl GoldenSetup {
        fn new(golden_blob: &[u8], spare: usize) -> Self {
            let blob = blob(golden_blob);
            let needed = arena_bytes_needed(&check_model_region(blob.as_bytes()).unwrap());
            GoldenSetup { blob, arena: vec![0u8; needed + spare] }
        }

        /// The localizer with the default configuration, and the model it runs.
        fn localizer(&mut self) -> (Localizer<'_>, Model<'_>) {
            let model = check_model_region(self.blob.as_bytes()).unwrap();
            (Localizer::new(model, &mut self.arena, &config()).unwrap(), model)
        }
    }

    #[test]
    fn the_network_output_is_the_executors_on_the_same_pixels_bit_for_bit() {
        for golden_blob in [golden::GOLDEN_I8, golden::GOLDEN_F32] {
            let mut setup = GoldenSetup::new(golden_blob, 0);
            let (mut loc, model) = setup.localizer();
            let mut exec_arena = vec![0u8; model.arena_bytes() + 16];
            for i in 0..4 {
                let f = frame(i);
                let r = loc
                    .process(Frame { timestamp_us: 1_000_000 + i as u64 * 62_500, bytes: &f }, &mut NoClock, 0)
                    .unwrap();
                let pixels: Vec<f32> = f.iter().map(|&v| f32::from(v) / 255.0).collect();
                let want = run(&model, &pixels, &mut exec_arena).unwrap();
                assert_eq!(r.net_t.map(f32::to_bits), want.t.map(f32::to_bits));
                assert_eq!(r.net_q.map(f32::to_bits), want.q.map(f32::to_bits));
                assert_eq!(r.net_log_var.map(f32::to_bits), want.log_var.map(f32::to_bits));
                assert_eq!(r.frame, i as u32);
            }
        }
    }

    use crate::seams::NoClock;

    /// A clock that advances by 10 per reading.
    struct Ticks(u32);
    impl Clock for Ticks {
        fn now(&mut self) -> u32 {
            self.0 = self.0.wrapping_add(10);
            self.0
        }
    }

    #[test]
    fn the_first_frame_initialises_the_filter_at_the_measurement() {
        let mut setup = GoldenSetup::new(golden::GOLDEN_I8, 0);
        let (mut loc, _) = setup.localizer();
        let f = frame(0);
        let mut clock = Ticks(u32::MAX - 15);
        let r = loc.process(Frame { timestamp_us: 5_000_000, bytes: &f }, &mut clock, 77).unwrap();
        assert_eq!(r.outcome, Outcome::Initialised);
        assert!(r.d2.is_nan() && r.gate_threshold.is_nan());
        for a in 0..3 {
            assert!((r.position[a] - f64::from(r.net_t[a])).abs() < 1e-3, "{r:?}");
        }
        assert!(r.pose_covariance.iter().all(|v| v.is_finite()));
        assert_eq!(r.cycles, StageCycles { preprocess: 10, network: 10, ekf: 10, output: 77 });
        let r2 = loc.process(Frame { timestamp_us: 5_062_500, bytes: &f }, &mut clock, 0).unwrap();
        assert!(matches!(r2.outcome, Outcome::Accepted | Outcome::RejectedGate | Outcome::Uninformative), "{r2:?}");
        assert!(r2.d2.is_finite());
        assert_eq!(loc.frames(), 2);
        assert!(loc.filter().is_initialised());
    }

    #[test]
    fn a_frame_of_the_wrong_size_is_an_error_and_changes_nothing() {
        let mut setup = GoldenSetup::new(golden::GOLDEN_I8, 0);
        let (mut loc, _) = setup.localizer();
        let short = vec![0u8; 16 * 24 * 3 - 1];
        assert!(loc.process(Frame { timestamp_us: 0, bytes: &short }, &mut NoClock, 0).is_err());
        assert_eq!(loc.frames(), 0);
        assert!(!loc.filter().is_initialised());
    }

    #[test]
    fn setup_faults() {
        let b = blob(golden::GOLDEN_I8);
        let model = check_model_region(b.as_bytes()).unwrap();
        let needed = arena_bytes_needed(&model);
        let mut storage = vec![0u8; needed + 16];
        // Any start address works with exactly `needed` bytes.
        for skip in 0..16 {
            let arena = &mut storage[skip..skip + needed];
            assert!(Localizer::new(model, arena, &config()).is_ok(), "skip {skip}");
        }
        let fault = Localizer::new(model, &mut storage[..needed - 16], &config()).err().unwrap();
        assert_eq!(fault, Fault::with_detail(FaultCode::ArenaTooSmall, needed as u32));
        let mismatched = LocalizerConfig { model_input: [16, 24, 1], ..config() };
        let fault = Localizer::new(model, &mut storage, &mismatched).err().unwrap();
        assert_eq!(fault.code, FaultCode::ModelShapeMismatch);
        assert_eq!(fault.detail, (16 << 20) | (24 << 8) | 3);
        let bad_camera = LocalizerConfig { camera: CameraConfig { width: 0, ..CAM }, ..config() };
        assert_eq!(Localizer::new(model, &mut storage, &bad_camera).err().unwrap().code, FaultCode::CameraConfig);
        let mut bad_filter = config();
        bad_filter.filter.variance_floor = -1.0;
        assert_eq!(Localizer::new(model, &mut storage, &bad_filter).err().unwrap().code, FaultCode::FilterConfig);
    }

    #[test]
    fn the_boot_record_describes_the_model() {
        let mut setup = GoldenSetup::new(golden::GOLDEN_I8, 100);
        let (loc, model) = setup.localizer();
        let r = loc.boot_record([0, 1, 0], 1 << 20, CAM);
        assert_eq!(r.model_bytes as usize, golden::GOLDEN_I8.len());
        assert_eq!(r.input_hwc, [16, 24, 3]);
        assert!(r.int8);
        assert_eq!(r.ops, 21);
        assert_eq!(r.blob_version, [1, 0]);
        assert_eq!(r.calibration, [1.0, 1.0, 1.5, 0.8]);
        assert_eq!(r.arena_reserved as usize, arena_bytes_needed(&model) + 100);
        assert_eq!(r.camera, [4, 24, 16]);
    }
}

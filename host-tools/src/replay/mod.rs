//! # Replaying a blob over a rendered set: the network, the EKF, the paper's metrics, the plots
//!
//! The work behind `coordinet replay` and `coordinet calibrate`, as library calls (`coordinet demo`
//! uses them without the command line):
//!
//! 1. [`run_frames`]: the blob over every frame of a [`Dataset`], frames in parallel (rayon, one
//!    engine per worker), outputs in frame order ([`NetworkRun`]).
//! 2. [`evaluate_run`]: per configuration ([`Configuration`]) the trajectory and its metrics
//!    ([`crate::evaluation`], i.e. `coordinet_core::metrics`), the EKF ([`crate::filtering`], in
//!    frame order, f32 as on the ECU), and the 1σ/2σ coverage of the raw predictions per axis
//!    ([`calibration::coverage`]). [`replay`] is 1 + 2.
//! 3. [`output::write_outputs`]: raw and filtered TUM files, filter reports, `metrics.json` and the
//!    three plots ([`plots`]), all published atomically.
//!
//! # Covariance configurations
//! The blob reports `σ² = k·exp(s)` with its calibration factors `k` folded in. The *learned*
//! variances are `exp(s)`: the blob's `σ²` divided by `k`. `learned` filters with those;
//! `calibrated` multiplies them by `k` (the blob's factors, or another blob's given with
//! `--calib-blob`, e.g. the output of `coordinet calibrate`) through the EKF's calibrated mode;
//! `fixed` uses one constant covariance for the whole sequence: per axis, the **median of the
//! learned variances over the sequence** (what a user without per-frame variances would tune to,
//! and the same scale as `learned`). `raw` (`--ekf off`) is the network alone.

pub mod calibration;
pub mod network;
pub mod output;
pub mod plots;

pub use network::{FrameOutput, NetworkRun, Precision, run_frames};

use crate::evaluation::{EvalOptions, Evaluation, evaluate};
use crate::filtering::{FilterSummary, run_filter};
use crate::io::dataset::{Dataset, DatasetError};
use crate::io::update_report::UpdateRow;
use crate::trajectory::{Measurement, StampedPose};
use calibration::{AxisSample, Coverage};
use coordinet_ekf::{CovarianceMode, EkfError, FilterConfig};

/// Why a replay failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ReplayError {
    /// The set could not be read.
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    /// The blob is not valid.
    #[error("{0}")]
    Model(String),
    /// The frames do not have the blob's input size.
    #[error("the frames are {frames:?} (H, W, C), the blob's input is {blob:?}")]
    InputShape {
        /// `[H, W, C]` of the frames.
        frames: [usize; 3],
        /// `[H, W, C]` of the blob.
        blob: [usize; 3],
    },
    /// The executor failed on a frame.
    #[error("frame {frame}: {message}")]
    Inference {
        /// The frame index.
        frame: usize,
        /// What happened.
        message: String,
    },
    /// The filter rejected its configuration.
    #[error("EKF: {0}")]
    Filter(EkfError),
    /// No prediction could be paired with ground truth, or a statistic was undefined.
    #[error("{0}")]
    Evaluation(String),
    /// Writing an output failed.
    #[error(transparent)]
    Write(crate::io::FileError),
    /// Drawing a plot failed.
    #[error("plot {name}: {message}")]
    Plot {
        /// The plot file name.
        name: String,
        /// What failed.
        message: String,
    },
}

/// One way of producing a trajectory from the network's outputs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Configuration {
    /// The network alone.
    Raw,
    /// EKF, one constant covariance (the median learned variances).
    Fixed,
    /// EKF, the learned variances (the blob's factors divided out).
    Learned,
    /// EKF, the learned variances times the calibration factors.
    Calibrated,
}

impl Configuration {
    /// Every EKF configuration.
    pub const EKF: [Configuration; 3] = [Configuration::Fixed, Configuration::Learned, Configuration::Calibrated];

    /// The name used in files and tables.
    pub fn name(self) -> &'static str {
        match self {
            Configuration::Raw => "raw",
            Configuration::Fixed => "fixed",
            Configuration::Learned => "learned",
            Configuration::Calibrated => "calibrated",
        }
    }
}

/// What [`evaluate_run`] does.
#[derive(Debug, Clone, PartialEq)]
pub struct ReplayOptions {
    /// EKF configurations to run (raw is always evaluated).
    pub ekf: Vec<Configuration>,
    /// The road-vehicle filter profile for camera poses ([`FilterConfig::road_vehicle_camera`]).
    pub road_vehicle: bool,
    /// Factors for `calibrated` instead of the blob's (e.g. from `coordinet calibrate`'s output).
    pub calibration: Option<[f32; 4]>,
}

impl Default for ReplayOptions {
    fn default() -> Self {
        ReplayOptions { ekf: Configuration::EKF.to_vec(), road_vehicle: false, calibration: None }
    }
}

/// One configuration's trajectory and metrics.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ConfigResult {
    /// Which configuration.
    pub configuration: Configuration,
    /// The paper's metrics against ground truth.
    #[serde(flatten)]
    pub evaluation: Evaluation,
    /// What the filter did (EKF configurations only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub filter: Option<FilterSummary>,
    /// The trajectory (raw: one pose per frame; EKF: from its initialisation on).
    #[serde(skip)]
    pub poses: Vec<StampedPose>,
    /// Position variances `(σ²x, σ²y)` of each pose (raw: calibrated prediction; EKF: state).
    #[serde(skip)]
    pub position_variance: Vec<[f64; 2]>,
    /// The filter's per-update report rows (EKF configurations only).
    #[serde(skip)]
    pub rows: Vec<UpdateRow>,
}

/// Everything a replay measured.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ReplayResult {
    /// The network run (precision, input, the blob's factors, time).
    pub network: NetworkRun,
    /// Frames in the set, and how many are marked occluded.
    pub frames: usize,
    /// Frames marked occluded.
    pub occluded_frames: usize,
    /// Factors the `calibrated` configuration used.
    pub calibration_used: [f64; 4],
    /// Where they came from: `blob` or `override`.
    pub calibration_source: &'static str,
    /// Variances of the `fixed` configuration (`Tx, Ty, Tz` m², `R` rad²).
    pub fixed_variances: [f64; 4],
    /// 1σ/2σ coverage of the raw predictions with the learned variances.
    pub coverage_learned: Coverage,
    /// The same with the calibrated variances.
    pub coverage_calibrated: Coverage,
    /// Raw first, then the EKF configurations in the order asked.
    pub configurations: Vec<ConfigResult>,
    /// Per-frame errors and learned variances (for plots).
    #[serde(skip)]
    pub samples: Vec<AxisSample>,
}

impl ReplayResult {
    /// The result of one configuration, if it ran.
    pub fn get(&self, c: Configuration) -> Option<&ConfigResult> {
        self.configurations.iter().find(|r| r.configuration == c)
    }
}

/// [`run_frames`] then [`evaluate_run`].
pub fn replay(
    blob: &[u8],
    dataset: &Dataset,
    options: &ReplayOptions,
    progress: &(dyn Fn() + Sync),
) -> Result<ReplayResult, ReplayError> {
    let network = run_frames(blob, &dataset.frames, progress)?;
    evaluate_run(network, dataset, options)
}

/// Association of the evaluation: predictions and EKF poses are at the frame times exactly.
const EVAL: EvalOptions = EvalOptions { max_dt: 1e-3, interpolate: false, min_step: 1e-3 };

/// The metrics, EKF runs and coverage of a network run over `dataset`.
pub fn evaluate_run(
    network: NetworkRun,
    dataset: &Dataset,
    options: &ReplayOptions,
) -> Result<ReplayResult, ReplayError> {
    let times: Vec<f64> = dataset.gt.iter().map(|p| p.t).collect();
    let learned = network.learned_measurements(&times);
    let (calibration_used, calibration_source) = match options.calibration {
        Some(k) => (k.map(f64::from), "override"),
        None => (network.calibration.map(f64::from), "blob"),
    };
    let samples: Vec<AxisSample> = learned
        .iter()
        .zip(&dataset.gt)
        .map(|(m, g)| AxisSample::new(&m.pose, [m.var_t[0], m.var_t[1], m.var_t[2], m.var_r], &g.pose))
        .collect();
    let no_samples = || ReplayError::Evaluation("no frame to evaluate".into());
    let coverage_learned = calibration::coverage(&samples, [1.0; 4]).ok_or_else(no_samples)?;
    let coverage_calibrated = calibration::coverage(&samples, calibration_used).ok_or_else(no_samples)?;
    let fixed_variances = median_variances(&learned).ok_or_else(no_samples)?;

    let raw_poses = network.poses(&times);
    let raw_var: Vec<[f64; 2]> =
        learned.iter().map(|m| [m.var_t[0] * calibration_used[0], m.var_t[1] * calibration_used[1]]).collect();
    let mut configurations = vec![ConfigResult {
        configuration: Configuration::Raw,
        evaluation: evaluate_poses(&raw_poses, Some(&learned), &dataset.gt)?,
        filter: None,
        poses: raw_poses,
        position_variance: raw_var,
        rows: Vec::new(),
    }];
    for &c in options.ekf.iter().filter(|c| **c != Configuration::Raw) {
        let mode = match c {
            Configuration::Fixed => CovarianceMode::Fixed {
                var_translation: [0, 1, 2].map(|a| fixed_variances[a] as f32),
                var_rotation: fixed_variances[3] as f32,
            },
            Configuration::Calibrated => CovarianceMode::Calibrated {
                translation_factors: [0, 1, 2].map(|a| calibration_used[a] as f32),
                rotation_factor: calibration_used[3] as f32,
            },
            _ => CovarianceMode::Learned,
        };
        configurations.push(filtered(c, mode, options.road_vehicle, &learned, &dataset.gt)?);
    }
    Ok(ReplayResult {
        frames: dataset.frames.n,
        occluded_frames: dataset.occluded.iter().filter(|o| **o).count(),
        network,
        calibration_used,
        calibration_source,
        fixed_variances,
        coverage_learned,
        coverage_calibrated,
        configurations,
        samples,
    })
}

fn evaluate_poses(
    poses: &[StampedPose],
    measurements: Option<&[Measurement]>,
    gt: &[StampedPose],
) -> Result<Evaluation, ReplayError> {
    evaluate(poses, measurements, gt, &EVAL)
        .ok_or_else(|| ReplayError::Evaluation("no pose could be paired with the ground truth".into()))
}

/// One EKF configuration over the learned measurements.
fn filtered(
    configuration: Configuration,
    covariance: CovarianceMode<f32>,
    road_vehicle: bool,
    learned: &[Measurement],
    gt: &[StampedPose],
) -> Result<ConfigResult, ReplayError> {
    let base = if road_vehicle { FilterConfig::<f32>::road_vehicle_camera() } else { FilterConfig::<f32>::default() };
    let run = run_filter(learned, FilterConfig { covariance, ..base }, || {}).map_err(ReplayError::Filter)?;
    // The filter outputs a pose per measurement from its initialisation on: the rows' suffix.
    let skip = run.rows.len().saturating_sub(run.poses.len());
    let position_variance =
        run.rows[skip..].iter().map(|r| [r.covariance_diagonal[0], r.covariance_diagonal[1]]).collect();
    Ok(ConfigResult {
        configuration,
        evaluation: evaluate_poses(&run.poses, None, gt)?,
        filter: Some(run.summary),
        poses: run.poses,
        position_variance,
        rows: run.rows,
    })
}

/// Per-axis medians of the learned variances.
fn median_variances(learned: &[Measurement]) -> Option<[f64; 4]> {
    let mut out = [0.0; 4];
    for (axis, slot) in out.iter_mut().enumerate() {
        let mut v: Vec<f64> = learned.iter().map(|m| if axis < 3 { m.var_t[axis] } else { m.var_r }).collect();
        *slot = coordinet_core::metrics::median(&mut v)?;
    }
    Some(out)
}

//! `coordinet filter`: the EKF over a measurement CSV (see [`crate::filtering`]), writing the
//! filtered trajectory (TUM) and the per-update report (CSV, [`crate::io::update_report`]).

use crate::exit::CliError;
use crate::filtering::{FilterRunner, FilterScalar, FilterSummary};
use crate::io::clash::{Named, check_outputs};
use crate::io::measurements::VariancePolicy;
use crate::io::update_report::UpdateRow;
use crate::io::{self, atomic::PendingFile};
use crate::output;
use crate::trajectory::{Measurement, StampedPose};
use crate::values::parse_numbers;
use clap::{Args, ValueEnum};
use coordinet_ekf::{CovarianceMode, FilterConfig, Gate, RotationCovariance};
use nalgebra::RealField;
use std::path::{Path, PathBuf};

const EXAMPLES: &str = "\
Defaults are robot_localization's (process noise, initial covariance) with the chi-square 99.9% gate
(22.458 for the 6-DoF pose). The report lists, per measurement, the outcome (initialised, accepted,
rejected-gate, rejected-uninformative, rejected-invalid:REASON), d^2, the gate threshold and the state covariance diagonal.

Examples:
  coordinet filter meas.csv -o ekf.tum                       # learned covariance, gated
  coordinet filter meas.csv -o ekf.tum --cov fixed --fixed-var 4,0.0001
  coordinet filter meas.csv -o ekf.tum --cov calibrated --calib 4,4,4,4 --report updates.csv
  coordinet filter meas.csv -o ekf.tum --gate off --rotation-cov paper
  coordinet filter meas.csv -o ekf.tum --road-vehicle               # ground-vehicle constraint + information gate";

/// Where the measurement covariance comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum CovArg {
    /// The network's per-frame variances.
    Learned,
    /// The network's variances times the --calib factors.
    Calibrated,
    /// The same --fixed-var variances for every frame.
    Fixed,
}

/// How σ²_R is spread over roll, pitch, yaw.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum RotationCovArg {
    /// The paper's diag(σ²R, σ²R, σ²R) on roll, pitch, yaw.
    Paper,
    /// Isotropic in the rotation tangent space, mapped through the Euler-angle Jacobian.
    Jacobian,
}

/// The forward axis of the measured poses (`--forward-axis`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ForwardAxisArg {
    /// Vehicle body poses: x forward.
    X,
    /// Camera poses in the optical frame: z forward.
    Z,
}

/// Scalar type of the filter.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum PrecisionArg {
    /// Single precision, as on the ECU.
    F32,
    /// Double precision.
    F64,
}

/// The gate setting.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum GateArg {
    /// No gating.
    Off,
    /// Reject when d² exceeds this.
    Threshold(f64),
}

fn parse_gate(s: &str) -> Result<GateArg, String> {
    if s.eq_ignore_ascii_case("off") {
        return Ok(GateArg::Off);
    }
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(GateArg::Threshold(v)),
        _ => Err(format!("`{s}` is neither `off` nor a positive chi-square threshold")),
    }
}

/// Arguments of `coordinet filter`.
#[derive(Debug, Args)]
#[command(after_help = EXAMPLES)]
pub struct FilterArgs {
    /// Measurement CSV (header t,x,y,z,qx,qy,qz,qw,var_tx,var_ty,var_tz,var_r).
    #[arg(value_name = "MEAS.csv")]
    pub measurements: PathBuf,
    /// Filtered trajectory, TUM format (t tx ty tz qx qy qz qw).
    #[arg(short, long, value_name = "OUT.tum")]
    pub output: PathBuf,
    /// Per-update report CSV [default: OUT with its extension replaced by .updates.csv].
    #[arg(long, value_name = "PATH")]
    pub report: Option<PathBuf>,
    /// Measurement covariance.
    #[arg(long, value_enum, default_value_t = CovArg::Learned)]
    pub cov: CovArg,
    /// Mahalanobis gate: a chi-square threshold on d², or `off` [default: 99.9% quantile for the measured DoF].
    #[arg(long, value_name = "CHI2|off", value_parser = parse_gate)]
    pub gate: Option<GateArg>,
    /// Calibration factors for --cov calibrated: FX,FY,FZ,FR (or one for all).
    #[arg(long, value_name = "FX,FY,FZ,FR", value_parser = |s: &str| parse_numbers::<4>(s, true))]
    pub calib: Option<[f64; 4]>,
    /// Variances for --cov fixed: VT (m², every axis), VR (rad²).
    #[arg(long, value_name = "VT,VR", value_parser = |s: &str| parse_numbers::<2>(s, false))]
    pub fixed_var: Option<[f64; 2]>,
    /// Rotation covariance mapping [default: the filter's default, jacobian].
    #[arg(long, value_enum)]
    pub rotation_cov: Option<RotationCovArg>,
    /// Multiply robot_localization's default process noise Q by this factor (1: the defaults).
    #[arg(long, value_name = "F", default_value_t = 1.0)]
    pub process_noise_scale: f64,
    /// Planar vehicle mode: fuse only x, y, yaw.
    #[arg(long)]
    pub planar: bool,
    /// Road-vehicle constraint: after every measurement fuse "body-frame lateral and vertical
    /// velocity are 0" with this standard deviation (m/s, e.g. 0.1). Off by default.
    #[arg(long, value_name = "SIGMA")]
    pub ground_vehicle: Option<f64>,
    /// Information gate: skip a measurement whose position variance exceeds RATIO times the
    /// filter's predicted position variance (e.g. 100: Kalman gain below 1%). Off by default.
    #[arg(long, value_name = "RATIO")]
    pub uninformative_ratio: Option<f64>,
    /// The road-vehicle profile: --ground-vehicle 0.1 --uninformative-ratio 100 (explicit values win).
    #[arg(long)]
    pub road_vehicle: bool,
    /// Which axis of the measured poses points forward, for the ground-vehicle constraint: `x` for
    /// vehicle body poses (y lateral, z vertical; RobotCar's INS, `simulate`), `z` for camera poses
    /// in the optical frame (x lateral, y vertical; CoordiNet's, `replay`'s `measurements.csv`).
    #[arg(long, value_enum, default_value_t = ForwardAxisArg::X)]
    pub forward_axis: ForwardAxisArg,
    /// Scalar type of the filter.
    #[arg(long, value_enum, default_value_t = PrecisionArg::F32)]
    pub precision: PrecisionArg,
    /// Pass zero and negative variances to the filter, which floors them (reported per row on
    /// stderr and in the report's `variances_adjusted` column). Without it such a row is refused.
    #[arg(long)]
    pub floor_variances: bool,
    /// Print the summary as JSON on stdout (it goes to stderr as text otherwise).
    #[arg(long)]
    pub json: bool,
}

/// `OUT.tum` → `OUT.updates.csv`.
pub fn default_report_path(output: &Path) -> PathBuf {
    output.with_extension("updates.csv")
}

fn config<T: RealField + Copy>(args: &FilterArgs) -> Result<FilterConfig<T>, CliError> {
    let t = nalgebra::convert::<f64, T>;
    let covariance = match (args.cov, args.calib, args.fixed_var) {
        (CovArg::Learned, None, None) => CovarianceMode::Learned,
        (CovArg::Calibrated, Some([fx, fy, fz, fr]), None) => {
            CovarianceMode::Calibrated { translation_factors: [t(fx), t(fy), t(fz)], rotation_factor: t(fr) }
        }
        (CovArg::Fixed, None, Some([vt, vr])) => {
            CovarianceMode::Fixed { var_translation: [t(vt); 3], var_rotation: t(vr) }
        }
        (CovArg::Calibrated, None, _) => return Err(CliError::input("--cov calibrated needs --calib FX,FY,FZ,FR")),
        (CovArg::Fixed, _, None) => return Err(CliError::input("--cov fixed needs --fixed-var VT,VR")),
        (_, Some(_), _) => return Err(CliError::input("--calib is only used with --cov calibrated")),
        (_, _, Some(_)) => return Err(CliError::input("--fixed-var is only used with --cov fixed")),
    };
    if !(args.process_noise_scale.is_finite() && args.process_noise_scale > 0.0) {
        return Err(CliError::input(format!("--process-noise-scale must be > 0, got {}", args.process_noise_scale)));
    }
    let base = if args.road_vehicle { FilterConfig::<T>::road_vehicle() } else { FilterConfig::<T>::default() };
    let axes = match args.forward_axis {
        ForwardAxisArg::X => coordinet_ekf::BodyAxes::Vehicle,
        ForwardAxisArg::Z => coordinet_ekf::BodyAxes::CameraOptical,
    };
    let ground_vehicle = match args.ground_vehicle {
        Some(sigma) => {
            Some(coordinet_ekf::GroundVehicle { lateral_velocity_std: t(sigma), vertical_velocity_std: t(sigma), axes })
        }
        None => base.ground_vehicle.map(|g| coordinet_ekf::GroundVehicle { axes, ..g }),
    };
    let uninformative_ratio = args.uninformative_ratio.map(t).or(base.uninformative_ratio);
    let mut config = FilterConfig::<T> { covariance, planar: args.planar, ground_vehicle, uninformative_ratio, ..base };
    let scale = t(args.process_noise_scale);
    config.process_noise = config.process_noise.map(|q| q * scale);
    if let Some(gate) = args.gate {
        config.gate = match gate {
            GateArg::Off => Gate::Disabled,
            GateArg::Threshold(v) => Gate::Threshold(t(v)),
        };
    }
    if let Some(r) = args.rotation_cov {
        config.rotation_covariance = match r {
            RotationCovArg::Paper => RotationCovariance::PaperDiagonal,
            RotationCovArg::Jacobian => RotationCovariance::TangentIsotropic,
        };
    }
    config.validate().map_err(CliError::input)?;
    Ok(config)
}

/// How many floored rows are named one by one on stderr (the rest are counted).
const FLOOR_NOTES: usize = 10;

/// The outputs being written.
struct Outputs {
    tum: PendingFile,
    report: PendingFile,
}

impl Outputs {
    fn create(tum: &Path, report: &Path) -> Result<Self, CliError> {
        let mut out = Outputs {
            tum: PendingFile::create(tum).map_err(CliError::writing)?,
            report: PendingFile::create(report).map_err(CliError::writing)?,
        };
        io::tum::write_tum_header(out.tum.writer()).map_err(|e| CliError::writing(out.tum.wrap(e)))?;
        io::update_report::write_report_header(out.report.writer())
            .map_err(|e| CliError::writing(out.report.wrap(e)))?;
        Ok(out)
    }

    fn write(&mut self, pose: Option<StampedPose>, row: &UpdateRow) -> Result<(), CliError> {
        if let Some(p) = pose {
            io::tum::write_tum_pose(self.tum.writer(), &p).map_err(|e| CliError::writing(self.tum.wrap(e)))?;
        }
        io::update_report::write_report_row(self.report.writer(), row)
            .map_err(|e| CliError::writing(self.report.wrap(e)))
    }
}

/// Streams the measurements through the filter into the outputs; returns the summary and the
/// number of rows whose variances were floored on request.
fn filter<T: FilterScalar>(args: &FilterArgs, out: &mut Outputs) -> Result<(FilterSummary, usize), CliError> {
    let mut runner = FilterRunner::new(config::<T>(args)?).map_err(CliError::input)?;
    let policy = if args.floor_variances { VariancePolicy::PassToFilter } else { VariancePolicy::Refuse };
    let mut reader = io::open_measurements(&args.measurements, policy).map_err(CliError::reading)?;
    let bar = crate::progress::counter("filter");
    let mut floored = 0;
    while let Some(m) = reader.next() {
        let m = m.map_err(CliError::reading)?;
        let (pose, row) = runner.step(&m);
        if let Some(column) = non_positive_variance(&m) {
            floored += 1;
            if floored <= FLOOR_NOTES {
                let line = reader.line();
                output::stderr_line(&format!(
                    "{}:{line}: {column} is not positive; floored by the filter (--floor-variances){}",
                    args.measurements.display(),
                    if row.variances_adjusted { "" } else { " [not adjusted]" }
                ))?;
            }
        }
        out.write(pose, &row)?;
        bar.inc(1);
    }
    bar.finish_and_clear();
    Ok((runner.summary(), floored))
}

/// The first variance column of `m` that is zero or negative.
fn non_positive_variance(m: &Measurement) -> Option<&'static str> {
    let v = [m.var_t[0], m.var_t[1], m.var_t[2], m.var_r];
    v.iter().position(|&x| x <= 0.0).map(|i| ["var_tx", "var_ty", "var_tz", "var_r"][i])
}

/// Runs `coordinet filter`.
pub fn run(args: &FilterArgs) -> Result<(), CliError> {
    // Check the options before reading anything.
    match args.precision {
        PrecisionArg::F32 => config::<f32>(args).map(|_| ())?,
        PrecisionArg::F64 => config::<f64>(args).map(|_| ())?,
    }
    let report_path = args.report.clone().unwrap_or_else(|| default_report_path(&args.output));
    let report_arg = if args.report.is_some() { "--report" } else { "(default report)" };
    check_outputs(
        &[Named::new("MEAS.csv", &args.measurements)],
        &[Named::new("-o", &args.output), Named::new(report_arg, &report_path)],
    )
    .map_err(CliError::input)?;
    let mut out = Outputs::create(&args.output, &report_path)?;
    let (s, floored) = match args.precision {
        PrecisionArg::F32 => filter::<f32>(args, &mut out)?,
        PrecisionArg::F64 => filter::<f64>(args, &mut out)?,
    };
    if s.poses == 0 {
        return Err(CliError::input(format!(
            "{}: the filter accepted no measurement, nothing to write",
            args.measurements.display()
        )));
    }
    io::atomic::commit_all(vec![out.tum, out.report]).map_err(CliError::writing)?;
    if floored > FLOOR_NOTES {
        output::stderr_line(&format!("filter: {} more rows floored", floored - FLOOR_NOTES))?;
    }
    if args.json {
        let doc = serde_json::json!({
            "measurements_path": args.measurements,
            "output": args.output,
            "report": report_path,
            "summary": s,
            "variances_floored": floored,
        });
        output::stdout_line(&serde_json::to_string_pretty(&doc).map_err(CliError::runtime)?)
    } else {
        output::stderr_line(&format!(
            "filter: {} measurements: {} initialised, {} accepted, {} rejected by the gate, {} skipped as \
             uninformative, {} invalid, {} with adjusted variances ({} floored on request); wrote {} poses to {} \
             and the report to {}",
            s.measurements,
            s.initialised,
            s.accepted,
            s.rejected_gate,
            s.rejected_uninformative,
            s.rejected_invalid,
            s.variances_adjusted,
            floored,
            s.poses,
            args.output.display(),
            report_path.display()
        ))
    }
}

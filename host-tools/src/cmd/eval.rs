//! `coordinet eval`: the paper's metrics for one or more trajectories against ground truth (see
//! [`crate::evaluation`]), as a table, a markdown table (with raw/estimate ratios) or JSON.

use crate::evaluation::{EstimateRow, EvalOptions, Evaluation, evaluate_stream};
use crate::exit::CliError;
use crate::io::{self, FileError, TrajectoryFormat};
use crate::output;
use clap::Args;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

const EXAMPLES: &str = "\
EST and GT may each be a TUM trajectory, a measurement CSV or a RobotCar ins.csv (detected from the
first line). RobotCar frame: x = northing, y = easting, z = down (NED, metres), orientation from
roll, pitch, yaw as given. With several EST files, the first is the baseline of the ratio columns
(baseline error / this error: above 1 means better than the baseline).

Examples:
  coordinet eval ekf.tum --gt ins.csv
  coordinet eval meas.csv ekf.tum --gt ins.csv --interpolate --markdown
  coordinet eval meas.csv --gt ins.csv --only-accepted ekf.updates.csv --json
  coordinet filter test.csv -o ekf.tum --cov calibrated \
      --calib \"$(coordinet eval calibration.csv --gt calibration-gt.tum --calib-factors)\"";

/// Arguments of `coordinet eval`.
#[derive(Debug, Args)]
#[command(after_help = EXAMPLES)]
pub struct EvalArgs {
    /// Trajectories to evaluate (TUM, measurement CSV or RobotCar ins.csv).
    #[arg(required = true, value_name = "EST")]
    pub estimates: Vec<PathBuf>,
    /// Ground truth (TUM, measurement CSV or RobotCar ins.csv).
    #[arg(long, value_name = "GT")]
    pub gt: PathBuf,
    /// Name of each EST in the output, in order (default: the file name).
    #[arg(long, value_name = "NAME")]
    pub label: Vec<String>,
    /// Largest time difference between an estimate and its ground-truth sample (s).
    #[arg(long, value_name = "S", default_value_t = 0.02)]
    pub max_dt: f64,
    /// Interpolate the ground truth at the estimate times (linear/slerp) instead of taking the nearest sample.
    #[arg(long)]
    pub interpolate: bool,
    /// Steps shorter than this (m) are merged by the smoothness score.
    #[arg(long, value_name = "M", default_value_t = 0.001)]
    pub min_step: f64,
    /// Evaluate only the estimates whose update was accepted in this `filter` report.
    #[arg(long, value_name = "REPORT.csv")]
    pub only_accepted: Option<PathBuf>,
    /// Print JSON instead of a table.
    #[arg(long, conflicts_with_all = ["markdown", "calib_factors"])]
    pub json: bool,
    /// Print only the variance calibration factors of a measurement CSV as `FX,FY,FZ,FR`, the
    /// format `filter --calib` takes.
    #[arg(long, conflicts_with = "markdown")]
    pub calib_factors: bool,
    /// Print a markdown table.
    #[arg(long)]
    pub markdown: bool,
}

/// One evaluated trajectory.
#[derive(Debug, serde::Serialize)]
struct Row {
    label: String,
    path: PathBuf,
    format: TrajectoryFormat,
    #[serde(flatten)]
    evaluation: Evaluation,
}

/// Keeps the estimates whose time is (within 1 µs) one of the accepted update times of a report,
/// walking both in time order (each strictly increases).
struct OnlyAccepted<E, A: Iterator> {
    estimates: E,
    accepted: std::iter::Peekable<A>,
}

impl<E, A> Iterator for OnlyAccepted<E, A>
where
    E: Iterator<Item = Result<EstimateRow, FileError>>,
    A: Iterator<Item = Result<f64, FileError>>,
{
    type Item = Result<EstimateRow, FileError>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            let row = match self.estimates.next()? {
                Ok(row) => row,
                Err(e) => return Some(Err(e)),
            };
            let t = row.0.t;
            while self.accepted.next_if(|a| a.as_ref().is_ok_and(|&a| a < t - 1e-6)).is_some() {}
            match self.accepted.peek() {
                Some(Ok(a)) if (a - t).abs() <= 1e-6 => return Some(Ok(row)),
                Some(Err(_)) => return self.accepted.next().and_then(|r| r.err()).map(Err),
                _ => {}
            }
        }
    }
}

fn check_options(args: &EvalArgs) -> Result<(), CliError> {
    if !(args.max_dt.is_finite() && args.max_dt >= 0.0) {
        return Err(CliError::input(format!("--max-dt must be a finite number >= 0, got {}", args.max_dt)));
    }
    if !(args.min_step.is_finite() && args.min_step >= 0.0) {
        return Err(CliError::input(format!("--min-step must be a finite number >= 0, got {}", args.min_step)));
    }
    if !args.label.is_empty() && args.label.len() != args.estimates.len() {
        return Err(CliError::input(format!(
            "{} --label given for {} EST files: give one per file or none",
            args.label.len(),
            args.estimates.len()
        )));
    }
    Ok(())
}

/// Streams one EST file against the ground truth; the row and the ground truth's format and size.
fn evaluate_file(args: &EvalArgs, k: usize, options: &EvalOptions) -> Result<(Row, TrajectoryFormat, usize), CliError> {
    let path = &args.estimates[k];
    let (gt_format, gt) = io::open_trajectory(&args.gt).map_err(CliError::reading)?;
    let gt = gt.map(|r| r.map(|r| r.pose));
    let (format, est) = io::open_trajectory(path).map_err(CliError::reading)?;
    let est = est.map(|r| r.map(|r| (r.pose, r.measurement)));
    let (evaluation, gt_samples) = match &args.only_accepted {
        Some(p) => {
            let accepted = io::open_accepted_times(p).map_err(CliError::reading)?.peekable();
            evaluate_stream(OnlyAccepted { estimates: est, accepted }, gt, options)
        }
        None => evaluate_stream(est, gt, options),
    }?;
    let evaluation = evaluation.ok_or_else(|| {
        CliError::input(format!(
            "{}: no estimate is within {} s of a ground-truth sample of {}{}",
            path.display(),
            args.max_dt,
            args.gt.display(),
            if args.only_accepted.is_some() { " (after --only-accepted)" } else { "" }
        ))
    })?;
    let label = args.label.get(k).cloned().unwrap_or_else(|| file_label(path));
    Ok((Row { label, path: path.clone(), format, evaluation }, gt_format, gt_samples))
}

/// Runs `coordinet eval`.
pub fn run(args: &EvalArgs) -> Result<(), CliError> {
    check_options(args)?;
    let options = EvalOptions { max_dt: args.max_dt, interpolate: args.interpolate, min_step: args.min_step };
    let mut rows = Vec::with_capacity(args.estimates.len());
    let (mut gt_format, mut gt_samples) = (TrajectoryFormat::Tum, 0);
    for k in 0..args.estimates.len() {
        let (row, format, samples) = evaluate_file(args, k, &options)?;
        (gt_format, gt_samples) = (format, samples);
        rows.push(row);
    }

    let text = if args.calib_factors {
        let Some([x, y, z, r]) = rows[0].evaluation.variance_calibration else {
            return Err(CliError::input(format!(
                "{}: --calib-factors needs a measurement CSV (with variances) as EST",
                rows[0].path.display()
            )));
        };
        format!("{x},{y},{z},{r}\n")
    } else if args.json {
        let doc = serde_json::json!({
            "ground_truth": { "path": args.gt, "format": gt_format, "poses": gt_samples },
            "max_dt": args.max_dt,
            "interpolate": args.interpolate,
            "min_step": args.min_step,
            "estimates": rows,
        });
        serde_json::to_string_pretty(&doc).map_err(CliError::runtime)? + "\n"
    } else if args.markdown {
        markdown(&rows)
    } else {
        table(&rows, &args.gt, gt_format)
    };
    output::stdout(&text)
}

fn file_label(path: &Path) -> String {
    path.file_name().map_or_else(|| path.display().to_string(), |n| n.to_string_lossy().into_owned())
}

fn fmt_opt(v: Option<f64>, digits: usize) -> String {
    v.map_or_else(|| "-".to_string(), |v| format!("{v:.digits$}"))
}

/// `baseline / value`, the improvement factor of a row over the first one.
fn ratio(baseline: f64, value: f64) -> Option<f64> {
    (value > 0.0).then(|| baseline / value)
}

/// Median, mean and max of the translation (m) and of the rotation (degrees) errors.
fn errors(e: &Evaluation) -> [f64; 6] {
    let (t, r) = (&e.translation_m, &e.rotation_deg);
    [t.median, t.mean, t.max, r.median, r.mean, r.max]
}

fn table(rows: &[Row], gt: &Path, gt_format: TrajectoryFormat) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "ground truth: {} ({gt_format})", gt.display());
    let width = rows.iter().map(|r| r.label.len()).max().unwrap_or(0).max(8);
    let _ = writeln!(
        s,
        "{:<width$}  {:>7}  {:>8} {:>8} {:>8}  {:>8} {:>8} {:>8}  {:>7}",
        "estimate", "frames", "t med", "t mean", "t max", "r med", "r mean", "r max", "s"
    );
    let _ = writeln!(s, "{:<width$}  {:>7}  {:>26}  {:>26}", "", "", "translation (m)", "rotation (deg)");
    for r in rows {
        let e = &r.evaluation;
        let [tm, ta, tx, rm, ra, rx] = errors(e).map(|v| format!("{v:>8.3}"));
        let smoothness = fmt_opt(e.smoothness, 4);
        let _ =
            writeln!(s, "{:<width$}  {:>7}  {tm} {ta} {tx}  {rm} {ra} {rx}  {smoothness:>7}", r.label, e.associated);
    }
    for r in rows {
        let e = &r.evaluation;
        if e.associated < e.estimates {
            let _ =
                writeln!(s, "{}: {} of {} estimates not associated", r.label, e.estimates - e.associated, e.estimates);
        }
        if let Some([x, y, z, rot]) = e.variance_calibration {
            let _ = writeln!(
                s,
                "{}: variance calibration factors (median e²/σ² ÷ 0.455) x {x:.3}, y {y:.3}, z {z:.3}, R {rot:.3}",
                r.label
            );
        }
    }
    s
}

fn markdown(rows: &[Row]) -> String {
    let mut s = String::new();
    let ratios = rows.len() > 1;
    s.push_str("| estimate | frames | median t (m) | mean t (m) | max t (m) | median r (°) | mean r (°) | max r (°) | smoothness s |");
    if ratios {
        s.push_str(" max ratio | mean ratio | s ratio |");
    }
    s.push('\n');
    s.push_str("|---|---:|---:|---:|---:|---:|---:|---:|---:|");
    if ratios {
        s.push_str("---:|---:|---:|");
    }
    s.push('\n');
    let base = &rows[0].evaluation;
    for r in rows {
        let e = &r.evaluation;
        let cells = errors(e).map(|v| format!("{v:.2}")).join(" | ");
        let _ = write!(s, "| {} | {} | {cells} | {} |", r.label, e.associated, fmt_opt(e.smoothness, 3));
        if ratios {
            let s_ratio = base.smoothness.zip(e.smoothness).and_then(|(b, v)| ratio(b, v));
            let _ = write!(
                s,
                " {} | {} | {} |",
                fmt_opt(ratio(base.translation_m.max, e.translation_m.max), 1),
                fmt_opt(ratio(base.translation_m.mean, e.translation_m.mean), 2),
                fmt_opt(s_ratio, 1)
            );
        }
        s.push('\n');
    }
    s
}

//! `coordinet demo`: the paper end to end on a drive no training frame came from, with nothing
//! but this binary.
//!
//! Everything it needs is compiled in: the committed world around the RobotCar LOOP
//! (`data/synth/robotcar-loop.world.json`), the demo drive (an excerpt of the held-out recording,
//! `data/robotcar-loop-demo/`) and the sample CoordiNet's f32 and int8 blobs
//! (`models/sample/`). It renders the drive under conditions no training or calibration set used,
//! runs both blobs over every frame, the EKF with fixed, learned and calibrated covariance, and
//! prints the paper's metrics for each, with the plots written under `-o DIR`.

use super::synth::{stack_frames, to_local};
use crate::exit::CliError;
use crate::io::dataset::Dataset;
use crate::io::{camera_times, robotcar};
use crate::output;
use crate::replay::{self, Configuration, ReplayOptions, ReplayResult};
use crate::trajectory::StampedPose;
use clap::Args;
use coordinet_core::geom::Pose;
use coordinet_synth::{Conditions, Intrinsics, World, camera, render_sequence};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The committed world (see `data/synth/README.md`).
pub const WORLD: &str = include_str!("../../../data/synth/robotcar-loop.world.json");
/// The demo drive: RobotCar `ins.csv` excerpt of the held-out recording.
pub const DEMO_INS: &str = include_str!("../../../data/robotcar-loop-demo/ins.csv");
/// Its camera times.
pub const DEMO_TIMES: &str = include_str!("../../../data/robotcar-loop-demo/stereo.timestamps");
/// The sample model, f32 blob.
pub const SAMPLE_F32: &[u8] = include_bytes!("../../../models/sample/coordinet-sample-f32.cnb");
/// The sample model, int8 blob.
pub const SAMPLE_INT8: &[u8] = include_bytes!("../../../models/sample/coordinet-sample-int8.cnb");
/// Conditions seed of the demo (no training, calibration or test set uses it; `models/README.md`).
pub const DEMO_CONDITIONS: u64 = 9001;
/// Marker file of a demo output directory (a directory holding it may be overwritten).
const MARKER: &str = "demo.json";

const EXAMPLES: &str = "\
Examples:
  coordinet demo                      # the whole 34 s demo drive, outputs in ./coordinet-demo
  coordinet demo --seconds 10 --json  # a shorter drive, the numbers as JSON";

/// Arguments of `coordinet demo`.
#[derive(Debug, Args)]
#[command(after_help = EXAMPLES)]
pub struct DemoArgs {
    /// Output directory (created; an earlier demo's output is replaced, anything else refused).
    #[arg(short, long, default_value = "coordinet-demo", value_name = "DIR")]
    pub output: PathBuf,
    /// Only the first SECONDS of the demo drive.
    #[arg(long, value_name = "SECONDS")]
    pub seconds: Option<f64>,
    /// Keep every N-th camera frame (the camera runs at 16 Hz).
    #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u64).range(1..=16))]
    pub stride: u64,
    /// Conditions seed of the rendering.
    #[arg(long, default_value_t = DEMO_CONDITIONS)]
    pub conditions: u64,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
}

/// What the demo measured, per precision.
#[derive(Debug, serde::Serialize)]
pub struct DemoSummary {
    /// Frames rendered.
    pub frames: usize,
    /// Rendering time (s).
    pub render_seconds: f64,
    /// f32 then int8.
    pub precisions: Vec<DemoPrecision>,
    /// int8 raw median translation error ÷ f32's.
    pub int8_over_f32_median: f64,
}

/// One precision's results.
#[derive(Debug, serde::Serialize)]
pub struct DemoPrecision {
    /// `f32` or `int8`.
    pub precision: String,
    /// Everything replay measured.
    pub result: serde_json::Value,
    /// Raw ÷ EKF-calibrated maximum translation error.
    pub max_error_ratio: f64,
    /// Raw ÷ EKF-calibrated smoothness.
    pub smoothness_ratio: f64,
    /// Where the outputs went.
    pub dir: PathBuf,
}

/// Runs `coordinet demo`.
pub fn run(args: &DemoArgs) -> Result<(), CliError> {
    check_output_dir(&args.output)?;
    let (dataset, render_seconds) = render_demo(args)?;
    let mut precisions = Vec::new();
    let mut results = Vec::new();
    for (name, blob) in [("f32", SAMPLE_F32), ("int8", SAMPLE_INT8)] {
        let result = replay::replay(blob, &dataset, &ReplayOptions::default(), &|| {}).map_err(CliError::runtime)?;
        let dir = args.output.join(name);
        replay::output::write_outputs(&result, &dataset, None, &dir).map_err(CliError::runtime)?;
        precisions.push(precision_summary(name, &result, dir)?);
        results.push(result);
    }
    let median = |r: &ReplayResult| r.get(Configuration::Raw).map_or(f64::NAN, |c| c.evaluation.translation_m.median);
    let summary = DemoSummary {
        frames: dataset.frames.n,
        render_seconds,
        int8_over_f32_median: median(&results[1]) / median(&results[0]),
        precisions,
    };
    let json = serde_json::to_string_pretty(&summary).map_err(CliError::runtime)?;
    std::fs::write(args.output.join(MARKER), format!("{json}\n"))
        .map_err(|e| CliError::runtime(format!("{}: {e}", args.output.join(MARKER).display())))?;
    if args.json {
        return output::stdout_line(&json);
    }
    output::stdout(&text_report(&summary, &results, &args.output))
}

/// Refuses an existing output directory that is not empty and not an earlier demo's.
fn check_output_dir(dir: &Path) -> Result<(), CliError> {
    if dir.exists() {
        let empty = std::fs::read_dir(dir).is_ok_and(|mut d| d.next().is_none());
        if !dir.is_dir() || !(empty || dir.join(MARKER).is_file()) {
            return Err(CliError::input(format!(
                "-o {}: exists and is neither empty nor an earlier demo's output; choose another directory",
                dir.display()
            )));
        }
    }
    std::fs::create_dir_all(dir).map_err(|e| CliError::runtime(format!("{}: {e}", dir.display())))
}

/// Renders the demo drive into an in-memory set.
fn render_demo(args: &DemoArgs) -> Result<(Dataset, f64), CliError> {
    let world = World::from_json(WORLD).map_err(CliError::runtime)?;
    let ins_path = Path::new("data/robotcar-loop-demo/ins.csv (built in)");
    let ins = robotcar::parse_ins(DEMO_INS.as_bytes(), ins_path).map_err(CliError::runtime)?;
    let times_path = Path::new("data/robotcar-loop-demo/stereo.timestamps (built in)");
    let mut times = camera_times::parse_camera_times(DEMO_TIMES.as_bytes(), times_path).map_err(CliError::runtime)?;
    if let Some(s) = args.seconds {
        if !(s > 0.0 && s.is_finite()) {
            return Err(CliError::input(format!("--seconds {s}: must be positive")));
        }
        let t0 = times[0];
        times.retain(|t| t - t0 <= s);
    }
    let times: Vec<f64> = times.into_iter().step_by(args.stride as usize).collect();
    let body = to_local(&ins, world.file.origin);
    let cameras: Vec<(f64, Pose<f64>)> =
        times.iter().filter_map(|&t| camera::interpolate(&body, t).map(|b| (t, camera::camera_pose(&b)))).collect();
    let (h, w) = blob_input(SAMPLE_F32)?;
    let intrinsics = Intrinsics::new(h, w).map_err(CliError::runtime)?;
    let cond = Conditions::generate(args.conditions, times[0], times[times.len() - 1]);
    let start = std::time::Instant::now();
    let frames = render_sequence(&world, intrinsics, &cameras, &cond).map_err(CliError::runtime)?;
    let seconds = start.elapsed().as_secs_f64();
    let dataset = Dataset {
        dir: args.output.clone(),
        frames: stack_frames(&frames, h, w),
        gt: cameras.iter().map(|(t, pose)| StampedPose { t: *t, pose: *pose }).collect(),
        occluded_fraction: frames.iter().map(|f| f64::from(f.occluded_fraction)).collect(),
        occluded: frames.iter().map(|f| f.occluded()).collect(),
        gt_path: PathBuf::from("demo drive (rendered)"),
    };
    Ok((dataset, seconds))
}

fn blob_input(blob: &[u8]) -> Result<(usize, usize), CliError> {
    let (_, [h, w, _], _) = replay::network::blob_info(blob).map_err(CliError::runtime)?;
    Ok((h as usize, w as usize))
}

fn precision_summary(name: &str, r: &ReplayResult, dir: PathBuf) -> Result<DemoPrecision, CliError> {
    let missing = || CliError::runtime("a configuration did not run");
    let raw = r.get(Configuration::Raw).ok_or_else(missing)?;
    let cal = r.get(Configuration::Calibrated).ok_or_else(missing)?;
    let ratio = |a: Option<f64>, b: Option<f64>| match (a, b) {
        (Some(a), Some(b)) if b > 0.0 => a / b,
        _ => f64::NAN,
    };
    Ok(DemoPrecision {
        precision: name.into(),
        result: serde_json::to_value(r).map_err(CliError::runtime)?,
        max_error_ratio: raw.evaluation.translation_m.max / cal.evaluation.translation_m.max,
        smoothness_ratio: ratio(raw.evaluation.smoothness, cal.evaluation.smoothness),
        dir,
    })
}

fn text_report(s: &DemoSummary, results: &[ReplayResult], out: &Path) -> String {
    let mut t = String::new();
    let _ = writeln!(
        t,
        "coordinet demo: {} frames of the held-out drive rendered in {:.1} s, sample CoordiNet in f32 and int8\n",
        s.frames, s.render_seconds
    );
    for (p, r) in s.precisions.iter().zip(results) {
        let _ = writeln!(t, "== {} ({})", p.precision, p.dir.display());
        t.push_str(&replay::output::table(r));
        let _ = writeln!(
            t,
            "EKF calibrated vs raw: max error ÷ {:.2}, smoothness ÷ {:.2}\n",
            p.max_error_ratio, p.smoothness_ratio
        );
    }
    let _ = writeln!(t, "int8 / f32 raw median translation error: {:.3}", s.int8_over_f32_median);
    let _ = writeln!(t, "plots: {}/{{f32,int8}}/*.png; numbers: {}/{MARKER}", out.display(), out.display());
    t
}

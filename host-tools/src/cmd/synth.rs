//! `coordinet synth world|render`: the procedural city around real drives, and its camera views.
//!
//! The work is `coordinet_synth`'s; this module reads the drives (RobotCar `ins.csv` or TUM), turns
//! them into local body poses, and writes the world file and the rendered sets.

use crate::exit::CliError;
use crate::io::dataset::Frames;
use crate::io::render_set::{RenderSet, RenderSetError, write_render_set};
use crate::io::{self, TrajectoryFormat, atomic::PendingFile};
use crate::output;
use crate::trajectory::StampedPose;
use crate::values::parse_numbers;
use clap::{Args, Subcommand};
use coordinet_core::geom::Pose;
use coordinet_synth::{Conditions, Intrinsics, World, camera};
use nalgebra::Vector3;
use sha2::Digest;
use std::io::Write;
use std::path::{Path, PathBuf};

/// Largest rendered set (frames × H × W × 3 bytes), checked before rendering: the frames are held
/// in memory until the set is written.
pub const MAX_SET_BYTES: u64 = 1 << 30;

const EXAMPLES: &str = "\
Examples:
  coordinet synth world --roads a/ins.csv,b/ins.csv --seed 1 -o world.json
  coordinet synth render --world world.json --traj a/ins.csv --times a/stereo.timestamps \\
      --size 64x112 --conditions 7 -o frames_a/";

/// Arguments of `coordinet synth`.
#[derive(Debug, Args)]
#[command(after_help = EXAMPLES)]
pub struct SynthArgs {
    /// What to make.
    #[command(subcommand)]
    pub what: SynthCommand,
}

/// `synth world` or `synth render`.
#[derive(Debug, Subcommand)]
#[non_exhaustive]
pub enum SynthCommand {
    /// Build a deterministic city around one or more drives.
    World(WorldArgs),
    /// Render the camera view along a trajectory.
    Render(RenderArgs),
}

/// Arguments of `coordinet synth world`.
#[derive(Debug, Args)]
pub struct WorldArgs {
    /// The drives the roads follow: RobotCar `ins.csv` files (comma separated).
    #[arg(long, value_name = "INS.csv[,INS.csv…]", value_delimiter = ',', required = true)]
    pub roads: Vec<PathBuf>,
    /// Seed of the city.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// The world file to write (JSON).
    #[arg(short, long, value_name = "WORLD")]
    pub output: PathBuf,
}

/// Arguments of `coordinet synth render`.
#[derive(Debug, Args)]
pub struct RenderArgs {
    /// The world file.
    #[arg(long, value_name = "WORLD")]
    pub world: PathBuf,
    /// Vehicle trajectory: RobotCar `ins.csv` (UTM, made local with the world's origin) or TUM
    /// (vehicle body poses already in the world's local frame).
    #[arg(long, value_name = "INS.csv|TUM")]
    pub traj: PathBuf,
    /// Camera times (RobotCar `*.timestamps`); default: the trajectory's own sample times.
    #[arg(long, value_name = "TIMESTAMPS")]
    pub times: Option<PathBuf>,
    /// Image size `HxW`.
    #[arg(long, default_value = "96x160", value_parser = parse_size)]
    pub size: (usize, usize),
    /// Seed of the drive's conditions (sun, exposure, tint, noise, traffic); 0 = nominal, none.
    #[arg(long, default_value_t = 0)]
    pub conditions: u64,
    /// Only camera times in `[START, END]` seconds after the first camera time.
    #[arg(long, value_name = "START,END")]
    pub window: Option<String>,
    /// Training augmentation: move each frame's vehicle pose sideways by up to METRES and turn it
    /// by up to DEGREES (uniform, per frame, seeded by `--conditions`); the written poses are the
    /// moved ones. Off by default.
    #[arg(long, value_name = "METRES,DEGREES", allow_hyphen_values = true)]
    pub view_jitter: Option<String>,
    /// Keep every N-th camera time.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=1000))]
    pub stride: u64,
    /// Output directory (must not exist, or be empty).
    #[arg(short, long, value_name = "DIR")]
    pub output: PathBuf,
}

fn parse_size(s: &str) -> Result<(usize, usize), String> {
    let (h, w) = s.split_once(['x', 'X']).ok_or_else(|| format!("`{s}` is not HxW (e.g. 96x160)"))?;
    let n = |v: &str| v.trim().parse::<usize>().map_err(|_| format!("`{v}` in `{s}` is not a whole number"));
    let (h, w) = (n(h)?, n(w)?);
    Intrinsics::new(h, w).map_err(|e| e.to_string())?;
    Ok((h, w))
}

/// Runs `coordinet synth`.
pub fn run(args: &SynthArgs) -> Result<(), CliError> {
    match &args.what {
        SynthCommand::World(a) => world(a),
        SynthCommand::Render(a) => render(a),
    }
}

fn world(args: &WorldArgs) -> Result<(), CliError> {
    let inputs: Vec<_> = args.roads.iter().map(|p| io::clash::Named::new("--roads", p)).collect();
    io::clash::check_outputs(&inputs, &[io::clash::Named::new("-o", &args.output)]).map_err(CliError::input)?;
    let mut drives = Vec::new();
    for path in &args.roads {
        let (format, traj) = io::read_trajectory(path).map_err(CliError::reading)?;
        if format != TrajectoryFormat::RobotCarIns {
            return Err(CliError::input(format!(
                "{}: roads come from RobotCar ins.csv files, this is {format}",
                path.display()
            )));
        }
        drives.push(traj.poses.iter().map(|p| [p.pose.translation.x, p.pose.translation.y]).collect::<Vec<_>>());
    }
    let w = World::generate(&drives, args.seed).map_err(|e| CliError::input(format!("--roads: {e}")))?;
    let mut file = PendingFile::create(&args.output).map_err(CliError::writing)?;
    let json = w.to_json();
    file.writer().write_all(json.as_bytes()).map_err(|e| CliError::writing(file.wrap(e)))?;
    io::atomic::commit_all(vec![file]).map_err(CliError::writing)?;
    output::stdout_line(&format!(
        "wrote {}: {} objects around {} roads, origin N {} E {} (seed {})",
        args.output.display(),
        w.file.objects.len(),
        w.file.roads.len(),
        w.file.origin[0],
        w.file.origin[1],
        args.seed
    ))
}

/// Reads a world file; errors name it.
pub fn read_world(path: &Path) -> Result<(World, String), CliError> {
    let bytes = io::read_bytes(path).map_err(CliError::reading)?;
    let text = std::str::from_utf8(&bytes)
        .map_err(|_| CliError::input(format!("{}: not a UTF-8 world file", path.display())))?;
    let w = World::from_json(text).map_err(|e| CliError::input(format!("{}: {e}", path.display())))?;
    Ok((w, hex(&sha2::Sha256::digest(&bytes))))
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// Body poses in the world's local frame: INS rows shifted by the origin, TUM rows as they are;
/// both put on the flat ground (`z = 0`), orientation kept.
pub fn local_body_poses(world: &World, path: &Path) -> Result<Vec<(f64, Pose<f64>)>, CliError> {
    let (format, traj) = io::read_trajectory(path).map_err(CliError::reading)?;
    let [on, oe] = match format {
        TrajectoryFormat::RobotCarIns => world.file.origin,
        TrajectoryFormat::Tum => [0.0, 0.0],
        other => {
            return Err(CliError::input(format!("{}: --traj takes ins.csv or TUM, this is {other}", path.display())));
        }
    };
    Ok(to_local(&traj.poses, [on, oe]))
}

/// Vehicle poses shifted by `origin` (`[northing, easting]`, m) into the world's local frame and
/// put on its flat ground (`z = 0`), orientation kept.
pub fn to_local(poses: &[StampedPose], origin: [f64; 2]) -> Vec<(f64, Pose<f64>)> {
    poses
        .iter()
        .map(|p| {
            let t = p.pose.translation;
            (p.t, Pose::new(Vector3::new(t.x - origin[0], t.y - origin[1], 0.0), p.pose.rotation))
        })
        .collect()
}

/// Rendered frames of `h × w` pixels as one set of frames, in order.
pub fn stack_frames(frames: &[coordinet_synth::Frame], h: usize, w: usize) -> Frames {
    let mut pixels = Vec::with_capacity(frames.len() * h * w * 3);
    for f in frames {
        pixels.extend_from_slice(&f.rgb);
    }
    Frames { n: frames.len(), h, w, pixels }
}

/// The camera times to render: `--times` (or the trajectory's own), `--window`, `--stride`; each
/// must lie within the trajectory.
fn camera_times(args: &RenderArgs, body: &[(f64, Pose<f64>)]) -> Result<Vec<f64>, CliError> {
    let mut times = match &args.times {
        Some(p) => io::read_camera_times(p).map_err(CliError::reading)?,
        None => body.iter().map(|b| b.0).collect(),
    };
    if let Some(w) = &args.window {
        let [start, end] = parse_numbers::<2>(w, false).map_err(|e| CliError::input(format!("--window: {e}")))?;
        if !(start >= 0.0 && end > start) {
            return Err(CliError::input(format!("--window: need 0 <= START < END, got {start},{end}")));
        }
        let t0 = times.first().copied().unwrap_or(0.0);
        times.retain(|t| *t - t0 >= start && *t - t0 <= end);
    }
    let times: Vec<f64> = times.into_iter().step_by(args.stride as usize).collect();
    if times.is_empty() {
        return Err(CliError::input("no camera time to render (check --times and --window)"));
    }
    let (first, last) = (body[0].0, body[body.len() - 1].0);
    if let Some(t) = times.iter().find(|t| !(**t >= first && **t <= last)) {
        let src = args.times.as_ref().unwrap_or(&args.traj);
        return Err(CliError::input(format!(
            "{}: camera time {t} is outside the trajectory {} [{first}, {last}]",
            src.display(),
            args.traj.display()
        )));
    }
    Ok(times)
}

/// `--view-jitter METRES,DEGREES`, seeded by the conditions seed.
fn view_jitter(args: &RenderArgs) -> Result<Option<camera::ViewJitter>, CliError> {
    let Some(spec) = &args.view_jitter else { return Ok(None) };
    let [lateral, yaw] = parse_numbers::<2>(spec, false).map_err(|e| CliError::input(format!("--view-jitter: {e}")))?;
    let seed = args.conditions ^ 0x5EED_0F0F_F5E7;
    camera::ViewJitter::new(lateral, yaw, seed).map(Some).map_err(|e| CliError::input(format!("--view-jitter: {e}")))
}

fn render(args: &RenderArgs) -> Result<(), CliError> {
    // The output is a directory that must not exist or be empty, so it cannot be an input:
    // `write_render_set` refuses anything else before writing.
    let (world, world_hash) = read_world(&args.world)?;
    let body = local_body_poses(&world, &args.traj)?;
    let times = camera_times(args, &body)?;
    let (h, w) = args.size;
    let intrinsics = Intrinsics::new(h, w).map_err(CliError::input)?;
    let bytes = times.len() as u64 * (h * w * 3) as u64;
    if bytes > MAX_SET_BYTES {
        return Err(CliError::input(format!(
            "{} frames of {h}x{w} would be {bytes} bytes, over the {MAX_SET_BYTES}-byte limit of one set; use --window or --stride",
            times.len()
        )));
    }
    let cond = if args.conditions == 0 {
        Conditions::nominal()
    } else {
        Conditions::generate(args.conditions, times[0], times[times.len() - 1])
    };
    let jitter = view_jitter(args)?;
    let cameras: Vec<(f64, Pose<f64>)> = times
        .iter()
        .enumerate()
        .map(|(i, &t)| {
            let body = camera::interpolate(&body, t).unwrap_or(body[0].1);
            let body = jitter.map_or(body, |j| j.apply(&body, i as u64));
            (t, camera::camera_pose(&body))
        })
        .collect();
    let start = std::time::Instant::now();
    let frames = coordinet_synth::render_sequence(&world, intrinsics, &cameras, &cond).map_err(CliError::input)?;
    let seconds = start.elapsed().as_secs_f64();
    let set_frames = stack_frames(&frames, h, w);
    let poses: Vec<StampedPose> = cameras.iter().map(|(t, pose)| StampedPose { t: *t, pose: *pose }).collect();
    let fractions: Vec<f64> = frames.iter().map(|f| f64::from(f.occluded_fraction)).collect();
    let info = serde_json::json!({
        "world": args.world.display().to_string(),
        "world_sha256": world_hash,
        "trajectory": args.traj.display().to_string(),
        "times": args.times.as_ref().map(|p| p.display().to_string()),
        "window": args.window,
        "stride": args.stride,
        "size": [h, w],
        "intrinsics": intrinsics,
        "mount_t_body": camera::MOUNT_T_BODY,
        "conditions": cond,
        "view_jitter": jitter,
        "frames": frames.len(),
        "occluded_frames": frames.iter().filter(|f| f.occluded()).count(),
    });
    let set = RenderSet { frames: &set_frames, poses: &poses, occluded_fraction: &fractions, info: &info };
    write_render_set(&args.output, &set).map_err(|e| match e {
        RenderSetError::Exists(_) => CliError::input(e),
        other => CliError::runtime(other),
    })?;
    output::stdout_line(&format!(
        "rendered {} frames of {h}x{w} in {seconds:.2} s ({:.0} frames/s), {} occluded; wrote {}",
        frames.len(),
        frames.len() as f64 / seconds.max(1e-9),
        info["occluded_frames"],
        args.output.display()
    ))
}

//! `coordinet frames`: a rendered set packed into a frame file for a QEMU run of the firmware
//! (the layout is `coordinet_app::frame_file`, the pixel conversions [`crate::camera_frames`]).

use crate::camera_frames::{convert, exact_micros};
use crate::exit::CliError;
use crate::io::atomic::{PendingFile, commit_all};
use crate::io::clash::{Named, check_outputs};
use crate::io::dataset::{DatasetError, read_frame_times, read_frames_npy};
use crate::output;
use clap::{Args, ValueEnum};
use coordinet_app::camera::{CameraConfig, PixelFormat};
use coordinet_app::frame_file::{WriteFrameFileError, write_frame_file};
use std::path::PathBuf;

const EXAMPLES: &str = "\
SETDIR is a set rendered by `coordinet synth render` (frames.npy, frames.csv; docs/synth.md). Each
frame's time t (seconds) becomes the integer microseconds us with us * 1e-6 == t exactly (the rule
of every microsecond reader of the host, so the firmware's records carry the set's very times); a
time without such an integer is an error naming its frames.csv line. Layout: docs/pose-record.md.

Conversions from the rendered RGB888, integer arithmetic (>> rounds down):
  rgb888  the bytes as rendered
  rgb565  truncation: (R>>3)<<11 | (G>>2)<<5 | B>>3, little-endian u16
  gray8   BT.601 luma, full range: Y = (77R + 150G + 29B + 128) >> 8
  yuyv    BT.601 limited range: Y = ((66R + 129G + 25B + 128) >> 8) + 16,
          U = ((-38R - 74G + 112B + 128) >> 8) + 128, V = ((112R - 94G - 18B + 128) >> 8) + 128;
          bytes Y0 U Y1 V per pixel pair, U and V averaged over the pair ((a + b + 1) >> 1);
          the width must be even

Examples:
  coordinet frames --frames test/ --format rgb888 -o test.cnf
  coordinet frames --frames test/ --format yuyv --first 100 --count 50 -o clip.cnf";

/// Camera pixel formats.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum FormatArg {
    /// 3 bytes per pixel, R G B.
    Rgb888,
    /// 16 bits per pixel (truncated).
    Rgb565,
    /// YUV 4:2:2, BT.601 limited range.
    Yuyv,
    /// BT.601 luma.
    Gray8,
}

impl FormatArg {
    fn pixel_format(self) -> PixelFormat {
        match self {
            FormatArg::Rgb888 => PixelFormat::Rgb888,
            FormatArg::Rgb565 => PixelFormat::Rgb565,
            FormatArg::Yuyv => PixelFormat::Yuyv422,
            FormatArg::Gray8 => PixelFormat::Gray8,
        }
    }
}

/// Arguments of `coordinet frames`.
#[derive(Debug, Args)]
#[command(after_help = EXAMPLES)]
pub struct FramesArgs {
    /// The rendered set directory.
    #[arg(long, value_name = "SETDIR")]
    pub frames: PathBuf,
    /// The camera's pixel format.
    #[arg(long, value_enum)]
    pub format: FormatArg,
    /// First frame to pack (0-based).
    #[arg(long, value_name = "K", default_value_t = 0)]
    pub first: usize,
    /// Frames to pack [default: all from --first on].
    #[arg(long, value_name = "N")]
    pub count: Option<usize>,
    /// Output frame file.
    #[arg(short, long, value_name = "OUT.cnf")]
    pub output: PathBuf,
}

fn dataset_error(e: DatasetError) -> CliError {
    if e.is_os_failure() { CliError::runtime(e) } else { CliError::input(e) }
}

/// Runs `coordinet frames`.
pub fn run(args: &FramesArgs) -> Result<(), CliError> {
    check_outputs(&[Named::new("--frames", &args.frames)], &[Named::new("-o", &args.output)])
        .map_err(CliError::input)?;
    let frames = read_frames_npy(&args.frames.join("frames.npy")).map_err(dataset_error)?;
    let csv = args.frames.join("frames.csv");
    let times = read_frame_times(&csv, frames.n).map_err(dataset_error)?;
    let count = args.count.unwrap_or(frames.n.saturating_sub(args.first));
    if count == 0 || args.first.checked_add(count).is_none_or(|end| end > frames.n) {
        return Err(CliError::input(format!(
            "--first {} --count {count}: the set has {} frames (0..{})",
            args.first, frames.n, frames.n
        )));
    }
    let format = args.format.pixel_format();
    let size = |v: usize, name: &str| {
        u16::try_from(v)
            .map_err(|_| CliError::input(format!("{}: frame {name} {v} does not fit a frame file", csv.display())))
    };
    let camera = CameraConfig { format, width: size(frames.w, "width")?, height: size(frames.h, "height")? };
    if camera.frame_bytes().is_none() {
        return Err(CliError::input(format!(
            "--format {:?}: the frames' width {} must be even",
            args.format, frames.w
        )));
    }
    let mut packed = Vec::with_capacity(count);
    for (k, &(t, line)) in times.iter().enumerate().skip(args.first).take(count) {
        let us = exact_micros(t).ok_or_else(|| {
            CliError::input(format!(
                "{}:{line}: column `t`: {t} s is not an integer number of microseconds (no us with us * 1e-6 == t)",
                csv.display()
            ))
        })?;
        let mut pixels = Vec::new();
        if !convert(frames.frame(k).unwrap_or_default(), frames.w, format, &mut pixels) {
            return Err(CliError::runtime(format!("frame {k}: conversion to {:?} failed", args.format)));
        }
        packed.push((us, pixels));
    }
    let mut f = PendingFile::create(&args.output).map_err(CliError::writing)?;
    write_frame_file(f.writer(), camera, packed.iter().map(|(us, p)| (*us, p.as_slice()))).map_err(|e| match e {
        WriteFrameFileError::Io(io) => CliError::writing(f.wrap(io)),
        other => CliError::input(format!("{}: {other}", args.frames.display())),
    })?;
    commit_all(vec![f]).map_err(CliError::writing)?;
    output::stderr_line(&format!(
        "frames: {count} frames {}x{} {:?} ({} bytes each) written to {}",
        frames.w,
        frames.h,
        args.format,
        camera.frame_bytes().unwrap_or(0),
        args.output.display()
    ))
}

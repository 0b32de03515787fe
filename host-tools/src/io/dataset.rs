//! A rendered image set (`coordinet synth render … -o DIR`, format in `docs/synth.md`): the frames,
//! their times and occlusion flags, and the ground-truth camera pose of every frame.
//!
//! | file | read as |
//! |---|---|
//! | `DIR/frames.npy` | `uint8` `(N, H, W, 3)`, C order, RGB: the frames, kept as `u8` HWC |
//! | `DIR/frames.csv` | `index,t,file,occluded_fraction,occluded`: `index` = 0, 1, …; `t` strictly increasing; fraction in `[0, 1]`; flag `0` or `1` |
//! | `DIR/poses.tum` or `--gt GT` | the ground truth (TUM, via [`super::tum`]; `--gt` takes any trajectory [`super::read_trajectory`] knows) |
//!
//! Validation: `frames.npy` must be a C-order `uint8` array of rank 4 with 3 channels and `N ≥ 1`;
//! `frames.csv` must have exactly `N` rows. The ground truth `DIR/poses.tum` (the default) must have
//! `N` poses at the frames' times (within [`TIME_TOLERANCE`]), line for line. A separate `--gt` is
//! instead interpolated at the frame times ([`crate::trajectory::interpolate`]: linear position,
//! slerp rotation) and must cover every frame. The `file` column is not opened (the PNG copies are
//! for people); the flag is not cross-checked against the fraction, which the renderer prints
//! rounded. Every error names the file and, where there is one, the line.

use super::csv_columns::{ColumnCsv, ExtraColumns};
use super::error::{FileError, IoErrorKind};
use super::fields::IncreasingTime;
use crate::trajectory::{StampedPose, interpolate};
use std::fmt;
use std::path::{Path, PathBuf};

/// Largest difference between a frame time in `frames.csv` and its pose time in `poses.tum` (s).
pub const TIME_TOLERANCE: f64 = 1e-6;

/// The columns of `frames.csv` this reader needs (others are ignored).
const FRAME_COLUMNS: [&str; 5] = ["index", "t", "file", "occluded_fraction", "occluded"];

/// The frames of a set: `n` images of `h × w × 3` bytes, RGB, HWC, one after the other.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Frames {
    /// Number of frames.
    pub n: usize,
    /// Height in pixels.
    pub h: usize,
    /// Width in pixels.
    pub w: usize,
    /// `n * h * w * 3` bytes.
    pub pixels: Vec<u8>,
}

impl Frames {
    /// Frame `i` as `h * w * 3` bytes (HWC); `None` past the end.
    pub fn frame(&self, i: usize) -> Option<&[u8]> {
        let len = self.h * self.w * 3;
        self.pixels.get(i * len..(i + 1) * len)
    }
}

/// A rendered set read and validated.
#[derive(Debug, Clone, PartialEq)]
pub struct Dataset {
    /// The directory it was read from.
    pub dir: PathBuf,
    /// The frames.
    pub frames: Frames,
    /// Ground-truth camera pose (`T_world_cam`) of every frame, at the frame's time.
    pub gt: Vec<StampedPose>,
    /// Fraction of each frame hidden by near vehicles.
    pub occluded_fraction: Vec<f64>,
    /// Whether each frame is marked occluded.
    pub occluded: Vec<bool>,
    /// The ground-truth file used.
    pub gt_path: PathBuf,
}

/// Why a set could not be read: a file error, or content that disagrees with another file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DatasetError {
    /// Reading or parsing one file failed.
    #[error(transparent)]
    File(#[from] FileError),
    /// A file is well formed but wrong for this set (shape, count, time, value).
    #[error("{}: {message}", place(path, *line))]
    Invalid {
        /// The file.
        path: PathBuf,
        /// 1-based line, when the problem belongs to one.
        line: Option<u64>,
        /// What is wrong.
        message: String,
    },
}

fn place(path: &Path, line: Option<u64>) -> Placed<'_> {
    Placed { path, line }
}

/// Formats `path[:line]` for [`DatasetError::Invalid`]; the message follows.
struct Placed<'a> {
    path: &'a Path,
    line: Option<u64>,
}

impl fmt::Display for Placed<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.line {
            Some(l) => write!(f, "{}:{l}", self.path.display()),
            None => write!(f, "{}", self.path.display()),
        }
    }
}

impl DatasetError {
    fn invalid(path: &Path, line: Option<u64>, message: impl Into<String>) -> Self {
        DatasetError::Invalid { path: path.to_path_buf(), line, message: message.into() }
    }

    /// True when the operating system failed on a file that exists (permissions, I/O): a runtime
    /// failure rather than bad input.
    pub fn is_os_failure(&self) -> bool {
        matches!(self, DatasetError::File(FileError { kind: IoErrorKind::Os(e), .. }) if e.kind() != std::io::ErrorKind::NotFound)
    }
}

/// One row of `frames.csv`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct FrameRow {
    t: f64,
    line: u64,
    fraction: f64,
    occluded: bool,
}

/// Reads the set in `dir`; the ground truth is `gt` when given, `dir/poses.tum` otherwise.
pub fn read_dataset(dir: &Path, gt: Option<&Path>) -> Result<Dataset, DatasetError> {
    let npy = dir.join("frames.npy");
    let frames = read_frames_npy(&npy)?;
    let csv_path = dir.join("frames.csv");
    let rows = read_frames_csv(&csv_path)?;
    if rows.len() != frames.n {
        let message = format!("{} rows, but {} holds {} frames", rows.len(), npy.display(), frames.n);
        return Err(DatasetError::invalid(&csv_path, None, message));
    }
    let default_gt = dir.join("poses.tum");
    let gt_path = gt.map_or(default_gt.clone(), Path::to_path_buf);
    let gt_poses = if gt.is_none_or(|g| g == default_gt) {
        poses_line_by_line(&gt_path, &rows)?
    } else {
        poses_interpolated(&gt_path, &rows)?
    };
    Ok(Dataset {
        dir: dir.to_path_buf(),
        frames,
        gt: gt_poses,
        occluded_fraction: rows.iter().map(|r| r.fraction).collect(),
        occluded: rows.iter().map(|r| r.occluded).collect(),
        gt_path,
    })
}

/// Reads `frames.npy`: `uint8`, C order, `(N, H, W, 3)`, `N, H, W ≥ 1`.
pub fn read_frames_npy(path: &Path) -> Result<Frames, DatasetError> {
    let bytes = super::read_bytes(path)?;
    let bad = |m: String| DatasetError::invalid(path, None, m);
    let npy = npyz::NpyFile::new(&bytes[..]).map_err(|e| bad(format!("not a .npy file: {e}")))?;
    if npy.order() != npyz::Order::C {
        return Err(bad("Fortran-order array; expected C order".into()));
    }
    let dtype = match npy.dtype() {
        npyz::DType::Plain(t) => t.to_string(),
        other => format!("{other:?}"),
    };
    if dtype != "|u1" && dtype != "<u1" {
        return Err(bad(format!("dtype {dtype}: expected uint8 ('|u1')")));
    }
    let shape: Vec<u64> = npy.shape().to_vec();
    let [n, h, w, 3] = shape[..] else {
        return Err(bad(format!("shape {shape:?}: expected (N, H, W, 3)")));
    };
    if n == 0 || h == 0 || w == 0 {
        return Err(bad(format!("shape {shape:?}: no frames (N, H and W must be at least 1)")));
    }
    let pixels = npy.into_vec::<u8>().map_err(|e| bad(format!("cannot read the data: {e}")))?;
    let dims = [n, h, w].map(|d| usize::try_from(d).unwrap_or(usize::MAX));
    let expected = dims.iter().try_fold(3usize, |acc, &d| acc.checked_mul(d));
    if expected != Some(pixels.len()) {
        return Err(bad(format!("holds {} bytes, shape {shape:?} needs more", pixels.len())));
    }
    Ok(Frames { n: dims[0], h: dims[1], w: dims[2], pixels })
}

fn read_frames_csv(path: &Path) -> Result<Vec<FrameRow>, DatasetError> {
    let bytes = super::read_bytes(path)?;
    let csv = ColumnCsv::open(bytes.as_slice(), path, &FRAME_COLUMNS, ExtraColumns::Ignore)?;
    let mut rows = Vec::new();
    let mut order = IncreasingTime::default();
    let mut invalid: Option<DatasetError> = None;
    csv.for_each_row(|place, f| {
        let index = place.integer("index", f[0])?;
        let t = place.finite("t", f[1])?;
        order.check(place, t)?;
        let fraction = place.finite("occluded_fraction", f[3])?;
        let flag = place.integer("occluded", f[4])?;
        let line = Some(place.line);
        let problem = if index != rows.len() as i64 {
            Some(format!("column `index`: {index}, expected {} (frames are numbered 0, 1, … in order)", rows.len()))
        } else if !(0.0..=1.0).contains(&fraction) {
            Some(format!("column `occluded_fraction`: {fraction} is outside [0, 1]"))
        } else if flag != 0 && flag != 1 {
            Some(format!("column `occluded`: {flag}, expected 0 or 1"))
        } else {
            None
        };
        if let Some(message) = problem {
            invalid = Some(DatasetError::invalid(place.path, line, message));
            // Stop the scan with any error; the real one is in `invalid`.
            return Err(place.error(IoErrorKind::Empty));
        }
        rows.push(FrameRow { t, line: place.line, fraction, occluded: flag == 1 });
        Ok(())
    })
    .map_err(|e| invalid.take().unwrap_or(DatasetError::File(e)))?;
    if rows.is_empty() {
        return Err(DatasetError::File(FileError::file(path, IoErrorKind::Empty)));
    }
    Ok(rows)
}

/// The frame times of a set's `frames.csv` (validated as [`read_dataset`] does), each with its
/// 1-based line; `n` is the number of frames in `frames.npy` (the row count must equal it).
pub fn read_frame_times(path: &Path, n: usize) -> Result<Vec<(f64, u64)>, DatasetError> {
    let rows = read_frames_csv(path)?;
    if rows.len() != n {
        return Err(DatasetError::invalid(path, None, format!("{} rows, but frames.npy holds {n} frames", rows.len())));
    }
    Ok(rows.iter().map(|r| (r.t, r.line)).collect())
}

/// The set's own `poses.tum`: one pose per frame, at the frame's time.
fn poses_line_by_line(path: &Path, rows: &[FrameRow]) -> Result<Vec<StampedPose>, DatasetError> {
    let poses = super::tum::parse_tum(super::read_bytes(path)?.as_slice(), path)?;
    if poses.len() != rows.len() {
        let message = format!("{} poses, but the set has {} frames (frames.csv)", poses.len(), rows.len());
        return Err(DatasetError::invalid(path, None, message));
    }
    for (k, (p, r)) in poses.iter().zip(rows).enumerate() {
        if (p.t - r.t).abs() > TIME_TOLERANCE {
            let message =
                format!("pose {k} is at t = {}, but frame {k} (frames.csv line {}) is at t = {}", p.t, r.line, r.t);
            return Err(DatasetError::invalid(path, None, message));
        }
    }
    Ok(poses.iter().zip(rows).map(|(p, r)| StampedPose { t: r.t, pose: p.pose }).collect())
}

/// A separate ground truth, interpolated at the frame times.
fn poses_interpolated(path: &Path, rows: &[FrameRow]) -> Result<Vec<StampedPose>, DatasetError> {
    let (_, traj) = super::read_trajectory(path)?;
    rows.iter()
        .enumerate()
        .map(|(k, r)| {
            interpolate(&traj.poses, r.t).map(|pose| StampedPose { t: r.t, pose }).ok_or_else(|| {
                let (first, last) = (traj.poses[0].t, traj.poses[traj.poses.len() - 1].t);
                let message = format!("frame {k} at t = {} is outside the ground truth's span [{first}, {last}]", r.t);
                DatasetError::invalid(path, None, message)
            })
        })
        .collect()
}

/// Writes a set in the `docs/synth.md` layout (`frames.npy`, `frames.csv`, `poses.tum`; no PNGs):
/// for tests and for tools that make small sets. Not atomic; `dir` must exist.
pub fn write_dataset(
    dir: &Path,
    frames: &Frames,
    gt: &[StampedPose],
    occluded_fraction: &[f64],
) -> std::io::Result<()> {
    use npyz::WriterBuilder;
    use std::fmt::Write as _;
    let mut npy = Vec::new();
    let shape = [frames.n, frames.h, frames.w, 3].map(|d| d as u64);
    let mut w = npyz::WriteOptions::<u8>::new().default_dtype().shape(&shape).writer(&mut npy).begin_nd()?;
    w.extend(frames.pixels.iter().copied())?;
    w.finish()?;
    std::fs::write(dir.join("frames.npy"), npy)?;
    let mut csv = String::from("index,t,file,occluded_fraction,occluded\n");
    for (k, p) in gt.iter().enumerate() {
        let f = occluded_fraction.get(k).copied().unwrap_or(0.0);
        let _ = writeln!(csv, "{k},{},frames/{k:06}.png,{f},{}", p.t, u8::from(f > 0.5));
    }
    std::fs::write(dir.join("frames.csv"), csv)?;
    let mut tum = Vec::new();
    super::tum::write_tum(&mut tum, gt)?;
    std::fs::write(dir.join("poses.tum"), tum)
}

#[cfg(test)]
mod tests {
    use super::*;
    use coordinet_core::geom::{Pose, quat_from_rpy};
    use nalgebra::Vector3;

    fn small(dir: &Path, n: usize) -> (Frames, Vec<StampedPose>) {
        let frames = Frames { n, h: 2, w: 3, pixels: (0..n * 18).map(|i| (i * 7 % 256) as u8).collect() };
        let gt: Vec<StampedPose> = (0..n)
            .map(|k| StampedPose {
                t: 10.0 + k as f64 * 0.1,
                pose: Pose::new(Vector3::new(k as f64, 0.5, 0.0), quat_from_rpy(0.0, 0.0, 0.1 * k as f64)),
            })
            .collect();
        let fractions: Vec<f64> = (0..n).map(|k| if k == 1 { 0.75 } else { 0.0 }).collect();
        write_dataset(dir, &frames, &gt, &fractions).unwrap();
        (frames, gt)
    }

    #[test]
    fn round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let (frames, gt) = small(dir.path(), 4);
        let d = read_dataset(dir.path(), None).unwrap();
        assert_eq!(d.frames, frames);
        assert_eq!(d.frames.frame(3).unwrap().len(), 18);
        assert!(d.frames.frame(4).is_none());
        assert_eq!(d.gt.len(), 4);
        assert_eq!(d.gt[2].pose.translation, gt[2].pose.translation);
        assert_eq!(d.occluded, [false, true, false, false]);
        // A separate ground truth at other times is interpolated.
        let coarse = dir.path().join("coarse.tum");
        let mut out = Vec::new();
        crate::io::tum::write_tum(&mut out, &[gt[0], gt[3]]).unwrap();
        std::fs::write(&coarse, out).unwrap();
        let d = read_dataset(dir.path(), Some(&coarse)).unwrap();
        assert!((d.gt[1].pose.translation.x - 1.0).abs() < 1e-9);
    }

    fn err(dir: &Path, gt: Option<&Path>) -> String {
        read_dataset(dir, gt).unwrap_err().to_string()
    }

    #[test]
    fn errors_name_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let (_, gt) = small(dir.path(), 3);
        let p = dir.path();
        let csv = std::fs::read_to_string(p.join("frames.csv")).unwrap();
        let drop_last = |s: &str| s.lines().take(s.lines().count() - 1).map(|l| format!("{l}\n")).collect::<String>();
        std::fs::write(p.join("frames.csv"), drop_last(&csv)).unwrap();
        assert!(err(p, None).contains("frames.csv: 2 rows, but"), "{}", err(p, None));
        std::fs::write(p.join("frames.csv"), csv.replace(",0.75,1", ",0.75,2")).unwrap();
        assert!(err(p, None).contains("frames.csv:3: column `occluded`: 2"), "{}", err(p, None));
        std::fs::write(p.join("frames.csv"), csv.replace("\n1,", "\n5,")).unwrap();
        assert!(err(p, None).contains("frames.csv:3: column `index`"), "{}", err(p, None));
        std::fs::write(p.join("frames.csv"), csv.replace("10.1,", "9,")).unwrap();
        assert!(err(p, None).contains("frames.csv:3: timestamp 9 is not after"), "{}", err(p, None));
        std::fs::write(p.join("frames.csv"), &csv).unwrap();
        let mut out = Vec::new();
        crate::io::tum::write_tum(&mut out, &gt[..2]).unwrap();
        std::fs::write(p.join("poses.tum"), out).unwrap();
        assert!(err(p, None).contains("poses.tum: 2 poses"), "{}", err(p, None));
        let outside = p.join("short.tum");
        std::fs::copy(p.join("poses.tum"), &outside).unwrap();
        assert!(err(p, Some(&outside)).contains("short.tum: frame 2 at t = 10.2 is outside"));
        std::fs::write(p.join("frames.npy"), b"not numpy").unwrap();
        assert!(err(p, None).contains("frames.npy: not a .npy file"), "{}", err(p, None));
        std::fs::remove_file(p.join("frames.npy")).unwrap();
        let e = read_dataset(p, None).unwrap_err();
        assert!(e.to_string().contains("frames.npy"), "{e}");
        assert!(!e.is_os_failure());
    }

    #[test]
    fn npy_shape_and_dtype_are_checked() {
        use npyz::WriterBuilder;
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("x.npy");
        let write = |shape: &[u64], n: usize| {
            let mut v = Vec::new();
            let mut w = npyz::WriteOptions::<u8>::new().default_dtype().shape(shape).writer(&mut v).begin_nd().unwrap();
            w.extend((0..n).map(|i| i as u8)).unwrap();
            w.finish().unwrap();
            std::fs::write(&path, v).unwrap();
        };
        write(&[2, 2, 2], 8);
        assert!(read_frames_npy(&path).unwrap_err().to_string().contains("expected (N, H, W, 3)"));
        write(&[0, 2, 2, 3], 0);
        assert!(read_frames_npy(&path).unwrap_err().to_string().contains("no frames"));
        let mut v = Vec::new();
        let mut w =
            npyz::WriteOptions::<f32>::new().default_dtype().shape(&[1, 1, 1, 3]).writer(&mut v).begin_nd().unwrap();
        w.extend([0.0f32; 3]).unwrap();
        w.finish().unwrap();
        std::fs::write(&path, v).unwrap();
        assert!(read_frames_npy(&path).unwrap_err().to_string().contains("expected uint8"));
    }
}

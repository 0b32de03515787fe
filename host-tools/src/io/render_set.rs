//! Writing a rendered set (`coordinet synth render … -o DIR`, layout in `docs/synth.md`), all or
//! nothing: everything goes into a hidden temporary directory beside `DIR`, which is renamed to
//! `DIR` only when every file is complete. An existing non-empty `DIR` is refused (nothing is
//! replaced); an existing empty one is replaced.
//!
//! `frames.npy`, `frames.csv` and `poses.tum` are written by [`super::dataset::write_dataset`] (the
//! reader's own counterpart); this module adds the PNG copies, the Cambridge-Landmarks-style
//! `dataset.txt` and `render.json`.

use super::dataset::{Frames, write_dataset};
use super::error::{FileError, IoErrorKind};
use crate::trajectory::StampedPose;
use coordinet_core::geom::quat_to_xyzw;
use std::fmt::Write as _;
use std::path::Path;

/// Why a set could not be written.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RenderSetError {
    /// The destination exists and is not an empty directory (input error: choose another).
    #[error("{0}: exists and is not an empty directory; remove it or choose another output")]
    Exists(String),
    /// Writing failed (runtime error).
    #[error(transparent)]
    Write(#[from] FileError),
}

/// A rendered set in memory.
#[derive(Debug, Clone)]
pub struct RenderSet<'a> {
    /// The frames.
    pub frames: &'a Frames,
    /// Camera pose of each frame.
    pub poses: &'a [StampedPose],
    /// Fraction of each frame hidden by moving vehicles.
    pub occluded_fraction: &'a [f64],
    /// `render.json` content.
    pub info: &'a serde_json::Value,
}

/// Writes `set` to `dir` atomically.
pub fn write_render_set(dir: &Path, set: &RenderSet<'_>) -> Result<(), RenderSetError> {
    if dir.exists() && !std::fs::read_dir(dir).is_ok_and(|mut d| d.next().is_none()) {
        return Err(RenderSetError::Exists(dir.display().to_string()));
    }
    let os = |e: std::io::Error| RenderSetError::Write(FileError::file(dir, IoErrorKind::Os(e)));
    let parent = match dir.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => std::path::PathBuf::from("."),
    };
    let tmp = tempfile::Builder::new().prefix(".coordinet-render-").tempdir_in(&parent).map_err(os)?;
    write_all(tmp.path(), set).map_err(os)?;
    #[cfg(unix)]
    std::fs::set_permissions(tmp.path(), std::os::unix::fs::PermissionsExt::from_mode(0o755)).map_err(os)?;
    if dir.exists() {
        std::fs::remove_dir(dir).map_err(os)?;
    }
    let path = tmp.keep();
    std::fs::rename(&path, dir).map_err(|e| {
        let _ = std::fs::remove_dir_all(&path);
        os(e)
    })
}

fn write_all(dir: &Path, set: &RenderSet<'_>) -> std::io::Result<()> {
    write_dataset(dir, set.frames, set.poses, set.occluded_fraction)?;
    let png_dir = dir.join("frames");
    std::fs::create_dir(&png_dir)?;
    let (w, h) = (set.frames.w as u32, set.frames.h as u32);
    for k in 0..set.frames.n {
        let pixels = set.frames.frame(k).unwrap_or_default();
        let mut bytes = Vec::new();
        let encoder = image::codecs::png::PngEncoder::new(&mut bytes);
        image::ImageEncoder::write_image(encoder, pixels, w, h, image::ExtendedColorType::Rgb8)
            .map_err(std::io::Error::other)?;
        std::fs::write(png_dir.join(format!("{k:06}.png")), bytes)?;
    }
    std::fs::write(dir.join("dataset.txt"), cambridge(set.poses))?;
    let json = serde_json::to_string_pretty(set.info).map_err(std::io::Error::other)?;
    std::fs::write(dir.join("render.json"), json + "\n")
}

/// Cambridge Landmarks `dataset_*.txt`: three header lines, then `file x y z w p q r`.
fn cambridge(poses: &[StampedPose]) -> String {
    let mut s = String::from(
        "Visual Landmark Dataset V1 (coordinet synth render)\nImageFile, Camera Position [X Y Z W P Q R]\n\n",
    );
    for (k, p) in poses.iter().enumerate() {
        let t = p.pose.translation;
        let [x, y, z, w] = quat_to_xyzw(&p.pose.rotation);
        let _ = writeln!(s, "frames/{k:06}.png {} {} {} {w} {x} {y} {z}", t.x, t.y, t.z);
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use coordinet_core::geom::Pose;

    #[test]
    fn writes_all_or_nothing_and_never_replaces() {
        let root = tempfile::tempdir().unwrap();
        let frames = Frames { n: 2, h: 2, w: 2, pixels: (0..24).collect() };
        let poses = [StampedPose { t: 1.0, pose: Pose::identity() }, StampedPose { t: 2.0, pose: Pose::identity() }];
        let info = serde_json::json!({"k": 1});
        let set = RenderSet { frames: &frames, poses: &poses, occluded_fraction: &[0.0, 0.9], info: &info };
        let out = root.path().join("set");
        write_render_set(&out, &set).unwrap();
        for f in ["frames.npy", "frames.csv", "poses.tum", "dataset.txt", "render.json", "frames/000001.png"] {
            assert!(out.join(f).is_file(), "{f}");
        }
        let d = super::super::dataset::read_dataset(&out, None).unwrap();
        assert_eq!(d.frames, frames);
        assert!(matches!(write_render_set(&out, &set), Err(RenderSetError::Exists(_))));
        let leftovers = std::fs::read_dir(root.path()).unwrap().count();
        assert_eq!(leftovers, 1, "no temporary directory left behind");
    }
}

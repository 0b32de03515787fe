//! The files of a replay (all published together by [`crate::io::atomic::commit_all`]):
//!
//! | file | content |
//! |---|---|
//! | `raw.tum` | the network's poses, one per frame |
//! | `measurements.csv` | the same with the *learned* variances (`coordinet filter` input) |
//! | `ekf_<config>.tum`, `ekf_<config>.updates.csv` | each EKF configuration's trajectory and report |
//! | `metrics.json` | [`metrics_json`]: every number of the replay |
//! | `trajectory.png`, `errors.png`, `cdf.png` | the plots ([`super::plots`]) |

use super::calibration::AXES;
use super::{Configuration, ReplayError, ReplayResult, plots};
use crate::io::atomic::{PendingFile, commit_all};
use crate::io::dataset::Dataset;
use crate::io::{self, FileError, IoErrorKind};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The JSON document of a replay (`metrics.json`, and what `--json` prints).
pub fn metrics_json(result: &ReplayResult, dataset: &Dataset, model: Option<&Path>) -> serde_json::Value {
    serde_json::json!({
        "model": model,
        "frames_dir": dataset.dir,
        "ground_truth": dataset.gt_path,
        "frames": result.frames,
        "occluded_frames": result.occluded_frames,
        "network": result.network,
        "frames_per_second": result.frames as f64 / result.network.seconds.max(1e-9),
        "calibration_used": result.calibration_used,
        "calibration_source": result.calibration_source,
        "fixed_variances": result.fixed_variances,
        "axes": AXES,
        "coverage": { "learned": result.coverage_learned, "calibrated": result.coverage_calibrated },
        "configurations": result.configurations,
    })
}

/// The metrics table as text (one row per configuration, then the coverage).
pub fn table(result: &ReplayResult) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{} frames ({} occluded), {} blob, {:.1} frames/s",
        result.frames,
        result.occluded_frames,
        result.network.precision,
        result.frames as f64 / result.network.seconds.max(1e-9)
    );
    let _ = writeln!(
        s,
        "{:<11} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9} {:>8}",
        "config", "med m", "mean m", "max m", "med deg", "mean deg", "max deg", "smooth"
    );
    for c in &result.configurations {
        let (t, r) = (c.evaluation.translation_m, c.evaluation.rotation_deg);
        let smooth = c.evaluation.smoothness.map_or_else(|| "-".into(), |v| format!("{v:.3}"));
        let _ = writeln!(
            s,
            "{:<11} {:>9.3} {:>9.3} {:>9.3} {:>9.3} {:>9.3} {:>9.3} {:>8}",
            c.configuration.name(),
            t.median,
            t.mean,
            t.max,
            r.median,
            r.mean,
            r.max,
            smooth
        );
    }
    let pct = |v: [f64; 4]| v.iter().map(|x| format!("{:>5.1}%", 100.0 * x)).collect::<Vec<_>>().join(" ");
    let _ = writeln!(s, "coverage per axis {}:", AXES.map(|a| format!("{a:>6}")).join(""));
    let (l, c) = (&result.coverage_learned, &result.coverage_calibrated);
    let _ = writeln!(s, "  learned     1σ {}   2σ {}", pct(l.one_sigma), pct(l.two_sigma));
    let _ = writeln!(s, "  calibrated  1σ {}   2σ {}", pct(c.one_sigma), pct(c.two_sigma));
    let k = result.calibration_used;
    let _ = writeln!(
        s,
        "calibration factors ({}): {:.4e} {:.4e} {:.4e} {:.4e}",
        result.calibration_source, k[0], k[1], k[2], k[3]
    );
    s
}

/// Starts `dir/name`, fills it with `write`, records its path.
fn pending(
    files: &mut Vec<(PendingFile, PathBuf)>,
    dir: &Path,
    name: &str,
    write: impl FnOnce(&mut dyn std::io::Write) -> std::io::Result<()>,
) -> Result<(), ReplayError> {
    let path = dir.join(name);
    let mut f = PendingFile::create(&path).map_err(ReplayError::Write)?;
    write(f.writer()).map_err(|e| ReplayError::Write(f.wrap(e)))?;
    files.push((f, path));
    Ok(())
}

/// Writes every output of `result` into `dir` (created if missing); returns the paths written.
pub fn write_outputs(
    result: &ReplayResult,
    dataset: &Dataset,
    model: Option<&Path>,
    dir: &Path,
) -> Result<Vec<PathBuf>, ReplayError> {
    std::fs::create_dir_all(dir).map_err(|e| ReplayError::Write(FileError::file(dir, IoErrorKind::Os(e))))?;
    let mut files = Vec::new();
    let raw = result.get(Configuration::Raw).ok_or_else(|| ReplayError::Evaluation("no raw result".into()))?;
    pending(&mut files, dir, "raw.tum", |w| io::tum::write_tum(w, &raw.poses))?;
    let times: Vec<f64> = dataset.gt.iter().map(|p| p.t).collect();
    let learned = result.network.learned_measurements(&times);
    pending(&mut files, dir, "measurements.csv", |w| io::measurements::write_measurements(w, &learned))?;
    for c in result.configurations.iter().filter(|c| c.configuration != Configuration::Raw) {
        let name = c.configuration.name();
        pending(&mut files, dir, &format!("ekf_{name}.tum"), |w| io::tum::write_tum(w, &c.poses))?;
        pending(&mut files, dir, &format!("ekf_{name}.updates.csv"), |w| io::update_report::write_report(w, &c.rows))?;
    }
    let json = metrics_json(result, dataset, model);
    let text = serde_json::to_string_pretty(&json).map_err(|e| ReplayError::Evaluation(e.to_string()))?;
    pending(&mut files, dir, "metrics.json", |w| writeln!(w, "{text}"))?;
    for (name, png) in plots::render_all(result, dataset)? {
        pending(&mut files, dir, name, |w| w.write_all(&png))?;
    }
    let (files, paths): (Vec<PendingFile>, Vec<PathBuf>) = files.into_iter().unzip();
    commit_all(files).map_err(ReplayError::Write)?;
    Ok(paths)
}

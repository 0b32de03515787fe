//! What a capture holds, counted: records by kind, the boot record, the faults by name, the
//! filter's outcomes, the stage costs, and the undecodable stretches. One [`Summary`], printed
//! as text ([`Summary::text`]) or as JSON (its `serde` form).

use super::Decoded;
use crate::io::capture::CaptureIssue;
use coordinet_app::camera::PixelFormat;
use coordinet_app::wire::{BootRecord, Outcome};
use serde::Serialize;
use std::collections::BTreeMap;
use std::fmt::Write as _;

/// Total and mean of one stage's cycles over the pose records.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CycleStats {
    /// Sum over the records.
    pub total: u64,
    /// Mean per record (0 without records).
    pub mean: f64,
    /// Largest.
    pub max: u32,
}

/// The summary of a decoded capture.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    /// Bytes in the capture.
    pub bytes: u64,
    /// Records by kind (`boot`, `pose`, `fault`).
    pub records: BTreeMap<&'static str, usize>,
    /// The first boot record, field by field.
    pub boot: Option<serde_json::Value>,
    /// Faults: code, name, detail, frames, byte offset.
    pub faults: Vec<serde_json::Value>,
    /// Pose records by outcome name.
    pub outcomes: BTreeMap<&'static str, usize>,
    /// Pose records whose variances the filter adjusted.
    pub variances_adjusted: usize,
    /// Stage cycles (`preprocess`, `network`, `ekf`, `output`).
    pub cycles: BTreeMap<&'static str, CycleStats>,
    /// Undecodable stretches: offset, bytes, kind, message.
    pub issues: Vec<serde_json::Value>,
}

fn boot_json(b: &BootRecord) -> serde_json::Value {
    let [code, width, height] = b.camera;
    let format = u8::try_from(code).ok().and_then(PixelFormat::from_code).map(|f| format!("{f:?}").to_lowercase());
    serde_json::json!({
        "firmware": format!("{}.{}.{}", b.firmware[0], b.firmware[1], b.firmware[2]),
        "blob_version": format!("{}.{}", b.blob_version[0], b.blob_version[1]),
        "model_bytes": b.model_bytes,
        "model_crc": format!("{:#010x}", b.model_crc),
        "region_bytes": b.region_bytes,
        "input_hwc": b.input_hwc,
        "precision": if b.int8 { "int8" } else { "f32" },
        "ops": b.ops,
        "arena_needed": b.arena_needed,
        "arena_reserved": b.arena_reserved,
        "calibration": b.calibration,
        "camera": { "format_code": code, "format": format, "width": width, "height": height },
    })
}

fn issue_json(i: &CaptureIssue) -> serde_json::Value {
    serde_json::json!({ "offset": i.offset, "bytes": i.bytes, "kind": i.name(), "message": i.describe() })
}

fn cycle_stats(values: impl Iterator<Item = u32> + Clone) -> CycleStats {
    let n = values.clone().count();
    let total: u64 = values.clone().map(u64::from).sum();
    let mean = if n == 0 { 0.0 } else { total as f64 / n as f64 };
    CycleStats { total, mean, max: values.max().unwrap_or(0) }
}

/// Counts and describes `d`.
pub fn summary(d: &Decoded) -> Summary {
    let records = BTreeMap::from([("boot", d.boots.len()), ("pose", d.poses.len()), ("fault", d.faults.len())]);
    let mut outcomes: BTreeMap<&'static str, usize> = Outcome::ALL.iter().map(|o| (o.name(), 0)).collect();
    for p in &d.poses {
        *outcomes.entry(p.outcome.name()).or_default() += 1;
    }
    let c = || d.poses.iter().map(|p| p.cycles);
    let cycles = BTreeMap::from([
        ("preprocess", cycle_stats(c().map(|c| c.preprocess))),
        ("network", cycle_stats(c().map(|c| c.network))),
        ("ekf", cycle_stats(c().map(|c| c.ekf))),
        ("output", cycle_stats(c().map(|c| c.output))),
    ]);
    let faults = d
        .faults
        .iter()
        .map(|(offset, f)| {
            serde_json::json!({
                "code": f.code.code(), "name": f.code.name(), "detail": f.detail, "frames": f.frames, "offset": offset,
            })
        })
        .collect();
    Summary {
        bytes: d.capture.bytes,
        records,
        boot: d.boot().map(boot_json),
        faults,
        outcomes,
        variances_adjusted: d.poses.iter().filter(|p| p.variances_adjusted).count(),
        cycles,
        issues: d.capture.issues.iter().map(issue_json).collect(),
    }
}

impl Summary {
    /// The summary as lines of text.
    pub fn text(&self, d: &Decoded) -> String {
        let mut s = String::new();
        let r = |k| self.records.get(k).copied().unwrap_or(0);
        let _ = writeln!(
            s,
            "{} bytes: {} records ({} boot, {} pose, {} fault), {} undecodable stretches",
            self.bytes,
            r("boot") + r("pose") + r("fault"),
            r("boot"),
            r("pose"),
            r("fault"),
            self.issues.len()
        );
        if let Some(b) = d.boot() {
            let _ = writeln!(
                s,
                "boot: firmware {}.{}.{}, blob v{}.{} ({} bytes of a {} byte region, CRC {:#010x}), {} ops, {}, \
                 input {:?}, arena {}/{} bytes, calibration {:?}, camera code {} {}x{}",
                b.firmware[0],
                b.firmware[1],
                b.firmware[2],
                b.blob_version[0],
                b.blob_version[1],
                b.model_bytes,
                b.region_bytes,
                b.model_crc,
                b.ops,
                if b.int8 { "int8" } else { "f32" },
                b.input_hwc,
                b.arena_needed,
                b.arena_reserved,
                b.calibration,
                b.camera[0],
                b.camera[1],
                b.camera[2]
            );
        }
        if d.boots.len() > 1 {
            let offsets: Vec<String> = d.boots.iter().map(|(o, _)| o.to_string()).collect();
            let _ = writeln!(
                s,
                "note: {} boot records (at bytes {}): the firmware restarted; the first one's calibration is used",
                d.boots.len(),
                offsets.join(", ")
            );
        }
        for (offset, f) in &d.faults {
            let _ = writeln!(
                s,
                "fault at byte {offset}: {} (code {:#04x}), detail {}, after {} frames",
                f.code.name(),
                f.code.code(),
                f.detail,
                f.frames
            );
        }
        let outcomes: Vec<String> = self.outcomes.iter().map(|(k, v)| format!("{v} {k}")).collect();
        let _ = writeln!(s, "outcomes: {} ({} with adjusted variances)", outcomes.join(", "), self.variances_adjusted);
        for (stage, c) in &self.cycles {
            let _ = writeln!(s, "cycles {stage:<10} total {:>14}  mean {:>14.1}  max {:>12}", c.total, c.mean, c.max);
        }
        for i in &d.capture.issues {
            let _ = writeln!(s, "note: {}", i.describe());
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::super::tests::{boot, pose};
    use super::*;
    use crate::io::capture::{CapturedRecord, parse_capture};
    use coordinet_app::boot::FaultCode;
    use coordinet_app::wire::{FaultRecord, Record};

    #[test]
    fn counts_and_describes() {
        let mut capture = parse_capture(&[1, 2, 3]);
        let recs = [
            Record::Boot(boot()),
            Record::Pose(pose(0, Outcome::Initialised)),
            Record::Pose(pose(1, Outcome::Accepted)),
            Record::Fault(FaultRecord { code: FaultCode::FrameSource, detail: 9, frames: 2 }),
        ];
        capture.records =
            recs.iter().enumerate().map(|(i, &record)| CapturedRecord { offset: i as u64, record }).collect();
        let d = Decoded::new(capture);
        let s = summary(&d);
        assert_eq!(s.records["pose"], 2);
        assert_eq!((s.outcomes["initialised"], s.outcomes["accepted"], s.outcomes["rejected-gate"]), (1, 1, 0));
        assert_eq!(s.cycles["network"], CycleStats { total: 200, mean: 100.0, max: 100 });
        let text = s.text(&d);
        assert!(text.contains("fault at byte 3: frame-source (code 0x30), detail 9, after 2 frames"), "{text}");
        assert!(text.contains("note: byte offset 0: 3 bytes: partial last frame"), "{text}");
        let json = serde_json::to_value(&s).unwrap();
        assert_eq!(json["faults"][0]["name"], "frame-source");
        assert_eq!(json["boot"]["camera"]["format"], "rgb888");
    }
}

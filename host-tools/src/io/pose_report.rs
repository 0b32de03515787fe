//! The per-frame report of a decoded capture (`coordinet decode --report`), one row per pose
//! record:
//!
//! `frame,t,outcome,d2,threshold,variances_adjusted,preprocess_cycles,network_cycles,ekf_cycles,output_cycles,p_x,p_y,p_z,p_roll,p_pitch,p_yaw`
//!
//! - `t`: seconds (`timestamp_us · 1e-6`); `outcome`: the filter report's vocabulary
//!   ([`coordinet_app::wire::Outcome::name`]);
//! - `d2`, `threshold`: the gate's values (empty when no gate ran, NaN on the wire);
//! - `*_cycles`: the record's stage costs (`output` is the previous frame's record);
//! - `p_*`: the diagonal of the 6×6 pose covariance the record carries (m², rad²).
//!
//! The `f32` fields are printed in their own shortest round-trip form (parsing them as `f32`
//! gives the record's bits back).

use coordinet_app::wire::PoseRecord;
use std::io::Write;

/// The header columns.
pub const HEADER: [&str; 16] = [
    "frame",
    "t",
    "outcome",
    "d2",
    "threshold",
    "variances_adjusted",
    "preprocess_cycles",
    "network_cycles",
    "ekf_cycles",
    "output_cycles",
    "p_x",
    "p_y",
    "p_z",
    "p_roll",
    "p_pitch",
    "p_yaw",
];

/// Indices of the diagonal in the record's row-by-row upper triangle of the 6×6 covariance.
pub const DIAGONAL: [usize; 6] = [0, 6, 11, 15, 18, 20];

/// The diagonal of the pose covariance of `r`.
pub fn covariance_diagonal(r: &PoseRecord) -> [f32; 6] {
    DIAGONAL.map(|i| r.pose_covariance[i])
}

/// Writes the header line.
pub fn write_header(mut w: impl Write) -> std::io::Result<()> {
    writeln!(w, "{}", HEADER.join(","))
}

/// Writes one row; `t` is the record's time in seconds.
pub fn write_row(mut w: impl Write, r: &PoseRecord, t: f64) -> std::io::Result<()> {
    let opt = |v: f32| if v.is_nan() { String::new() } else { v.to_string() };
    let c = r.cycles;
    write!(
        w,
        "{},{t},{},{},{},{},{},{},{},{}",
        r.frame,
        r.outcome.name(),
        opt(r.d2),
        opt(r.gate_threshold),
        u8::from(r.variances_adjusted),
        c.preprocess,
        c.network,
        c.ekf,
        c.output
    )?;
    for p in covariance_diagonal(r) {
        write!(w, ",{p}")?;
    }
    writeln!(w)
}

#[cfg(test)]
mod tests {
    use super::*;
    use coordinet_app::wire::{Outcome, StageCycles};

    #[test]
    fn writes_rows() {
        let r = PoseRecord {
            frame: 3,
            timestamp_us: 1_500_000,
            outcome: Outcome::RejectedGate,
            variances_adjusted: true,
            d2: 30.25,
            gate_threshold: f32::NAN,
            position: [0.0; 3],
            orientation: [0.0, 0.0, 0.0, 1.0],
            pose_covariance: core::array::from_fn(|i| i as f32),
            net_t: [0.0; 3],
            net_q: [0.0, 0.0, 0.0, 1.0],
            net_log_var: [0.0; 4],
            cycles: StageCycles { preprocess: 1, network: 2, ekf: 3, output: 4 },
        };
        let mut out = Vec::new();
        write_header(&mut out).unwrap();
        write_row(&mut out, &r, 1.5).unwrap();
        let text = String::from_utf8(out).unwrap();
        assert_eq!(text.lines().nth(1).unwrap(), "3,1.5,rejected-gate,30.25,,1,1,2,3,4,0,6,11,15,18,20");
        assert_eq!(text.lines().next().unwrap().split(',').count(), 16);
    }
}

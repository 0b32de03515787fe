//! The float reference: tract's optimised plan of the ONNX model (also the bench baseline).

use std::path::Path;

use tract_onnx::prelude::*;

use crate::error::{ConvertError, Result};

/// A runnable tract plan with the model's I/O description.
pub struct TractReference {
    plan: std::sync::Arc<TypedRunnableModel>,
    /// Input `[C, H, W]`.
    pub input_chw: [usize; 3],
    /// Output index of t, q, s; `None` for one concatenated output `[t, q, s]`.
    outputs: Option<[usize; 3]>,
}

/// Outputs of one reference run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReferenceOutput {
    /// Translation.
    pub t: [f32; 3],
    /// Unit quaternion.
    pub q: [f32; 4],
    /// Log-variances.
    pub s: [f32; 4],
}

fn err(e: impl std::fmt::Display) -> ConvertError {
    ConvertError::Reference(format!("{e:#}"))
}

impl TractReference {
    /// Loads and optimises `path` (tract's full codegen).
    pub fn new(path: &Path) -> Result<Self> {
        let loaded = crate::load::load(path)?;
        let names = loaded.output_names.clone();
        let find = |n: &str, pos: usize| names.iter().position(|x| x == n).unwrap_or(pos);
        let outputs = (names.len() != 1).then(|| [find("t", 0), find("q", 1), find("s", 2)]);
        // A float16 model runs as the converter promoted it (f32 in, f32 out).
        let model = if loaded.float16 {
            loaded.model.clone().into_optimized()
        } else {
            tract_onnx::onnx().model_for_path(path).and_then(|m| m.into_optimized())
        };
        let model = model.map_err(|e| ConvertError::Load { path: path.to_path_buf(), message: format!("{e:#}") })?;
        let plan = model.into_runnable().map_err(err)?;
        Ok(TractReference { plan, input_chw: loaded.input_chw, outputs })
    }

    /// Runs one normalised `[C, H, W]` input.
    pub fn run(&self, chw: &[f32]) -> Result<ReferenceOutput> {
        let [c, h, w] = self.input_chw;
        let x = Tensor::from_shape::<f32>(&[1, c, h, w], chw).map_err(err)?;
        let out = self.plan.run(tvec!(x.into_tvalue())).map_err(err)?;
        let get = |i: usize, n: usize| -> Result<Vec<f32>> {
            let t = out.get(i).ok_or_else(|| err("missing output"))?;
            let v: Vec<f32> = t.to_plain_array_view::<f32>().map_err(err)?.iter().copied().collect();
            if v.len() == n { Ok(v) } else { Err(err(format!("output {i} has {} values, expected {n}", v.len()))) }
        };
        let (t, q, s) = match self.outputs {
            Some([t, q, s]) => (get(t, 3)?, get(q, 4)?, get(s, 4)?),
            None => {
                let all = get(0, 11)?;
                (all[0..3].to_vec(), all[3..7].to_vec(), all[7..11].to_vec())
            }
        };
        Ok(ReferenceOutput { t: [t[0], t[1], t[2]], q: [q[0], q[1], q[2], q[3]], s: [s[0], s[1], s[2], s[3]] })
    }
}

/// Geodesic angle between two quaternions, degrees (`q` and `-q` are the same rotation).
/// Uses `4 atan2(|a - b|, |a + b|)` on the normalised, sign-aligned 4-vectors, which stays
/// accurate for tiny angles where `2 acos(|a . b|)` loses all precision.
pub fn quat_angle_deg(a: &[f32; 4], b: &[f32; 4]) -> f64 {
    let norm = |q: &[f32; 4]| {
        let n = q.iter().map(|x| f64::from(*x).powi(2)).sum::<f64>().sqrt().max(1e-300);
        q.map(|x| f64::from(x) / n)
    };
    let (a, mut b) = (norm(a), norm(b));
    if a.iter().zip(&b).map(|(x, y)| x * y).sum::<f64>() < 0.0 {
        b = b.map(|x| -x);
    }
    let d = a.iter().zip(&b).map(|(x, y)| (x - y).powi(2)).sum::<f64>().sqrt();
    let p = a.iter().zip(&b).map(|(x, y)| (x + y).powi(2)).sum::<f64>().sqrt();
    (4.0 * d.atan2(p)).to_degrees()
}

#[cfg(test)]
mod tests {
    use super::quat_angle_deg;

    #[test]
    fn angle_of_known_rotations() {
        let id = [0.0, 0.0, 0.0, 1.0];
        let h = (0.5f32).sqrt();
        assert!((quat_angle_deg(&id, &[h, 0.0, 0.0, h]) - 90.0).abs() < 1e-4);
        assert!(quat_angle_deg(&id, &[0.0, 0.0, 0.0, -1.0]).abs() < 1e-9);
        let tiny = [1e-6f32, 0.0, 0.0, 1.0];
        assert!((quat_angle_deg(&id, &tiny) - 2e-6f64.to_degrees()).abs() < 1e-9);
    }
}

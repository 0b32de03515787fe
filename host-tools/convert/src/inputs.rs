//! Model inputs from files: `.npy` tensors (the exact, already normalised `[1, C, H, W]` input)
//! and PNG/JPEG images (decoded by the `image` crate, resized to the model input with a
//! triangle (bilinear) filter, scaled to `[0, 1]` and normalised with the blob's mean/std).
//!
//! Tensors are kept in ONNX order `[C, H, W]`; [`chw_to_hwc`] converts to the blob's layout.

use std::path::{Path, PathBuf};

use crate::error::{ConvertError, Result};

/// A named model input, normalised, `[C, H, W]`.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    /// Where it came from (file, plus `#i` for the i-th tensor of a batch `.npy`).
    pub name: String,
    /// `C * H * W` values.
    pub chw: Vec<f32>,
}

/// Reads a float32 (or float64) C-order `.npy` file: `(shape, values)`.
pub fn read_npy(path: &Path) -> Result<(Vec<usize>, Vec<f32>)> {
    let bytes = std::fs::read(path).map_err(|e| ConvertError::read(path, e))?;
    let npy = npyz::NpyFile::new(&bytes[..]).map_err(|e| ConvertError::input(path, format!("not a .npy file: {e}")))?;
    if npy.order() != npyz::Order::C {
        return Err(ConvertError::input(path, "Fortran-order arrays are not supported"));
    }
    let shape: Vec<usize> = npy.shape().iter().map(|&d| d as usize).collect();
    let dtype = npy.dtype();
    let type_str = match &dtype {
        npyz::DType::Plain(t) => t.to_string(),
        other => format!("{other:?}"),
    };
    let values: Vec<f32> = match type_str.as_str() {
        "<f4" => npy.into_vec::<f32>().map_err(|e| ConvertError::input(path, e.to_string()))?,
        "<f8" => npy
            .into_vec::<f64>()
            .map_err(|e| ConvertError::input(path, e.to_string()))?
            .into_iter()
            .map(|v| v as f32)
            .collect(),
        other => return Err(ConvertError::input(path, format!("dtype {other}: expected float32 ('<f4')"))),
    };
    if values.len() != shape.iter().product::<usize>() {
        return Err(ConvertError::input(path, "data length does not match the shape"));
    }
    Ok((shape, values))
}

/// Writes `values` with `shape` as a float32 `.npy` file.
pub fn write_npy(path: &Path, shape: &[usize], values: &[f32]) -> Result<()> {
    use npyz::WriterBuilder;
    let mut out = Vec::new();
    {
        let mut w = npyz::WriteOptions::<f32>::new()
            .default_dtype()
            .shape(&shape.iter().map(|&d| d as u64).collect::<Vec<_>>())
            .writer(&mut out)
            .begin_nd()
            .map_err(|e| ConvertError::io(path, e))?;
        w.extend(values.iter().copied()).map_err(|e| ConvertError::io(path, e))?;
        w.finish().map_err(|e| ConvertError::io(path, e))?;
    }
    std::fs::write(path, out).map_err(|e| ConvertError::io(path, e))
}

/// The samples of a `.npy` file for a model input `[C, H, W]`: shape `[1, C, H, W]`,
/// `[C, H, W]`, or a batch `[N, C, H, W]` (N samples).
pub fn npy_samples(path: &Path, chw: [usize; 3]) -> Result<Vec<Sample>> {
    let (shape, values) = read_npy(path)?;
    let n = chw.iter().product::<usize>();
    let batch = match shape.as_slice() {
        [c, h, w] if [*c, *h, *w] == chw => 1,
        [b, c, h, w] if [*c, *h, *w] == chw => *b,
        _ => {
            return Err(ConvertError::input(
                path,
                format!("shape {shape:?} does not match the model input [1, {}, {}, {}]", chw[0], chw[1], chw[2]),
            ));
        }
    };
    if let Some(i) = values.iter().position(|v| !v.is_finite()) {
        return Err(ConvertError::input(path, format!("value {i} is not finite")));
    }
    if batch == 0 {
        return Err(ConvertError::input(path, format!("shape {shape:?} holds no input")));
    }
    let name = path.display().to_string();
    Ok(values
        .chunks_exact(n)
        .enumerate()
        .map(|(i, c)| Sample { name: if batch == 1 { name.clone() } else { format!("{name}#{i}") }, chw: c.to_vec() })
        .collect())
}

/// The last 12 bytes of every complete PNG: the empty `IEND` chunk with its CRC.
const PNG_END: [u8; 12] = [0, 0, 0, 0, b'I', b'E', b'N', b'D', 0xae, 0x42, 0x60, 0x82];

/// Refuses a truncated image before decoding: decoders fill a JPEG cut short with grey and may stop
/// reading a PNG before its end, so a truncated file would silently give another input. A PNG must
/// end with its `IEND` chunk, a JPEG with its end-of-image marker (`FF D9`, trailing zero padding
/// allowed). Corruption inside a PNG is caught by its chunk CRCs while decoding.
fn check_complete(path: &Path, bytes: &[u8]) -> Result<()> {
    let complete = if bytes.starts_with(b"\x89PNG\r\n\x1a\n") {
        bytes.ends_with(&PNG_END)
    } else if bytes.starts_with(&[0xff, 0xd8]) {
        let end = bytes.iter().rposition(|&b| b != 0).map_or(0, |i| i + 1);
        bytes[..end].ends_with(&[0xff, 0xd9])
    } else {
        return Err(ConvertError::input(path, "not a PNG or JPEG file (unknown signature)"));
    };
    if complete { Ok(()) } else { Err(ConvertError::input(path, "truncated image (no end marker)")) }
}

/// Decodes an image, resizes it to `h x w` and returns RGB `[3, H, W]` pixels in `[0, 1]`.
/// Truncated or corrupt files are refused (see `check_complete`).
pub fn image_pixels(path: &Path, h: usize, w: usize) -> Result<Vec<f32>> {
    let bytes = std::fs::read(path).map_err(|e| ConvertError::read(path, e))?;
    check_complete(path, &bytes)?;
    let img = image::ImageReader::new(std::io::Cursor::new(&bytes))
        .with_guessed_format()
        .map_err(|e| ConvertError::io(path, e))?
        .decode()
        .map_err(|e| ConvertError::input(path, format!("cannot decode image: {e}")))?;
    let rgb = image::imageops::resize(&img.to_rgb8(), w as u32, h as u32, image::imageops::FilterType::Triangle);
    let mut chw = vec![0.0f32; 3 * h * w];
    for (x, y, p) in rgb.enumerate_pixels() {
        for c in 0..3 {
            chw[c * h * w + y as usize * w + x as usize] = f32::from(p.0[c]) / 255.0;
        }
    }
    Ok(chw)
}

/// Normalises `[C, H, W]` pixels in place: `(x - mean[c]) / std[c]`.
pub fn normalize(chw: &mut [f32], c: usize, mean: &[f32], std: &[f32]) {
    let plane = chw.len() / c.max(1);
    for (i, v) in chw.iter_mut().enumerate() {
        let ch = i / plane.max(1);
        *v = (*v - mean.get(ch).copied().unwrap_or(0.0)) / std.get(ch).copied().unwrap_or(1.0);
    }
}

fn is_image(p: &Path) -> bool {
    matches!(
        p.extension().and_then(|e| e.to_str()).map(|e| e.to_ascii_lowercase()).as_deref(),
        Some("png" | "jpg" | "jpeg")
    )
}

fn is_npy(p: &Path) -> bool {
    p.extension().and_then(|e| e.to_str()).is_some_and(|e| e.eq_ignore_ascii_case("npy"))
}

/// Expands directories (sorted, `.npy`/`.png`/`.jpg`/`.jpeg` files only) and keeps files;
/// `true` marks files found in a directory.
pub fn expand_paths(paths: &[PathBuf]) -> Result<Vec<(PathBuf, bool)>> {
    let mut out = Vec::new();
    for p in paths {
        if p.is_dir() {
            let mut entries: Vec<PathBuf> = std::fs::read_dir(p)
                .map_err(|e| ConvertError::read(p, e))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|f| f.is_file() && (is_npy(f) || is_image(f)))
                .collect();
            entries.sort();
            if entries.is_empty() {
                return Err(ConvertError::input(p, "directory has no .npy, .png or .jpg files"));
            }
            out.extend(entries.into_iter().map(|e| (e, true)));
        } else if p.is_file() {
            out.push((p.clone(), false));
        } else {
            return Err(ConvertError::input(p, "no such file or directory"));
        }
    }
    Ok(out)
}

/// Loads every sample of `paths` (files or directories) as normalised `[C, H, W]` tensors:
/// `.npy` as the exact tensor, images resized and normalised with `mean`/`std`. In a directory,
/// only `.npy`, `.png`, `.jpg` and `.jpeg` files are inputs (other files are not looked at); each
/// of them must be a valid input of the model's shape, exactly as a file named on the command
/// line: a `.npy` of another shape (e.g. reference outputs stored beside the inputs) is an error
/// naming it, never silently skipped.
pub fn load_samples(paths: &[PathBuf], chw: [usize; 3], mean: &[f32], std: &[f32]) -> Result<Vec<Sample>> {
    let mut out = Vec::new();
    for (p, _in_dir) in expand_paths(paths)? {
        if is_npy(&p) {
            out.extend(npy_samples(&p, chw)?);
        } else if is_image(&p) {
            if chw[0] != 3 {
                return Err(ConvertError::input(&p, "images need a 3-channel model input"));
            }
            let mut v = image_pixels(&p, chw[1], chw[2])?;
            normalize(&mut v, 3, mean, std);
            out.push(Sample { name: p.display().to_string(), chw: v });
        } else {
            return Err(ConvertError::input(&p, "expected a .npy, .png or .jpg file"));
        }
    }
    if out.is_empty() {
        let first = paths.first().cloned().unwrap_or_default();
        return Err(ConvertError::input(first, "no input matching the model input shape"));
    }
    Ok(out)
}

/// `[C, H, W]` to `[H, W, C]`.
pub fn chw_to_hwc(chw: &[f32], c: usize, h: usize, w: usize) -> Vec<f32> {
    relayout(chw, [c, h, w], true)
}

/// `[H, W, C]` to `[C, H, W]`.
pub fn hwc_to_chw(hwc: &[f32], c: usize, h: usize, w: usize) -> Vec<f32> {
    relayout(hwc, [c, h, w], false)
}

/// Moves every value of a `[C, H, W]` image between the channel-major and the channel-last
/// layout (`to_hwc`: from the first to the second).
fn relayout(src: &[f32], [c, h, w]: [usize; 3], to_hwc: bool) -> Vec<f32> {
    let mut out = vec![0.0f32; src.len()];
    for ch in 0..c {
        for y in 0..h {
            for x in 0..w {
                let (chw, hwc) = ((ch * h + y) * w + x, (y * w + x) * c + ch);
                let (to, from) = if to_hwc { (hwc, chw) } else { (chw, hwc) };
                out[to] = src[from];
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout_round_trip() {
        let chw: Vec<f32> = (0..24).map(|i| i as f32).collect();
        let hwc = chw_to_hwc(&chw, 2, 3, 4);
        assert_eq!(hwc[1], 12.0); // (y0, x0, c1)
        assert_eq!(hwc_to_chw(&hwc, 2, 3, 4), chw);
    }

    #[test]
    fn npy_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("x.npy");
        let v: Vec<f32> = (0..2 * 3 * 2 * 2).map(|i| i as f32 * 0.5).collect();
        write_npy(&p, &[2, 3, 2, 2], &v).unwrap();
        let s = npy_samples(&p, [3, 2, 2]).unwrap();
        assert_eq!(s.len(), 2);
        assert_eq!(s[1].chw, v[12..].to_vec());
        assert!(npy_samples(&p, [3, 4, 2]).is_err());
    }
}

//! Materials, lighting, haze and the camera response: from a G-buffer pixel to RGB.
//!
//! Albedos are procedural functions of the face's texture coordinates in metres (window grids,
//! shop signs, bands, paving), so detail does not depend on the image size. Light is ambient plus
//! Lambertian sun (no shadows); haze blends towards the horizon colour with distance; the camera
//! multiplies by exposure and tint, adds Gaussian noise and rounds to 8 bits.

use crate::conditions::Conditions;
use crate::ground::GroundKind;
use crate::world::{Kind, Object};

/// Colour of the sky at the horizon (also the haze colour).
pub const HORIZON: [f32; 3] = [0.80, 0.85, 0.92];
const ZENITH: [f32; 3] = [0.32, 0.52, 0.84];
const WINDOW: [f32; 3] = [0.12, 0.15, 0.22];
const LIT_WINDOW: [f32; 3] = [0.75, 0.62, 0.35];
const GLASS: [f32; 3] = [0.10, 0.12, 0.16];

/// Which face of a box a pixel sees.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FaceSide {
    /// A vertical side; `u` runs along it, `v` is the height above the ground.
    Side,
    /// The top; `u`, `v` are the box's length and width coordinates.
    Top,
}

/// A small integer hash in `[0, 1)` (deterministic texture noise).
pub fn hash2(i: i32, j: i32) -> f32 {
    let mut h = (i as u32).wrapping_mul(0x8da6_b343) ^ (j as u32).wrapping_mul(0xd816_3841);
    h ^= h >> 13;
    h = h.wrapping_mul(0x5bd1_e995);
    h ^= h >> 15;
    (h >> 8) as f32 / (1u32 << 24) as f32
}

fn rgb(c: [u8; 3]) -> [f32; 3] {
    c.map(|v| f32::from(v) / 255.0)
}

fn scale(c: [f32; 3], k: f32) -> [f32; 3] {
    c.map(|v| v * k)
}

fn frac(x: f32) -> f32 {
    x - x.floor()
}

/// Hue `1..=12` as a saturated sign colour.
fn sign_colour(hue: f32) -> [f32; 3] {
    const SIGNS: [[f32; 3]; 12] = [
        [0.9, 0.1, 0.1],
        [0.1, 0.5, 0.9],
        [0.95, 0.8, 0.1],
        [0.1, 0.7, 0.3],
        [0.9, 0.4, 0.1],
        [0.6, 0.1, 0.7],
        [0.95, 0.95, 0.95],
        [0.1, 0.1, 0.1],
        [0.9, 0.3, 0.6],
        [0.2, 0.8, 0.8],
        [0.5, 0.3, 0.1],
        [0.3, 0.3, 0.8],
    ];
    SIGNS[(hue as usize).clamp(1, 12) - 1]
}

/// The albedo of an object's face at texture coordinates `(u, v)`.
pub fn object_albedo(o: &Object, side: FaceSide, u: f32, v: f32) -> [f32; 3] {
    let base = rgb(o.colour);
    match (o.kind, side) {
        (Kind::Building, FaceSide::Side) => facade(o, base, u, v),
        (Kind::Building, FaceSide::Top) => scale(base, 0.45),
        (Kind::Landmark, FaceSide::Side) => {
            if (v / o.pattern[0].max(0.5)).floor() as i32 % 2 == 0 {
                base
            } else {
                [0.92, 0.92, 0.90]
            }
        }
        (Kind::Canopy, _) => scale(base, 0.75 + 0.5 * hash2((u / 0.6).floor() as i32, (v / 0.6).floor() as i32)),
        (Kind::Car, FaceSide::Side) if v > 1.0 => GLASS,
        (Kind::Vehicle, FaceSide::Side) if v > 1.5 && v < 2.7 && frac(u / 1.6) > 0.1 => GLASS,
        _ => base,
    }
}

fn facade(o: &Object, base: [f32; 3], u: f32, v: f32) -> [f32; 3] {
    let [spacing, floor_h, width, sign] = o.pattern;
    let fv = v / floor_h.max(1.0);
    let floor = fv.floor() as i32;
    if floor >= 1 && v < o.height[1] - 0.6 {
        let fu = u / spacing.max(1.0);
        let cu = frac(fu);
        if (0.5 - width / 2.0..0.5 + width / 2.0).contains(&cu) && (0.25..0.8).contains(&frac(fv)) {
            return if hash2(fu.floor() as i32, floor) < 0.12 { LIT_WINDOW } else { WINDOW };
        }
        return base;
    }
    if floor == 0 {
        if sign > 0.0 && (0.72..0.95).contains(&frac(fv)) {
            return sign_colour(sign);
        }
        if (0.15..0.55).contains(&frac(u / 6.0)) && v < 2.4 {
            return GLASS;
        }
    }
    base
}

/// The albedo of the ground at world `(x, y)` that is of kind `kind`.
pub fn ground_albedo(kind: GroundKind, x: f32, y: f32) -> [f32; 3] {
    let cell = |size: f32| hash2((x / size).floor() as i32, (y / size).floor() as i32);
    match kind {
        GroundKind::Road => scale([0.33, 0.33, 0.35], 0.9 + 0.2 * cell(0.5)),
        GroundKind::Marking => [0.9, 0.9, 0.86],
        GroundKind::Kerb => [0.62, 0.62, 0.60],
        GroundKind::Pavement => {
            let joint = frac(x / 0.9) < 0.07 || frac(y / 0.9) < 0.07;
            scale([0.64, 0.60, 0.54], if joint { 0.75 } else { 0.95 + 0.1 * cell(0.9) })
        }
        GroundKind::Grass => scale([0.30, 0.47, 0.21], 0.8 + 0.35 * cell(1.0)),
    }
}

/// The sky seen along the world-frame ray `d` (unit, North-East-Down).
pub fn sky(d: [f32; 3], sun: [f32; 3]) -> [f32; 3] {
    let up = (-d[2]).max(0.0).sqrt();
    let mut c: [f32; 3] = core::array::from_fn(|i| HORIZON[i] + (ZENITH[i] - HORIZON[i]) * up);
    let cos_sun = d[0] * sun[0] + d[1] * sun[1] + d[2] * sun[2];
    if cos_sun > 0.9986 {
        c = c.map(|v| v + 0.6);
    }
    c
}

/// Ambient plus Lambertian sun for a surface with world normal `n`.
pub fn light(albedo: [f32; 3], n: [f32; 3], sun: [f32; 3]) -> [f32; 3] {
    let lambert = (n[0] * sun[0] + n[1] * sun[1] + n[2] * sun[2]).max(0.0);
    scale(albedo, 0.5 + 0.65 * lambert)
}

/// Blends towards the haze colour at `depth` metres.
pub fn haze(c: [f32; 3], depth: f32, cond: &Conditions) -> [f32; 3] {
    let f = 1.0 - libm::expf(-depth * core::f32::consts::LN_2 / cond.haze_m.max(1.0));
    core::array::from_fn(|i| c[i] + (HORIZON[i] - c[i]) * f)
}

/// Exposure, tint, noise (`noise` in 0–255 units, one per channel) and 8-bit rounding.
pub fn camera_response(c: [f32; 3], cond: &Conditions, noise: [f32; 3]) -> [u8; 3] {
    core::array::from_fn(|i| {
        let v = c[i] * cond.exposure * cond.tint[i] * 255.0 + noise[i] * cond.noise_sigma;
        v.round().clamp(0.0, 255.0) as u8
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hash_is_in_range_and_varies() {
        let v: Vec<f32> = (0..100).map(|i| hash2(i, 7)).collect();
        assert!(v.iter().all(|x| (0.0..1.0).contains(x)));
        let mean = v.iter().sum::<f32>() / 100.0;
        assert!((0.35..0.65).contains(&mean), "{mean}");
    }

    #[test]
    fn response_saturates_and_rounds() {
        let c = Conditions::nominal();
        assert_eq!(camera_response([0.0, 0.5, 2.0], &c, [0.0; 3]), [0, 128, 255]);
    }
}

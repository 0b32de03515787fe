//! A z-buffered rasteriser of convex polygons into a G-buffer.
//!
//! Polygons arrive in the camera frame with per-vertex texture coordinates (metres on the face).
//! Each is clipped against the near plane `z = NEAR` (Sutherland–Hodgman), projected with the
//! pinhole intrinsics and drawn as a triangle fan. Per pixel centre the barycentric weights come
//! from edge functions; `1/z`, `u/z` and `v/z` are interpolated linearly in screen space
//! (perspective-correct texture coordinates), the nearest surface (largest `1/z`) wins, ties keep
//! the first. Shading happens later, once per pixel ([`crate::shade`]).

use crate::camera::Intrinsics;

/// Near clipping plane (m).
pub const NEAR: f32 = 0.05;
/// Largest polygon after clipping (a quad gains at most one vertex per clipping plane).
const MAX_VERTS: usize = 8;

/// Per-pixel surface record: `1/z` of the nearest surface (0 = nothing), which face (0 = none)
/// and its texture coordinates.
#[derive(Debug, Clone)]
pub struct GBuffer {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Inverse depth of the nearest surface.
    pub inv_z: Vec<f32>,
    /// Face index + 1 of the nearest polygon; 0 = ground or sky.
    pub face: Vec<u32>,
    /// Texture coordinate u (m).
    pub u: Vec<f32>,
    /// Texture coordinate v (m).
    pub v: Vec<f32>,
}

impl GBuffer {
    /// An empty buffer.
    pub fn new(width: usize, height: usize) -> Self {
        let n = width * height;
        GBuffer { width, height, inv_z: vec![0.0; n], face: vec![0; n], u: vec![0.0; n], v: vec![0.0; n] }
    }

    /// Starts a frame: depths from `background` (the ground's `1/z`, 0 for sky), no faces.
    pub fn clear(&mut self, background: &[f32]) {
        self.inv_z.copy_from_slice(background);
        self.face.fill(0);
    }
}

/// A polygon vertex: camera-frame position and texture coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Vertex {
    /// Position in the camera frame (m).
    pub p: [f32; 3],
    /// Texture coordinates (m).
    pub uv: [f32; 2],
}

/// Projection constants in f32.
#[derive(Debug, Clone, Copy)]
pub struct Projection {
    fx: f32,
    fy: f32,
    cx: f32,
    cy: f32,
}

impl From<&Intrinsics> for Projection {
    fn from(k: &Intrinsics) -> Self {
        Projection { fx: k.fx as f32, fy: k.fy as f32, cx: k.cx as f32, cy: k.cy as f32 }
    }
}

/// A projected vertex: screen position and the attributes divided by z.
#[derive(Debug, Clone, Copy)]
struct Screen {
    x: f32,
    y: f32,
    inv_z: f32,
    u_z: f32,
    v_z: f32,
}

/// Clips `poly` against `z >= NEAR`; returns the number of vertices written to `out`.
fn clip_near(poly: &[Vertex], out: &mut [Vertex; MAX_VERTS]) -> usize {
    let mut n = 0;
    for i in 0..poly.len() {
        let (a, b) = (poly[i], poly[(i + 1) % poly.len()]);
        let (ina, inb) = (a.p[2] >= NEAR, b.p[2] >= NEAR);
        if ina && n < MAX_VERTS {
            out[n] = a;
            n += 1;
        }
        if ina != inb && n < MAX_VERTS {
            let t = (NEAR - a.p[2]) / (b.p[2] - a.p[2]);
            let lerp = |x: f32, y: f32| x + t * (y - x);
            out[n] = Vertex {
                p: [lerp(a.p[0], b.p[0]), lerp(a.p[1], b.p[1]), NEAR],
                uv: [lerp(a.uv[0], b.uv[0]), lerp(a.uv[1], b.uv[1])],
            };
            n += 1;
        }
    }
    n
}

/// Draws a convex polygon (≤ 6 vertices) tagged `face` (≥ 1) into `g`.
pub fn draw_polygon(g: &mut GBuffer, k: &Projection, poly: &[Vertex], face: u32) {
    let mut clipped = [Vertex { p: [0.0; 3], uv: [0.0; 2] }; MAX_VERTS];
    let n = clip_near(poly, &mut clipped);
    if n < 3 {
        return;
    }
    let screen: [Screen; MAX_VERTS] = core::array::from_fn(|i| {
        let v = &clipped[i.min(n - 1)];
        let inv_z = 1.0 / v.p[2];
        Screen {
            x: k.fx * v.p[0] * inv_z + k.cx,
            y: k.fy * v.p[1] * inv_z + k.cy,
            inv_z,
            u_z: v.uv[0] * inv_z,
            v_z: v.uv[1] * inv_z,
        }
    });
    for i in 1..n - 1 {
        draw_triangle(g, [screen[0], screen[i], screen[i + 1]], face);
    }
}

fn edge(a: &Screen, b: &Screen, x: f32, y: f32) -> f32 {
    (b.x - a.x) * (y - a.y) - (b.y - a.y) * (x - a.x)
}

fn draw_triangle(g: &mut GBuffer, tri: [Screen; 3], face: u32) {
    let [a, mut b, mut c] = tri;
    let mut area = edge(&a, &b, c.x, c.y);
    if area < 0.0 {
        core::mem::swap(&mut b, &mut c);
        area = -area;
    }
    if area.is_nan() || area <= 1e-9 {
        return;
    }
    let x0 = a.x.min(b.x).min(c.x).floor().max(0.0) as usize;
    let y0 = a.y.min(b.y).min(c.y).floor().max(0.0) as usize;
    let x1 = (a.x.max(b.x).max(c.x).ceil().min(g.width as f32)).max(0.0) as usize;
    let y1 = (a.y.max(b.y).max(c.y).ceil().min(g.height as f32)).max(0.0) as usize;
    let inv_area = 1.0 / area;
    for py in y0..y1 {
        let y = py as f32 + 0.5;
        let row = py * g.width;
        for px in x0..x1 {
            let x = px as f32 + 0.5;
            let (w0, w1, w2) = (edge(&b, &c, x, y), edge(&c, &a, x, y), edge(&a, &b, x, y));
            if w0 < 0.0 || w1 < 0.0 || w2 < 0.0 {
                continue;
            }
            let (l0, l1, l2) = (w0 * inv_area, w1 * inv_area, w2 * inv_area);
            let inv_z = l0 * a.inv_z + l1 * b.inv_z + l2 * c.inv_z;
            let i = row + px;
            if inv_z > g.inv_z[i] {
                g.inv_z[i] = inv_z;
                g.face[i] = face;
                g.u[i] = (l0 * a.u_z + l1 * b.u_z + l2 * c.u_z) / inv_z;
                g.v[i] = (l0 * a.v_z + l1 * b.v_z + l2 * c.v_z) / inv_z;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn quad(z: f32, half: f32) -> [Vertex; 4] {
        [[-half, -half], [half, -half], [half, half], [-half, half]].map(|[x, y]| Vertex { p: [x, y, z], uv: [x, y] })
    }

    #[test]
    fn a_square_covers_the_expected_pixels_and_the_nearer_wins() {
        let k = Intrinsics::new(20, 20).unwrap();
        let proj = Projection::from(&k);
        let mut g = GBuffer::new(20, 20);
        g.clear(&[0.0; 400]);
        // Half side 1 m at 10 m: ±fx/10 pixels around the centre.
        draw_polygon(&mut g, &proj, &quad(10.0, 1.0), 1);
        let r = k.fx / 10.0;
        for py in 0..20 {
            for px in 0..20 {
                let (x, y) = (px as f64 + 0.5 - 10.0, py as f64 + 0.5 - 10.0);
                let inside = x.abs() < r - 1e-3 && y.abs() < r - 1e-3;
                let outside = x.abs() > r + 1e-3 || y.abs() > r + 1e-3;
                let f = g.face[py * 20 + px];
                if inside {
                    assert_eq!(f, 1, "pixel {px},{py} is inside the square");
                }
                if outside {
                    assert_eq!(f, 0, "pixel {px},{py} is outside the square");
                }
            }
        }
        // Texture coordinates are perspective-correct: the centre pixel sees uv ≈ its ray.
        let c = 10 * 20 + 10;
        let expected_u = 0.5 / k.fx as f32 * 10.0;
        assert!((g.u[c] - expected_u).abs() < 1e-4, "{} vs {expected_u}", g.u[c]);
        assert!((1.0 / g.inv_z[c] - 10.0).abs() < 1e-4, "{}", 1.0 / g.inv_z[c]);
        draw_polygon(&mut g, &proj, &quad(5.0, 0.2), 2);
        draw_polygon(&mut g, &proj, &quad(20.0, 30.0), 3);
        assert_eq!(g.face[c], 2);
        assert_eq!(g.face[0], 3);
    }

    #[test]
    fn polygons_crossing_the_camera_are_clipped() {
        let k = Intrinsics::new(16, 16).unwrap();
        let mut g = GBuffer::new(16, 16);
        g.clear(&[0.0; 256]);
        // A floor-like quad from behind the camera to 10 m ahead, 1 m below.
        let poly =
            [[-2.0, -5.0], [2.0, -5.0], [2.0, 10.0], [-2.0, 10.0]].map(|[x, z]| Vertex { p: [x, 1.0, z], uv: [x, z] });
        draw_polygon(&mut g, &Projection::from(&k), &poly, 1);
        assert!(g.face.iter().filter(|&&f| f == 1).count() > 20);
        assert!(g.inv_z.iter().all(|v| v.is_finite() && *v <= 1.0 / NEAR + 1e-3));
        // Entirely behind: nothing.
        let mut g2 = GBuffer::new(16, 16);
        g2.clear(&[0.0; 256]);
        draw_polygon(&mut g2, &Projection::from(&k), &quad(-3.0, 1.0), 1);
        assert!(g2.face.iter().all(|&f| f == 0));
    }
}

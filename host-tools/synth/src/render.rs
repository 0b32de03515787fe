//! The renderer: a camera pose in, an RGB frame (and how much of it moving vehicles hide) out.
//!
//! Per frame: the ground's depth is computed per pixel from the camera ray and the plane `z = 0`
//! (sky where the ray does not go down); every object within [`FAR`] metres and inside the view
//! frustum (bounding-sphere test) contributes its front-facing box faces to the G-buffer
//! ([`crate::raster`]); then each pixel is shaded once ([`crate::shade`]). Sensor noise comes from
//! a `Pcg64` seeded by the conditions' seed and the frame index, so a frame's bytes do not depend
//! on which thread rendered it or in which order.

use crate::camera::{Intrinsics, body_pose, rotation_matrix};
use crate::conditions::{Conditions, MovingVehicle};
use crate::error::SynthError;
use crate::raster::{GBuffer, Projection, Vertex, draw_polygon};
use crate::shade::{self, FaceSide};
use crate::world::{Kind, Object, World};
use coordinet_core::geom::Pose;
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;
use rayon::prelude::*;

/// Objects farther than this (m) are not drawn.
pub const FAR: f32 = 350.0;
/// A moving vehicle nearer than this (m) counts as occluding the pixel.
pub const OCCLUSION_RANGE: f32 = 12.0;
/// A frame whose occluded fraction exceeds this is marked occluded.
pub const OCCLUDED_ABOVE: f32 = 0.5;

/// One rendered frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// RGB8, row-major, `height × width × 3`.
    pub rgb: Vec<u8>,
    /// Fraction of pixels showing a moving vehicle nearer than [`OCCLUSION_RANGE`].
    pub occluded_fraction: f32,
}

impl Frame {
    /// Whether moving vehicles hide most of the view.
    pub fn occluded(&self) -> bool {
        self.occluded_fraction > OCCLUDED_ABOVE
    }
}

/// A face drawn this frame: which object, which side, its world normal, whether it moves.
#[derive(Debug, Clone, Copy)]
struct FaceInfo {
    object: Object,
    side: FaceSide,
    normal: [f32; 3],
}

/// The camera in f32: world-from-camera rotation rows/columns and centre.
#[derive(Debug, Clone, Copy)]
struct View {
    r: [[f32; 3]; 3],
    c: [f32; 3],
}

impl View {
    fn new(pose: &Pose<f64>) -> Self {
        let r = rotation_matrix(&pose.rotation).map(|row| row.map(|v| v as f32));
        let t = &pose.translation;
        View { r, c: [t.x as f32, t.y as f32, t.z as f32] }
    }

    /// World point → camera frame: `Rᵀ (p − c)`.
    fn to_camera(self, p: [f32; 3]) -> [f32; 3] {
        let d = [p[0] - self.c[0], p[1] - self.c[1], p[2] - self.c[2]];
        core::array::from_fn(|j| self.r[0][j] * d[0] + self.r[1][j] * d[1] + self.r[2][j] * d[2])
    }

    /// Camera-frame direction → world: `R d`.
    fn to_world(self, d: [f32; 3]) -> [f32; 3] {
        core::array::from_fn(|i| self.r[i][0] * d[0] + self.r[i][1] * d[1] + self.r[i][2] * d[2])
    }
}

/// Renders frames of one world at one image size; reuses its buffers between frames.
#[derive(Debug, Clone)]
pub struct Renderer<'w> {
    world: &'w World,
    intrinsics: Intrinsics,
    projection: Projection,
    /// Camera-frame ray of each pixel centre, `z = 1`.
    rays: Vec<[f32; 3]>,
    /// Half-angle tangents of the view frustum (x, y).
    tan_half: [f32; 2],
    gbuf: GBuffer,
    background: Vec<f32>,
    faces: Vec<FaceInfo>,
}

impl<'w> Renderer<'w> {
    /// A renderer for `world` seen through `intrinsics`.
    pub fn new(world: &'w World, intrinsics: Intrinsics) -> Self {
        let (w, h) = (intrinsics.width, intrinsics.height);
        let rays = (0..w * h)
            .map(|i| intrinsics.unproject([(i % w) as f64 + 0.5, (i / w) as f64 + 0.5]).map(|v| v as f32))
            .collect();
        let tan_half = [(intrinsics.cx / intrinsics.fx) as f32, (intrinsics.cy / intrinsics.fy) as f32];
        Renderer {
            world,
            intrinsics,
            projection: Projection::from(&intrinsics),
            rays,
            tan_half,
            gbuf: GBuffer::new(w, h),
            background: vec![0.0; w * h],
            faces: Vec::new(),
        }
    }

    /// The intrinsics.
    pub fn intrinsics(&self) -> &Intrinsics {
        &self.intrinsics
    }

    /// Renders the view of a camera at `camera` (camera-to-world) at time `t` under `cond`;
    /// `frame_index` selects the sensor-noise stream.
    pub fn render(&mut self, camera: &Pose<f64>, t: f64, cond: &Conditions, frame_index: u64) -> Frame {
        let view = View::new(camera);
        self.ground_depths(&view);
        self.gbuf.clear(&self.background);
        self.faces.clear();
        for i in 0..self.world.file.objects.len() {
            let o = self.world.file.objects[i];
            self.draw_object(&view, o);
        }
        for v in moving_objects(camera, t, &cond.vehicles) {
            self.draw_object(&view, v);
        }
        self.shade(&view, cond, frame_index)
    }

    fn ground_depths(&mut self, view: &View) {
        let height = -view.c[2];
        for (bg, ray) in self.background.iter_mut().zip(&self.rays) {
            let down = view.to_world(*ray)[2];
            *bg = if height > 0.0 && down > 1e-6 { down / height } else { 0.0 };
        }
    }

    fn visible(&self, view: &View, o: &Object) -> bool {
        let (h0, h1) = (o.height[0], o.height[1]);
        let centre = [o.centre[0], o.centre[1], -(h0 + h1) / 2.0];
        let radius = 0.5 * (o.size[0] * o.size[0] + o.size[1] * o.size[1] + (h1 - h0) * (h1 - h0)).sqrt();
        let p = view.to_camera(centre);
        if p[2] < -radius || p[2] > FAR + radius {
            return false;
        }
        // Signed distances to the four side planes of the frustum (unit normals).
        for (axis, tan) in [(0, self.tan_half[0]), (1, self.tan_half[1])] {
            let norm = (1.0 + tan * tan).sqrt();
            if (p[axis].abs() - tan * p[2]) / norm > radius {
                return false;
            }
        }
        true
    }

    fn draw_object(&mut self, view: &View, o: Object) {
        if !self.visible(view, &o) {
            return;
        }
        let (c, s) = (libm::cosf(o.yaw), libm::sinf(o.yaw));
        let (hl, hw) = (o.size[0] / 2.0, o.size[1] / 2.0);
        let corner = |a: f32, b: f32| [o.centre[0] + a * c - b * s, o.centre[1] + a * s + b * c];
        let foot = [corner(hl, hw), corner(-hl, hw), corner(-hl, -hw), corner(hl, -hw)];
        let (z0, z1) = (-o.height[0], -o.height[1]);
        for i in 0..4 {
            let (p, q) = (foot[i], foot[(i + 1) % 4]);
            let mid = [(p[0] + q[0]) / 2.0 - o.centre[0], (p[1] + q[1]) / 2.0 - o.centre[1]];
            let len = (mid[0] * mid[0] + mid[1] * mid[1]).sqrt().max(1e-6);
            let normal = [mid[0] / len, mid[1] / len, 0.0];
            let to_face = [p[0] - view.c[0], p[1] - view.c[1]];
            if normal[0] * to_face[0] + normal[1] * to_face[1] >= 0.0 {
                continue; // back face
            }
            let edge = ((q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2)).sqrt();
            let quad = [
                (p, z0, [0.0, o.height[0]]),
                (q, z0, [edge, o.height[0]]),
                (q, z1, [edge, o.height[1]]),
                (p, z1, [0.0, o.height[1]]),
            ];
            self.push_face(view, &quad, FaceInfo { object: o, side: FaceSide::Side, normal });
        }
        if view.c[2] < z1 {
            let uv = [[hl, hw], [-hl, hw], [-hl, -hw], [hl, -hw]];
            let quad: [([f32; 2], f32, [f32; 2]); 4] = core::array::from_fn(|i| (foot[i], z1, uv[i]));
            self.push_face(view, &quad, FaceInfo { object: o, side: FaceSide::Top, normal: [0.0, 0.0, -1.0] });
        }
    }

    fn push_face(&mut self, view: &View, quad: &[([f32; 2], f32, [f32; 2]); 4], info: FaceInfo) {
        let poly = quad.map(|(xy, z, uv)| Vertex { p: view.to_camera([xy[0], xy[1], z]), uv });
        self.faces.push(info);
        draw_polygon(&mut self.gbuf, &self.projection, &poly, self.faces.len() as u32);
    }

    fn shade(&self, view: &View, cond: &Conditions, frame_index: u64) -> Frame {
        let sun = cond.sun_direction();
        let mut rng = Pcg64::seed_from_u64(cond.seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ frame_index);
        let n = self.rays.len();
        let mut rgb = Vec::with_capacity(n * 3);
        let mut occluded = 0usize;
        for i in 0..n {
            let inv_z = self.gbuf.inv_z[i];
            let depth = if inv_z > 0.0 { 1.0 / inv_z } else { f32::INFINITY };
            let colour = match self.gbuf.face[i] {
                0 if inv_z > 0.0 => {
                    let d = view.to_world(self.rays[i]);
                    let (x, y) = (view.c[0] + depth * d[0], view.c[1] + depth * d[1]);
                    let albedo = shade::ground_albedo(self.world.ground.kind(x, y), x, y);
                    shade::haze(shade::light(albedo, [0.0, 0.0, -1.0], sun), depth, cond)
                }
                0 => {
                    let d = view.to_world(self.rays[i]);
                    let norm = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
                    shade::sky(d.map(|v| v / norm), sun)
                }
                f => {
                    let face = &self.faces[f as usize - 1];
                    if face.object.kind == Kind::Vehicle && depth < OCCLUSION_RANGE {
                        occluded += 1;
                    }
                    let albedo = shade::object_albedo(&face.object, face.side, self.gbuf.u[i], self.gbuf.v[i]);
                    let lit =
                        if face.object.kind == Kind::Lamp { albedo } else { shade::light(albedo, face.normal, sun) };
                    shade::haze(lit, depth, cond)
                }
            };
            let noise: [f32; 3] = core::array::from_fn(|_| approx_normal(rng.next_u64()));
            rgb.extend_from_slice(&shade::camera_response(colour, cond, noise));
        }
        Frame { rgb, occluded_fraction: occluded as f32 / n as f32 }
    }
}

/// A standard-normal-like sample from 64 random bits: the Irwin–Hall sum of four 16-bit uniforms,
/// centred and scaled to unit variance (tails end at ±3.46; three times cheaper than a ziggurat
/// sample, which matters at three samples per pixel).
fn approx_normal(bits: u64) -> f32 {
    let sum: u32 = (0..4).map(|i| ((bits >> (16 * i)) & 0xffff) as u32).sum();
    (sum as f32 / 65535.0 - 2.0) * 1.732_050_8
}

/// The moving vehicles present at `t`, as world objects, placed relative to the ego vehicle.
fn moving_objects(camera: &Pose<f64>, t: f64, vehicles: &[MovingVehicle]) -> Vec<Object> {
    let body = body_pose(camera);
    let r = rotation_matrix(&body.rotation);
    let fwd = [r[0][0], r[1][0]];
    let norm = (fwd[0] * fwd[0] + fwd[1] * fwd[1]).sqrt().max(1e-9);
    let (f, right) = ([fwd[0] / norm, fwd[1] / norm], [-fwd[1] / norm, fwd[0] / norm]);
    let yaw = libm::atan2(f[1], f[0]) as f32;
    vehicles
        .iter()
        .filter_map(|v| {
            let [a, b] = v.body_offset(t)?.map(f64::from);
            let x = body.translation.x + a * f[0] + b * right[0];
            let y = body.translation.y + a * f[1] + b * right[1];
            Some(Object::plain(
                Kind::Vehicle,
                [x as f32, y as f32],
                yaw,
                [v.size[0], v.size[1]],
                [0.3, v.size[2]],
                v.colour,
            ))
        })
        .collect()
}

/// Renders a sequence of `(time, camera pose)` in parallel (one [`Renderer`] per worker thread);
/// frame `i` uses noise stream `i`. The result is in input order and independent of the thread
/// count.
pub fn render_sequence(
    world: &World,
    intrinsics: Intrinsics,
    cameras: &[(f64, Pose<f64>)],
    cond: &Conditions,
) -> Result<Vec<Frame>, SynthError> {
    if let Some(i) = cameras.iter().position(|(t, p)| {
        !(t.is_finite()
            && p.translation.iter().all(|v| v.is_finite())
            && p.rotation.coords.iter().all(|v| v.is_finite()))
    }) {
        return Err(SynthError::NonFinitePose(i));
    }
    Ok(cameras
        .par_iter()
        .enumerate()
        .map_init(|| Renderer::new(world, intrinsics), |r, (i, (t, pose))| r.render(pose, *t, cond, i as u64))
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::camera_pose;
    use crate::world::{FORMAT, WorldFile};
    use nalgebra::{UnitQuaternion, Vector3};

    fn one_box_world(o: Object) -> World {
        let file = WorldFile {
            format: FORMAT.into(),
            seed: 0,
            origin: [0.0, 0.0],
            roads: vec![vec![[-50.0, 0.0], [50.0, 0.0]]],
            objects: vec![o],
        };
        World::from_file(file).unwrap()
    }

    fn red_box(centre: [f32; 2]) -> Object {
        Object::plain(Kind::Trunk, centre, 0.0, [2.0, 2.0], [0.0, 2.8], [255, 0, 0])
    }

    /// A 2 m box 20 m ahead of a camera facing north: its front face spans the pixels the
    /// pinhole model predicts.
    #[test]
    fn a_known_box_lands_on_the_expected_pixels() {
        let world = one_box_world(red_box([0.0, 0.0]));
        let k = Intrinsics::new(96, 160).unwrap();
        let body = Pose::new(Vector3::new(-21.5, 0.0, 0.0), UnitQuaternion::identity());
        let cam = camera_pose(&body);
        let mut cond = Conditions::nominal();
        cond.haze_m = 1e9;
        let frame = Renderer::new(&world, k).render(&cam, 0.0, &cond, 0);
        // Front face at x = -1: 19 m from the camera (at x = -20). Box spans y in [-1, 1] and
        // heights [0, 2.8] m, i.e. camera-frame y from +1.4 (ground) to -1.4 (top).
        let z = 19.0;
        let (u0, u1) = (k.cx - k.fx * 1.0 / z, k.cx + k.fx * 1.0 / z);
        let (v0, v1) = (k.cy - k.fy * 1.4 / z, k.cy + k.fy * 1.4 / z);
        let red = |px: usize, py: usize| {
            let p = &frame.rgb[(py * k.width + px) * 3..][..3];
            p[0] > 100 && p[1] < 40 && p[2] < 40
        };
        for py in 0..k.height {
            for px in 0..k.width {
                let (x, y) = (px as f64 + 0.5, py as f64 + 0.5);
                if x > u0 + 0.6 && x < u1 - 0.6 && y > v0 + 0.6 && y < v1 - 0.6 {
                    assert!(red(px, py), "pixel {px},{py} should see the box");
                }
                if x < u0 - 0.6 || x > u1 + 0.6 || y < v0 - 0.6 || y > v1 + 0.6 {
                    assert!(!red(px, py), "pixel {px},{py} should not see the box");
                }
            }
        }
        assert_eq!(frame.occluded_fraction, 0.0);
    }

    #[test]
    fn rendering_is_deterministic_and_parallel_safe() {
        let world = one_box_world(red_box([10.0, 3.0]));
        let k = Intrinsics::new(32, 48).unwrap();
        let cond = Conditions::generate(9, 0.0, 30.0);
        let cams: Vec<(f64, Pose<f64>)> = (0..40)
            .map(|i| {
                let body = Pose::new(
                    Vector3::new(i as f64 * 0.7 - 20.0, 0.0, 0.0),
                    UnitQuaternion::from_euler_angles(0.0, 0.0, 0.02 * i as f64),
                );
                (i as f64 * 0.5, camera_pose(&body))
            })
            .collect();
        let a = render_sequence(&world, k, &cams, &cond).unwrap();
        let mut r = Renderer::new(&world, k);
        for (i, (t, p)) in cams.iter().enumerate().rev() {
            assert_eq!(r.render(p, *t, &cond, i as u64), a[i], "frame {i}");
        }
        assert_ne!(a[0].rgb, a[1].rgb);
        let mut bad = cams.clone();
        bad[3].0 = f64::NAN;
        assert!(matches!(render_sequence(&world, k, &bad, &cond), Err(SynthError::NonFinitePose(3))));
    }

    #[test]
    fn an_occluder_hides_most_of_the_view() {
        let world = one_box_world(red_box([200.0, 30.0]));
        let k = Intrinsics::new(64, 112).unwrap();
        let mut cond = Conditions::nominal();
        cond.vehicles.push(MovingVehicle {
            motion: crate::conditions::VehicleMotion::Occluder,
            t0: 0.0,
            t1: 2.0,
            offset: 2.0,
            size: [10.0, 2.6, 3.4],
            colour: [230, 200, 40],
        });
        let cam = camera_pose(&Pose::identity());
        let mut r = Renderer::new(&world, k);
        assert!(r.render(&cam, 1.0, &cond, 0).occluded());
        assert!(!r.render(&cam, 3.0, &cond, 0).occluded());
    }
}

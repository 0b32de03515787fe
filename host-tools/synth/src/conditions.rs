//! Per-drive conditions: light, camera response, sensor noise and moving vehicles.
//!
//! Generated from a seed and the drive's time span, so that each rendering of a drive can look
//! different while staying reproducible. Moving vehicles are placed relative to the ego vehicle
//! (forward and lateral offsets in its body frame as functions of time), which is what matters to
//! the camera: *occluders* cut in a few metres ahead and hide most of the view for one to two
//! seconds (frames on which the network should be uncertain); *oncoming* cars pass on the right
//! (traffic keeps left, as in Oxford).

use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64;
use serde::Serialize;

/// How a moving vehicle moves relative to the ego vehicle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum VehicleMotion {
    /// Cuts in from the right 2–3.5 m ahead, stays, then pulls away.
    Occluder,
    /// Drives past in the opposite lane.
    Oncoming,
}

/// One moving vehicle.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MovingVehicle {
    /// How it moves.
    pub motion: VehicleMotion,
    /// Visible from this time (s) …
    pub t0: f64,
    /// … to this time (s).
    pub t1: f64,
    /// Closest distance ahead of the camera (occluder) or lateral offset (oncoming), m.
    pub offset: f32,
    /// `[length, width, height]` (m).
    pub size: [f32; 3],
    /// Colour (sRGB).
    pub colour: [u8; 3],
}

impl MovingVehicle {
    /// `[forward, lateral]` of the vehicle's centre in the ego body frame at `t`, or `None` when
    /// it is not there.
    pub fn body_offset(&self, t: f64) -> Option<[f32; 2]> {
        if !(t >= self.t0 && t <= self.t1) {
            return None;
        }
        let p = ((t - self.t0) / (self.t1 - self.t0)) as f32;
        let camera_ahead = crate::camera::MOUNT_T_BODY[0] as f32;
        match self.motion {
            VehicleMotion::Occluder => {
                let lateral = 3.6 * (1.0 - p / 0.3).max(0.0);
                let forward = self.offset + 12.0 * (p - 0.7).max(0.0);
                Some([camera_ahead + forward + self.size[0] / 2.0, lateral])
            }
            VehicleMotion::Oncoming => Some([90.0 - 110.0 * p, self.offset]),
        }
    }
}

/// Everything that differs between two renderings of the same drive.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Conditions {
    /// The seed they came from (also seeds the per-frame sensor noise).
    pub seed: u64,
    /// Sun azimuth (degrees from north towards east).
    pub sun_azimuth_deg: f32,
    /// Sun elevation above the horizon (degrees).
    pub sun_elevation_deg: f32,
    /// Exposure gain (1 = nominal).
    pub exposure: f32,
    /// Per-channel colour gain (white balance shift).
    pub tint: [f32; 3],
    /// Standard deviation of the Gaussian sensor noise (0–255 units).
    pub noise_sigma: f32,
    /// Distance at which haze halves the contrast (m).
    pub haze_m: f32,
    /// Moving vehicles.
    pub vehicles: Vec<MovingVehicle>,
}

impl Conditions {
    /// The nominal conditions: noon-ish sun, no tint, no noise, no traffic.
    pub fn nominal() -> Self {
        Conditions {
            seed: 0,
            sun_azimuth_deg: 160.0,
            sun_elevation_deg: 45.0,
            exposure: 1.0,
            tint: [1.0; 3],
            noise_sigma: 0.0,
            haze_m: 400.0,
            vehicles: Vec::new(),
        }
    }

    /// Random conditions for a drive spanning `[t_start, t_end]` seconds.
    pub fn generate(seed: u64, t_start: f64, t_end: f64) -> Self {
        let mut rng = Pcg64::seed_from_u64(seed ^ 0x636f_6e64_6974_696f);
        let mut u = |lo: f32, hi: f32| lo + (hi - lo) * rng.random::<f32>();
        let sun_azimuth_deg = u(0.0, 360.0);
        let sun_elevation_deg = u(12.0, 65.0);
        let exposure = u(0.7, 1.3);
        let tint = [u(0.88, 1.12), u(0.92, 1.08), u(0.85, 1.15)];
        let noise_sigma = u(1.0, 6.0);
        let haze_m = u(180.0, 600.0);
        let vehicles = traffic(&mut rng, t_start, t_end);
        Conditions { seed, sun_azimuth_deg, sun_elevation_deg, exposure, tint, noise_sigma, haze_m, vehicles }
    }

    /// Unit vector towards the sun in the world frame (North-East-Down).
    pub fn sun_direction(&self) -> [f32; 3] {
        let (a, e) = (self.sun_azimuth_deg.to_radians(), self.sun_elevation_deg.to_radians());
        [libm::cosf(e) * libm::cosf(a), libm::cosf(e) * libm::sinf(a), -libm::sinf(e)]
    }
}

/// Occluders about every 25 s, oncoming cars about every 7 s.
fn traffic(rng: &mut Pcg64, t_start: f64, t_end: f64) -> Vec<MovingVehicle> {
    let span = t_end - t_start;
    let mut out = Vec::new();
    if span.is_nan() || span <= 0.0 {
        return out;
    }
    let mut t = t_start + 3.0 + 10.0 * rng.random::<f64>();
    while t < t_end {
        let duration = 1.0 + rng.random::<f64>();
        let colour = [[230, 200, 40], [200, 40, 40], [235, 235, 235], [40, 110, 60]][rng.random_range(0..4)];
        let offset = 1.8 + 1.5 * rng.random::<f32>();
        out.push(MovingVehicle {
            motion: VehicleMotion::Occluder,
            t0: t,
            t1: t + duration,
            offset,
            size: [10.0, 2.6, 3.4],
            colour,
        });
        t += 15.0 + 20.0 * rng.random::<f64>();
    }
    let mut t = t_start + 5.0 * rng.random::<f64>();
    while t < t_end {
        let colour = [[60, 60, 200], [180, 180, 180], [20, 20, 20], [200, 90, 30]][rng.random_range(0..4)];
        let offset = 3.3 + 0.8 * rng.random::<f32>();
        out.push(MovingVehicle {
            motion: VehicleMotion::Oncoming,
            t0: t,
            t1: t + 5.0,
            offset,
            size: [4.4, 1.8, 1.5],
            colour,
        });
        t += 3.0 + 8.0 * rng.random::<f64>();
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn deterministic_and_varied() {
        let a = Conditions::generate(5, 0.0, 200.0);
        assert_eq!(a, Conditions::generate(5, 0.0, 200.0));
        assert_ne!(a, Conditions::generate(6, 0.0, 200.0));
        let occluders = a.vehicles.iter().filter(|v| v.motion == VehicleMotion::Occluder).count();
        assert!((4..=14).contains(&occluders), "{occluders}");
        assert!(Conditions::generate(5, 10.0, 10.0).vehicles.is_empty());
    }

    #[test]
    fn an_occluder_comes_close_then_leaves() {
        let v = Conditions::generate(1, 0.0, 100.0)
            .vehicles
            .into_iter()
            .find(|v| v.motion == VehicleMotion::Occluder)
            .unwrap();
        let mid = v.body_offset(0.5 * (v.t0 + v.t1)).unwrap();
        assert!(mid[1] == 0.0 && mid[0] < 12.0, "{mid:?}");
        assert!(v.body_offset(v.t1 + 0.1).is_none());
    }
}

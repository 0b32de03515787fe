//! The ground: what lies under each point of the flat world, derived from the roads.
//!
//! A raster of 0.25 m cells over the roads' bounding box (plus [`MARGIN`]) holds, per cell, the
//! distance to the nearest drive (centimetres, saturating at [`REACH`]) and the arclength along
//! that drive (decimetres, modulo 6553.5 m), computed once by visiting, for each road segment, the
//! cells within [`REACH`] of it. From the distance the ground is road (the drive is the lane
//! centre), lane markings (dashed, at ±1.75 m), kerb, pavement or grass. The same distances keep
//! the generated objects off the road.

/// Cell side (m).
pub const CELL: f32 = 0.25;
/// Distances are computed up to this far from a drive (m); beyond, a cell is "far".
pub const REACH: f32 = 14.0;
/// Extra extent of the raster around the roads' bounding box (m).
pub const MARGIN: f32 = 60.0;
/// Half width of the asphalt around the drive (m).
pub const ROAD_HALF_WIDTH: f32 = 4.8;
/// Outer edge of the pavement (m from the drive).
pub const PAVEMENT_EDGE: f32 = 8.5;

/// What covers the ground at a point.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GroundKind {
    /// Asphalt.
    Road,
    /// A white lane marking.
    Marking,
    /// The kerb stone between road and pavement.
    Kerb,
    /// Paving slabs.
    Pavement,
    /// Grass (also everything far from every road).
    Grass,
}

/// The distance raster.
#[derive(Debug, Clone)]
pub struct GroundMap {
    x0: f32,
    y0: f32,
    nx: usize,
    ny: usize,
    dist_cm: Vec<u16>,
    along_dm: Vec<u16>,
}

impl GroundMap {
    /// Builds the raster for roads given as polylines in the local frame (x north, y east).
    pub fn build(roads: &[Vec<[f32; 2]>]) -> Self {
        let (lo, hi) = bounds(roads);
        let (x0, y0) = (lo[0] - MARGIN, lo[1] - MARGIN);
        let nx = ((hi[0] - lo[0] + 2.0 * MARGIN) / CELL).ceil().max(1.0) as usize;
        let ny = ((hi[1] - lo[1] + 2.0 * MARGIN) / CELL).ceil().max(1.0) as usize;
        let far = (REACH * 100.0) as u16;
        let mut map = GroundMap { x0, y0, nx, ny, dist_cm: vec![far; nx * ny], along_dm: vec![0; nx * ny] };
        for road in roads {
            let mut s = 0.0f32;
            for seg in road.windows(2) {
                map.stamp_segment(seg[0], seg[1], s);
                s += dist(seg[0], seg[1]);
            }
        }
        map
    }

    fn stamp_segment(&mut self, a: [f32; 2], b: [f32; 2], s0: f32) {
        let (d, len2) = ([b[0] - a[0], b[1] - a[1]], (b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2));
        let cell_range = |lo: f32, hi: f32, origin: f32, n: usize| {
            let i0 = (((lo - REACH - origin) / CELL).floor().max(0.0)) as usize;
            let i1 = ((((hi + REACH - origin) / CELL).ceil()) as usize).min(n);
            i0..i1
        };
        for i in cell_range(a[0].min(b[0]), a[0].max(b[0]), self.x0, self.nx) {
            let x = self.x0 + (i as f32 + 0.5) * CELL;
            for j in cell_range(a[1].min(b[1]), a[1].max(b[1]), self.y0, self.ny) {
                let y = self.y0 + (j as f32 + 0.5) * CELL;
                let t = if len2 > 0.0 { (((x - a[0]) * d[0] + (y - a[1]) * d[1]) / len2).clamp(0.0, 1.0) } else { 0.0 };
                let p = [a[0] + t * d[0], a[1] + t * d[1]];
                let cm = (dist([x, y], p) * 100.0).min(REACH * 100.0) as u16;
                let k = i * self.ny + j;
                if cm < self.dist_cm[k] {
                    self.dist_cm[k] = cm;
                    self.along_dm[k] = (((s0 + t * len2.sqrt()) * 10.0) as u32 % 65536) as u16;
                }
            }
        }
    }

    fn cell(&self, x: f32, y: f32) -> Option<usize> {
        let (fi, fj) = ((x - self.x0) / CELL, (y - self.y0) / CELL);
        if !(fi >= 0.0 && fj >= 0.0) {
            return None;
        }
        let (i, j) = (fi as usize, fj as usize);
        (i < self.nx && j < self.ny).then_some(i * self.ny + j)
    }

    /// Distance to the nearest drive (m), [`REACH`] when farther or outside the raster.
    pub fn distance(&self, x: f32, y: f32) -> f32 {
        self.cell(x, y).map_or(REACH, |k| f32::from(self.dist_cm[k]) / 100.0)
    }

    /// What covers the ground at `(x, y)`.
    pub fn kind(&self, x: f32, y: f32) -> GroundKind {
        let Some(k) = self.cell(x, y) else { return GroundKind::Grass };
        let d = f32::from(self.dist_cm[k]) / 100.0;
        let along = f32::from(self.along_dm[k]) / 10.0;
        if (1.6..1.9).contains(&d) && along % 9.0 < 4.0 {
            GroundKind::Marking
        } else if d < ROAD_HALF_WIDTH {
            GroundKind::Road
        } else if d < ROAD_HALF_WIDTH + 0.3 {
            GroundKind::Kerb
        } else if d < PAVEMENT_EDGE {
            GroundKind::Pavement
        } else {
            GroundKind::Grass
        }
    }
}

/// The bounding box `(min, max)` of every road point.
pub(crate) fn bounds(roads: &[Vec<[f32; 2]>]) -> ([f32; 2], [f32; 2]) {
    let (mut lo, mut hi) = ([f32::MAX; 2], [f32::MIN; 2]);
    for p in roads.iter().flatten() {
        for i in 0..2 {
            lo[i] = lo[i].min(p[i]);
            hi[i] = hi[i].max(p[i]);
        }
    }
    (lo, hi)
}

fn dist(a: [f32; 2], b: [f32; 2]) -> f32 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_straight_road() {
        let map = GroundMap::build(&[vec![[0.0, 0.0], [100.0, 0.0]]]);
        assert!(map.distance(50.0, 0.1) < 0.3);
        assert!((map.distance(50.0, 6.0) - 6.0).abs() < 0.2);
        assert_eq!(map.distance(50.0, 30.0), REACH);
        assert_eq!(map.kind(50.0, 0.0), GroundKind::Road);
        assert_eq!(map.kind(50.0, 6.5), GroundKind::Pavement);
        assert_eq!(map.kind(50.0, -20.0), GroundKind::Grass);
        assert_eq!(map.kind(1e6, 0.0), GroundKind::Grass);
        assert_eq!(map.kind(f32::NAN, 0.0), GroundKind::Grass);
    }
}

//! The world file and its generation.
//!
//! A world is the drives it was built around (decimated to one point every [`ROAD_STEP`] metres,
//! in a local North-East-Down frame whose origin is stored with it) and a list of [`Object`]s:
//! oriented boxes standing on the flat ground, each with a kind, a colour and pattern parameters.
//! Everything the renderer needs is in the file, so a committed world renders without the drives.
//!
//! # Generation
//! One `Pcg64` stream seeded with the world seed. Along every road, on both sides: buildings with
//! random frontage (8–22 m), depth (8–18 m), height (5–28 m), set back 9.5–12 m from the drive,
//! with window grids, optional shop signs and distinct facade colours; gaps and small parks so that
//! places differ; a few landmark towers (45–90 m) set 30–70 m back, visible from afar; trees and
//! lamp poles on the pavement; parked cars at the kerb. A candidate is kept only if its whole
//! footprint keeps its clearance from every drive (the [`GroundMap`]) and overlaps nothing placed
//! before it (a 1 m occupancy grid).

use crate::error::SynthError;
use crate::ground::{GroundMap, PAVEMENT_EDGE, ROAD_HALF_WIDTH};
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};

/// Road polylines keep one point every this many metres.
pub const ROAD_STEP: f64 = 2.0;
/// The world file's format tag.
pub const FORMAT: &str = "coordinet-synth-world/1";

/// What an object is (selects its material).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Kind {
    /// A building: facade with windows; `pattern = [window spacing m, floor height m, window
    /// width fraction, sign hue (0 none, else 1..=12)]`.
    Building,
    /// A tall landmark tower: horizontal bands; `pattern = [band height m, …]`.
    Landmark,
    /// A tree trunk.
    Trunk,
    /// A tree canopy.
    Canopy,
    /// A lamp pole.
    Pole,
    /// A lamp head.
    Lamp,
    /// A parked car.
    Car,
    /// A moving vehicle (only created by [`crate::conditions`], never stored in a world).
    Vehicle,
}

/// An oriented box on the ground.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Object {
    /// Kind.
    pub kind: Kind,
    /// Footprint centre `[x, y]` (m, local frame).
    pub centre: [f32; 2],
    /// Heading of the box's length axis (rad, from north towards east).
    pub yaw: f32,
    /// `[length, width]` (m).
    pub size: [f32; 2],
    /// `[bottom, top]` heights above the ground (m).
    pub height: [f32; 2],
    /// Base colour (sRGB 0–255).
    pub colour: [u8; 3],
    /// Kind-specific pattern parameters.
    pub pattern: [f32; 4],
}

impl Object {
    /// A box with no pattern (`pattern` all zero); the arguments are the fields in order.
    pub fn plain(kind: Kind, centre: [f32; 2], yaw: f32, size: [f32; 2], height: [f32; 2], colour: [u8; 3]) -> Self {
        Object { kind, centre, yaw, size, height, colour, pattern: [0.0; 4] }
    }
}

/// The file: everything needed to render.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WorldFile {
    /// [`FORMAT`].
    pub format: String,
    /// The seed it was generated with.
    pub seed: u64,
    /// `[northing, easting]` of the local origin (m, UTM).
    pub origin: [f64; 2],
    /// The drives, decimated, in the local frame.
    pub roads: Vec<Vec<[f32; 2]>>,
    /// Every static object.
    pub objects: Vec<Object>,
}

/// A loaded world: the file plus the derived ground map.
#[derive(Debug, Clone)]
pub struct World {
    /// The file content.
    pub file: WorldFile,
    /// The ground map derived from `file.roads`.
    pub ground: GroundMap,
}

impl World {
    /// Generates a world around drives given as `[northing, easting]` positions (UTM, m).
    pub fn generate(drives: &[Vec<[f64; 2]>], seed: u64) -> Result<World, SynthError> {
        let first = drives.first().and_then(|d| d.first()).ok_or(SynthError::NoRoads)?;
        let origin = [(first[0] / 100.0).round() * 100.0, (first[1] / 100.0).round() * 100.0];
        let roads = drives
            .iter()
            .enumerate()
            .map(|(index, d)| decimate(d, origin).ok_or(SynthError::EmptyRoad { index }))
            .collect::<Result<Vec<_>, _>>()?;
        let ground = GroundMap::build(&roads);
        let objects = Placer::new(&roads, &ground, seed).place_all();
        let file = WorldFile { format: FORMAT.into(), seed, origin, roads, objects };
        Ok(World { file, ground })
    }

    /// Reads a world file (JSON); the error names the line and column.
    pub fn from_json(text: &str) -> Result<World, SynthError> {
        let file: WorldFile = serde_json::from_str(text).map_err(|e| SynthError::BadWorld(e.to_string()))?;
        World::from_file(file)
    }

    /// Validates a parsed file and derives the ground map.
    pub fn from_file(file: WorldFile) -> Result<World, SynthError> {
        let bad = |m: String| Err(SynthError::BadWorld(m));
        if file.format != FORMAT {
            return bad(format!("format `{}`, expected `{FORMAT}`", file.format));
        }
        if file.roads.is_empty() {
            return Err(SynthError::NoRoads);
        }
        if !file.origin.iter().all(|v| v.is_finite()) {
            return bad("origin is not finite".into());
        }
        for (i, r) in file.roads.iter().enumerate() {
            if r.len() < 2 || !r.iter().flatten().all(|v| v.is_finite() && v.abs() < 1e6) {
                return bad(format!("road {i}: needs at least two finite points within 1000 km"));
            }
        }
        for (i, o) in file.objects.iter().enumerate() {
            let finite = o.centre.iter().chain(&o.size).chain(&o.height).chain(&o.pattern).all(|v| v.is_finite());
            let sane = o.centre.iter().all(|v| v.abs() < 1e6)
                && o.size.iter().all(|v| *v > 0.0 && *v < 1000.0)
                && o.height[0] >= 0.0
                && o.height[1] > o.height[0]
                && o.height[1] < 1000.0;
            if !(finite && sane && o.yaw.is_finite()) || o.kind == Kind::Vehicle {
                return bad(format!("object {i}: sizes must be positive and finite, heights 0 <= bottom < top"));
            }
        }
        let ground = GroundMap::build(&file.roads);
        Ok(World { file, ground })
    }

    /// The world file as JSON (one object per line, so diffs stay readable).
    pub fn to_json(&self) -> String {
        let f = &self.file;
        let roads: Vec<String> = f.roads.iter().map(line).collect();
        let objects: Vec<String> = f.objects.iter().map(line).collect();
        format!(
            "{{\"format\":{},\"seed\":{},\"origin\":{},\n\"roads\":[\n{}\n],\n\"objects\":[\n{}\n]}}\n",
            line(&f.format),
            f.seed,
            line(&f.origin),
            roads.join(",\n"),
            objects.join(",\n")
        )
    }
}

/// Serialises a value on one line (the world's values are plain numbers and strings, which
/// cannot fail to serialise).
fn line<T: Serialize + ?Sized>(v: &T) -> String {
    serde_json::to_string(v).unwrap_or_default()
}

/// One point every [`ROAD_STEP`] m in the local frame, rounded to centimetres; `None` if the drive
/// never moves that far.
fn decimate(drive: &[[f64; 2]], origin: [f64; 2]) -> Option<Vec<[f32; 2]>> {
    let mut out: Vec<[f64; 2]> = Vec::new();
    for p in drive {
        let local = [p[0] - origin[0], p[1] - origin[1]];
        let far =
            out.last().is_none_or(|q| ((q[0] - local[0]).powi(2) + (q[1] - local[1]).powi(2)).sqrt() >= ROAD_STEP);
        if far {
            out.push(local);
        }
    }
    let cm = |v: f64| ((v * 100.0).round() / 100.0) as f32;
    (out.len() >= 2).then(|| out.iter().map(|p| [cm(p[0]), cm(p[1])]).collect())
}

/// Facade colours: distinct hues so that streets differ.
const FACADE_PALETTE: [[u8; 3]; 12] = [
    [178, 84, 62],
    [205, 170, 125],
    [150, 150, 160],
    [222, 210, 180],
    [120, 70, 50],
    [90, 110, 140],
    [200, 120, 90],
    [170, 190, 170],
    [230, 225, 215],
    [110, 100, 90],
    [190, 160, 70],
    [140, 80, 110],
];

/// Landmark colours: saturated, unlike any facade.
const LANDMARK_PALETTE: [[u8; 3]; 6] =
    [[220, 40, 40], [40, 90, 220], [240, 200, 20], [30, 170, 80], [160, 40, 200], [250, 120, 20]];

/// Places objects: the RNG, the clearance map and the occupancy grid.
struct Placer<'a> {
    roads: &'a [Vec<[f32; 2]>],
    ground: &'a GroundMap,
    rng: Pcg64,
    occupied: Occupancy,
    objects: Vec<Object>,
}

impl<'a> Placer<'a> {
    fn new(roads: &'a [Vec<[f32; 2]>], ground: &'a GroundMap, seed: u64) -> Self {
        let occupied = Occupancy::new(roads);
        Placer { roads, ground, rng: Pcg64::seed_from_u64(seed), occupied, objects: Vec::new() }
    }

    fn place_all(mut self) -> Vec<Object> {
        self.landmarks();
        for r in 0..self.roads.len() {
            for side in [1.0f32, -1.0] {
                self.buildings_along(r, side);
            }
        }
        for r in 0..self.roads.len() {
            for side in [1.0f32, -1.0] {
                self.street_furniture_along(r, side);
            }
        }
        self.objects
    }

    fn uniform(&mut self, lo: f32, hi: f32) -> f32 {
        lo + (hi - lo) * self.rng.random::<f32>()
    }

    /// Tries to add `o`, keeping at least `clearance` metres from every drive; true if added.
    fn try_add(&mut self, o: Object, clearance: f32) -> bool {
        let samples = footprint_samples(&o);
        if samples.iter().any(|p| self.ground.distance(p[0], p[1]) < clearance) || self.occupied.any(&samples) {
            return false;
        }
        self.occupied.mark(&samples);
        self.objects.push(o);
        true
    }

    fn buildings_along(&mut self, road: usize, side: f32) {
        let path = Path::new(&self.roads[road]);
        let mut s = self.uniform(0.0, 10.0);
        while s < path.length {
            let frontage = self.uniform(8.0, 22.0);
            if self.rng.random::<f32>() < 0.08 {
                s += self.uniform(15.0, 40.0); // a park or a square
                continue;
            }
            let (p, heading) = path.at(s + frontage / 2.0);
            let (depth, setback) = (self.uniform(8.0, 18.0), self.uniform(9.5, 12.0));
            let n = right_normal(heading);
            let off = side * (setback + depth / 2.0);
            let colour = jitter(FACADE_PALETTE[self.rng.random_range(0..FACADE_PALETTE.len())], &mut self.rng);
            let tall = self.rng.random::<f32>() < 0.2;
            let height = if tall { self.uniform(18.0, 28.0) } else { self.uniform(5.0, 16.0) };
            let sign = if self.rng.random::<f32>() < 0.45 { self.rng.random_range(1..=12) as f32 } else { 0.0 };
            let pattern = [self.uniform(2.4, 4.0), self.uniform(2.9, 3.6), self.uniform(0.35, 0.65), sign];
            let o = Object {
                kind: Kind::Building,
                centre: [p[0] + n[0] * off, p[1] + n[1] * off],
                yaw: heading,
                size: [frontage, depth],
                height: [0.0, height],
                colour,
                pattern,
            };
            self.try_add(o, 9.0);
            s += frontage + self.uniform(0.5, 4.0);
        }
    }

    fn landmarks(&mut self) {
        let path = Path::new(&self.roads[0]);
        let count = ((path.length / 250.0).ceil() as usize).clamp(3, 12);
        for i in 0..count {
            for _attempt in 0..20 {
                let s = (i as f32 + self.uniform(0.0, 1.0)) * path.length / count as f32;
                let (p, heading) = path.at(s);
                let side = if self.rng.random::<bool>() { 1.0 } else { -1.0 };
                let off = side * self.uniform(30.0, 70.0);
                let n = right_normal(heading);
                let w = self.uniform(10.0, 16.0);
                let o = Object {
                    kind: Kind::Landmark,
                    centre: [p[0] + n[0] * off, p[1] + n[1] * off],
                    yaw: self.uniform(0.0, core::f32::consts::PI),
                    size: [w, w * self.uniform(0.7, 1.0)],
                    height: [0.0, self.uniform(45.0, 90.0)],
                    colour: LANDMARK_PALETTE[i % LANDMARK_PALETTE.len()],
                    pattern: [self.uniform(4.0, 9.0), 0.0, 0.0, 0.0],
                };
                if self.try_add(o, 12.0) {
                    break;
                }
            }
        }
    }

    fn street_furniture_along(&mut self, road: usize, side: f32) {
        let path = Path::new(&self.roads[road]);
        let mut s = self.uniform(0.0, 8.0);
        while s < path.length {
            let (p, heading) = path.at(s);
            let n = right_normal(heading);
            let at = |off: f32| [p[0] + n[0] * side * off, p[1] + n[1] * side * off];
            let (choice, off) = (self.rng.random_range(0..10), self.rng.random::<f32>());
            match choice {
                0..=3 => self.tree(at(6.5 + off * (PAVEMENT_EDGE - 7.3))),
                4..=5 => self.pole(at(ROAD_HALF_WIDTH + 0.8), heading),
                6..=8 => self.parked_car(at(3.3 + off * 0.6), heading),
                _ => {}
            }
            s += self.uniform(6.0, 18.0);
        }
    }

    fn tree(&mut self, c: [f32; 2]) {
        let canopy = self.uniform(2.5, 4.5);
        let trunk = Object::plain(Kind::Trunk, c, 0.0, [0.35, 0.35], [0.0, 2.6], [95, 70, 45]);
        let green = jitter([70, 120, 50], &mut self.rng);
        let top = self.uniform(5.0, 8.0);
        let leaves = Object::plain(Kind::Canopy, c, self.uniform(0.0, 1.5), [canopy, canopy], [2.2, top], green);
        if self.try_add(trunk, ROAD_HALF_WIDTH + 0.5) {
            self.objects.push(leaves); // the canopy may hang over the pavement
        }
    }

    fn pole(&mut self, c: [f32; 2], heading: f32) {
        let pole = Object::plain(Kind::Pole, c, heading, [0.18, 0.18], [0.0, 6.5], [120, 120, 125]);
        if self.try_add(pole, ROAD_HALF_WIDTH + 0.5) {
            let lamp =
                Object { kind: Kind::Lamp, size: [0.9, 0.35], height: [6.3, 6.6], colour: [250, 240, 200], ..pole };
            self.objects.push(lamp);
        }
    }

    fn parked_car(&mut self, c: [f32; 2], heading: f32) {
        let colour = jitter(
            [[200, 30, 30], [30, 60, 160], [220, 220, 220], [30, 30, 30], [150, 150, 150]][self.rng.random_range(0..5)],
            &mut self.rng,
        );
        let o = Object::plain(Kind::Car, c, heading, [4.3, 1.8], [0.15, 1.5], colour);
        self.try_add(o, 2.3);
    }
}

/// A road polyline with cumulative arclength.
struct Path<'a> {
    pts: &'a [[f32; 2]],
    cum: Vec<f32>,
    length: f32,
}

impl<'a> Path<'a> {
    fn new(pts: &'a [[f32; 2]]) -> Self {
        let mut cum = vec![0.0f32];
        for w in pts.windows(2) {
            let d = ((w[1][0] - w[0][0]).powi(2) + (w[1][1] - w[0][1]).powi(2)).sqrt();
            cum.push(cum[cum.len() - 1] + d);
        }
        let length = cum[cum.len() - 1];
        Path { pts, cum, length }
    }

    /// Position and heading at arclength `s` (clamped to the path).
    fn at(&self, s: f32) -> ([f32; 2], f32) {
        let s = s.clamp(0.0, self.length);
        let i = self.cum.partition_point(|&c| c <= s).clamp(1, self.pts.len() - 1);
        let (a, b) = (self.pts[i - 1], self.pts[i]);
        let seg = (self.cum[i] - self.cum[i - 1]).max(1e-6);
        let t = ((s - self.cum[i - 1]) / seg).clamp(0.0, 1.0);
        ([a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])], libm::atan2f(b[1] - a[1], b[0] - a[0]))
    }
}

/// The unit vector to the right of a heading (NED: heading rotated by +90° about down).
fn right_normal(heading: f32) -> [f32; 2] {
    [-libm::sinf(heading), libm::cosf(heading)]
}

fn jitter(c: [u8; 3], rng: &mut Pcg64) -> [u8; 3] {
    let k = 0.85 + 0.3 * rng.random::<f32>();
    c.map(|v| (f32::from(v) * k).clamp(0.0, 255.0) as u8)
}

/// Points covering a footprint every metre (corners included).
pub(crate) fn footprint_samples(o: &Object) -> Vec<[f32; 2]> {
    let (c, s) = (libm::cosf(o.yaw), libm::sinf(o.yaw));
    let (hl, hw) = (o.size[0] / 2.0, o.size[1] / 2.0);
    let (nl, nw) = ((o.size[0].ceil() as usize).max(1), (o.size[1].ceil() as usize).max(1));
    let mut out = Vec::with_capacity((nl + 1) * (nw + 1));
    for i in 0..=nl {
        for j in 0..=nw {
            let (a, b) = (-hl + o.size[0] * i as f32 / nl as f32, -hw + o.size[1] * j as f32 / nw as f32);
            out.push([o.centre[0] + a * c - b * s, o.centre[1] + a * s + b * c]);
        }
    }
    out
}

/// A 1 m grid of occupied ground.
struct Occupancy {
    x0: f32,
    y0: f32,
    nx: usize,
    ny: usize,
    cells: Vec<bool>,
}

impl Occupancy {
    fn new(roads: &[Vec<[f32; 2]>]) -> Self {
        let (lo, hi) = crate::ground::bounds(roads);
        let m = 120.0;
        let (nx, ny) = ((hi[0] - lo[0] + 2.0 * m) as usize + 1, (hi[1] - lo[1] + 2.0 * m) as usize + 1);
        Occupancy { x0: lo[0] - m, y0: lo[1] - m, nx, ny, cells: vec![false; nx * ny] }
    }

    fn index(&self, p: &[f32; 2]) -> Option<usize> {
        let (i, j) = ((p[0] - self.x0).floor(), (p[1] - self.y0).floor());
        (i >= 0.0 && j >= 0.0 && (i as usize) < self.nx && (j as usize) < self.ny)
            .then(|| i as usize * self.ny + j as usize)
    }

    /// True if any sample is occupied or off the grid.
    fn any(&self, samples: &[[f32; 2]]) -> bool {
        samples.iter().any(|p| self.index(p).is_none_or(|k| self.cells[k]))
    }

    fn mark(&mut self, samples: &[[f32; 2]]) {
        for p in samples {
            if let Some(k) = self.index(p) {
                self.cells[k] = true;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square_drive() -> Vec<[f64; 2]> {
        let mut d = Vec::new();
        for i in 0..400 {
            let s = i as f64;
            let p = match i / 100 {
                0 => [s, 0.0],
                1 => [100.0, s - 100.0],
                2 => [300.0 - s, 100.0],
                _ => [0.0, 400.0 - s],
            };
            d.push([5_736_000.0 + p[0], 620_000.0 + p[1]]);
        }
        d
    }

    #[test]
    fn generation_is_deterministic_and_keeps_the_road_clear() {
        let a = World::generate(&[square_drive()], 7).unwrap();
        let b = World::generate(&[square_drive()], 7).unwrap();
        assert_eq!(a.to_json(), b.to_json());
        assert_ne!(a.to_json(), World::generate(&[square_drive()], 8).unwrap().to_json());
        let buildings = a.file.objects.iter().filter(|o| o.kind == Kind::Building).count();
        assert!(buildings > 20, "{buildings} buildings");
        for o in &a.file.objects {
            let clearance = if o.kind == Kind::Canopy || o.kind == Kind::Lamp { 0.0 } else { 2.2 };
            for p in footprint_samples(o) {
                assert!(a.ground.distance(p[0], p[1]) >= clearance, "{o:?} is on the road");
            }
        }
    }

    #[test]
    fn json_round_trips() {
        let a = World::generate(&[square_drive()], 3).unwrap();
        let b = World::from_json(&a.to_json()).unwrap();
        assert_eq!(a.file, b.file);
    }

    #[test]
    fn the_committed_world_reads_and_writes_back_byte_for_byte() {
        let text = include_str!("../../../data/synth/robotcar-loop.world.json");
        assert_eq!(World::from_json(text).unwrap().to_json(), text);
    }

    #[test]
    fn bad_worlds_are_refused() {
        assert!(matches!(World::generate(&[], 1), Err(SynthError::NoRoads)));
        assert!(matches!(World::generate(&[vec![[1.0, 1.0]; 5]], 1), Err(SynthError::EmptyRoad { index: 0 })));
        let good = World::generate(&[square_drive()], 3).unwrap();
        let mut f = good.file.clone();
        f.objects[0].size[0] = -1.0;
        assert!(World::from_file(f).is_err());
        let mut f = good.file.clone();
        f.format = "other".into();
        assert!(World::from_file(f).is_err());
        let err = World::from_json("{\"format\": 3").unwrap_err().to_string();
        assert!(err.contains("line 1"), "{err}");
    }
}

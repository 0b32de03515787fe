//! # coordinet-synth: a city we can render, around drives that really happened
//!
//! No image data set can be downloaded where this project is built, so it renders its own: a
//! deterministic procedural city laid out around real vehicle drives (the Oxford RobotCar LOOP
//! INS trajectories), seen by a forward-facing pinhole camera at the real camera times. The
//! frames, with their exact camera poses, are what the sample CoordiNet learns from and is tested
//! on (`docs/synth.md` has the frames, the mount and the file layout).
//!
//! Layers, one way:
//! - [`camera`]: intrinsics, the camera mount on the vehicle, body → camera poses.
//! - [`world`]: the world file (roads and objects, serde), its generation from drives and a seed,
//!   and [`ground`]: the road / pavement / grass map derived from the roads.
//! - [`conditions`]: per-drive conditions (sun, exposure, colour shift, sensor noise, moving
//!   vehicles) generated from a seed.
//! - [`raster`]: a z-buffered rasteriser of convex polygons into a G-buffer; [`shade`]: materials,
//!   lighting and the camera response; [`render`]: the renderer that ties them together, one frame
//!   at a time or a whole sequence in parallel.
//!
//! # Determinism
//! Same world, poses and conditions give the same bytes: all randomness comes from seeded
//! `rand_pcg::Pcg64` streams (one per frame for sensor noise, so frames render in any order and in
//! parallel), trigonometry goes through the `libm` crate (not the platform's), and each pixel is
//! computed by one thread in a fixed order of operations.
#![deny(unsafe_code)]
#![warn(missing_docs)]

pub mod camera;
pub mod conditions;
pub mod error;
pub mod ground;
pub mod raster;
pub mod render;
pub mod shade;
pub mod world;

pub use camera::Intrinsics;
pub use conditions::Conditions;
pub use error::SynthError;
pub use render::{Frame, Renderer, render_sequence};
pub use world::World;

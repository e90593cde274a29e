//! pbgi — point-based global illumination, the algorithms.
//!
//! This crate holds every computation of the pipeline as plain functions over columns
//! (structure of arrays): no file formats and no argument parsing live here, so each
//! algorithm can be tested against closed forms without touching a file. The archive
//! formats are in `pbgi-formats`, the stage binaries in `pbgi-stages`; see DESIGN.md §2.

// `!(x > 0.0)` is how this code rejects NaN together with out-of-range values.
#![allow(clippy::neg_cmp_op_on_partial_ord)]
// Index loops over fixed-size coefficient arrays read like the equations they implement.
#![allow(clippy::needless_range_loop)]

pub mod bake;
pub mod bounds;
pub mod bsdf;
pub mod camera;
pub mod components;
pub mod direct_light;
pub mod factorized;
pub mod gather;
pub mod light;
pub mod material;
pub mod metrics;
pub mod microbuffer;
pub mod mipmap;
pub mod morton;
pub mod octree;
pub mod parting;
pub mod path_tracer;
pub mod progress;
pub mod radix_sort;
pub mod raycast;
pub mod render;
pub mod rng;
pub mod sample_elimination;
pub mod sampling;
pub mod scene;
pub mod sh;
pub mod surfelize;
pub mod texture;
pub mod triangle;

/// Linear RGB, one `f32` per channel (radiance, reflectance, power).
pub type Rgb = glam::Vec3;

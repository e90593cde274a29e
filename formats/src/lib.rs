//! pbgi-formats — everything that touches a file: the archive container every stage
//! writes and reads (DESIGN.md §3), one module per archive kind, the scene description
//! (`scene.toml`, `shots.toml`) and OBJ/MTL loading.
//!
//! The algorithms in the `pbgi` crate never see a file: stages open archives here, hand
//! the columns (borrowed straight from the memory map) to `pbgi`, and write the results
//! back through [`container::ArchiveWriter`].

// `!(x > 0.0)` is how this code rejects NaN together with out-of-range values.
#![allow(clippy::neg_cmp_op_on_partial_ord)]
// Index loops over fixed-size coefficient arrays read like the equations they implement.
#![allow(clippy::needless_range_loop)]

#[cfg(target_endian = "big")]
compile_error!("pbgi archives are little-endian and read in place; big-endian hosts are not supported");

pub mod container;
pub mod direct_archive;
pub mod fingerprint;
pub mod image_io;
pub mod inspect;
pub mod mitsuba_export;
pub mod obj;
pub mod ply;
pub mod scene_archive;
pub mod scene_desc;
pub mod scene_load;
pub mod shots;
pub mod stored;
pub mod surfels_archive;
pub mod texture_load;
mod toml_reader;
pub mod tree_archive;

pub use container::{Archive, ArchiveError, ArchiveKind, ArchiveWriter, OpenOptions};
pub use fingerprint::Fingerprint;

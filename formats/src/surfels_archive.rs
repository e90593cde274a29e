//! `surfels.pbgi`: the point cloud, one entry per surfel (entity), as columns.
//!
//! | section | type | what |
//! |---|---|---|
//! | `position` | f32 × 3 | disk centre |
//! | `normal` | f32 × 3 | unit disk normal |
//! | `radius` | f32 | disk radius (area πr²) |
//! | `material` | u32 | index into scene.pbgi's materials |
//! | `reflectance` | f32 × 3 | diffuse reflectance ρ (linear RGB) |
//! | `triangle` | u32 | index of the scene triangle it lies on |
//! | `info` | rkyv [`SurfelInfo`] | counts, bounds, sampling parameters |
//!
//! Provenance records the `scene` archive written beside it.

use crate::container::{Archive, ArchiveError, ArchiveKind, ArchiveWriter, OpenOptions, Provenance};
use crate::fingerprint::Fingerprint;
use crate::scene_archive::SceneArchive;
use pbgi::surfelize::Surfels;
use std::path::Path;

pub const VERSION: u32 = 1;

#[derive(Clone, Debug, PartialEq, rkyv::Archive, rkyv::Serialize, rkyv::Deserialize)]
pub struct SurfelInfo {
    pub count: u64,
    pub bounds_min: [f32; 3],
    pub bounds_max: [f32; 3],
    pub total_area: f64,
    pub surfel_radius: f32,
    pub r_max: f32,
    pub seed: u64,
    pub candidate_ratio: f32,
    pub candidates: u64,
    pub tiles: u64,
    /// Sizes of the scene tables the indices refer to.
    pub material_count: u32,
    pub triangle_count: u64,
}

/// Writes `surfels.pbgi` atomically; returns its size.
pub fn write(
    path: &Path,
    surfels: Surfels<'_>,
    info: &SurfelInfo,
    fingerprint: Fingerprint,
    params: &str,
    provenance: &Provenance,
    creator: &str,
) -> Result<u64, ArchiveError> {
    build(surfels, info, fingerprint, params, provenance, creator, crate::container::creator_version())?
        .write_atomic(path)
}

/// The archive writer for `surfels`, borrowing its columns.
pub fn build<'a>(
    surfels: Surfels<'a>,
    info: &SurfelInfo,
    fingerprint: Fingerprint,
    params: &str,
    provenance: &Provenance,
    creator: &str,
    creator_version: &str,
) -> Result<ArchiveWriter<'a>, ArchiveError> {
    let mut w = ArchiveWriter::new(ArchiveKind::Surfels, creator, creator_version, fingerprint, params, provenance)?;
    w.column("position", surfels.position);
    w.column("normal", surfels.normal);
    w.column("radius", surfels.radius);
    w.column("material", surfels.material);
    w.column("reflectance", surfels.reflectance);
    w.column("triangle", surfels.triangle);
    w.meta("info", info)?;
    Ok(w)
}

/// An open `surfels.pbgi`.
pub struct SurfelsArchive {
    pub archive: Archive,
    pub info: SurfelInfo,
}

impl SurfelsArchive {
    /// Opens and validates: equal column lengths and every material and triangle index
    /// inside the tables recorded in `info`.
    pub fn open(path: &Path, opts: &OpenOptions) -> Result<Self, ArchiveError> {
        Self::open_archive(Archive::open_kind(path, ArchiveKind::Surfels, opts)?)
    }

    /// Validates an already opened container as a surfels archive.
    pub fn open_archive(archive: Archive) -> Result<Self, ArchiveError> {
        if archive.kind() != ArchiveKind::Surfels {
            return Err(ArchiveError::WrongKind {
                path: archive.path().to_owned(),
                found: archive.kind(),
                expected: ArchiveKind::Surfels,
            });
        }
        let info = archive.meta_owned::<SurfelInfo>("info")?;
        let s = SurfelsArchive { archive, info };
        s.validate()?;
        Ok(s)
    }

    pub fn surfels(&self) -> Surfels<'_> {
        let a = &self.archive;
        // Every column was checked by `validate` on open.
        Surfels {
            position: a.column("position").unwrap_or(&[]),
            normal: a.column("normal").unwrap_or(&[]),
            radius: a.column("radius").unwrap_or(&[]),
            material: a.column("material").unwrap_or(&[]),
            reflectance: a.column("reflectance").unwrap_or(&[]),
            triangle: a.column("triangle").unwrap_or(&[]),
        }
    }

    fn validate(&self) -> Result<(), ArchiveError> {
        let a = &self.archive;
        let n = self.info.count as usize;
        let lens = [
            ("position", a.column::<glam::Vec3>("position")?.len()),
            ("normal", a.column::<glam::Vec3>("normal")?.len()),
            ("radius", a.column::<f32>("radius")?.len()),
            ("material", a.column::<u32>("material")?.len()),
            ("reflectance", a.column::<glam::Vec3>("reflectance")?.len()),
            ("triangle", a.column::<u32>("triangle")?.len()),
        ];
        if let Some((name, len)) = lens.iter().find(|(_, len)| *len != n) {
            return Err(a.invalid(format!("column `{name}` has {len} entries, info says {n}")));
        }
        let materials = self.info.material_count;
        if let Some(i) = a.column::<u32>("material")?.iter().position(|&m| m >= materials) {
            return Err(a.invalid(format!("surfel {i} names a material outside the {materials} of its scene")));
        }
        let triangles = self.info.triangle_count;
        if let Some(i) = a.column::<u32>("triangle")?.iter().position(|&t| u64::from(t) >= triangles) {
            return Err(a.invalid(format!("surfel {i} names a triangle outside the {triangles} of its scene")));
        }
        Ok(())
    }

    /// Refuses a scene this cloud was not sampled from.
    pub fn require_scene(&self, scene: &SceneArchive) -> Result<(), ArchiveError> {
        self.archive.require_input("scene", &scene.archive, "surfelize")?;
        if u64::from(self.info.material_count) != scene.materials.len() as u64
            || self.info.triangle_count != scene.info.triangles
        {
            return Err(self.archive.invalid("material or triangle counts differ from its scene"));
        }
        Ok(())
    }
}

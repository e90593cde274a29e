//! `direct.pbgi`: direct light arriving at and leaving every surfel (see `pbgi::bake`).
//!
//! | section | type | count | what |
//! |---|---|---|---|
//! | `irradiance` | f32 × 3 | surfels | direct irradiance E |
//! | `radiance` | f32 × 3 | surfels | view-independent outgoing radiance (ρE/π for diffuse) |
//! | `emission` | f32 × 3 | surfels | emitted radiance; only when some surfel emits |
//! | `lobe_surfel` | u32 | K | the non-diffuse surfels, ascending; only when there are any |
//! | `lobe_start` | u32 | K + 1 | lobes of `lobe_surfel[k]` are `lobe_start[k]..lobe_start[k+1]` |
//! | `lobe_light` | u32 | L | which light |
//! | `lobe_dir` | f32 × 3 | L | unit mean arrival direction |
//! | `lobe_irr` | f32 × 3 | L | irradiance of that light (visibility included) |
//! | `lobe_omega` | f32 | L | solid angle of the light |
//! | `info` | rkyv [`DirectInfo`] | | counts and sampling parameters |
//!
//! Provenance records the `scene` and `surfels` archives it was baked from.

use crate::container::{Archive, ArchiveError, ArchiveKind, ArchiveWriter, OpenOptions, Provenance};
use crate::fingerprint::Fingerprint;
use crate::scene_archive::SceneArchive;
use crate::surfels_archive::SurfelsArchive;
use glam::Vec3;
use pbgi::bake::{DirectColumns, IncidentLobes};
use std::path::Path;

pub const VERSION: u32 = 1;

#[derive(Clone, Debug, PartialEq, rkyv::Archive, rkyv::Serialize, rkyv::Deserialize)]
pub struct DirectInfo {
    pub count: u64,
    pub lights: u64,
    pub light_samples: u32,
    pub sky_samples: u32,
    pub seed: u64,
    pub shadow_rays: u64,
    /// Σ π·radiance·area over surfels (W per channel): the reflected direct power.
    pub reflected_power: [f64; 3],
}

/// Borrowed contents of a direct archive.
#[derive(Clone, Copy, Debug)]
pub struct DirectView<'a> {
    pub irradiance: &'a [Vec3],
    pub radiance: &'a [Vec3],
    pub emission: Option<&'a [Vec3]>,
    pub lobes: Option<LobesView<'a>>,
}

#[derive(Clone, Copy, Debug)]
pub struct LobesView<'a> {
    pub surfel: &'a [u32],
    pub start: &'a [u32],
    pub light: &'a [u32],
    pub direction: &'a [Vec3],
    pub irradiance: &'a [Vec3],
    pub solid_angle: &'a [f32],
}

impl LobesView<'_> {
    /// Index range of the lobes of non-diffuse surfel `k` (an index into `surfel`).
    pub fn range(&self, k: usize) -> std::ops::Range<usize> {
        self.start[k] as usize..self.start[k + 1] as usize
    }
}

/// Writes `direct.pbgi` atomically; returns its size.
pub fn write(
    path: &Path,
    columns: &DirectColumns,
    info: &DirectInfo,
    fingerprint: Fingerprint,
    params: &str,
    provenance: &Provenance,
    creator: &str,
) -> Result<u64, ArchiveError> {
    let mut w = ArchiveWriter::new(
        ArchiveKind::Direct,
        creator,
        crate::container::creator_version(),
        fingerprint,
        params,
        provenance,
    )?;
    w.column("irradiance", &columns.irradiance);
    w.column("radiance", &columns.radiance);
    if let Some(e) = &columns.emission {
        w.column("emission", e);
    }
    if let Some(l) = &columns.lobes {
        add_lobes(&mut w, l);
    }
    w.meta("info", info)?;
    w.write_atomic(path)
}

fn add_lobes<'a>(w: &mut ArchiveWriter<'a>, l: &'a IncidentLobes) {
    w.column("lobe_surfel", &l.surfel);
    w.column("lobe_start", &l.start);
    w.column("lobe_light", &l.light);
    w.column("lobe_dir", &l.direction);
    w.column("lobe_irr", &l.irradiance);
    w.column("lobe_omega", &l.solid_angle);
}

/// An open `direct.pbgi`.
pub struct DirectArchive {
    pub archive: Archive,
    pub info: DirectInfo,
}

impl DirectArchive {
    pub fn open(path: &Path, opts: &OpenOptions) -> Result<Self, ArchiveError> {
        Self::open_archive(Archive::open_kind(path, ArchiveKind::Direct, opts)?)
    }

    /// Validates an already opened container as a direct archive (what [`Self::open`]
    /// does after opening the file; fuzzing and tests open bytes in memory).
    pub fn open_archive(archive: Archive) -> Result<Self, ArchiveError> {
        if archive.kind() != ArchiveKind::Direct {
            return Err(ArchiveError::WrongKind {
                path: archive.path().to_owned(),
                found: archive.kind(),
                expected: ArchiveKind::Direct,
            });
        }
        let info = archive.meta_owned::<DirectInfo>("info")?;
        let d = DirectArchive { archive, info };
        d.validate()?;
        Ok(d)
    }

    pub fn view(&self) -> DirectView<'_> {
        let a = &self.archive;
        // Every column was checked by `validate` on open.
        DirectView {
            irradiance: a.column("irradiance").unwrap_or(&[]),
            radiance: a.column("radiance").unwrap_or(&[]),
            emission: a.column("emission").ok(),
            lobes: a.section("lobe_surfel").map(|_| LobesView {
                surfel: a.column("lobe_surfel").unwrap_or(&[]),
                start: a.column("lobe_start").unwrap_or(&[0]),
                light: a.column("lobe_light").unwrap_or(&[]),
                direction: a.column("lobe_dir").unwrap_or(&[]),
                irradiance: a.column("lobe_irr").unwrap_or(&[]),
                solid_angle: a.column("lobe_omega").unwrap_or(&[]),
            }),
        }
    }

    fn validate(&self) -> Result<(), ArchiveError> {
        let a = &self.archive;
        let n = self.info.count as usize;
        for name in ["irradiance", "radiance"] {
            let len = a.column::<Vec3>(name)?.len();
            if len != n {
                return Err(a.invalid(format!("column `{name}` has {len} entries, info says {n}")));
            }
        }
        if a.section("emission").is_some() && a.column::<Vec3>("emission")?.len() != n {
            return Err(a.invalid("column `emission` has the wrong length"));
        }
        if a.section("lobe_surfel").is_some() {
            let surfel = a.column::<u32>("lobe_surfel")?;
            let start = a.column::<u32>("lobe_start")?;
            let l = a.column::<u32>("lobe_light")?.len();
            if start.len() != surfel.len() + 1
                || start.first() != Some(&0)
                || start.last().map(|&x| x as usize) != Some(l)
            {
                return Err(a.invalid("lobe_start does not partition the lobes"));
            }
            if start.windows(2).any(|w| w[0] > w[1]) || surfel.windows(2).any(|w| w[0] >= w[1]) {
                return Err(a.invalid("lobe indices are not ascending"));
            }
            if surfel.last().is_some_and(|&s| s as usize >= n) {
                return Err(a.invalid("a lobe names a surfel out of range"));
            }
            let lights = self.info.lights;
            if a.column::<u32>("lobe_light")?.iter().any(|&x| u64::from(x) >= lights) {
                return Err(a.invalid("a lobe names a light out of range"));
            }
            if a.column::<Vec3>("lobe_dir")?.len() != l
                || a.column::<Vec3>("lobe_irr")?.len() != l
                || a.column::<f32>("lobe_omega")?.len() != l
            {
                return Err(a.invalid("lobe columns differ in length"));
            }
        }
        Ok(())
    }

    /// Refuses a bake not made from these surfels.
    pub fn require_surfels(&self, surfels: &SurfelsArchive) -> Result<(), ArchiveError> {
        self.archive.require_input("surfels", &surfels.archive, "bake-direct")?;
        if self.info.count != surfels.info.count {
            return Err(self.archive.invalid("surfel count differs from its surfels archive"));
        }
        Ok(())
    }

    /// Refuses a bake not made from this scene and these surfels.
    pub fn require_inputs(&self, scene: &SceneArchive, surfels: &SurfelsArchive) -> Result<(), ArchiveError> {
        self.archive.require_input("scene", &scene.archive, "bake-direct")?;
        self.archive.require_input("surfels", &surfels.archive, "bake-direct")?;
        if self.info.count != surfels.info.count {
            return Err(self.archive.invalid("surfel count differs from its surfels archive"));
        }
        Ok(())
    }
}

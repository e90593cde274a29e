//! rkyv records for the structured metadata of archives: materials and lights.
//!
//! The records are flat (integer kind codes and fixed parameter arrays, no enums and no
//! bools), which keeps bytecheck validation to a bounds check per field and makes the
//! stored layout explicit. Conversions back to the `pbgi` model validate every code and
//! value, so a corrupt table is an error, never a panic.

use glam::Vec3;
use pbgi::Rgb;
use pbgi::light::{Light, LightKind};
use pbgi::material::{Lobe, Material, MaterialKind};

#[derive(Clone, Debug, PartialEq, rkyv::Archive, rkyv::Serialize, rkyv::Deserialize)]
pub struct StoredMaterial {
    pub name: String,
    /// 1 diffuse, 2 glossy-Phong, 3 glossy-GGX, 4 mirror, 5 conductor, 6 dielectric.
    pub kind: u32,
    /// Phong exponent, GGX/conductor roughness or IOR in `params[0]`; conductor η in
    /// `params[1..4]` and k in `params[4..7]`.
    pub params: [f32; 8],
    pub diffuse: [f32; 3],
    pub specular: [f32; 3],
    pub emission: [f32; 3],
    pub two_sided: u32,
    /// Index into the scene's texture table, or [`NO_TEXTURE`].
    pub diffuse_texture: u32,
    pub alpha_texture: u32,
}

/// A texture slot that names no texture.
pub const NO_TEXTURE: u32 = u32::MAX;

/// One texture of a scene archive: its texels are `width × height` entries of the
/// `texel` column from `first` on.
#[derive(Clone, Debug, PartialEq, rkyv::Archive, rkyv::Serialize, rkyv::Deserialize)]
pub struct StoredTexture {
    pub name: String,
    pub width: u32,
    pub height: u32,
    pub first: u64,
}

#[derive(Clone, Debug, PartialEq, rkyv::Archive, rkyv::Serialize, rkyv::Deserialize)]
pub struct StoredLight {
    pub name: String,
    /// 1 quad, 2 point, 3 spot, 4 directional, 5 sky.
    pub kind: u32,
    /// Positions/directions/colours packed per kind; see [`StoredLight::from_light`].
    pub data: [f32; 16],
}

fn v3(a: &[f32]) -> Vec3 {
    Vec3::new(a[0], a[1], a[2])
}

impl StoredMaterial {
    pub fn from_material(m: &Material) -> Self {
        let mut params = [0.0f32; 8];
        let kind = match m.kind {
            MaterialKind::Diffuse => 1,
            MaterialKind::Glossy { lobe: Lobe::Phong { exponent } } => {
                params[0] = exponent;
                2
            }
            MaterialKind::Glossy { lobe: Lobe::Ggx { roughness } } => {
                params[0] = roughness;
                3
            }
            MaterialKind::Mirror => 4,
            MaterialKind::Conductor { eta, k, roughness } => {
                params[0] = roughness;
                params[1..4].copy_from_slice(&eta.to_array());
                params[4..7].copy_from_slice(&k.to_array());
                5
            }
            MaterialKind::Dielectric { ior } => {
                params[0] = ior;
                6
            }
        };
        StoredMaterial {
            name: m.name.clone(),
            kind,
            params,
            diffuse: m.diffuse.to_array(),
            specular: m.specular.to_array(),
            emission: m.emission.to_array(),
            two_sided: u32::from(m.two_sided),
            diffuse_texture: m.diffuse_texture.unwrap_or(NO_TEXTURE),
            alpha_texture: m.alpha_texture.unwrap_or(NO_TEXTURE),
        }
    }
}

impl ArchivedStoredMaterial {
    /// Back to the model; `Err` names what is wrong.
    pub fn to_material(&self) -> Result<Material, String> {
        let p: Vec<f32> = self.params.iter().map(|v| v.to_native()).collect();
        let rgb = |a: &[rkyv::rend::f32_le; 3]| Rgb::new(a[0].to_native(), a[1].to_native(), a[2].to_native());
        let kind = match self.kind.to_native() {
            1 => MaterialKind::Diffuse,
            2 => MaterialKind::Glossy { lobe: Lobe::Phong { exponent: p[0] } },
            3 => MaterialKind::Glossy { lobe: Lobe::Ggx { roughness: p[0] } },
            4 => MaterialKind::Mirror,
            5 => MaterialKind::Conductor { eta: v3(&p[1..4]), k: v3(&p[4..7]), roughness: p[0] },
            6 => MaterialKind::Dielectric { ior: p[0] },
            code => {
                return Err(format!("material `{}` has unknown kind code {code}", self.name));
            }
        };
        let m = Material {
            name: self.name.to_string(),
            kind,
            diffuse: rgb(&self.diffuse),
            specular: rgb(&self.specular),
            emission: rgb(&self.emission),
            two_sided: self.two_sided.to_native() != 0,
            diffuse_texture: Some(self.diffuse_texture.to_native()).filter(|&t| t != NO_TEXTURE),
            alpha_texture: Some(self.alpha_texture.to_native()).filter(|&t| t != NO_TEXTURE),
        };
        let finite = m.diffuse.is_finite()
            && m.specular.is_finite()
            && m.emission.is_finite()
            && p.iter().all(|v| v.is_finite());
        if !finite {
            return Err(format!("material `{}` has a non-finite value", m.name));
        }
        Ok(m)
    }
}

impl StoredLight {
    pub fn from_light(l: &Light) -> Self {
        let mut d = [0.0f32; 16];
        let mut put = |at: usize, v: Vec3| d[at..at + 3].copy_from_slice(&v.to_array());
        let kind = match l.kind {
            LightKind::Quad { corner, edge_u, edge_v, radiance, two_sided } => {
                put(0, corner);
                put(3, edge_u);
                put(6, edge_v);
                put(9, radiance);
                d[12] = if two_sided { 1.0 } else { 0.0 };
                1
            }
            LightKind::Point { position, intensity } => {
                put(0, position);
                put(3, intensity);
                2
            }
            LightKind::Spot { position, direction, intensity, cutoff_angle, beam_width } => {
                put(0, position);
                put(3, direction);
                put(6, intensity);
                d[9] = cutoff_angle;
                d[10] = beam_width;
                3
            }
            LightKind::Directional { direction, irradiance, angular_radius } => {
                put(0, direction);
                put(3, irradiance);
                d[6] = angular_radius;
                4
            }
            LightKind::Sky { radiance } => {
                put(0, radiance);
                5
            }
        };
        StoredLight { name: l.name.clone(), kind, data: d }
    }
}

impl ArchivedStoredLight {
    pub fn to_light(&self) -> Result<Light, String> {
        let d: Vec<f32> = self.data.iter().map(|v| v.to_native()).collect();
        if !d.iter().all(|v| v.is_finite()) {
            return Err(format!("light `{}` has a non-finite value", self.name));
        }
        let kind = match self.kind.to_native() {
            1 => LightKind::Quad {
                corner: v3(&d[0..]),
                edge_u: v3(&d[3..]),
                edge_v: v3(&d[6..]),
                radiance: v3(&d[9..]),
                two_sided: d[12] != 0.0,
            },
            2 => LightKind::Point { position: v3(&d[0..]), intensity: v3(&d[3..]) },
            3 => LightKind::Spot {
                position: v3(&d[0..]),
                direction: v3(&d[3..]),
                intensity: v3(&d[6..]),
                cutoff_angle: d[9],
                beam_width: d[10],
            },
            4 => LightKind::Directional { direction: v3(&d[0..]), irradiance: v3(&d[3..]), angular_radius: d[6] },
            5 => LightKind::Sky { radiance: v3(&d[0..]) },
            code => {
                return Err(format!("light `{}` has unknown kind code {code}", self.name));
            }
        };
        Ok(Light { name: self.name.to_string(), kind })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn round_trip_material(m: &Material) -> Material {
        let bytes = rkyv::to_bytes::<rkyv::rancor::BoxedError>(&StoredMaterial::from_material(m)).unwrap();
        rkyv::access::<ArchivedStoredMaterial, rkyv::rancor::BoxedError>(&bytes).unwrap().to_material().unwrap()
    }

    #[test]
    fn every_material_kind_round_trips() {
        let base = Material::default_diffuse("m");
        for kind in [
            MaterialKind::Diffuse,
            MaterialKind::Glossy { lobe: Lobe::Phong { exponent: 1e4 } },
            MaterialKind::Glossy { lobe: Lobe::Ggx { roughness: 1e-3 } },
            MaterialKind::Mirror,
            MaterialKind::Conductor { eta: Rgb::new(0.2, 0.9, 1.1), k: Rgb::new(3.9, 2.4, 2.2), roughness: 0.1 },
            MaterialKind::Dielectric { ior: 1.5 },
        ] {
            let m = Material { kind, emission: Rgb::new(1.0, 2.0, 3.0), two_sided: true, ..base.clone() };
            assert_eq!(round_trip_material(&m), m);
        }
    }

    #[test]
    fn every_light_kind_round_trips() {
        let kinds = [
            LightKind::Quad {
                corner: Vec3::ONE,
                edge_u: Vec3::X,
                edge_v: Vec3::Z,
                radiance: Rgb::splat(5.0),
                two_sided: true,
            },
            LightKind::Point { position: Vec3::Y, intensity: Rgb::splat(2.0) },
            LightKind::Spot {
                position: Vec3::Y,
                direction: -Vec3::Y,
                intensity: Rgb::ONE,
                cutoff_angle: 0.5,
                beam_width: 0.3,
            },
            LightKind::Directional { direction: -Vec3::Y, irradiance: Rgb::splat(3.0), angular_radius: 0.0047 },
            LightKind::Sky { radiance: Rgb::splat(0.5) },
        ];
        for kind in kinds {
            let l = Light { name: "l".into(), kind };
            let bytes = rkyv::to_bytes::<rkyv::rancor::BoxedError>(&StoredLight::from_light(&l)).unwrap();
            let back =
                rkyv::access::<ArchivedStoredLight, rkyv::rancor::BoxedError>(&bytes).unwrap().to_light().unwrap();
            assert_eq!(back, l);
        }
    }
}

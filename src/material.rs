//! Surface materials: the reflectance models every stage shades with.
//!
//! Kinds follow the scene description (docs/scene-format.md): `diffuse` (Lambert),
//! `glossy` (Lambert plus a Phong or GGX specular lobe), `mirror` (perfect specular),
//! `conductor` (Fresnel conductor, smooth or GGX-rough) and `dielectric` (smooth glass).
//! A material also carries emission (MTL `Ke`, radiance in W·m⁻²·sr⁻¹ per channel) and
//! whether it reflects on both sides. Evaluation of the BRDFs lives with the stages that
//! need it; this module is the data model.

use crate::Rgb;

/// The specular lobe of a glossy material.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Lobe {
    /// Normalised modified Phong lobe, (n+2)/(2π)·cosⁿ of the angle to the mirror direction.
    Phong { exponent: f32 },
    /// GGX (Trowbridge–Reitz) microfacet lobe with roughness α (Walter et al. 2007).
    Ggx { roughness: f32 },
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum MaterialKind {
    Diffuse,
    Glossy {
        lobe: Lobe,
    },
    Mirror,
    /// Complex index of refraction `eta + i·k` per channel; `roughness` 0 is a smooth metal.
    Conductor {
        eta: Rgb,
        k: Rgb,
        roughness: f32,
    },
    /// Smooth dielectric with index of refraction `ior` (outside medium 1).
    Dielectric {
        ior: f32,
    },
}

impl MaterialKind {
    /// Short lowercase name, as written in scene.toml.
    pub fn name(&self) -> &'static str {
        match self {
            MaterialKind::Diffuse => "diffuse",
            MaterialKind::Glossy { .. } => "glossy",
            MaterialKind::Mirror => "mirror",
            MaterialKind::Conductor { .. } => "conductor",
            MaterialKind::Dielectric { .. } => "dielectric",
        }
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct Material {
    pub name: String,
    pub kind: MaterialKind,
    /// Diffuse reflectance ρ (MTL `Kd`), used by `diffuse` and `glossy`.
    pub diffuse: Rgb,
    /// Specular reflectance (MTL `Ks`): the glossy lobe's weight, the mirror's tint.
    pub specular: Rgb,
    /// Emitted radiance (MTL `Ke`); non-zero makes every triangle of this material an
    /// area light emitting on its front side (both sides when `two_sided`).
    pub emission: Rgb,
    /// Reflects (and emits) on both sides; one-sided surfaces are black from the back,
    /// as Mitsuba's `diffuse` BSDF is.
    pub two_sided: bool,
    /// Texture (index into the scene's texture table) that replaces `diffuse` (MTL
    /// `map_Kd`; see [`crate::texture`]).
    pub diffuse_texture: Option<u32>,
    /// Cut-out mask (MTL `map_d`): the surface is absent where its alpha is below ½.
    pub alpha_texture: Option<u32>,
}

impl Material {
    /// A grey Lambertian material, used for triangles that name no material.
    pub fn default_diffuse(name: &str) -> Self {
        Material {
            name: name.to_owned(),
            kind: MaterialKind::Diffuse,
            diffuse: Rgb::splat(0.5),
            specular: Rgb::ZERO,
            emission: Rgb::ZERO,
            two_sided: false,
            diffuse_texture: None,
            alpha_texture: None,
        }
    }

    pub fn is_emissive(&self) -> bool {
        self.emission.max_element() > 0.0
    }

    /// Purely Lambertian: its outgoing radiance is ρE/π in every direction, so the point
    /// cloud needs no directional encoding for it.
    pub fn is_diffuse(&self) -> bool {
        matches!(self.kind, MaterialKind::Diffuse)
    }

    /// The colour a surfel of this material carries as its reflectance: the diffuse
    /// albedo for diffuse and glossy, the specular tint for a mirror, white for the rest.
    pub fn surfel_reflectance(&self) -> Rgb {
        match self.kind {
            MaterialKind::Diffuse | MaterialKind::Glossy { .. } => self.diffuse,
            MaterialKind::Mirror => self.specular,
            MaterialKind::Conductor { .. } | MaterialKind::Dielectric { .. } => Rgb::ONE,
        }
    }
}

//! The scene model shared by every stage: a triangle soup as columns (structure of
//! arrays, one entry per triangle), the material table and the light list.
//!
//! Triangles are stored unindexed (three positions, normals and texture coordinates each)
//! because every consumer — BVH build, surfel sampling, shading at a hit — wants the
//! three vertices of one triangle together, and the archive then maps straight onto
//! these columns.

use crate::light::Light;
use crate::material::Material;
use glam::{Vec2, Vec3};

/// Owned triangle columns.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TriangleMesh {
    pub positions: Vec<[Vec3; 3]>,
    /// Unit shading normals per vertex (the geometric normal where the input had none).
    pub normals: Vec<[Vec3; 3]>,
    /// Texture coordinates per vertex (zero where the input had none).
    pub uvs: Vec<[Vec2; 3]>,
    /// Index into the material table.
    pub material: Vec<u32>,
}

/// Borrowed triangle columns, all of the same length (as read from an archive).
#[derive(Clone, Copy, Debug)]
pub struct Triangles<'a> {
    pub positions: &'a [[Vec3; 3]],
    pub normals: &'a [[Vec3; 3]],
    pub uvs: &'a [[Vec2; 3]],
    pub material: &'a [u32],
}

impl TriangleMesh {
    pub fn len(&self) -> usize {
        self.positions.len()
    }

    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }

    pub fn push(&mut self, positions: [Vec3; 3], normals: [Vec3; 3], uvs: [Vec2; 3], material: u32) {
        self.positions.push(positions);
        self.normals.push(normals);
        self.uvs.push(uvs);
        self.material.push(material);
    }

    /// The triangles in the order `order` gives (`order[k]` is the index of the `k`-th).
    pub fn permuted(&self, order: &[u32]) -> TriangleMesh {
        let pick = |i: &u32| *i as usize;
        TriangleMesh {
            positions: order.iter().map(|i| self.positions[pick(i)]).collect(),
            normals: order.iter().map(|i| self.normals[pick(i)]).collect(),
            uvs: order.iter().map(|i| self.uvs[pick(i)]).collect(),
            material: order.iter().map(|i| self.material[pick(i)]).collect(),
        }
    }

    pub fn view(&self) -> Triangles<'_> {
        Triangles { positions: &self.positions, normals: &self.normals, uvs: &self.uvs, material: &self.material }
    }
}

impl Triangles<'_> {
    pub fn len(&self) -> usize {
        self.positions.len()
    }

    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }
}

/// A whole scene as loaded from a scene description.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Scene {
    pub mesh: TriangleMesh,
    pub materials: Vec<Material>,
    pub lights: Vec<Light>,
    /// Textures the materials name by index ([`crate::texture`]).
    pub textures: Vec<crate::texture::TextureImage>,
}

impl Scene {
    /// Borrowed views of the textures, for [`crate::texture::Shading`].
    pub fn texture_views(&self) -> Vec<crate::texture::Texture<'_>> {
        self.textures.iter().map(|t| t.view()).collect()
    }
}

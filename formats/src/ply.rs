//! Binary little-endian PLY export of a surfel cloud, openable in MeshLab or
//! CloudCompare: position, normal, 8-bit sRGB colour and radius per point.

use glam::Vec3;
use std::io::{self, Write};

/// Linear [0,1] → 8-bit sRGB.
pub fn srgb8(linear: f32) -> u8 {
    pbgi::texture::linear_to_srgb8(linear)
}

/// Writes the points; `colour` is linear RGB (clamped to [0, 1]).
pub fn write_points(
    out: &mut impl Write,
    position: &[Vec3],
    normal: &[Vec3],
    colour: &[Vec3],
    radius: &[f32],
) -> io::Result<()> {
    let n = position.len();
    assert!(normal.len() == n && colour.len() == n && radius.len() == n, "PLY columns differ in length");
    write!(
        out,
        "ply\nformat binary_little_endian 1.0\ncomment written by pbgi-dump\nelement vertex {n}\n\
         property float x\nproperty float y\nproperty float z\n\
         property float nx\nproperty float ny\nproperty float nz\n\
         property uchar red\nproperty uchar green\nproperty uchar blue\n\
         property float radius\nend_header\n"
    )?;
    let mut rec = [0u8; 31];
    for i in 0..n {
        let f = [position[i].x, position[i].y, position[i].z, normal[i].x, normal[i].y, normal[i].z];
        for (k, v) in f.iter().enumerate() {
            rec[k * 4..k * 4 + 4].copy_from_slice(&v.to_le_bytes());
        }
        rec[24] = srgb8(colour[i].x);
        rec[25] = srgb8(colour[i].y);
        rec[26] = srgb8(colour[i].z);
        rec[27..31].copy_from_slice(&radius[i].to_le_bytes());
        out.write_all(&rec)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_and_record_sizes() {
        let mut v = Vec::new();
        write_points(&mut v, &[Vec3::ONE; 2], &[Vec3::Z; 2], &[Vec3::splat(0.5); 2], &[0.1; 2]).unwrap();
        let text = String::from_utf8_lossy(&v);
        let header_end = text.find("end_header\n").unwrap() + "end_header\n".len();
        assert!(text.contains("element vertex 2"));
        assert_eq!(v.len() - header_end, 2 * 31);
        assert_eq!(srgb8(0.0), 0);
        assert_eq!(srgb8(1.0), 255);
        assert_eq!(srgb8(0.5), 188);
    }
}

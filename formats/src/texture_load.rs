//! Decoding the texture files MTL materials name (`map_Kd`, `map_d`) into
//! [`TextureImage`]s, with the `image` crate (JPEG, PNG, TGA).
//!
//! Colour maps keep their 8-bit sRGB codes (decoded to linear at lookup, see
//! `pbgi::texture`); their alpha channel, if any, is kept too. A `map_d` mask is a scalar
//! texture: its alpha channel when the file has one, else its luminance (the usual
//! grey-scale mask), stored in the alpha byte.

use pbgi::texture::{Texel, TextureImage};
use std::path::Path;

/// What a texture file is used as.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum TextureUse {
    /// `map_Kd`: reflectance.
    Colour,
    /// `map_d`: a cut-out mask.
    Mask,
}

/// Largest texture side accepted (a guard against absurd headers before decoding).
pub const MAX_SIDE: u32 = 16384;

/// Decodes `path` for `usage`; `Err` says why (unreadable, unknown format, too large).
pub fn load(path: &Path, bytes: &[u8], usage: TextureUse) -> Result<TextureImage, String> {
    let reader = image::ImageReader::new(std::io::Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| format!("cannot read it: {e}"))?;
    let (w, h) = reader.into_dimensions().map_err(|e| format!("cannot decode it: {e}"))?;
    if w == 0 || h == 0 || w > MAX_SIDE || h > MAX_SIDE {
        return Err(format!("{w}×{h} texels; textures must be 1 to {MAX_SIDE} texels on a side"));
    }
    let decoded = image::ImageReader::new(std::io::Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| format!("cannot read it: {e}"))?
        .decode()
        .map_err(|e| format!("cannot decode it: {e}"))?;
    let has_alpha = decoded.color().has_alpha();
    let rgba = decoded.to_rgba8();
    let texels: Vec<Texel> = match usage {
        TextureUse::Colour => rgba.pixels().map(|p| p.0).collect(),
        TextureUse::Mask => rgba
            .pixels()
            .map(|p| {
                let [r, g, b, a] = p.0;
                let mask = if has_alpha {
                    a
                } else {
                    // Rec. 709 luminance of the codes: a grey-scale mask reads as itself.
                    (0.2126 * f32::from(r) + 0.7152 * f32::from(g) + 0.0722 * f32::from(b)).round() as u8
                };
                [255, 255, 255, mask]
            })
            .collect(),
    };
    Ok(TextureImage { name: path.display().to_string(), width: rgba.width(), height: rgba.height(), texels })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn png(w: u32, h: u32, colour: png::ColorType, data: &[u8]) -> Vec<u8> {
        let mut out = Vec::new();
        {
            let mut e = png::Encoder::new(&mut out, w, h);
            e.set_color(colour);
            e.set_depth(png::BitDepth::Eight);
            e.write_header().unwrap().write_image_data(data).unwrap();
        }
        out
    }

    #[test]
    fn colour_keeps_srgb_codes_and_masks_read_luminance_or_alpha() {
        let rgb = png(2, 1, png::ColorType::Rgb, &[10, 20, 30, 200, 100, 0]);
        let t = load(Path::new("a.png"), &rgb, TextureUse::Colour).unwrap();
        assert_eq!((t.width, t.height), (2, 1));
        assert_eq!(t.texels, vec![[10, 20, 30, 255], [200, 100, 0, 255]]);
        let grey = png(2, 1, png::ColorType::Grayscale, &[0, 255]);
        let m = load(Path::new("m.png"), &grey, TextureUse::Mask).unwrap();
        assert_eq!(m.texels.iter().map(|t| t[3]).collect::<Vec<_>>(), vec![0, 255]);
        let rgba = png(1, 1, png::ColorType::Rgba, &[255, 255, 255, 7]);
        assert_eq!(load(Path::new("m.png"), &rgba, TextureUse::Mask).unwrap().texels[0][3], 7);
    }

    #[test]
    fn garbage_is_an_error_not_a_panic() {
        assert!(load(Path::new("x.jpg"), b"not an image", TextureUse::Colour).is_err());
        assert!(load(Path::new("x.jpg"), &[], TextureUse::Colour).is_err());
        let mut truncated = png(4, 4, png::ColorType::Rgb, &[9; 48]);
        truncated.truncate(truncated.len() / 2);
        assert!(load(Path::new("t.png"), &truncated, TextureUse::Colour).is_err());
    }
}

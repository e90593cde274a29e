//! Image files: multi-layer OpenEXR (the renders, with layers a compositor reads as
//! `layer.channel`) and 8-bit sRGB PNG previews. Both written atomically.

use glam::Vec3;
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum ImageError {
    #[error("{}: {reason}", path.display())]
    Io { path: PathBuf, reason: String },
    #[error("{}: not a readable OpenEXR image: {reason}", path.display())]
    BadExr { path: PathBuf, reason: String },
    #[error("{}: has no channel `{channel}` (channels: {available})", path.display())]
    MissingChannel { path: PathBuf, channel: String, available: String },
}

/// A float image as named channels, each `width × height` values, row-major from the top.
#[derive(Clone, Debug, PartialEq)]
pub struct ChannelImage {
    pub width: usize,
    pub height: usize,
    pub channels: Vec<(String, Vec<f32>)>,
}

impl ChannelImage {
    pub fn channel(&self, name: &str) -> Option<&[f32]> {
        self.channels.iter().find(|(n, _)| n == name).map(|(_, v)| v.as_slice())
    }

    /// Layer names: the part before the dot (`beauty` of `beauty.R`), `""` for bare names.
    pub fn layers(&self) -> Vec<String> {
        let mut out: Vec<String> = self
            .channels
            .iter()
            .map(|(n, _)| n.rsplit_once('.').map_or(String::new(), |(l, _)| l.to_owned()))
            .collect();
        out.sort();
        out.dedup();
        out
    }

    /// The RGB triple of `layer` (channels `layer.R/G/B`, or `R/G/B` for `""`).
    pub fn rgb(&self, path: &Path, layer: &str) -> Result<Vec<Vec3>, ImageError> {
        let name = |c: &str| if layer.is_empty() { c.to_owned() } else { format!("{layer}.{c}") };
        let get = |c: &str| {
            self.channel(&name(c)).ok_or_else(|| ImageError::MissingChannel {
                path: path.to_owned(),
                channel: name(c),
                available: self.channels.iter().map(|(n, _)| n.as_str()).collect::<Vec<_>>().join(", "),
            })
        };
        let (r, g, b) = (get("R")?, get("G")?, get("B")?);
        Ok((0..r.len()).map(|i| Vec3::new(r[i], g[i], b[i])).collect())
    }
}

fn temp_path(path: &Path) -> PathBuf {
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    path.with_file_name(format!(".{name}.{}.tmp", std::process::id()))
}

fn finish(tmp: &Path, path: &Path) -> Result<(), ImageError> {
    std::fs::rename(tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(tmp);
        ImageError::Io { path: path.to_owned(), reason: e.to_string() }
    })
}

/// Writes `image` as a single-part scan-line EXR (32-bit float, ZIP, increasing line
/// order so that the bytes do not depend on threads).
pub fn write_exr(path: &Path, image: &ChannelImage) -> Result<(), ImageError> {
    write_exr_half(path, image, &[])
}

/// [`write_exr`] with the channels of `half_layers` (`albedo` for `albedo.R` …) stored as
/// 16-bit half floats, as renderers store their utility layers: half keeps three decimal
/// digits, ample for albedo, normals and occlusion, and halves what deflate has to
/// compress. ZIP per scan line (not per 16): as small within 2 %, and 1.3× faster to
/// write, measured on the Cornell box's 20 channels.
pub fn write_exr_half(path: &Path, image: &ChannelImage, half_layers: &[&str]) -> Result<(), ImageError> {
    use exr::prelude::*;
    let io = |e: String| ImageError::Io { path: path.to_owned(), reason: e };
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| io(e.to_string()))?;
    }
    let half = |name: &str| name.split_once('.').is_some_and(|(layer, _)| half_layers.contains(&layer));
    let channels: SmallVec<[AnyChannel<FlatSamples>; 4]> = image
        .channels
        .iter()
        .map(|(name, data)| {
            let samples = if half(name) {
                FlatSamples::F16(data.iter().map(|&v| f16::from_f32(v)).collect())
            } else {
                FlatSamples::F32(data.clone())
            };
            AnyChannel::new(name.as_str(), samples)
        })
        .collect();
    let encoding =
        Encoding { compression: Compression::ZIP1, blocks: Blocks::ScanLines, line_order: LineOrder::Increasing };
    let layer =
        Layer::new((image.width, image.height), LayerAttributes::default(), encoding, AnyChannels::sort(channels));
    let tmp = temp_path(path);
    Image::from_layer(layer).write().to_file(&tmp).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        io(e.to_string())
    })?;
    finish(&tmp, path)
}

/// Reads every channel of the first layer of an EXR as f32.
pub fn read_exr(path: &Path) -> Result<ChannelImage, ImageError> {
    use exr::prelude::*;
    let image = read()
        .no_deep_data()
        .largest_resolution_level()
        .all_channels()
        .first_valid_layer()
        .all_attributes()
        .from_file(path)
        .map_err(|e| ImageError::BadExr { path: path.to_owned(), reason: e.to_string() })?;
    let layer = image.layer_data;
    let size = layer.size;
    let prefix = layer.attributes.layer_name.as_ref().map(|n| format!("{n}."));
    let channels = layer
        .channel_data
        .list
        .iter()
        .map(|c| {
            let name = format!("{}{}", prefix.as_deref().unwrap_or(""), c.name);
            (name, c.sample_data.values_as_f32().collect::<Vec<f32>>())
        })
        .collect();
    Ok(ChannelImage { width: size.width(), height: size.height(), channels })
}

/// Linear → sRGB-encoded 8 bits.
pub fn srgb8(linear: f32) -> u8 {
    crate::ply::srgb8(linear)
}

/// Writes linear RGB as an 8-bit sRGB PNG, scaled by `exposure` and clamped.
pub fn write_png(path: &Path, width: usize, height: usize, rgb: &[Vec3], exposure: f32) -> Result<(), ImageError> {
    let io = |e: String| ImageError::Io { path: path.to_owned(), reason: e };
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| io(e.to_string()))?;
    }
    let mut data = Vec::with_capacity(width * height * 3);
    for c in rgb {
        let c = *c * exposure;
        data.extend_from_slice(&[srgb8(c.x), srgb8(c.y), srgb8(c.z)]);
    }
    let tmp = temp_path(path);
    let file = std::fs::File::create(&tmp).map_err(|e| io(e.to_string()))?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), width as u32, height as u32);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    enc.set_source_srgb(png::SrgbRenderingIntent::Perceptual);
    let result = enc.write_header().and_then(|mut w| w.write_image_data(&data).and_then(|_| w.finish()));
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(io(e.to_string()));
    }
    finish(&tmp, path)
}

/// Reads an 8-bit RGB(A) PNG to linear RGB.
pub fn read_png(path: &Path) -> Result<(usize, usize, Vec<Vec3>), ImageError> {
    let io = |e: String| ImageError::Io { path: path.to_owned(), reason: e };
    let file = std::fs::File::open(path).map_err(|e| io(e.to_string()))?;
    let mut dec = png::Decoder::new(std::io::BufReader::new(file));
    dec.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
    let mut reader = dec.read_info().map_err(|e| io(e.to_string()))?;
    let mut buf = vec![0; reader.output_buffer_size().ok_or_else(|| io("image too large".into()))?];
    let info = reader.next_frame(&mut buf).map_err(|e| io(e.to_string()))?;
    let channels = info.color_type.samples();
    let lin = |v: u8| {
        let c = f32::from(v) / 255.0;
        if c <= 0.04045 { c / 12.92 } else { ((c + 0.055) / 1.055).powf(2.4) }
    };
    let px = buf[..info.buffer_size()]
        .chunks(channels)
        .map(|p| if channels >= 3 { Vec3::new(lin(p[0]), lin(p[1]), lin(p[2])) } else { Vec3::splat(lin(p[0])) })
        .collect();
    Ok((info.width as usize, info.height as usize, px))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exr_round_trip_with_layers() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("a.exr");
        let img = ChannelImage {
            width: 3,
            height: 2,
            channels: vec![
                ("beauty.R".into(), vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]),
                ("beauty.G".into(), vec![0.0; 6]),
                ("beauty.B".into(), vec![0.5; 6]),
                ("depth.Z".into(), vec![9.0; 6]),
            ],
        };
        write_exr(&p, &img).unwrap();
        let back = read_exr(&p).unwrap();
        assert_eq!((back.width, back.height), (3, 2));
        assert_eq!(back.channel("beauty.R").unwrap(), &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        assert_eq!(back.layers(), vec!["beauty".to_string(), "depth".to_string()]);
        assert_eq!(back.rgb(&p, "beauty").unwrap()[1], Vec3::new(2.0, 0.0, 0.5));
        assert!(matches!(back.rgb(&p, "albedo"), Err(ImageError::MissingChannel { .. })));
        // Same bytes twice.
        let q = d.path().join("b.exr");
        write_exr(&q, &img).unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), std::fs::read(&q).unwrap());
    }

    #[test]
    fn half_layers_keep_three_digits_and_the_rest_stays_exact() {
        let d = tempfile::tempdir().unwrap();
        let (p, q) = (d.path().join("h.exr"), d.path().join("f.exr"));
        let values = vec![0.123_456_79, -0.987_654_3, 1.0e-3, 4.0];
        let img = ChannelImage {
            width: 2,
            height: 2,
            channels: vec![("albedo.R".into(), values.clone()), ("beauty.R".into(), values.clone())],
        };
        write_exr_half(&p, &img, &["albedo"]).unwrap();
        write_exr(&q, &img).unwrap();
        let back = read_exr(&p).unwrap();
        assert_eq!(back.channel("beauty.R").unwrap(), &values[..]);
        let albedo = back.channel("albedo.R").unwrap();
        assert_ne!(albedo, &values[..], "stored as half");
        for (a, v) in albedo.iter().zip(&values) {
            assert!((a - v).abs() <= 1e-3 * v.abs(), "{a} against {v}");
        }
        assert!(std::fs::metadata(&p).unwrap().len() < std::fs::metadata(&q).unwrap().len());
    }

    #[test]
    fn png_round_trip_is_srgb() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("a.png");
        let px = vec![Vec3::new(0.0, 0.5, 1.0), Vec3::splat(2.0)];
        write_png(&p, 2, 1, &px, 1.0).unwrap();
        let (w, h, back) = read_png(&p).unwrap();
        assert_eq!((w, h), (2, 1));
        assert!((back[0] - Vec3::new(0.0, 0.5, 1.0)).abs().max_element() < 0.01);
        assert_eq!(back[1], Vec3::ONE);
    }
}

//! `shots.toml`: the cameras of a scene. Only gather reads it, so editing a camera never
//! invalidates the bake. Format in docs/scene-format.md; every key is checked.

use crate::toml_reader::{DescError, Doc, TableReader};
use glam::Vec3;
use std::path::{Path, PathBuf};

/// Pixel reconstruction filter.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum PixelFilter {
    /// Equal weight over the pixel (what error measurements compare against).
    Box,
    /// Gaussian of standard deviation 0.5 px truncated at 2 px, as Mitsuba's default.
    Gaussian,
}

#[derive(Clone, Debug, PartialEq)]
pub struct ShotDesc {
    pub name: String,
    pub eye: Vec3,
    pub target: Vec3,
    pub up: Vec3,
    /// Vertical field of view, degrees.
    pub fov_degrees: f32,
    pub width: u32,
    pub height: u32,
    pub spp: u32,
    pub filter: PixelFilter,
    pub line: usize,
}

#[derive(Clone, Debug, PartialEq)]
pub struct ShotsDesc {
    pub path: PathBuf,
    pub shots: Vec<ShotDesc>,
}

impl ShotsDesc {
    pub fn load(path: &Path) -> Result<Self, DescError> {
        Self::parse(path, &crate::toml_reader::read_text(path)?)
    }

    pub fn parse(path: &Path, src: &str) -> Result<Self, DescError> {
        let doc = Doc { path, src };
        let parsed = doc.parse()?;
        let root = TableReader::root(&doc, &parsed);
        let tables = root.tables("shot")?;
        root.finish(&["shot"])?;
        if tables.is_empty() {
            return Err(root.missing("shot", "add at least one [[shot]] table"));
        }
        let mut shots: Vec<ShotDesc> = Vec::new();
        for t in &tables {
            let s = shot(t)?;
            if shots.iter().any(|o| o.name == s.name) {
                return Err(t.error("name", format!("a second shot is named `{}`", s.name)));
            }
            shots.push(s);
        }
        Ok(ShotsDesc { path: path.to_owned(), shots })
    }

    pub fn get(&self, name: &str) -> Option<&ShotDesc> {
        self.shots.iter().find(|s| s.name == name)
    }

    /// The shots named (in file order), or all of them when `names` is empty; an unknown
    /// name is an error listing the shots there are.
    pub fn select(&self, names: &[String]) -> Result<Vec<&ShotDesc>, DescError> {
        if let Some(missing) = names.iter().find(|n| self.get(n).is_none()) {
            let known: Vec<&str> = self.shots.iter().map(|s| s.name.as_str()).collect();
            let message = format!("no shot named `{missing}` (shots: {})", known.join(", "));
            return Err(DescError::file(&self.path, message));
        }
        Ok(self.shots.iter().filter(|s| names.is_empty() || names.contains(&s.name)).collect())
    }
}

fn shot(t: &TableReader<'_, '_>) -> Result<ShotDesc, DescError> {
    let name = t.string("name")?.ok_or_else(|| t.missing("name", "give the shot a name (used for its file names)"))?;
    if name.is_empty() || !name.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_') {
        return Err(t.error("name", format!("`{name}` must be letters, digits, '-' and '_' (it names files)")));
    }
    let big = 1e12;
    let eye = t.vec3_in("eye", -big, big)?.ok_or_else(|| t.missing("eye", "give the camera position [x, y, z]"))?;
    let target = t.vec3_in("target", -big, big)?.ok_or_else(|| t.missing("target", "give the point looked at"))?;
    let up = t.vec3_in("up", -big, big)?.unwrap_or(Vec3::Y);
    let forward = target - eye;
    if !(forward.length() > 0.0) {
        return Err(t.error("target", "target equals eye: the view direction is undefined"));
    }
    if !(forward.normalize().cross(up.normalize_or_zero()).length() > 1e-6) {
        return Err(t.error("up", "up is zero or parallel to the view direction"));
    }
    let fov_degrees = t.f32_in("fov", 1e-3, 179.0)?.unwrap_or(40.0);
    let width = t.u64_in("width", 1, 16384)?.unwrap_or(512) as u32;
    let height = t.u64_in("height", 1, 16384)?.unwrap_or(512) as u32;
    let spp = t.u64_in("spp", 1, 1 << 16)?.unwrap_or(4) as u32;
    let filter = match t.string("filter")?.as_deref() {
        None | Some("box") => PixelFilter::Box,
        Some("gaussian") => PixelFilter::Gaussian,
        Some(other) => {
            return Err(t.error("filter", format!("unknown filter `{other}` (expected box or gaussian)")));
        }
    };
    t.finish(&["name", "eye", "target", "up", "fov", "width", "height", "spp", "filter"])?;
    Ok(ShotDesc { name, eye, target, up, fov_degrees, width, height, spp, filter, line: t.line() })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(src: &str) -> Result<ShotsDesc, DescError> {
        ShotsDesc::parse(Path::new("shots.toml"), src)
    }

    #[test]
    fn two_shots() {
        let s = parse(
            "[[shot]]\nname = \"front\"\neye = [0, 0, 3.9]\ntarget = [0, 0, 0]\nfov = 39.3077\n\n\
             [[shot]]\nname = \"side\"\neye = [2, 0.5, 3]\ntarget = [0, 0, 0]\nwidth = 640\nheight = 480\nspp = 16\nfilter = \"gaussian\"\n",
        )
        .unwrap();
        assert_eq!(s.shots.len(), 2);
        assert_eq!(s.shots[0].width, 512);
        assert_eq!(s.shots[1].filter, PixelFilter::Gaussian);
        assert_eq!(s.get("side").unwrap().spp, 16);
        assert_eq!(s.shots[1].line, 7);
    }

    #[test]
    fn bad_shots_name_line_and_key() {
        let base = "[[shot]]\nname = \"a\"\neye = [0, 0, 1]\ntarget = [0, 0, 0]\n";
        let cases = [
            ("fov = 0\n", 5, "shot[0].fov"),
            ("width = 0\n", 5, "shot[0].width"),
            ("lens = 35\n", 5, "shot[0].lens"),
            ("up = [0, 0, 1]\n", 5, "shot[0].up"),
            ("filter = \"mitchell\"\n", 5, "shot[0].filter"),
        ];
        for (tail, line, key) in cases {
            let e = parse(&format!("{base}{tail}")).unwrap_err();
            assert_eq!((e.line, e.key.as_str()), (line, key), "{e}");
        }
        let e = parse(&format!("{base}{base}")).unwrap_err();
        assert!(e.message.contains("second shot"), "{e}");
        let e = parse("[[shot]]\nname = \"../x\"\neye = [0,0,1]\ntarget = [0,0,0]\n").unwrap_err();
        assert_eq!(e.key, "shot[0].name");
        assert!(parse("").unwrap_err().message.contains("at least one"));
    }
}

//! What the fuzz targets share: each input is tried as it is (the header checks) and
//! resealed (both checksums recomputed, so that mutations reach the structural checks
//! and the code that uses what opened), and whatever opens is used the way the stages
//! and `pbgi-dump` use it. Any panic, out-of-bounds index or abort is a finding.

use glam::Vec3;
use pbgi_formats::container::{self, Archive};
use pbgi_formats::{OpenOptions, inspect};
use std::path::{Path, PathBuf};

/// The name errors give the in-memory archive.
pub const NAME: &str = "fuzz.pbgi";

/// Calls `open` with the input as it is and with its checksums recomputed.
pub fn each_variant(data: &[u8], mut open: impl FnMut(&[u8])) {
    open(data);
    let mut sealed = data.to_vec();
    container::reseal(&mut sealed);
    if sealed != data {
        open(&sealed);
    }
}

/// Opens bytes as the container (checksum verified, as the stages do by default).
pub fn container(bytes: &[u8]) -> Option<Archive> {
    let a = Archive::from_bytes(Path::new(NAME), bytes, &OpenOptions::default());
    if let Err(e) = &a {
        assert!(e.to_string().starts_with(NAME), "an error that does not name the file: {e}");
    }
    a.ok()
}

/// What `pbgi-dump` does with any archive: the summary, every column's statistics and
/// its first and last elements.
pub fn dump(a: &Archive) {
    let _ = inspect::summarize(a);
    for s in a.sections() {
        let _ = inspect::column_stats(a, s);
        let _ = inspect::element(a, s, 0);
        let _ = inspect::element(a, s, s.count.saturating_sub(1));
    }
    let _ = (a.params(), a.creator(), a.creator_version(), a.provenance());
}

/// 26 directions, to cast rays and gather along.
pub fn directions() -> impl Iterator<Item = Vec3> {
    (0..27)
        .filter(|&i| i != 13)
        .map(|i| Vec3::new((i % 3) as f32 - 1.0, ((i / 3) % 3) as f32 - 1.0, (i / 9) as f32 - 1.0).normalize())
}

/// A file of this process for the inputs that only open from a path (scene.pbgi), on a
/// RAM-backed folder where there is one.
pub fn scratch_file() -> PathBuf {
    let dir = if Path::new("/dev/shm").is_dir() { PathBuf::from("/dev/shm") } else { std::env::temp_dir() };
    dir.join(format!("pbgi-fuzz-{}.pbgi", std::process::id()))
}

//! surfels.pbgi: open and validate arbitrary bytes, then read the columns as bake-direct
//! and build-tree do.
#![no_main]
use libfuzzer_sys::fuzz_target;
use pbgi_formats::surfels_archive::SurfelsArchive;

fuzz_target!(|data: &[u8]| {
    pbgi_fuzz::each_variant(data, |bytes| {
        let Some(a) = pbgi_fuzz::container(bytes) else { return };
        pbgi_fuzz::dump(&a);
        if let Ok(s) = SurfelsArchive::open_archive(a) {
            let v = s.surfels();
            assert_eq!(v.position.len() as u64, s.info.count);
            let _ = inspect_lengths(&v);
        }
    });
});

fn inspect_lengths(v: &pbgi::surfelize::Surfels<'_>) -> usize {
    v.position.len() + v.normal.len() + v.radius.len() + v.material.len() + v.reflectance.len() + v.triangle.len()
}

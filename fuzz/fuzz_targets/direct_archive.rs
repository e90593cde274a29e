//! direct.pbgi: open and validate arbitrary bytes, then read every column and every
//! surfel's incident lobes as build-tree and gather do.
#![no_main]
use libfuzzer_sys::fuzz_target;
use pbgi_formats::direct_archive::DirectArchive;

fuzz_target!(|data: &[u8]| {
    pbgi_fuzz::each_variant(data, |bytes| {
        let Some(a) = pbgi_fuzz::container(bytes) else { return };
        pbgi_fuzz::dump(&a);
        if let Ok(d) = DirectArchive::open_archive(a) {
            let v = d.view();
            assert_eq!(v.irradiance.len() as u64, d.info.count);
            if let Some(l) = v.lobes {
                for k in 0..l.surfel.len() {
                    for j in l.range(k) {
                        let _ = (l.light[j], l.direction[j], l.irradiance[j], l.solid_angle[j]);
                    }
                }
            }
        }
    });
});

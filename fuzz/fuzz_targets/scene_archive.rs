//! scene.pbgi: open and validate arbitrary bytes (through a file: the scene archive
//! opens from a path), then what bake-direct and gather do: collect the lights and cast
//! rays through the stored BVH.
#![no_main]
use libfuzzer_sys::fuzz_target;
use pbgi_formats::OpenOptions;
use pbgi_formats::scene_archive::SceneArchive;
use std::sync::LazyLock;

static FILE: LazyLock<std::path::PathBuf> = LazyLock::new(pbgi_fuzz::scratch_file);

fuzz_target!(|data: &[u8]| {
    pbgi_fuzz::each_variant(data, |bytes| {
        let Some(a) = pbgi_fuzz::container(bytes) else { return };
        pbgi_fuzz::dump(&a);
        drop(a);
        std::fs::write(&*FILE, bytes).expect("scratch file");
        let Ok(s) = SceneArchive::open(&FILE, &OpenOptions::default()) else { return };
        let _ = pbgi::direct_light::LightSet::collect(s.triangles(), &s.materials, &s.lights);
        let caster = s.ray_caster();
        for d in pbgi_fuzz::directions() {
            let _ = caster.closest_hit(glam::Vec3::ZERO, d, f32::INFINITY);
            let _ = caster.surface_hit(glam::Vec3::new(0.1, 0.2, 0.3), d);
            let _ = caster.occluded(glam::Vec3::ZERO, d, 10.0);
        }
    });
});

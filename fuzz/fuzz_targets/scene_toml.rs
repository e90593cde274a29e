//! scene.toml: the parser on arbitrary text (each error names the file and a line).
#![no_main]
use libfuzzer_sys::fuzz_target;
use pbgi_formats::scene_desc::SceneDesc;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    if let Err(e) = SceneDesc::parse(Path::new("fuzz/scene.toml"), text) {
        assert!(e.to_string().starts_with("fuzz/scene.toml"), "{e}");
    }
});

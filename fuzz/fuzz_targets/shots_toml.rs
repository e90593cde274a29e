//! shots.toml: the parser on arbitrary text, then selecting every shot by name.
#![no_main]
use libfuzzer_sys::fuzz_target;
use pbgi_formats::shots::ShotsDesc;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    match ShotsDesc::parse(Path::new("fuzz/shots.toml"), text) {
        Ok(shots) => {
            let _ = shots.select(&[]);
            let _ = shots.select(&["front".to_owned()]);
        }
        Err(e) => assert!(e.to_string().starts_with("fuzz/shots.toml"), "{e}"),
    }
});

//! `cargo fuzz run config`: the config parser and validator (`ilc_run::schema::load_str`, the
//! entry point of `ilc run` and `ilc check`) must return Ok or a located error for any bytes,
//! never panic. See docs/fuzzing.md.
#![no_main]

use libfuzzer_sys::fuzz_target;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        // Relative CSV paths resolve against the configs folder, as for the shipped configs.
        let path = Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../../configs/fuzz.toml"
        ));
        if let Err(e) = ilc_run::schema::load_str(path, text.to_string()) {
            assert!(!e.to_string().is_empty());
        }
    }
});

//! The run-description parser: an error or a gait within bounds.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        let p = std::path::Path::new("fuzz.run.toml");
        if let Ok(f) = eeltrack::estimate::run::RunFile::from_toml(text, p) {
            if let Ok((_, g)) = f.gait(p, &eeltrack::dynamics::Body::reel2()) {
                assert!(g.validate().is_ok());
            }
        }
    }
});

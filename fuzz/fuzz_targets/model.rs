//! The model-file parser: an error or a body that passes its own validation.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        let p = std::path::Path::new("fuzz.model.toml");
        if let Ok(b) = eeltrack::dynamics::Body::from_toml(text, p) {
            assert!(b.validate(p).is_ok());
        }
    }
});

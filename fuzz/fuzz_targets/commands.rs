//! The command-line number parsers: a value inside its range or an error.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(s) = std::str::from_utf8(data) {
        if let Ok(v) = eeltrack::limits::parse_in(s, -1.0, 1.0) {
            assert!((-1.0..=1.0).contains(&v));
        }
        if let Ok(v) = eeltrack::limits::parse_positive(s, 10.0) {
            assert!(v > 0.0 && v <= 10.0);
        }
    }
});

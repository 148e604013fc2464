//! The calibration parser: an error or a calibration with a finite homography, never a panic.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        let p = std::path::Path::new("fuzz.calib.toml");
        if let Ok(c) = eeltrack::vision::calib::Calibration::from_toml(text, p) {
            assert!(c.image_from_pool.iter().all(|v| v.is_finite()));
            let _ = c.check_image(640, 480);
        }
    }
});

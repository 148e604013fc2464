//! The track-CSV parser: an error or finite fixes sorted by frame and time.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let p = std::path::Path::new("fuzz.track.csv");
    if let Ok(t) = eeltrack::estimate::run::MeasuredTrack::parse(data, p) {
        for w in t.fixes.windows(2) {
            assert!(w[1].t > w[0].t && w[1].frame > w[0].frame);
        }
    }
});

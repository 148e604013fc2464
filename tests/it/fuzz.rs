//! Property tests of every parser at the boundary (issue 12): valid files mutated at random
//! (bytes changed, lines cut, numbers replaced by NaN, infinities, huge, negative or
//! fractional values, tables repeated) and arbitrary command-line values. Each must give a
//! clear error or a valid result — never a panic, never a hang. The `fuzz/` targets run the
//! same parsers under libFuzzer for longer.

use eeltrack::dynamics::gait::Replay;
use eeltrack::dynamics::Body;
use eeltrack::estimate::run::{MeasuredTrack, RunFile};
use eeltrack::jobs::process::ProcessConfigFile;
use eeltrack::vision::calib::Calibration;
use proptest::prelude::*;
use std::path::Path;

/// Values that have broken parsers elsewhere.
const NASTY: &[&str] = &[
    "nan",
    "NaN",
    "inf",
    "-inf",
    "1e308",
    "-1e308",
    "1e-320",
    "0",
    "-0",
    "-1",
    "1e9",
    "100000000",
    "1000000000000",
    "99999999999999999999",
    "0.5",
    "\"",
    "[",
    "]",
    "=",
    ",",
    "\n",
    "",
    "[[point]]",
    "[[link]]\nindex = 2\n",
    "[[effect]]\nname = \"current\"\n",
    "ok",
    "rejected",
];

#[derive(Debug, Clone)]
enum Mutation {
    /// Replace the `n`-th number-like token by a nasty value.
    Token(usize, usize),
    /// Delete the bytes in [a, a + len).
    Cut(usize, usize),
    /// Duplicate line `n`.
    Repeat(usize),
    /// Replace one byte.
    Byte(usize, u8),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        (any::<usize>(), 0..NASTY.len()).prop_map(|(n, k)| Mutation::Token(n, k)),
        (any::<usize>(), 0usize..40).prop_map(|(a, l)| Mutation::Cut(a, l)),
        any::<usize>().prop_map(Mutation::Repeat),
        (any::<usize>(), any::<u8>()).prop_map(|(a, b)| Mutation::Byte(a, b)),
    ]
}

fn mutate(text: &str, muts: &[Mutation]) -> Vec<u8> {
    let mut t: Vec<u8> = text.as_bytes().to_vec();
    for m in muts {
        match *m {
            Mutation::Token(n, k) => {
                let s = String::from_utf8_lossy(&t).into_owned();
                // Tokens: maximal runs of digits, '.', '-', 'e'.
                let mut spans = Vec::new();
                let b = s.as_bytes();
                let mut i = 0;
                while i < b.len() {
                    if b[i].is_ascii_digit() {
                        let st = i;
                        while i < b.len() && (b[i].is_ascii_digit() || b".-e".contains(&b[i])) {
                            i += 1;
                        }
                        spans.push((st, i));
                    } else {
                        i += 1;
                    }
                }
                if let Some(&(a, z)) = spans.get(n % spans.len().max(1)) {
                    let mut out = b[..a].to_vec();
                    out.extend_from_slice(NASTY[k].as_bytes());
                    out.extend_from_slice(&b[z..]);
                    t = out;
                }
            }
            Mutation::Cut(a, l) if !t.is_empty() => {
                let a = a % t.len();
                let z = (a + l).min(t.len());
                t.drain(a..z);
            }
            Mutation::Repeat(n) => {
                let s = String::from_utf8_lossy(&t).into_owned();
                let lines: Vec<&str> = s.lines().collect();
                if !lines.is_empty() {
                    let k = n % lines.len();
                    let mut v = lines.clone();
                    v.insert(k, lines[k]);
                    t = (v.join("\n") + "\n").into_bytes();
                }
            }
            Mutation::Byte(a, b) if !t.is_empty() => {
                let a = a % t.len();
                t[a] = b;
            }
            _ => {}
        }
    }
    t
}

fn calibration_text() -> String {
    eeltrack::vision::render::Scene::default()
        .calibration_toml()
        .unwrap()
}

const MODEL: &str = "name = \"bench\"\nn_links = 5\n[defaults]\nhalf_length = 0.05\nmass = 0.2\nwidth = 0.04\nheight = 0.05\ndrag_factor = 1.0\n[[link]]\nindex = 1\nmass = 0.3\n[fluid]\ndensity = 1000.0\nmu_w = 2.3\nquadrature_points = 4\n[[effect]]\nname = \"current\"\nV_x = 0.01\nV_y = 0.0\n";

const RUN: &str = "[gait]\nname = \"circular\"\namplitude = 0.5236\nomega = 3.1416\nphase = 1.0472\noffset = 0.2618\nduration = 20.0\n[model]\n";

const CONFIG: &str = "[edges]\nblur_sigma = 1.0\ncanny_low = 20.0\ncanny_high = 60.0\nclose_px = 5\nmin_contrast = 12.0\n[track]\nmin_area_m2 = 0.003\nmax_area_m2 = 0.2\nmax_speed = 0.6\nmax_gap = 8\n";

fn commands_text() -> String {
    let mut s = String::from("t,phi1,phi2,phi3,phi4\n");
    for i in 0..30 {
        let t = i as f64 * 0.1;
        s.push_str(&format!(
            "{t:.3},{:.4},{:.4},{:.4},{:.4}\n",
            0.5 * t.sin(),
            0.5 * (t - 1.0).sin(),
            0.5 * (t - 2.0).sin(),
            0.5 * (t - 3.0).sin()
        ));
    }
    s
}

fn track_text() -> String {
    let mut s = String::from("frame,t,x,y,theta,u,v,area,status\n");
    for i in 0..40 {
        let t = i as f64 / 15.0;
        s.push_str(&format!(
            "{i},{t:.6},{:.5},{:.5},{:.5},{:.2},{:.2},0.0154,{}\n",
            1.0 + 0.05 * t,
            1.0 + 0.01 * t,
            0.2,
            300.0 + i as f64,
            240.0,
            if i % 7 == 3 { "rejected" } else { "ok" }
        ));
    }
    s
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 3000, ..ProptestConfig::default() })]

    #[test]
    fn calibration_parser_errs_or_validates(muts in prop::collection::vec(mutation(), 1..4)) {
        let text = String::from_utf8_lossy(&mutate(&calibration_text(), &muts)).into_owned();
        if let Ok(c) = Calibration::from_toml(&text, Path::new("c.toml")) {
            prop_assert!(c.points.len() >= 4);
            prop_assert!(c.image_from_pool.iter().all(|v| v.is_finite()));
            prop_assert!(c.reprojection_rms_px.is_finite());
            let _ = c.check_image(640, 480);
        }
    }

    #[test]
    fn model_parser_errs_or_validates(muts in prop::collection::vec(mutation(), 1..4)) {
        let text = String::from_utf8_lossy(&mutate(MODEL, &muts)).into_owned();
        if let Ok(b) = Body::from_toml(&text, Path::new("m.toml")) {
            prop_assert!(b.validate(Path::new("m.toml")).is_ok());
            prop_assert!(b.n_links() <= eeltrack::limits::MAX_LINKS);
        }
    }

    #[test]
    fn run_parser_errs_or_gives_a_valid_gait(muts in prop::collection::vec(mutation(), 1..4)) {
        let text = String::from_utf8_lossy(&mutate(RUN, &muts)).into_owned();
        let path = Path::new("r.run.toml");
        if let Ok(f) = RunFile::from_toml(&text, path) {
            if let Ok((_, g)) = f.gait(path, &Body::reel2()) {
                prop_assert!(g.validate().is_ok());
            }
        }
    }

    #[test]
    fn track_parser_errs_or_gives_finite_sorted_fixes(muts in prop::collection::vec(mutation(), 1..4)) {
        let bytes = mutate(&track_text(), &muts);
        if let Ok(t) = MeasuredTrack::parse(&bytes, Path::new("t.track.csv")) {
            for w in t.fixes.windows(2) {
                prop_assert!(w[1].t > w[0].t && w[1].frame > w[0].frame);
            }
            for f in &t.fixes {
                prop_assert!(f.pose.iter().all(|v| v.is_finite()) && f.t >= 0.0);
            }
        }
    }

    #[test]
    fn config_parser_errs_or_gives_valid_thresholds(muts in prop::collection::vec(mutation(), 1..4)) {
        let text = String::from_utf8_lossy(&mutate(CONFIG, &muts)).into_owned();
        if let Ok(c) = ProcessConfigFile::from_toml(&text, Path::new("c.toml")) {
            prop_assert!(eeltrack::jobs::process::validate_params(&c.edges, &c.track, None).is_ok());
        }
    }

    #[test]
    fn command_log_parser_errs_or_gives_a_replay(muts in prop::collection::vec(mutation(), 1..4)) {
        let bytes = mutate(&commands_text(), &muts);
        let f = tempfile::NamedTempFile::new().unwrap();
        std::fs::write(f.path(), &bytes).unwrap();
        if let Ok(r) = Replay::from_csv(f.path(), 4) {
            prop_assert!(r.t_end() > r.t0());
            prop_assert!(r.t_end() - r.t0() <= eeltrack::limits::MAX_DURATION_S);
        }
    }

    #[test]
    fn command_line_numbers_parse_only_into_their_range(
        s in prop_oneof![
            any::<f64>().prop_map(|v| v.to_string()),
            (0..NASTY.len()).prop_map(|k| NASTY[k].to_string()),
            ".*",
        ],
        lo in -1e3f64..0.0,
        hi in 0.0f64..1e3,
    ) {
        if let Ok(v) = eeltrack::limits::parse_in(&s, lo, hi) {
            prop_assert!(v.is_finite() && v >= lo && v <= hi);
        }
        if let Ok(v) = eeltrack::limits::parse_positive(&s, hi) {
            prop_assert!(v.is_finite() && v > 0.0 && v <= hi);
        }
    }
}

#[test]
fn the_seed_files_parse() {
    // The mutations start from valid files: a test whose seeds fail tests nothing.
    assert!(Calibration::from_toml(&calibration_text(), Path::new("c.toml")).is_ok());
    assert!(Body::from_toml(MODEL, Path::new("m.toml")).is_ok());
    let f = RunFile::from_toml(RUN, Path::new("r.toml")).unwrap();
    assert!(f.gait(Path::new("r.toml"), &Body::reel2()).is_ok());
    assert!(ProcessConfigFile::from_toml(CONFIG, Path::new("c.toml")).is_ok());
    let f = tempfile::NamedTempFile::new().unwrap();
    std::fs::write(f.path(), commands_text()).unwrap();
    assert!(Replay::from_csv(f.path(), 4).is_ok());
    let t = MeasuredTrack::parse(track_text().as_bytes(), Path::new("t.csv")).unwrap();
    assert!(t.fixes.len() > 30);
}

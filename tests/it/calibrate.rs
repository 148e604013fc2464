//! `eeltrack calibrate` (issue 29): the calibration made from the pool's marker layout alone.
//! The evidence that counts comes from footage nobody here made: on every practice run the
//! track from the made calibration, scored against `pN.truth.csv`, is within 0.1 mm of the
//! track from the shipped (hand-clicked) one; the shipped experiment likewise against
//! `fixtures/`. Our own renders then check what the practice runs do not show: hidden markers,
//! extra dark blobs, a rotated and a strongly tilted camera, a mirrored layout (refused), and
//! hints — each against the renderer's exact camera, not its calibration file.

use crate::practice::{practice_available, practice_dir, track_practice_with};
use eeltrack::dynamics::effects::EffectSet;
use eeltrack::dynamics::gait::{Gait, GaitKind, Wave};
use eeltrack::dynamics::{simulate, Body, SimConfig, Start};
use eeltrack::jobs::calibrate::{calibrate, default_outputs, CalibrateError, CalibrateJob, Hint};
use eeltrack::jobs::process::{process, ProcessJob};
use eeltrack::vision::calib::{apply, Calibration};
use eeltrack::vision::cv::EdgeParams;
use eeltrack::vision::render::{frames_from_simulation, render, Realism, Scene};
use eeltrack::vision::track::{Status, TrackParams};
use nalgebra::{Matrix3, Vector2};
use std::path::{Path, PathBuf};

/// A calibration file with its `pixel` lines deleted: the definition of a layout.
fn layout_from_calibration(calib: &Path, out: &Path) {
    let text = std::fs::read_to_string(calib).unwrap();
    let kept: Vec<&str> = text
        .lines()
        .filter(|l| !l.trim_start().starts_with("pixel"))
        .collect();
    std::fs::write(out, kept.join("\n")).unwrap();
}

fn job(video: &Path, layout: &Path, dir: &Path) -> CalibrateJob {
    let stem = video.file_stem().unwrap().to_string_lossy().into_owned();
    CalibrateJob {
        video: video.to_path_buf(),
        layout: layout.to_path_buf(),
        output: dir.join(format!("{stem}.calib.toml")),
        picture: dir.join(format!("{stem}.calib.png")),
        hints: vec![],
        force: false,
    }
}

#[test]
fn practice_runs_calibrated_from_their_layout_track_as_well_as_by_hand() {
    if !practice_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    for name in ["p1", "p2", "p3", "p4", "p5", "p6"] {
        let run = practice_dir().join(name);
        let layout = dir.path().join(format!("{name}.layout.toml"));
        layout_from_calibration(&run.join(format!("{name}.calib.toml")), &layout);
        let done = calibrate(&job(&run.join(format!("{name}.avi")), &layout, dir.path())).unwrap();
        assert_eq!(done.found.len(), 6, "{name}: {:?}", done.missing);
        assert!(done.picture.is_file());
        let made = track_practice_with(name, Some(&done.output));
        let shipped = track_practice_with(name, None);
        eprintln!(
            "{name}: position RMSE {:.3} mm with the made calibration, {:.3} mm with the shipped one ({} markers, {:.3} px RMS)",
            1e3 * made.position_rmse_m,
            1e3 * shipped.position_rmse_m,
            done.found.len(),
            done.calibration.reprojection_rms_px
        );
        assert!(
            made.position_rmse_m <= shipped.position_rmse_m + 1e-4,
            "{name}: {made:?} vs {shipped:?}"
        );
    }
}

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Position RMSE of `process` on a shipped experiment video with `calib`, against the truth.
fn experiment_rmse(video: &Path, calib: &Path, out: &Path) -> f64 {
    let run = eeltrack::estimate::run::locate_run(video, None)
        .ok()
        .map(|r| eeltrack::estimate::run::RunSpec::load(&r, None).unwrap());
    let job = ProcessJob {
        input: video.to_path_buf(),
        calib: calib.to_path_buf(),
        output: out.join("t.track.csv"),
        overlay: None,
        edges: EdgeParams::default(),
        track: TrackParams::default(),
        fps: None,
        run,
    };
    let done = process(&job, &|_| {}).unwrap();
    let stem = video.file_stem().unwrap().to_string_lossy().into_owned();
    let truth =
        std::fs::read_to_string(root().join(format!("fixtures/experiment/{stem}.truth.csv")))
            .unwrap();
    let mut rdr = csv::Reader::from_reader(truth.as_bytes());
    let (mut se, mut n) = (0.0, 0);
    for rec in rdr.records() {
        let rec = rec.unwrap();
        let f = |i: usize| rec[i].parse::<f64>().unwrap();
        let frame = f(0) as usize;
        let Some(r) = done.track.rows.iter().find(|r| r.frame == frame) else {
            continue;
        };
        if !matches!(r.status, Status::Ok | Status::Interpolated) {
            continue;
        }
        let p = r.pose.unwrap();
        se += (p[0] - f(2)).powi(2) + (p[1] - f(3)).powi(2);
        n += 1;
    }
    assert!(n > 100, "{stem}: {n} frames scored");
    (se / n as f64).sqrt()
}

#[test]
fn the_shipped_experiment_calibrated_from_the_shipped_layout_tracks_as_well() {
    let layout = root().join("layouts/experiment.layout.toml");
    for stem in ["forward", "backward", "circular", "turn_in_place"] {
        let dir = tempfile::tempdir().unwrap();
        let video = root().join(format!("videos/experiment/{stem}.mp4"));
        let done = calibrate(&job(&video, &layout, dir.path())).unwrap();
        assert_eq!(done.found.len(), 8, "{stem}: {:?}", done.missing);
        let made = experiment_rmse(&video, &done.output, dir.path());
        let shipped = experiment_rmse(
            &video,
            &root().join(format!("videos/experiment/{stem}.calib.toml")),
            dir.path(),
        );
        eprintln!(
            "{stem}: position RMSE {:.3} mm made, {:.3} mm shipped",
            1e3 * made,
            1e3 * shipped
        );
        assert!(made <= shipped + 1e-4, "{stem}: {made} vs {shipped}");
    }
}

/// A short render of `scene` (3 s of the forward gait, every condition of real footage on)
/// in `dir`, and the layout of `layout_markers` written beside it.
fn render_scene(
    scene: &Scene,
    dir: &Path,
    layout_markers: &[(String, [f64; 2])],
    extra: &str,
) -> (PathBuf, PathBuf) {
    let body = Body::reel2();
    let kind = GaitKind::Forward;
    let gait = Gait::Wave(Wave::named(kind, kind.paper_params(), body.n_joints()));
    let cfg = SimConfig {
        duration: 3.0,
        rate: scene.fps,
        start: Start::Observed([1.2, 0.9, 0.3]),
        ..Default::default()
    };
    let sim = simulate(&body, &EffectSet::baseline(&body), &gait, &cfg).unwrap();
    let frames = frames_from_simulation(&body, &sim);
    let video = dir.join("r.avi");
    render(
        scene,
        &body,
        &frames,
        &video,
        &dir.join("r.truth.csv"),
        &dir.join("rendered.calib.toml"),
    )
    .unwrap();
    let mut text = format!("units = \"m\"\n{extra}");
    for (name, w) in layout_markers {
        text.push_str(&format!(
            "\n[[point]]\nname = \"{name}\"\nworld = [{}, {}]\n",
            w[0], w[1]
        ));
    }
    let layout = dir.join("pool.layout.toml");
    std::fs::write(&layout, text).unwrap();
    (video, layout)
}

fn realistic() -> Scene {
    Scene {
        realism: Realism::pool(),
        quality: 70,
        ..Scene::default()
    }
}

/// The largest distance between where the calibration and the renderer's exact camera put a
/// pool point in the image [px], over a grid of the pool inside its markers, and the same in
/// the pool [m].
fn worst_error(c: &Calibration, truth: &Matrix3<f64>) -> (f64, f64) {
    let (mut px_err, mut m_err) = (0.0f64, 0.0f64);
    for i in 0..=10 {
        for j in 0..=10 {
            let w = Vector2::new(0.2 + 0.26 * i as f64, 0.2 + 0.16 * j as f64);
            let px = apply(truth, w);
            px_err = px_err.max((c.pixel_from_pool(w) - px).norm());
            m_err = m_err.max((c.pool_from_pixel(px.x, px.y) - w).norm());
        }
    }
    (px_err, m_err)
}

/// The calibration is as good as the markers' centres: within a quarter pixel of the true
/// camera everywhere inside the markers.
const WORST_PX: f64 = 0.25;

/// Image corners of the pool for a camera turned by `deg` about the image centre and shrunk
/// to stay in view.
fn turned(scene: &Scene, deg: f64, shrink: f64) -> [[f64; 2]; 4] {
    let (c, s) = (deg.to_radians().cos(), deg.to_radians().sin());
    let centre = [320.0, 240.0];
    scene.corners_px.map(|p| {
        let (x, y) = (shrink * (p[0] - centre[0]), shrink * (p[1] - centre[1]));
        [centre[0] + c * x - s * y, centre[1] + s * x + c * y]
    })
}

#[test]
fn hidden_markers_extra_blobs_and_turned_or_tilted_cameras_are_calibrated_to_the_true_camera() {
    let base = realistic();
    let all = base.markers.clone();
    // (what, scene, layout image_up, markers expected)
    let mut cases: Vec<(&str, Scene, &str, usize)> = Vec::new();
    let mut hidden = base.clone();
    hidden.markers.retain(|(n, _)| n != "M4" && n != "M7");
    cases.push(("two markers hidden", hidden, "", 6));
    let mut extra = base.clone();
    for (k, w) in [[0.7, 0.6], [2.2, 1.4], [1.0, 1.5], [2.6, 0.5]]
        .iter()
        .enumerate()
    {
        extra.markers.push((format!("X{k}"), *w));
    }
    cases.push(("four extra dark blobs", extra, "", 8));
    // Two hidden and ten look-alike blobs (markers' size and darkness) scattered on the floor.
    let mut crowd = base.clone();
    crowd.markers.retain(|(n, _)| n != "M4" && n != "M7");
    for k in 0..10 {
        let (a, b) = (0.37 * k as f64 + 0.05, 0.61 * k as f64 + 0.2);
        crowd.markers.push((
            format!("Y{k}"),
            [0.3 + 2.4 * (a % 1.0), 0.3 + 1.4 * (b % 1.0)],
        ));
    }
    cases.push(("two hidden, ten look-alike blobs", crowd, "", 6));
    let mut rot = base.clone();
    rot.corners_px = turned(&base, 35.0, 0.7);
    cases.push(("camera turned 35°", rot, "", 8));
    let mut back = base.clone();
    back.corners_px = turned(&base, 180.0 - 25.0, 0.7);
    cases.push((
        "camera turned 155°, the layout says so",
        back,
        "image_up = \"-y\"\n",
        8,
    ));
    let mut tilt = base.clone();
    // The far side a third narrower than the near one (the default scene's: a quarter).
    tilt.corners_px = [[20.0, 465.0], [620.0, 465.0], [520.0, 60.0], [120.0, 60.0]];
    cases.push(("camera tilted strongly", tilt, "", 8));
    for (what, scene, up, expect) in cases {
        let dir = tempfile::tempdir().unwrap();
        let (video, layout) = render_scene(&scene, dir.path(), &all, up);
        let done =
            calibrate(&job(&video, &layout, dir.path())).unwrap_or_else(|e| panic!("{what}: {e}"));
        let truth = scene.image_from_pool().unwrap();
        let (worst_px, worst_m) = worst_error(&done.calibration, &truth);
        eprintln!(
            "{what}: {} of 8 markers, {:.3} px RMS, worst error {worst_px:.3} px, {:.2} mm, {} other blobs",
            done.found.len(),
            done.calibration.reprojection_rms_px,
            1e3 * worst_m,
            done.others.len()
        );
        assert_eq!(done.found.len(), expect, "{what}: {:?}", done.missing);
        assert!(worst_px < WORST_PX, "{what}: {worst_px} px");
        for m in &done.found {
            let w = Vector2::new(m.world_m[0], m.world_m[1]);
            let d = (apply(&truth, w) - Vector2::new(m.pixel[0], m.pixel[1])).norm();
            assert!(d < 0.35, "{what}: {} is {d} px from its true pixel", m.name);
        }
        // What process reads is what was written: the file loads as this calibration.
        let c = Calibration::load(&done.output).unwrap();
        assert_eq!(c.points.len(), expect);
        if expect < 8 {
            let names: Vec<&str> = done.missing.iter().map(|m| m.name.as_str()).collect();
            assert_eq!(names, ["M4", "M7"], "{what}");
            assert!(done.missing.iter().all(|m| m.in_view));
            let text = std::fs::read_to_string(&done.output).unwrap();
            assert!(text.contains("# Not found: M4"), "{text}");
        }
    }
}

#[test]
fn a_mirrored_layout_too_few_markers_and_a_symmetric_layout_are_refused_and_hints_decide() {
    let mut scene = realistic();
    // A ninth marker off the middle: this pool is unlike its mirror image.
    scene.markers.push(("M9".into(), [0.6, 1.4]));
    let all = scene.markers.clone();
    let dir = tempfile::tempdir().unwrap();
    let mirrored: Vec<(String, [f64; 2])> = all
        .iter()
        .map(|(n, w)| (n.clone(), [3.0 - w[0], w[1]]))
        .collect();
    let (video, layout) = render_scene(&scene, dir.path(), &mirrored, "");
    let err = calibrate(&job(&video, &layout, dir.path())).unwrap_err();
    assert!(matches!(err, CalibrateError::Match { .. }), "{err}");
    assert!(err.to_string().contains("mirror"), "{err}");
    let (out, _) = default_outputs(&video);
    assert!(!out.exists() && !dir.path().join("r.calib.png").exists());

    // Four markers in view: not enough to check a homography; named, and nothing written.
    let mut few = realistic();
    let keep = ["M1", "M3", "M5", "M7"];
    few.markers.retain(|(n, _)| keep.contains(&n.as_str()));
    let layout_markers = realistic().markers;
    let dir = tempfile::tempdir().unwrap();
    let (video, layout) = render_scene(&few, dir.path(), &layout_markers, "");
    let j = job(&video, &layout, dir.path());
    let err = calibrate(&j).unwrap_err();
    assert!(err.to_string().contains("--hint"), "{err}");
    assert!(!j.output.exists());
    // A hint for a fifth (hidden: nothing to refine to, taken as given) decides it.
    let truth = few.image_from_pool().unwrap();
    let m2 = apply(&truth, Vector2::new(1.5, 0.10));
    let mut hinted = j.clone();
    hinted.hints = vec![format!("M2={:.2},{:.2}", m2.x, m2.y)
        .parse::<Hint>()
        .unwrap()];
    let done = calibrate(&hinted).unwrap();
    assert_eq!(done.found.len(), 5);
    assert!(done
        .found
        .iter()
        .any(|m| m.name == "M2" && m.source == "hint, as given"));
    // Four markers and a hint exactly where the fifth belongs: within a pixel.
    assert!(worst_error(&done.calibration, &truth).0 < 1.0);
    // Without --force the calibration is not replaced.
    let again = calibrate(&hinted).unwrap_err();
    assert!(matches!(again, CalibrateError::Exists { .. }), "{again}");

    // The shipped layout is symmetric under a half turn; a camera turned 90° leaves the
    // default image_up undecided: refused, naming the hint that decides.
    let mut side = realistic();
    side.corners_px = turned(&side, 90.0, 0.78);
    let dir = tempfile::tempdir().unwrap();
    let (video, layout) = render_scene(&side, dir.path(), &side.markers.clone(), "");
    let j = job(&video, &layout, dir.path());
    let err = calibrate(&j).unwrap_err();
    assert!(err.to_string().contains("symmetric"), "{err}");
    assert!(err.to_string().contains("--hint M1=U,V"), "{err}");
    let truth = side.image_from_pool().unwrap();
    let m1 = apply(&truth, Vector2::new(0.12, 0.12));
    let mut hinted = j.clone();
    hinted.hints = vec![Hint {
        name: "M1".into(),
        px: [m1.x + 2.0, m1.y - 1.5],
    }];
    let done = calibrate(&hinted).unwrap();
    assert_eq!(done.found.len(), 8);
    let worst = worst_error(&done.calibration, &truth);
    eprintln!("camera turned 90°, M1 hinted: worst error {worst:?}");
    assert!(worst.0 < WORST_PX, "{worst:?}");
    assert!(done
        .found
        .iter()
        .any(|m| m.name == "M1" && m.source == "hint, refined"));
}

#[test]
fn the_page_clicked_in_a_headless_browser_writes_a_calibration_that_loads() {
    let Some(browser) = crate::browser::chromium() else {
        panic!("Debian's chromium is needed for this test: scripts/setup.sh installs it");
    };
    let dir = tempfile::tempdir().unwrap();
    let video = root().join("videos/experiment/forward.mp4");
    let layout = root().join("layouts/experiment.layout.toml");
    let page = dir.path().join("forward.calib.html");
    eeltrack::jobs::calibrate::page(&video, &layout, &page, false).unwrap();
    // The shipped calibration's pixels to the nearest pixel (a click at zoom 1 lands on a
    // pixel's centre), M4 skipped (as for a hidden marker).
    let shipped = Calibration::load(&root().join("videos/experiment/forward.calib.toml")).unwrap();
    let clicks: Vec<String> = shipped
        .points
        .iter()
        .map(|p| {
            if p.name == "M4" {
                "skip".to_string()
            } else {
                format!("{},{}", p.pixel[0].round(), p.pixel[1].round())
            }
        })
        .collect();
    let url = format!("file://{}#clicks={}", page.display(), clicks.join(";"));
    let out = std::process::Command::new(browser)
        .args(crate::browser::FLAGS)
        .arg(format!(
            "--user-data-dir={}",
            dir.path().join("profile").display()
        ))
        .args([
            "--window-size=1200,900",
            "--virtual-time-budget=5000",
            "--dump-dom",
        ])
        .arg(url)
        .output()
        .unwrap();
    let dom = String::from_utf8_lossy(&out.stdout);
    assert!(
        dom.contains("data-complete=\"true\""),
        "{}",
        &dom[..dom.len().min(600)]
    );
    let start = dom.find("<textarea id=\"toml\"").unwrap();
    let body = &dom[start..];
    let text = &body[body.find('>').unwrap() + 1..body.find("</textarea>").unwrap()];
    let text = text
        .replace("&quot;", "\"")
        .replace("&lt;", "<")
        .replace("&gt;", ">")
        .replace("&amp;", "&");
    let c = Calibration::from_toml(&text, Path::new("clicked.calib.toml"))
        .unwrap_or_else(|e| panic!("{e}\n{text}"));
    assert_eq!(c.points.len(), 7, "{text}");
    for p in &c.points {
        let s = shipped.points.iter().find(|q| q.name == p.name).unwrap();
        assert_eq!(p.world_m, s.world_m);
        let d = Vector2::new(
            p.pixel[0] - s.pixel[0].round(),
            p.pixel[1] - s.pixel[1].round(),
        )
        .norm();
        // A click lands on a screen pixel: the image's top may sit a fraction of a CSS pixel
        // off the grid (text above it), so within 0.1 px.
        assert!(
            d < 0.1,
            "{}: clicked {:?}, read back {:?}",
            p.name,
            s.pixel,
            p.pixel
        );
    }
}

/// Found by a hostile-input campaign (2026-12-18): each wrote a wrong calibration with exit 0.
/// No marker in view, only look-alike blobs: five of them fitting a layout by chance is not
/// evidence. A hint at the wrong marker relabels every marker: refused. A layout in the wrong
/// unit: refused naming it. A picture that would land inside an image folder: refused.
#[test]
fn chance_fits_wrong_hints_wrong_units_and_outputs_among_frames_are_refused() {
    let base = realistic();
    let all = base.markers.clone();
    let mut decoys = base.clone();
    decoys.markers.clear();
    for k in 0..10 {
        let (a, b) = (0.53 * k as f64 + 0.11, 0.29 * k as f64 + 0.7);
        decoys.markers.push((
            format!("Z{k}"),
            [0.2 + 2.6 * (a % 1.0), 0.2 + 1.6 * (b % 1.0)],
        ));
    }
    for keep in [5usize, 6, 8] {
        let dir = tempfile::tempdir().unwrap();
        let (video, layout) = render_scene(&decoys, dir.path(), &all[..keep], "");
        let j = job(&video, &layout, dir.path());
        let r = calibrate(&j);
        assert!(
            r.is_err(),
            "{keep} layout markers, none in view: {:?}",
            r.map(|d| d.found)
        );
        assert!(!j.output.exists());
    }
    let dir = tempfile::tempdir().unwrap();
    let (video, layout) = render_scene(&base, dir.path(), &all, "");
    let truth = base.image_from_pool().unwrap();
    let m3 = apply(&truth, Vector2::new(2.88, 0.12));
    let mut wrong = job(&video, &layout, dir.path());
    wrong.hints = vec![Hint {
        name: "M1".into(),
        px: [m3.x, m3.y],
    }];
    let err = calibrate(&wrong).unwrap_err();
    assert!(matches!(err, CalibrateError::Hint { .. }), "{err}");
    assert!(!wrong.output.exists());
    let text = std::fs::read_to_string(&layout).unwrap();
    let cm = dir.path().join("cm.layout.toml");
    std::fs::write(&cm, text.replace("units = \"m\"", "units = \"cm\"")).unwrap();
    let err = calibrate(&job(&video, &cm, dir.path())).unwrap_err();
    assert!(err.to_string().contains("units"), "{err}");
    // An image folder as the video: outputs inside it are refused.
    let frames = dir.path().join("frames");
    std::fs::create_dir(&frames).unwrap();
    let gray = eeltrack::vision::markers::background(&video).unwrap().0;
    let png = eeltrack::vision::cv::Canvas::from_frame(&gray)
        .png()
        .unwrap();
    for k in 0..3 {
        std::fs::write(frames.join(format!("frame_{k:04}.png")), &png).unwrap();
    }
    let mut inside = job(&frames, &layout, &frames);
    inside.output = frames.join("frame_0001.toml");
    inside.picture = frames.join("frame_0001.png");
    inside.force = true;
    let err = calibrate(&inside).unwrap_err();
    assert!(err.to_string().contains("image folder"), "{err}");
    assert_eq!(std::fs::read(frames.join("frame_0001.png")).unwrap(), png);
    // The same folder with the outputs beside it calibrates.
    let ok = job(&frames, &layout, dir.path());
    assert_eq!(calibrate(&ok).unwrap().found.len(), 8);
}

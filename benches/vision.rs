//! Vision benchmark (issue 2): frames/s of `process` on a 640×480 MJPG video of 301 frames and
//! the decode-only frames/s of the same file (an OpenCV read loop), in the same run. The target
//! is process ≥ 0.8 × decode-only on 2 cores. The same pair on practice run p1 (independent
//! footage, `../shared/practice`), when it is there, with also the luma-only decode that
//! `process` itself uses on MJPG AVIs (decode-only stays the colour read loop a user would
//! write with OpenCV: the reference of the ratio).

use criterion::{criterion_group, Criterion, Throughput};
use eeltrack::dynamics::effects::EffectSet;
use eeltrack::dynamics::gait::{Gait, GaitKind, Wave};
use eeltrack::dynamics::{simulate, Body, SimConfig, Start};
use eeltrack::jobs::process::{process, ProcessJob};
use eeltrack::vision::cv::{EdgeParams, FrameSource};
use eeltrack::vision::render::{frames_from_simulation, render, Scene};
use eeltrack::vision::track::TrackParams;

fn vision(c: &mut Criterion) {
    let dir = tempfile::tempdir().unwrap();
    let body = Body::reel2();
    let gait = Gait::Wave(Wave::named(
        GaitKind::Forward,
        GaitKind::Forward.paper_params(),
        4,
    ));
    let scene = Scene {
        glare_frames: vec![20, 90, 200],
        ..Scene::default()
    };
    let cfg = SimConfig {
        duration: 20.0,
        rate: scene.fps,
        start: Start::Observed([0.6, 0.5, 0.3]),
        ..Default::default()
    };
    let sim = simulate(&body, &EffectSet::baseline(&body), &gait, &cfg).unwrap();
    let frames = frames_from_simulation(&body, &sim);
    let n = frames.len() as u64;
    let video = dir.path().join("bench.avi");
    render(
        &scene,
        &body,
        &frames,
        &video,
        &dir.path().join("t.csv"),
        &dir.path().join("bench.calib.toml"),
    )
    .unwrap();
    let job = ProcessJob {
        input: video.clone(),
        calib: dir.path().join("bench.calib.toml"),
        output: dir.path().join("bench.track.csv"),
        overlay: None,
        edges: EdgeParams::default(),
        track: TrackParams::default(),
        fps: None,
        run: None,
    };
    let mut g = c.benchmark_group("video_640x480_mjpg");
    g.throughput(Throughput::Elements(n));
    g.sample_size(10);
    g.bench_function("decode_only", |b| {
        b.iter(|| {
            let (mut src, _) = FrameSource::open(&video).unwrap();
            let mut k = 0;
            while let Some(_f) = src.next_frame().unwrap() {
                k += 1;
            }
            assert_eq!(k, n);
        })
    });
    g.bench_function("process", |b| b.iter(|| process(&job, &|_| {}).unwrap()));
    g.finish();

    // Independent footage (issue 10): practice run p1 (180 frames, tiled floor, caustics,
    // shadow, blur), processed as `eeltrack process p1.avi` does (its run description sizes
    // the detector and tells head from tail), beside the decode-only loop of the same file.
    if let Some(pjob) = practice_p1_job(dir.path()) {
        let pvideo = pjob.input.clone();
        let pn = FrameSource::open(&pvideo).unwrap().1.frame_count as u64;
        let mut g = c.benchmark_group("practice_p1_640x480_mjpg");
        g.throughput(Throughput::Elements(pn));
        g.sample_size(10);
        g.bench_function("decode_only", |b| {
            b.iter(|| {
                let (mut src, _) = FrameSource::open(&pvideo).unwrap();
                while let Some(_f) = src.next_frame().unwrap() {}
            })
        });
        // What `process` decodes: Motion-JPEG frames to their luma plane only.
        g.bench_function("decode_luma_only", |b| {
            b.iter(|| {
                let (mut src, _) = FrameSource::open_luma(&pvideo).unwrap();
                while let Some(_f) = src.next_frame().unwrap() {}
            })
        });
        g.bench_function("process", |b| b.iter(|| process(&pjob, &|_| {}).unwrap()));
        g.finish();
    }
}

/// `eeltrack process p1.avi` on practice run p1 (its run description sizes the detector and
/// tells head from tail), the track into `out`; `None` without `../shared/practice`.
fn practice_p1_job(out: &std::path::Path) -> Option<ProcessJob> {
    let pdir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/practice/p1");
    let video = pdir.join("p1.avi");
    video.is_file().then(|| ProcessJob {
        input: video,
        calib: pdir.join("p1.calib.toml"),
        output: out.join("p1.track.csv"),
        overlay: None,
        edges: EdgeParams::default(),
        track: TrackParams {
            travel: eeltrack::vision::track::Travel::Unknown,
            ..TrackParams::default()
        },
        fps: None,
        run: Some(
            eeltrack::estimate::run::RunSpec::load(&pdir.join("p1.run.toml"), None)
                .expect("p1.run.toml"),
        ),
    })
}

/// Process against decode-only on practice run p1, interleaved pair by pair: criterion times
/// one function for seconds and then the next, so a shared machine's drifting speed (steal
/// time, frequency) moves the two figures apart; alternating them cancels the drift. Prints
/// each pair's frames/s and the median ratio.
fn interleaved_ratio() {
    let dir = tempfile::tempdir().unwrap();
    let Some(job) = practice_p1_job(dir.path()) else {
        return;
    };
    let pvideo = job.input.clone();
    let n = FrameSource::open(&pvideo).unwrap().1.frame_count as f64;
    let mut ratios = Vec::new();
    let mut posture_cost = Vec::new();
    let bare = ProcessJob {
        edges: EdgeParams {
            posture: false,
            ..job.edges
        },
        ..job.clone()
    };
    println!("practice_p1 interleaved (decode-only, process, process without posture; frames/s):");
    for _ in 0..15 {
        let t = std::time::Instant::now();
        let (mut src, _) = FrameSource::open(&pvideo).unwrap();
        while let Some(_f) = src.next_frame().unwrap() {}
        let decode = n / t.elapsed().as_secs_f64();
        let t = std::time::Instant::now();
        process(&job, &|_| {}).unwrap();
        let proc = n / t.elapsed().as_secs_f64();
        let t = std::time::Instant::now();
        process(&bare, &|_| {}).unwrap();
        let without = n / t.elapsed().as_secs_f64();
        println!(
            "  {decode:6.0} {proc:6.0} {without:6.0}  ratio {:.3}  posture +{:.1} % time/frame",
            proc / decode,
            100.0 * (without / proc - 1.0)
        );
        ratios.push(proc / decode);
        posture_cost.push(without / proc - 1.0);
    }
    posture_cost.sort_by(f64::total_cmp);
    println!(
        "practice_p1 posture's share of process time per frame, median of {} triples: +{:.1} % (range {:.1}-{:.1} %)",
        posture_cost.len(),
        100.0 * posture_cost[posture_cost.len() / 2],
        100.0 * posture_cost[0],
        100.0 * posture_cost[posture_cost.len() - 1]
    );
    ratios.sort_by(f64::total_cmp);
    println!(
        "practice_p1 process / decode-only, median of {} interleaved pairs: {:.3} (range {:.3}-{:.3})",
        ratios.len(),
        ratios[ratios.len() / 2],
        ratios[0],
        ratios[ratios.len() - 1]
    );
}

criterion_group!(benches, vision);

fn main() {
    benches();
    interleaved_ratio();
    Criterion::default().configure_from_args().final_summary();
}

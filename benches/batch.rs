//! Batch throughput (issue 6): the same 4-video batch with --jobs 1 and --jobs 2 (recomputing
//! everything each time), in videos per second.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use eeltrack::dynamics::effects::EffectSet;
use eeltrack::dynamics::gait::{Gait, GaitKind, Wave};
use eeltrack::dynamics::{simulate, Body, SimConfig, Start};
use eeltrack::jobs::batch::{discover, run_batch, BatchJob};
use eeltrack::jobs::process::ProcessConfigFile;
use eeltrack::vision::render::{frames_from_simulation, render, Scene};

fn batch(c: &mut Criterion) {
    let dir = tempfile::tempdir().unwrap();
    let body = Body::reel2();
    let gait = Gait::Wave(Wave::named(
        GaitKind::Forward,
        GaitKind::Forward.paper_params(),
        4,
    ));
    for i in 0..4u64 {
        let scene = Scene {
            seed: i + 1,
            ..Scene::default()
        };
        let cfg = SimConfig {
            duration: 10.0,
            rate: scene.fps,
            start: Start::Observed([0.8, 0.6 + 0.2 * i as f64, 0.2]),
            ..Default::default()
        };
        let sim = simulate(&body, &EffectSet::baseline(&body), &gait, &cfg).unwrap();
        let p = |ext: &str| dir.path().join(format!("v{i}.{ext}"));
        render(
            &scene,
            &body,
            &frames_from_simulation(&body, &sim),
            &p("avi"),
            &p("truth.csv"),
            &p("calib.toml"),
        )
        .unwrap();
    }
    let videos = discover(dir.path()).unwrap();
    let mut g = c.benchmark_group("batch_4x151_frames");
    g.throughput(Throughput::Elements(videos.len() as u64));
    g.sample_size(10);
    for jobs in [1, 2] {
        let job = BatchJob {
            videos: videos.clone(),
            out: dir.path().join(format!("out{jobs}")),
            jobs,
            force: true,
            shard: None,
            config: ProcessConfigFile::default(),
            specs: Default::default(),
        };
        g.bench_with_input(BenchmarkId::new("jobs", jobs), &job, |b, job| {
            b.iter(|| run_batch(job, &()).unwrap())
        });
    }
    g.finish();
}

criterion_group!(benches, batch);
criterion_main!(benches);

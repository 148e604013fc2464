//! Dynamics benchmarks (issue 3): 20 s of the forward gait, 5 links, adaptive at rtol 1e-8;
//! and simulations per second over a batch of 64 parameter variants with rayon.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use eeltrack::dynamics::effects::EffectSet;
use eeltrack::dynamics::gait::{Gait, GaitKind, Wave};
use eeltrack::dynamics::{simulate, Body, Method, SimConfig};
use rayon::prelude::*;
use std::hint::black_box;

fn cfg() -> SimConfig {
    SimConfig {
        duration: 20.0,
        rate: 100.0,
        method: Method::Dopri5 {
            rtol: 1e-8,
            atol: 1e-10,
            max_step: 0.1,
        },
        ..Default::default()
    }
}

fn forward_20s(c: &mut Criterion) {
    let body = Body::reel2();
    let fx = EffectSet::baseline(&body);
    let gait = Gait::Wave(Wave::named(
        GaitKind::Forward,
        GaitKind::Forward.paper_params(),
        4,
    ));
    let cfg = cfg();
    let mut g = c.benchmark_group("simulate");
    g.throughput(Throughput::Elements(1));
    g.bench_function("forward_20s_dopri5_rtol1e-8", |b| {
        b.iter(|| simulate(black_box(&body), &fx, &gait, &cfg).unwrap())
    });
    g.finish();
}

fn batch_64(c: &mut Criterion) {
    let variants: Vec<(Body, Gait)> = (0..64)
        .map(|i| {
            let mut body = Body::reel2();
            body.fluid.mu_w *= 0.5 + i as f64 / 64.0;
            let mut p = GaitKind::Forward.paper_params();
            p.amplitude *= 0.8 + 0.4 * (i % 8) as f64 / 8.0;
            (body, Gait::Wave(Wave::named(GaitKind::Forward, p, 4)))
        })
        .collect();
    let cfg = cfg();
    let mut g = c.benchmark_group("simulate_batch");
    g.throughput(Throughput::Elements(64));
    g.sample_size(20);
    g.bench_with_input(BenchmarkId::new("rayon", 64), &variants, |b, v| {
        b.iter(|| {
            v.par_iter()
                .map(|(body, gait)| {
                    simulate(body, &EffectSet::baseline(body), gait, &cfg)
                        .unwrap()
                        .samples
                        .len()
                })
                .sum::<usize>()
        })
    });
    g.finish();
}

criterion_group!(benches, forward_20s, batch_64);
criterion_main!(benches);

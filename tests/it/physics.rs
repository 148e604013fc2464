//! Invariants of the dynamics engine that no bug survives (issue 3).

use eeltrack::dynamics::effects::catalog::{build, EffectInstance};
use eeltrack::dynamics::effects::{AddedMass, EffectSet};
use eeltrack::dynamics::eom::Dynamics;
use eeltrack::dynamics::gait::{Gait, GaitKind, JointState, Wave};
use eeltrack::dynamics::{simulate, Body, DragMode, Method, SimConfig, SimResult, Start};
use proptest::prelude::*;

fn gait(kind: GaitKind) -> Gait {
    Gait::Wave(Wave::named(kind, kind.paper_params(), 4))
}

fn tight() -> Method {
    Method::Dopri5 {
        rtol: 1e-12,
        atol: 1e-14,
        max_step: 0.05,
    }
}

fn run(body: &Body, effects: &EffectSet, g: &Gait, duration: f64, method: Method) -> SimResult {
    let cfg = SimConfig {
        duration,
        rate: 20.0,
        method,
        start: Start::Middle([0.3, -0.2, 0.4]),
    };
    simulate(body, effects, g, &cfg).unwrap()
}

/// Centre of mass and momenta along a simulated path.
fn invariants(body: &Body, effects: &EffectSet, g: &Gait, res: &SimResult) -> (f64, f64, f64) {
    let mut d = Dynamics::new(body, effects, g).unwrap();
    let mut com0 = None;
    let (mut com_drift, mut lin, mut ang) = (0.0f64, 0.0f64, 0.0f64);
    for s in &res.samples {
        d.evaluate(s.t, s.mid, s.mid_rate);
        let c = d.centre_of_mass();
        let c0 = *com0.get_or_insert(c);
        com_drift = com_drift.max((c - c0).norm());
        let (p, l) = d.momentum();
        lin = lin.max(p.norm());
        ang = ang.max(l.abs());
    }
    (com_drift, lin, ang)
}

#[test]
fn without_fluid_the_centre_of_mass_never_moves() {
    let body = Body::reel2();
    let none = EffectSet::none();
    for kind in GaitKind::ALL {
        let g = gait(kind);
        let res = run(&body, &none, &g, 20.0, tight());
        let (com, lin, ang) = invariants(&body, &none, &g, &res);
        assert!(
            com <= 1e-9,
            "{}: centre of mass moved {com:e} m",
            kind.name()
        );
        assert!(lin <= 1e-9, "{}: linear momentum {lin:e}", kind.name());
        assert!(ang <= 1e-9, "{}: angular momentum {ang:e}", kind.name());
    }
}

#[test]
fn added_mass_alone_conserves_body_plus_fluid_momentum() {
    // Ideal fluid: the reactive forces are −d/dt of the fluid impulse, so the total is conserved.
    let body = Body::reel2();
    let mut fx = EffectSet::none();
    fx.push(Box::new(AddedMass { c_a: 1.0, c_m: 1.0 }));
    let g = gait(GaitKind::Forward);
    let res = run(&body, &fx, &g, 20.0, tight());
    let (_, lin, ang) = invariants(&body, &fx, &g, &res);
    assert!(lin <= 1e-9, "linear momentum {lin:e}");
    assert!(ang <= 1e-9, "angular momentum {ang:e}");
}

/// The ellipsoid fluid model's potential-flow added mass and its reactive terms, alone (every
/// drag and lift coefficient 0): body plus fluid conserve their momentum, as for `added_mass`.
#[test]
fn ellipsoid_added_mass_alone_conserves_body_plus_fluid_momentum() {
    let body = Body::reel2();
    let e = EffectInstance::with_values(
        "ellipsoid_fluid",
        &[
            ("C_blunt", 0.0),
            ("C_kutta", 0.0),
            ("C_slender", 0.0),
            ("C_angular", 0.0),
            ("C_magnus", 0.0),
            ("added", 1.0),
        ],
    )
    .unwrap();
    let (body, mut fx) = build(&body, &[e]);
    fx.effects.remove(0); // the paper's drag
    let g = gait(GaitKind::Forward);
    let res = run(&body, &fx, &g, 20.0, tight());
    let (com, lin, ang) = invariants(&body, &fx, &g, &res);
    assert!(lin <= 1e-9, "linear momentum {lin:e}");
    assert!(ang <= 1e-9, "angular momentum {ang:e}");
    // It does move the body (the fluid's impulse is not the body's): not a force-free run.
    assert!(com > 1e-4, "centre of mass moved only {com:e} m");
}

fn final_pose(res: &SimResult) -> [f64; 3] {
    res.samples.last().unwrap().mid
}

fn pose_error(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (0.1 * (a[2] - b[2])).powi(2)).sqrt()
}

/// RK4's global error falls 16× per halving of dt on a smooth right-hand side (linear drag and
/// added mass; the quadratic law's v|v| is only C¹ at v = 0).
#[test]
fn rk4_converges_with_fourth_order() {
    let mut body = Body::reel2();
    body.fluid.drag = DragMode::Linear;
    let mut fx = EffectSet::baseline(&body);
    fx.push(Box::new(AddedMass { c_a: 1.0, c_m: 1.0 }));
    let g = gait(GaitKind::Circular);
    let reference = final_pose(&run(&body, &fx, &g, 4.0, tight()));
    let errs: Vec<f64> = [0.05, 0.025, 0.0125]
        .iter()
        .map(|&dt| {
            pose_error(
                final_pose(&run(&body, &fx, &g, 4.0, Method::Rk4 { dt })),
                reference,
            )
        })
        .collect();
    for w in errs.windows(2) {
        let ratio = w[0] / w[1];
        assert!((ratio - 16.0).abs() < 2.0, "error ratio {ratio} ({errs:?})");
    }
}

/// Dormand–Prince against a fine fixed-step reference: over one gait cycle (≈ 80 steps, each
/// controlled to the tolerance) the error stays within 10× the requested tolerance of the state's
/// scale (≈ 1 m); over a 20 s run (where errors
/// along the axis are barely damped: the paper's law has no tangential drag) the global error
/// falls in proportion to the tolerance.
#[test]
fn adaptive_solver_meets_its_tolerance_against_a_fine_reference() {
    let body = Body::reel2();
    let fx = EffectSet::baseline(&body);
    let g = gait(GaitKind::Forward);
    let worst = |duration: f64, method: Method, reference: &SimResult| {
        run(&body, &fx, &g, duration, method)
            .samples
            .iter()
            .zip(&reference.samples)
            .map(|(a, b)| pose_error(a.mid, b.mid))
            .fold(0.0, f64::max)
    };
    let dopri = |rtol: f64| Method::Dopri5 {
        rtol,
        atol: rtol * 1e-2,
        max_step: 0.1,
    };
    let cycle = run(&body, &fx, &g, 2.0, Method::Rk4 { dt: 5e-4 });
    for rtol in [1e-6, 1e-8, 1e-10] {
        let e = worst(2.0, dopri(rtol), &cycle);
        assert!(
            e <= 10.0 * rtol,
            "rtol {rtol:e}: worst error over one cycle {e:e}"
        );
    }
    let full = run(&body, &fx, &g, 20.0, Method::Rk4 { dt: 5e-4 });
    let (e7, e9) = (
        worst(20.0, dopri(1e-7), &full),
        worst(20.0, dopri(1e-9), &full),
    );
    assert!(
        e9 < e7 / 30.0 && e9 < 1e-6,
        "20 s: {e7:e} at 1e-7, {e9:e} at 1e-9"
    );
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]
    /// Reduced equations against maximal coordinates with solved joint forces.
    #[test]
    fn two_formulations_agree(
        g in proptest::array::uniform3(-1.0f64..1.0),
        dg in proptest::array::uniform3(-0.5f64..0.5),
        phi in proptest::collection::vec(-0.8f64..0.8, 4),
        dphi in proptest::collection::vec(-2.0f64..2.0, 4),
        ddphi in proptest::collection::vec(-6.0f64..6.0, 4),
        distributed in any::<bool>(),
        c_a in 0.0f64..1.5,
        head_factor in 0.5f64..2.0,
    ) {
        let mut body = Body::reel2();
        body.links[0].half_length *= head_factor;
        body.links[0].mass *= head_factor;
        body.links[4].half_length *= 1.5;
        body.fluid.drag = if distributed { DragMode::Distributed } else { DragMode::Lumped };
        let mut fx = EffectSet::baseline(&body);
        fx.push(Box::new(AddedMass { c_a, c_m: 1.0 }));
        fx.push(Box::new(eeltrack::dynamics::effects::extra::Current { v: nalgebra::Vector2::new(0.03, -0.02) }));
        fx.push(Box::new(eeltrack::dynamics::effects::extra::TangentialDrag { c_t: 0.1 }));
        fx.push(Box::new(eeltrack::dynamics::effects::extra::FluidTorque { lambda2: 1e-3, lambda3: 1e-3 }));
        let gt = gait(GaitKind::Forward);
        let mut d = Dynamics::new(&body, &fx, &gt).unwrap();
        d.evaluate_with_shape(g, dg, &JointState { phi, dphi, ddphi });
        let a = d.reduced_accel().unwrap();
        let b = d.maximal_accel().unwrap();
        prop_assert!((a - b).norm() <= 1e-9, "reduced {a:?} maximal {b:?}");
    }
}

fn displacement(res: &SimResult) -> (f64, f64, f64) {
    let (a, b) = (&res.samples[0], res.samples.last().unwrap());
    (
        b.obs[0] - a.obs[0],
        b.obs[1] - a.obs[1],
        b.obs[2] - a.obs[2],
    )
}

fn swim(kind: GaitKind, offset: Option<f64>, duration: f64) -> SimResult {
    let body = Body::reel2();
    let fx = EffectSet::baseline(&body);
    let mut p = kind.paper_params();
    if let Some(o) = offset {
        p.offset = o;
    }
    let g = Gait::Wave(Wave::named(kind, p, 4));
    let cfg = SimConfig {
        duration,
        rate: 20.0,
        start: Start::Observed([0.0, 0.0, 0.0]),
        ..Default::default()
    };
    simulate(&body, &fx, &g, &cfg).unwrap()
}

#[test]
fn forward_swims_head_first_and_straight() {
    let res = swim(GaitKind::Forward, None, 20.0);
    let (dx, dy, _) = displacement(&res);
    assert!(dx > 0.1, "forward moved {dx} m along its initial heading");
    assert!(dy.abs() < 0.05 * dx, "lateral drift {dy} m over {dx} m");
}

#[test]
fn backward_swims_tail_first() {
    let (dx, dy, _) = displacement(&swim(GaitKind::Backward, None, 20.0));
    assert!(dx < -0.1, "backward moved {dx} m");
    assert!(dy.abs() < 0.05 * dx.abs());
}

/// Radius of the circle through the path's samples, by the total turn and the path length.
fn turn_radius(res: &SimResult) -> f64 {
    let mut len = 0.0;
    for w in res.samples.windows(2) {
        len += ((w[1].obs[0] - w[0].obs[0]).powi(2) + (w[1].obs[1] - w[0].obs[1]).powi(2)).sqrt();
    }
    let turn = displacement(res).2.abs();
    len / turn
}

#[test]
fn circular_turns_by_the_offset_sign_tighter_for_larger_offsets_and_closes_a_loop() {
    let pos = swim(GaitKind::Circular, None, 40.0);
    let neg = swim(GaitKind::Circular, Some(-std::f64::consts::PI / 12.0), 40.0);
    let (_, _, turn_pos) = displacement(&pos);
    let (_, _, turn_neg) = displacement(&neg);
    assert!(turn_pos * turn_neg < 0.0, "turns {turn_pos} and {turn_neg}");
    assert!(
        turn_pos.abs() > 2.0 * std::f64::consts::PI,
        "turned only {turn_pos} rad in 40 s"
    );
    // Closes a loop: after a full turn the path comes back near its start.
    let start = &pos.samples[0].obs;
    let mut turned = false;
    let mut closest = f64::INFINITY;
    for s in &pos.samples {
        if (s.obs[2] - start[2]).abs() > 1.5 * std::f64::consts::PI {
            turned = true;
        }
        if turned {
            closest =
                closest.min(((s.obs[0] - start[0]).powi(2) + (s.obs[1] - start[1]).powi(2)).sqrt());
        }
    }
    let r = turn_radius(&pos);
    assert!(
        closest < 0.25 * r,
        "closest return {closest} m for radius {r} m"
    );
    let tighter = swim(GaitKind::Circular, Some(std::f64::consts::PI / 6.0), 40.0);
    assert!(turn_radius(&tighter) < turn_radius(&pos));
}

#[test]
fn turn_in_place_rotates_without_drifting() {
    let turn = swim(GaitKind::TurnInPlace, None, 20.0);
    let (dx, dy, dth) = displacement(&turn);
    let (fx, fy, _) = displacement(&swim(GaitKind::Forward, None, 20.0));
    let drift = (dx * dx + dy * dy).sqrt();
    let forward = (fx * fx + fy * fy).sqrt();
    assert!(dth.abs() > 0.5, "turned only {dth} rad");
    assert!(
        drift < 0.2 * forward,
        "drift {drift} m vs forward {forward} m"
    );
}

#[test]
fn sideways_moves_perpendicular_to_the_body() {
    let res = swim(GaitKind::Sideways, None, 20.0);
    let (dx, dy, _) = displacement(&res);
    let mean_theta = res.samples.iter().map(|s| s.obs[2]).sum::<f64>() / res.samples.len() as f64;
    let along = dx * mean_theta.cos() + dy * mean_theta.sin();
    let across = -dx * mean_theta.sin() + dy * mean_theta.cos();
    assert!(
        across.abs() > 2.0 * along.abs(),
        "along {along} m, across {across} m"
    );
}

#[test]
fn mirrored_gait_mirrors_the_path_exactly() {
    let body = Body::reel2();
    let fx = EffectSet::baseline(&body);
    for kind in GaitKind::ALL {
        let g = gait(kind);
        let m = g.mirrored();
        let cfg = SimConfig {
            duration: 10.0,
            ..Default::default()
        };
        let a = simulate(&body, &fx, &g, &cfg).unwrap();
        let b = simulate(&body, &fx, &m, &cfg).unwrap();
        for (p, q) in a.samples.iter().zip(&b.samples) {
            assert!((p.obs[0] - q.obs[0]).abs() < 1e-9, "{}", kind.name());
            assert!((p.obs[1] + q.obs[1]).abs() < 1e-9, "{}", kind.name());
            assert!((p.obs[2] + q.obs[2]).abs() < 1e-9, "{}", kind.name());
        }
    }
}

mod effects {
    use super::*;
    use eeltrack::dynamics::effects::catalog::{build, EffectInstance, CATALOG};

    fn sim(body: &Body, fx: &EffectSet, g: &Gait, duration: f64) -> SimResult {
        let cfg = SimConfig {
            duration,
            rate: 10.0,
            start: Start::Observed([1.0, 1.0, 0.3]),
            ..Default::default()
        };
        simulate(body, fx, g, &cfg).unwrap()
    }

    #[test]
    fn every_effect_at_its_off_value_gives_back_the_baseline_exactly() {
        let base = Body::reel2();
        let g = gait(GaitKind::Circular);
        let reference = sim(&base, &EffectSet::baseline(&base), &g, 10.0);
        for def in CATALOG {
            let (body, fx) = build(&base, &[EffectInstance::off(def)]);
            let r = sim(&body, &fx, &g, 10.0);
            for (a, b) in r.samples.iter().zip(&reference.samples) {
                for k in 0..3 {
                    assert!(
                        (a.obs[k] - b.obs[k]).abs() <= 1e-12,
                        "{}: {} vs {}",
                        def.name,
                        a.obs[k],
                        b.obs[k]
                    );
                }
            }
            // And at its default the effect changes the path (it is wired in).
            let on = EffectInstance::parse(def.name).unwrap();
            let (body, fx) = build(&base, &[on]);
            let r = sim(&body, &fx, &g, 10.0);
            let d = r
                .samples
                .iter()
                .zip(&reference.samples)
                .map(|(a, b)| (a.obs[0] - b.obs[0]).abs() + (a.obs[1] - b.obs[1]).abs())
                .fold(0.0, f64::max);
            assert!(
                d > 1e-4,
                "{} at its default changes nothing ({d} m)",
                def.name
            );
        }
    }

    #[test]
    fn a_cross_current_carries_the_body_along() {
        let base = Body::reel2();
        let v = 0.02;
        let g = gait(GaitKind::Forward);
        let (body, fx) = build(
            &base,
            &[EffectInstance::parse(&format!("current:V_x=0,V_y={v}")).unwrap()],
        );
        let with = sim(&body, &fx, &g, 40.0);
        let without = sim(&base, &EffectSet::baseline(&base), &g, 40.0);
        // After the start-up transient the difference moves at the current's speed.
        let n = with.samples.len();
        let (a, b) = (n / 2, n - 1);
        let dy = |k: usize| with.samples[k].obs[1] - without.samples[k].obs[1];
        let rate = (dy(b) - dy(a)) / (with.samples[b].t - with.samples[a].t);
        assert!(
            (rate - v).abs() < 0.15 * v,
            "drift rate {rate} m/s in a {v} m/s current"
        );
    }

    #[test]
    fn servo_limit_caps_the_joint_rate() {
        let base = Body::reel2();
        let rate = 45f64.to_radians();
        let (body, fx) = build(
            &base,
            &[EffectInstance::parse(&format!("servo_limit:rate={rate}")).unwrap()],
        );
        let cfg = SimConfig {
            duration: 6.0,
            rate: 200.0,
            ..Default::default()
        };
        let r = simulate(&body, &fx, &gait(GaitKind::Forward), &cfg).unwrap();
        let mut worst: f64 = 0.0;
        for w in r.samples.windows(2) {
            for j in 0..4 {
                worst = worst.max(((w[1].phi[j] - w[0].phi[j]) / (w[1].t - w[0].t)).abs());
            }
        }
        assert!(
            worst <= rate * 1.001,
            "joint rate {worst} rad/s over the {rate} rad/s limit"
        );
        // The gait asks for A·ω ≈ 1.64 rad/s: the limit binds, so the amplitude shrinks.
        let amp = r
            .samples
            .iter()
            .skip(200)
            .map(|s| s.phi[0].abs())
            .fold(0.0, f64::max);
        assert!(amp < 0.9 * std::f64::consts::PI / 6.0, "amplitude {amp}");
    }

    #[test]
    fn dissipative_effects_slow_the_forward_swim() {
        let base = Body::reel2();
        let g = gait(GaitKind::Forward);
        let dist = |r: &SimResult| {
            let (a, b) = (&r.samples[0].obs, &r.samples.last().unwrap().obs);
            ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt()
        };
        let d0 = dist(&sim(&base, &EffectSet::baseline(&base), &g, 20.0));
        for spec in ["tangential_drag:c_t=0.2", "linear_drag:mu_n=0,mu_t=0.2"] {
            let (body, fx) = build(&base, &[EffectInstance::parse(spec).unwrap()]);
            let d = dist(&sim(&body, &fx, &g, 20.0));
            assert!(d < 0.95 * d0, "{spec}: {d} m vs baseline {d0} m");
        }
    }

    #[test]
    fn asymmetric_body_lengthens_the_end_links_and_still_mirrors() {
        let base = Body::reel2();
        let (body, fx) = build(&base, &[EffectInstance::parse("asymmetric").unwrap()]);
        assert!((body.links[0].half_length - 1.5 * base.links[0].half_length).abs() < 1e-15);
        assert!((body.links[4].half_length - 1.5 * base.links[4].half_length).abs() < 1e-15);
        assert!(body.links[0].mass > body.links[4].mass);
        let g = gait(GaitKind::Forward);
        let cfg = SimConfig {
            duration: 8.0,
            ..Default::default()
        };
        let a = simulate(&body, &fx, &g, &cfg).unwrap();
        let b = simulate(&body, &fx, &g.mirrored(), &cfg).unwrap();
        for (p, q) in a.samples.iter().zip(&b.samples) {
            assert!((p.obs[1] + q.obs[1]).abs() < 1e-9 && (p.obs[0] - q.obs[0]).abs() < 1e-9);
        }
    }

    #[test]
    fn bad_effect_specs_are_refused_with_the_reason() {
        assert!(EffectInstance::parse("wake")
            .unwrap_err()
            .to_string()
            .contains("unknown effect `wake`"));
        assert!(EffectInstance::parse("current:V_z=1")
            .unwrap_err()
            .to_string()
            .contains("no parameter `V_z`"));
        assert!(EffectInstance::parse("current:V_x=9")
            .unwrap_err()
            .to_string()
            .contains("outside"));
    }
}

/// Two formulations of one gait: a wave, and a replay of its angles sampled at 100 Hz (a
/// commands log), swim the same path. The wave moves at t = 0, so the replay must start with
/// the spline's rate there: the first version held a replay's first angle with φ̇ = 0 at and
/// before its first sample (an impulsive start) and swam centimetres off.
#[test]
fn a_replay_of_a_waves_samples_swims_as_the_wave_does_at_any_time_offset() {
    let body = Body::reel2();
    let fx = EffectSet::baseline(&body);
    let wave = gait(GaitKind::Forward);
    let t: Vec<f64> = (0..=700).map(|i| i as f64 * 0.01).collect();
    let mut cols = vec![Vec::new(); 4];
    let mut js = JointState::zeros(4);
    for &ti in &t {
        wave.eval(ti, &mut js);
        for (c, v) in cols.iter_mut().zip(&js.phi) {
            c.push(*v);
        }
    }
    wave.eval(0.0, &mut js);
    assert!(js.dphi.iter().any(|v| v.abs() > 0.5), "{:?}", js.dphi);
    let replay = Gait::Replay(
        eeltrack::dynamics::gait::Replay::from_samples(std::path::Path::new("wave"), t, cols)
            .unwrap(),
    );
    let sim = |g: &Gait| {
        let cfg = SimConfig {
            duration: 5.0,
            rate: 20.0,
            start: Start::Observed([0.0, 0.0, 0.0]),
            ..Default::default()
        };
        simulate(&body, &fx, g, &cfg).unwrap()
    };
    for dt in [0.0, 0.37] {
        let (a, b) = (sim(&wave.shifted(dt)), sim(&replay.shifted(dt)));
        let moved = displacement(&a);
        assert!(moved.0.hypot(moved.1) > 0.05, "{moved:?}");
        let worst = a
            .samples
            .iter()
            .zip(&b.samples)
            .map(|(p, q)| pose_error(p.obs, q.obs))
            .fold(0.0, f64::max);
        assert!(
            worst < 1e-3,
            "time offset {dt} s: the replay strays {worst} m"
        );
    }
}

/// A run's fitted time offset moves where a replay's log starts in simulation time: the path
/// must move smoothly with it. Second differences of the final pose over offsets 2 ms apart
/// are then a small fraction of the first differences; a replay whose rate jumped at the
/// log's start (the first version) made a kink there of the order of the first differences.
#[test]
fn a_replays_path_moves_smoothly_with_its_time_offset_across_the_logs_start() {
    let body = Body::reel2();
    let fx = EffectSet::baseline(&body);
    let t: Vec<f64> = (0..=600).map(|i| i as f64 * 0.01).collect();
    let cols: Vec<Vec<f64>> = (0..4)
        .map(|j| {
            t.iter()
                .map(|&x| 0.6 * (2.0 * std::f64::consts::PI * 0.8 * x - j as f64).sin())
                .collect()
        })
        .collect();
    let replay =
        eeltrack::dynamics::gait::Replay::from_samples(std::path::Path::new("log"), t, cols)
            .unwrap();
    let g = Gait::Replay(replay);
    let end = |dt: f64| {
        let cfg = SimConfig {
            duration: 4.0,
            rate: 10.0,
            start: Start::Observed([0.0, 0.0, 0.0]),
            ..Default::default()
        };
        final_pose(&simulate(&body, &fx, &g.shifted(dt), &cfg).unwrap())
    };
    let h = 2e-3;
    let (m, z, p) = (end(-h), end(0.0), end(h));
    for i in 0..3 {
        let first = (p[i] - m[i]).abs() / 2.0;
        let second = (p[i] - 2.0 * z[i] + m[i]).abs();
        assert!(
            second < 0.05 * first + 1e-7,
            "coordinate {i}: first difference {first:e}, second {second:e}"
        );
    }
}

//! How far model and measurement are apart, in numbers: errors, speed and turn-rate ratios,
//! the residual series, and the tracking noise floor they should be judged against.

use super::model::{predict, Model, Nuisance};
use super::run::Run;
use super::EstimateError;
use crate::geometry::unwrap_near;
use serde::Serialize;
use std::f64::consts::PI;

/// One run's comparison. JSON keys are an interface: keep them.
#[derive(Debug, Clone, Serialize)]
pub struct RunMetrics {
    pub name: String,
    pub gait: String,
    pub frames_compared: usize,
    /// RMS distance between measured and simulated centroid \[m\].
    pub position_rmse_m: f64,
    /// Distance at the last compared frame \[m\].
    pub final_error_m: f64,
    /// RMS heading difference \[rad\].
    pub heading_rmse_rad: f64,
    /// Measured / simulated mean speed over one gait period (None when the simulation
    /// travels less than [`MIN_TRAVEL`] body lengths per period: a turn in place).
    pub speed_ratio: Option<f64>,
    /// Measured / simulated mean turn rate over one gait period (signed: negative when the
    /// robot turns the other way than the model).
    pub turn_rate_ratio: Option<f64>,
    /// Measured and simulated mean speeds [m/s] and turn rates [rad/s].
    pub measured_speed_m_s: f64,
    pub simulated_speed_m_s: f64,
    pub measured_turn_rate_rad_s: f64,
    pub simulated_turn_rate_rad_s: f64,
    /// Tracking noise floor estimated from the track itself \[m\].
    pub noise_floor_m: f64,
    /// position_rmse_m / noise_floor_m.
    pub error_over_floor: f64,
    /// The fitted nuisance parameters.
    pub time_offset_s: f64,
    pub initial_pose: [f64; 3],
    /// How each joint followed its command, when the run has a measured posture.
    pub joints: Option<Vec<JointFollow>>,
    /// Measured over the model's silhouette area, the median over the compared fixes [-]
    /// (None when the track has no `axis_length` column; see [`super::silhouette`]).
    pub silhouette_area_ratio: Option<f64>,
    /// The same for the silhouette's equivalent length along its principal axis [-].
    pub silhouette_length_ratio: Option<f64>,
    /// The body as the video measured it (each link's length with its interval against the
    /// model file's), when `process` measured it.
    pub body: Option<crate::vision::link_lengths::BodyMeasurement>,
}

/// How one joint followed its command (measured joint angles against the commanded ones at
/// the same instants, and against the model's own — a servo model's actual angles). JSON keys
/// are an interface.
#[derive(Debug, Clone, Serialize)]
pub struct JointFollow {
    /// 1 = the joint next to the head.
    pub joint: usize,
    /// RMS of the measured angle about its mean over that of the commanded one [-].
    pub amplitude_ratio: f64,
    /// The delay of the measured angle behind the commanded one on the video's clock that
    /// fits best, at 5 ms steps within ±0.5 s \[ms\] (positive: the joint lags; the servo's
    /// delay plus any offset of the command log against the video).
    pub lag_ms: f64,
    /// Mean of measured − commanded on the video's clock \[rad\] (a servo's zero error, or a
    /// posture bias).
    pub offset_rad: f64,
    /// Fastest rate reached (95th percentile of |Δφ/Δt|, central differences over two
    /// frames) [rad/s]:
    /// measured, commanded, the model's.
    pub peak_rate_measured_rad_s: f64,
    pub peak_rate_commanded_rad_s: f64,
    pub peak_rate_model_rad_s: f64,
    /// The noise of a measured rate (the joint's angle noise through the two-frame central
    /// difference) [rad/s].
    pub rate_noise_rad_s: f64,
    /// RMS of measured − commanded and of measured − the model's \[rad\].
    pub rmse_commanded_rad: f64,
    pub rmse_model_rad: f64,
    /// The joint does not keep up: its peak rate is under 85 % of the command's.
    pub rate_limited: bool,
    /// The joint hardly moves although commanded to: amplitude ratio under 0.2.
    pub stuck: bool,
}

/// A joint whose peak rate is under this share of another's (measured against commanded, or
/// a model's against measured) does not move as fast [-].
pub const RATE_LIMITED: f64 = 0.85;

/// Measured, commanded and model joint angles at the posture's frames: (t, φ measured,
/// commanded, model) [s, rad].
pub type JointSeries = Vec<(f64, Vec<f64>, Vec<f64>, Vec<f64>)>;

/// The joint-following figures of a run: commanded (on the video's clock) and the model's
/// angles (at its fitted time offset) at each measured frame.
pub fn joint_following(
    run: &Run,
    model: &Model,
    nuisance: &Nuisance,
) -> Result<Option<(Vec<JointFollow>, JointSeries)>, EstimateError> {
    let Some(post) = &run.posture else {
        return Ok(None);
    };
    let fixes: Vec<_> = run.track.ok().copied().collect();
    let times: Vec<f64> = post.fixes.iter().map(|(i, _)| fixes[*i].t).collect();
    let pred = super::model::predict_joints(model, &run.gait, nuisance, &times)?;
    // The commands on the video's own clock (the log starts with the video, to within the
    // run description's `[sync] max_offset_s`): a lag measured against the commands shifted
    // by the path fit's time offset would carry whatever that offset absorbs of the model's
    // error (on the shipped experiment −75 … −95 ms for joints that follow exactly).
    let gait = run.gait.clone();
    let nj = run.model.body.n_joints();
    let mut js = crate::dynamics::gait::JointState::zeros(nj);
    let commanded_at = |t: f64, js: &mut crate::dynamics::gait::JointState| -> Vec<f64> {
        gait.eval(t, js);
        js.phi.clone()
    };
    let series: JointSeries = post
        .fixes
        .iter()
        .zip(&times)
        .zip(&pred)
        .map(|(((_, phi), t), (_, model_phi))| {
            (
                *t,
                phi.clone(),
                commanded_at(*t, &mut js),
                model_phi.clone(),
            )
        })
        .collect();
    let wrap = crate::vision::posture::wrap;
    let rms_about_mean = |v: &[f64]| {
        let m = v.iter().sum::<f64>() / v.len().max(1) as f64;
        (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len().max(1) as f64).sqrt()
    };
    // Central differences over two frames (noise enters at a quarter of a one-frame
    // difference's variance), consecutive frames only.
    let peak_rate = |v: &[(f64, f64)]| {
        let mut r: Vec<f64> = v
            .windows(3)
            .filter(|w| w[2].0 > w[0].0 && w[2].0 - w[0].0 < 0.3)
            .map(|w| (wrap(w[2].1 - w[0].1) / (w[2].0 - w[0].0)).abs())
            .collect();
        r.sort_by(f64::total_cmp);
        r.get(((r.len() as f64) * 0.95) as usize)
            .or(r.last())
            .copied()
            .unwrap_or(0.0)
    };
    // The best lag of each joint, the commands evaluated once per lag for every joint.
    let mut best = vec![(0.0, f64::INFINITY); nj];
    for k in -100..=100 {
        let lag = k as f64 * 0.005;
        let mut se = vec![0.0; nj];
        for s in &series {
            let c = commanded_at(s.0 - lag, &mut js);
            for j in 0..nj {
                se[j] += wrap(s.1[j] - c[j]).powi(2);
            }
        }
        for (b, e) in best.iter_mut().zip(&se) {
            if *e < b.1 {
                *b = (lag, *e);
            }
        }
    }
    let mut out = Vec::with_capacity(nj);
    for (j, best) in best.iter().enumerate() {
        let meas: Vec<f64> = series.iter().map(|s| s.1[j]).collect();
        let cmd: Vec<f64> = series.iter().map(|s| s.2[j]).collect();
        let rms = |a: &[f64], b: &[f64]| {
            (a.iter()
                .zip(b)
                .map(|(x, y)| wrap(x - y).powi(2))
                .sum::<f64>()
                / a.len().max(1) as f64)
                .sqrt()
        };
        let amp_c = rms_about_mean(&cmd);
        let amplitude_ratio = if amp_c > 1e-9 {
            rms_about_mean(&meas) / amp_c
        } else {
            f64::NAN
        };
        let at = |k: usize| -> Vec<(f64, f64)> {
            series
                .iter()
                .map(|s| (s.0, [&s.1, &s.2, &s.3][k][j]))
                .collect()
        };
        let (pm, pc, pmod) = (peak_rate(&at(0)), peak_rate(&at(1)), peak_rate(&at(2)));
        let mut spans: Vec<f64> = series
            .windows(3)
            .map(|w| w[2].0 - w[0].0)
            .filter(|d| *d > 0.0 && *d < 0.3)
            .collect();
        spans.sort_by(f64::total_cmp);
        let span = spans.get(spans.len() / 2).copied().unwrap_or(f64::INFINITY);
        let rate_noise = std::f64::consts::SQRT_2 * post.sigma_rad[j] / span;
        out.push(JointFollow {
            joint: j + 1,
            amplitude_ratio,
            lag_ms: best.0 * 1e3,
            offset_rad: meas.iter().zip(&cmd).map(|(m, c)| wrap(m - c)).sum::<f64>()
                / meas.len().max(1) as f64,
            peak_rate_measured_rad_s: pm,
            peak_rate_commanded_rad_s: pc,
            peak_rate_model_rad_s: pmod,
            rate_noise_rad_s: rate_noise,
            rmse_commanded_rad: rms(&meas, &cmd),
            rmse_model_rad: rms(&meas, &series.iter().map(|s| s.3[j]).collect::<Vec<_>>()),
            rate_limited: pc > 1e-6 && pm < RATE_LIMITED * pc && pm < pc - 3.0 * rate_noise,
            stuck: amp_c > 0.02 && amplitude_ratio < 0.2,
        });
    }
    Ok(Some((out, series)))
}

/// Sentences for joints that do not follow their commands.
pub fn joint_findings(name: &str, joints: &[JointFollow]) -> Vec<String> {
    let mut out = Vec::new();
    for j in joints {
        if j.stuck {
            out.push(format!(
                "{name}: joint {} hardly moves: amplitude {:.0} % of the command's (RMS {:.1}° from it)",
                j.joint,
                100.0 * j.amplitude_ratio,
                j.rmse_commanded_rad.to_degrees()
            ));
        } else if j.rate_limited {
            out.push(format!(
                "{name}: joint {} does not keep up with its command: it reaches {:.0}°/s where the command asks {:.0}°/s (amplitude {:.0} %, lag {:.0} ms) — a servo slew limit",
                j.joint,
                j.peak_rate_measured_rad_s.to_degrees(),
                j.peak_rate_commanded_rad_s.to_degrees(),
                100.0 * j.amplitude_ratio,
                j.lag_ms
            ));
        }
    }
    out
}

/// One residual sample: along-track, cross-track \[m\] (in the simulated path's direction of
/// travel) and heading \[rad\].
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Residual {
    pub t: f64,
    pub along_m: f64,
    pub cross_m: f64,
    pub heading_rad: f64,
}

/// Everything about one run's comparison, with the series for plots.
#[derive(Debug, Clone)]
pub struct Comparison {
    pub metrics: RunMetrics,
    pub residuals: Vec<Residual>,
    /// (t, measured pose, simulated pose) at every compared frame.
    pub series: Vec<(f64, [f64; 3], [f64; 3])>,
    /// The simulated observed path at a fine rate, for the path plot.
    pub simulated_path: Vec<(f64, [f64; 3])>,
    /// The simulated body's outline every second from t = 0 (t, polygon \[m\]).
    pub simulated_outlines: Vec<(f64, Vec<[f64; 2]>)>,
    /// Joint angles measured, commanded and the model's (empty without a posture).
    pub joints: JointSeries,
}

pub use super::noise::second_difference_sigma;

/// Runs whose error exceeds this many times their noise floor are flagged ("FAILS").
pub const FAILURE_FACTOR: f64 = 10.0;

/// Tracking noise floor of a run \[m\] (see [`super::noise::position_noise_floor`]).
pub fn noise_floor(run: &Run) -> f64 {
    run.track.noise_floor()
}

/// Mean speed and mean |turn rate| over windows of one period.
fn rates(series: &[(f64, [f64; 3])], period: f64) -> (f64, f64) {
    let (mut sp, mut tr, mut n) = (0.0, 0.0, 0usize);
    let mut j = 0;
    for i in 0..series.len() {
        while j < series.len() && series[j].0 - series[i].0 < period {
            j += 1;
        }
        if j >= series.len() {
            break;
        }
        let dt = series[j].0 - series[i].0;
        let (a, b) = (series[i].1, series[j].1);
        sp += ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt() / dt;
        tr += (b[2] - a[2]) / dt; // signed: counter-clockwise positive
        n += 1;
    }
    if n == 0 {
        (0.0, 0.0)
    } else {
        (sp / n as f64, tr / n as f64)
    }
}

/// Compare one run with `model` at `nuisance`.
pub fn compare_run(
    run: &Run,
    model: &Model,
    nuisance: &Nuisance,
) -> Result<Comparison, EstimateError> {
    let fixes: Vec<_> = run.track.ok().copied().collect();
    if fixes.len() < 3 {
        return Err(EstimateError::TooFewRows {
            track: run.track.path.clone(),
            ok_rows: fixes.len(),
        });
    }
    let times: Vec<f64> = fixes.iter().map(|f| f.t).collect();
    let pred = predict(model, &run.gait, nuisance, &times)?;
    let t_end = times.last().copied().unwrap_or(0.0);
    let fine: Vec<f64> = (0..=((t_end * 50.0) as usize))
        .map(|i| i as f64 / 50.0)
        .collect();
    let fine_pred = predict(model, &run.gait, nuisance, &fine)?;
    let seconds: Vec<f64> = (0..=(t_end.max(0.0) as usize)).map(|i| i as f64).collect();
    let outlines = super::model::predict_outlines(model, &run.gait, nuisance, &seconds)?;
    let mut series = Vec::with_capacity(fixes.len());
    let mut residuals = Vec::with_capacity(fixes.len());
    let (mut se, mut sh) = (0.0, 0.0);
    for (k, (f, p)) in fixes.iter().zip(&pred).enumerate() {
        let th_m = unwrap_near(f.pose[2], p[2], 2.0 * PI);
        series.push((f.t, [f.pose[0], f.pose[1], th_m], *p));
        let (ex, ey) = (f.pose[0] - p[0], f.pose[1] - p[1]);
        // Direction of travel of the simulation around this sample.
        let (a, b) = (pred[k.saturating_sub(1)], pred[(k + 1).min(pred.len() - 1)]);
        let (mut dx, mut dy) = (b[0] - a[0], b[1] - a[1]);
        let norm = (dx * dx + dy * dy).sqrt();
        if norm < 1e-9 {
            dx = p[2].cos();
            dy = p[2].sin();
        } else {
            dx /= norm;
            dy /= norm;
        }
        residuals.push(Residual {
            t: f.t,
            along_m: ex * dx + ey * dy,
            cross_m: -ex * dy + ey * dx,
            heading_rad: th_m - p[2],
        });
        se += ex * ex + ey * ey;
        sh += (th_m - p[2]).powi(2);
    }
    let n = fixes.len() as f64;
    let last = series
        .last()
        .map(|s| (s.1, s.2))
        .unwrap_or(([0.0; 3], [0.0; 3]));
    let period = run.gait.period();
    let meas: Vec<(f64, [f64; 3])> = series.iter().map(|s| (s.0, s.1)).collect();
    let sim: Vec<(f64, [f64; 3])> = series.iter().map(|s| (s.0, s.2)).collect();
    let (vm, wm) = rates(&meas, period);
    let (vs, ws) = rates(&sim, period);
    let floor = noise_floor(run);
    let rmse = (se / n).sqrt();
    let joint_data = joint_following(run, model, nuisance)?;
    // A speed ratio of a run that hardly travels (a turn in place) is the noise's: only a
    // simulated travel of at least MIN_TRAVEL body lengths per gait period gives one.
    let body_length: f64 = run
        .model
        .body
        .links
        .iter()
        .map(|l| 2.0 * l.half_length)
        .sum();
    let travels = vs * period >= MIN_TRAVEL * body_length;
    let ratio = |a: f64, b: f64| (travels && b > 1e-6).then(|| a / b);
    let silhouette = super::silhouette::run_ratios(model, run, nuisance);
    Ok(Comparison {
        metrics: RunMetrics {
            name: run.name.clone(),
            gait: run.gait_name.clone(),
            frames_compared: fixes.len(),
            position_rmse_m: rmse,
            final_error_m: ((last.0[0] - last.1[0]).powi(2) + (last.0[1] - last.1[1]).powi(2))
                .sqrt(),
            heading_rmse_rad: (sh / n).sqrt(),
            speed_ratio: ratio(vm, vs),
            turn_rate_ratio: (ws.abs() > 1e-6).then(|| wm / ws),
            measured_speed_m_s: vm,
            simulated_speed_m_s: vs,
            measured_turn_rate_rad_s: wm,
            simulated_turn_rate_rad_s: ws,
            noise_floor_m: floor,
            error_over_floor: if floor > 0.0 {
                rmse / floor
            } else {
                f64::INFINITY
            },
            time_offset_s: nuisance.time_offset_s,
            initial_pose: nuisance.initial_pose,
            joints: joint_data.as_ref().map(|j| j.0.clone()),
            body: run.body_measured.clone(),
            silhouette_area_ratio: silhouette.map(|s| s.0),
            silhouette_length_ratio: silhouette.map(|s| s.1),
        },
        residuals,
        series,
        simulated_path: fine.iter().copied().zip(fine_pred).collect(),
        simulated_outlines: seconds.into_iter().zip(outlines).collect(),
        joints: joint_data.map(|j| j.1).unwrap_or_default(),
    })
}

/// A simulated travel below this many body lengths per gait period gives no speed ratio
/// (the ratio of two small speeds is noise: 35 for a turn in place).
pub const MIN_TRAVEL: f64 = 0.05;

/// Runs whose error is far above their noise floor, as sentences with numbers.
/// A mean turn rate below this is no turn [rad/s] (a full circle in more than five minutes).
pub const MIN_TURN_RATE_RAD_S: f64 = 0.02;

pub fn failures(metrics: &[RunMetrics], factor: f64) -> Vec<String> {
    metrics
        .iter()
        .filter(|m| m.error_over_floor > factor)
        .map(|m| {
            let speed = match m.speed_ratio {
                Some(r) => format!("measured speed {r:.2} × simulated"),
                None => format!(
                    "measured speed {:.4} m/s, simulated {:.4} m/s (the simulated robot hardly travels: no speed ratio)",
                    m.measured_speed_m_s, m.simulated_speed_m_s
                ),
            };
            // A turning run that turns the other way: a mirrored calibration or a gait
            // commanded with the opposite sign, not a missing force.
            let sense = if m.simulated_turn_rate_rad_s.abs() > MIN_TURN_RATE_RAD_S
                && m.turn_rate_ratio.is_some_and(|r| r < 0.0)
            {
                format!(
                    "; it turns the other way than the model ({:+.3} rad/s measured, {:+.3} rad/s simulated): check the calibration's axes and the sign of the gait's offset",
                    m.measured_turn_rate_rad_s, m.simulated_turn_rate_rad_s
                )
            } else {
                String::new()
            };
            format!(
                "{} ({}): {}; position RMSE {} against a floor of {}{sense}",
                m.name,
                m.gait,
                speed,
                human_length(m.position_rmse_m),
                human_length(m.noise_floor_m)
            )
        })
        .collect()
}

/// 0.31 → "31 cm", 0.0021 → "2.1 mm".
pub fn human_length(m: f64) -> String {
    if m >= 1.0 {
        format!("{m:.2} m")
    } else if m >= 0.01 {
        format!("{:.1} cm", m * 100.0)
    } else {
        format!("{:.1} mm", m * 1000.0)
    }
}

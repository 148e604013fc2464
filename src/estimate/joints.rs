//! The joints, measured: how the servos followed their commands, from the measured joint
//! angles and the commands alone — no body, no water (`../shared/PHYSICS.md` §4, servo speed
//! limit). This is the second stage of a diagnosis (after the body, before the physics): the
//! servo effects of the library (`servo_lag`, `servo_limit` with and without its lag) are
//! fitted to the joint angles, where they show directly, instead of being searched through
//! the path, where a slew limit seen through the water reads as a lag.
//!
//! Each candidate's parameters are fitted by Levenberg–Marquardt (the `levenberg-marquardt`
//! crate) on the residuals (measured − servo response)/σ_j at every frame with an `ok`
//! posture, the servos solved by [`crate::dynamics::servo::ServoTrack`] on the video's clock
//! (a command log starts with the video: an offset between them reads as lag). Starts come
//! from the data, not from a default: the slew rate from the fastest measured joint rate, the
//! lag from the measured delay. Intervals: a sandwich clustered over 1 s blocks of each run
//! (the residuals of a model that is not exactly right are correlated over many frames),
//! Student t for the number of blocks, in the search transform (log) and mapped back; a
//! slew rate's with the posture's amplitude accuracy ([`AMPLITUDE_ACCURACY`]) in quadrature. A
//! candidate is adopted when its adjusted ΔBIC against "the joints follow their commands" is
//! decisive, a slew limit is reached (below the commanded peak rate), and no description
//! outside the library — each joint its own gain, delay and offset — fits decisively better
//! (then the joints are reported as what they are, and nothing is adopted).

use super::diagnose::{ParamValue, ParamValues, DECISIVE_BIC};
use super::run::Run;
use crate::dynamics::effects::catalog::EffectInstance;
use crate::dynamics::effects::ServoLimit;
use crate::dynamics::gait::{Gait, JointState};
use crate::dynamics::servo::ServoTrack;
use crate::vision::link_lengths::t975;
use crate::vision::posture::wrap;
use levenberg_marquardt::{LeastSquaresProblem, LevenbergMarquardt};
use nalgebra::{storage::Owned, DMatrix, DVector, Dyn};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// One run's joint data: the frames with an `ok` posture.
struct Series<'a> {
    gait: &'a Gait,
    t: Vec<f64>,
    phi: Vec<Vec<f64>>,
    sigma: Vec<f64>,
}

/// A servo model: the library's effect and how its parameters map from the search's z.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Kind {
    /// The joints follow their commands.
    None,
    /// `servo_lag`: τ.
    Lag,
    /// `servo_limit`: rate, τ = 0.
    Limit,
    /// `servo_limit`: rate and τ.
    LimitLag,
}

impl Kind {
    fn k(self) -> usize {
        match self {
            Kind::None => 0,
            Kind::Lag | Kind::Limit => 1,
            Kind::LimitLag => 2,
        }
    }
    fn label(self) -> &'static str {
        match self {
            Kind::None => "none",
            Kind::Lag => "servo_lag",
            Kind::Limit => "servo_limit",
            Kind::LimitLag => "servo_limit (with lag)",
        }
    }
    /// (rate \[rad/s\], τ \[s\]) from z (logs).
    fn limit(self, z: &[f64]) -> ServoLimit {
        let tau = |v: f64| v.exp().clamp(1e-5, 2.0);
        let rate = |v: f64| v.exp().clamp(0.05, 1e3);
        match self {
            Kind::None => ServoLimit {
                rate: f64::INFINITY,
                tau: 0.0,
            },
            Kind::Lag => ServoLimit {
                rate: f64::INFINITY,
                tau: tau(z[0]),
            },
            Kind::Limit => ServoLimit {
                rate: rate(z[0]),
                tau: 0.0,
            },
            Kind::LimitLag => ServoLimit {
                rate: rate(z[0]),
                tau: tau(z[1]),
            },
        }
    }
    /// Parameter names as `--param` spells them, with units.
    fn names(self) -> &'static [(&'static str, &'static str)] {
        match self {
            Kind::None => &[],
            Kind::Lag => &[("servo_lag.tau", "s")],
            Kind::Limit => &[("servo_limit.rate", "rad/s")],
            Kind::LimitLag => &[("servo_limit.rate", "rad/s"), ("servo_limit.tau", "s")],
        }
    }
}

/// The joint angles a servo model gives at a run's frames.
fn response(s: &Series, limit: ServoLimit) -> Vec<Vec<f64>> {
    let nj = s.sigma.len();
    let mut js = JointState::zeros(nj);
    if limit.rate.is_infinite() && limit.tau == 0.0 {
        return s
            .t
            .iter()
            .map(|&t| {
                s.gait.eval(t, &mut js);
                js.phi.clone()
            })
            .collect();
    }
    let mut track = ServoTrack::new(limit, s.gait, nj);
    s.t.iter()
        .map(|&t| {
            track.eval(s.gait, t, &mut js);
            js.phi.clone()
        })
        .collect()
}

fn residuals_of(series: &[Series], kind: Kind, z: &[f64]) -> Vec<Vec<f64>> {
    let limit = kind.limit(z);
    series
        .par_iter()
        .map(|s| {
            let pred = response(s, limit);
            let mut r = Vec::with_capacity(s.t.len() * s.sigma.len());
            for (m, p) in s.phi.iter().zip(&pred) {
                for j in 0..s.sigma.len() {
                    r.push(wrap(m[j] - p[j]) / s.sigma[j]);
                }
            }
            r
        })
        .collect()
}

struct Problem<'a> {
    series: &'a [Series<'a>],
    kind: Kind,
    z: DVector<f64>,
    r: Vec<Vec<f64>>,
}

impl LeastSquaresProblem<f64, Dyn, Dyn> for Problem<'_> {
    type ResidualStorage = Owned<f64, Dyn>;
    type JacobianStorage = Owned<f64, Dyn, Dyn>;
    type ParameterStorage = Owned<f64, Dyn>;
    fn set_params(&mut self, z: &DVector<f64>) {
        self.z.copy_from(z);
        self.r = residuals_of(self.series, self.kind, z.as_slice());
    }
    fn params(&self) -> DVector<f64> {
        self.z.clone()
    }
    fn residuals(&self) -> Option<DVector<f64>> {
        let v: Vec<f64> = self.r.iter().flatten().copied().collect();
        v.iter()
            .all(|x| x.is_finite())
            .then(|| DVector::from_vec(v))
    }
    fn jacobian(&self) -> Option<DMatrix<f64>> {
        jacobian(self.series, self.kind, self.z.as_slice(), &self.r)
    }
}

/// Forward differences in z (a step of 1e-3 in a log is 0.1 % of the parameter: well above
/// the servo grid's resolution, which is fixed for every parameter).
fn jacobian(series: &[Series], kind: Kind, z: &[f64], base: &[Vec<f64>]) -> Option<DMatrix<f64>> {
    let flat: Vec<f64> = base.iter().flatten().copied().collect();
    let m = flat.len();
    let k = z.len();
    let mut jac = DMatrix::zeros(m, k);
    for c in 0..k {
        let h = 1e-3;
        let mut zp = z.to_vec();
        zp[c] += h;
        let rp: Vec<f64> = residuals_of(series, kind, &zp)
            .into_iter()
            .flatten()
            .collect();
        for i in 0..m {
            jac[(i, c)] = (rp[i] - flat[i]) / h;
        }
    }
    jac.iter().all(|v| v.is_finite()).then_some(jac)
}

/// Integrated autocorrelation time of residual series (each run's joints, in time order),
/// summed up to the first negative lag of the pooled autocorrelation, at least 1.
fn autocorrelation_time(r: &[Vec<f64>], nj: usize) -> f64 {
    let max_lag = 60;
    let mut num = vec![0.0; max_lag + 1];
    for run in r {
        let frames = run.len() / nj.max(1);
        for j in 0..nj {
            let x: Vec<f64> = (0..frames).map(|i| run[i * nj + j]).collect();
            let mean = x.iter().sum::<f64>() / x.len().max(1) as f64;
            for (lag, acc) in num.iter_mut().enumerate() {
                if lag >= x.len() {
                    break;
                }
                *acc += (lag..x.len())
                    .map(|i| (x[i] - mean) * (x[i - lag] - mean))
                    .sum::<f64>();
            }
        }
    }
    if num[0] <= 0.0 {
        return 1.0;
    }
    let mut tau = 1.0;
    for acc in &num[1..] {
        let rho = acc / num[0];
        if rho <= 0.0 {
            break;
        }
        tau += 2.0 * rho;
    }
    tau
}

/// One servo model fitted to the joint angles. JSON keys are an interface.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ServoFit {
    /// `none`, `servo_lag`, `servo_limit`, `servo_limit (with lag)`.
    pub model: String,
    /// Its parameters (`servo_limit.rate` \[rad/s\], `servo_limit.tau`, `servo_lag.tau` \[s\])
    /// with 95 % intervals.
    pub params: ParamValues,
    /// RMS of measured − modelled joint angles over all joints and frames \[rad\].
    pub rms_rad: f64,
    /// Sum of squares of the noise-normalised residuals, their count, the effective count
    /// (n / autocorrelation time).
    pub rss: f64,
    pub n: usize,
    pub n_eff: f64,
    /// ΔBIC against "the joints follow their commands", with n_eff.
    pub delta_bic: f64,
    /// For a slew limit: whether the fitted limit lies below the commanded peak rate (a
    /// limit above it changes nothing).
    pub limit_reached: Option<bool>,
}

/// A joint as a gain, a delay and an offset on its command — a description, not an effect
/// of the library. JSON keys are an interface.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct JointDescription {
    /// 1 = next to the head.
    pub joint: usize,
    /// Measured over commanded amplitude, fitted with the delay [-].
    pub gain: f64,
    pub delay_ms: f64,
    /// Measured minus commanded, mean \[rad\].
    pub offset_rad: f64,
}

/// The joints stage. JSON keys are an interface.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct JointStage {
    /// Frames with an `ok` posture, over all runs.
    pub frames: usize,
    /// Each joint's noise (RMS over runs of the second-difference estimate) \[rad\].
    pub noise_rad: Vec<f64>,
    /// Every servo model fitted, "none" first.
    pub candidates: Vec<ServoFit>,
    /// The one adopted (measured, then held fixed in the physics stage), if any.
    pub adopted: Option<ServoFit>,
    /// Each joint as gain, delay and offset on its command, and that description's ΔBIC
    /// against the best servo model of the library (n_eff): decisively negative means the
    /// joints do something the library does not model.
    pub description: Vec<JointDescription>,
    pub description_delta_bic: f64,
    /// What the joints show that the library lacks, in words.
    pub not_in_library: Vec<String>,
    /// The stage's finding in one sentence.
    pub finding: String,
}

impl JointStage {
    /// The adopted servo effect as an effect of the model.
    pub fn effect(&self) -> Option<EffectInstance> {
        let a = self.adopted.as_ref()?;
        let get = |k: &str| a.params.get(k).map(|p| p.value);
        if let Some(tau) = get("servo_lag.tau") {
            return EffectInstance::with_values("servo_lag", &[("tau", tau)]).ok();
        }
        let rate = get("servo_limit.rate")?;
        let tau = get("servo_limit.tau").unwrap_or(0.0);
        EffectInstance::with_values("servo_limit", &[("rate", rate), ("tau", tau)]).ok()
    }
}

fn bic(rss: f64, n: usize, k: usize, n_eff: f64) -> f64 {
    n_eff * (rss / n as f64).max(1e-300).ln() + k as f64 * n_eff.ln()
}

/// The servo fits' relative tolerance on the cost (ftol) and on the step (xtol, against the
/// scaled z: logs of τ and the rate); the fit stops when either holds. The stage's ΔBICs are
/// n_eff·ln(RSS ratio) with n_eff in the hundreds to thousands, so a cost within 10⁻⁸ of its
/// optimum moves them by about 10⁻⁵, and leaves z about 10⁻⁴·√n white standard errors
/// from it (0.01 for 10⁴ residuals; as [`crate::estimate::fit::FIT_TOL`]). Where the cost is
/// flat in a parameter (a limit that never binds) nothing pins it at any tolerance. At 10⁻¹⁰
/// the lag's fit on the practice runs took 10 evaluations to the same optimum (τ to 9
/// digits) as 6 at 10⁻⁸.
const JOINT_FIT_TOL: f64 = 1e-8;

/// Fit one servo model from `z0`; its z, residuals, rss.
fn fit_kind(series: &[Series], kind: Kind, z0: &[f64]) -> (Vec<f64>, Vec<Vec<f64>>) {
    if kind == Kind::None {
        return (Vec::new(), residuals_of(series, kind, &[]));
    }
    let problem = Problem {
        series,
        kind,
        z: DVector::from_column_slice(z0),
        r: residuals_of(series, kind, z0),
    };
    let (p, _report) = LevenbergMarquardt::new()
        .with_patience(40)
        .with_ftol(JOINT_FIT_TOL)
        .with_xtol(JOINT_FIT_TOL)
        .minimize(problem);
    (p.z.as_slice().to_vec(), p.r)
}

/// The parameters' values and intervals at z: a sandwich clustered over 1 s blocks of each
/// run, in z, mapped back through exp.
fn intervals(series: &[Series], kind: Kind, z: &[f64], r: &[Vec<f64>]) -> ParamValues {
    let mut out = ParamValues::new();
    let names = kind.names();
    let limit = kind.limit(z);
    let values: Vec<f64> = match kind {
        Kind::None => vec![],
        Kind::Lag => vec![limit.tau],
        Kind::Limit => vec![limit.rate],
        Kind::LimitLag => vec![limit.rate, limit.tau],
    };
    let Some(jac) = jacobian(series, kind, z, r) else {
        for ((name, unit), v) in names.iter().zip(&values) {
            out.insert(
                name.to_string(),
                ParamValue {
                    ci95: None,
                    ci95_method: None,
                    stderr: None,
                    unit: unit.to_string(),
                    value: *v,
                },
            );
        }
        return out;
    };
    let k = z.len();
    let bread = (jac.transpose() * &jac).try_inverse();
    let mut meat = DMatrix::<f64>::zeros(k, k);
    let mut row = 0;
    let mut blocks = 0usize;
    for (s, run) in series.iter().zip(r) {
        let nj = s.sigma.len();
        let mut g = DVector::<f64>::zeros(k);
        let mut block = None;
        for (i, t) in s.t.iter().enumerate() {
            let b = (t / 1.0).floor() as i64;
            if block != Some(b) {
                if block.is_some() {
                    meat += &g * g.transpose();
                    blocks += 1;
                }
                g.fill(0.0);
                block = Some(b);
            }
            for j in 0..nj {
                let ri = run[i * nj + j];
                for c in 0..k {
                    g[c] += jac[(row, c)] * ri;
                }
                row += 1;
            }
        }
        if block.is_some() {
            meat += &g * g.transpose();
            blocks += 1;
        }
    }
    let cov = bread.map(|b| &b * meat * &b * (blocks as f64 / (blocks.max(2) - 1) as f64));
    let tq = t975(blocks.max(2) - 1);
    for (c, ((name, unit), v)) in names.iter().zip(&values).enumerate() {
        let se_z = cov.as_ref().map(|m| m[(c, c)].max(0.0).sqrt());
        // A rate is read through the posture's amplitude, whose own accuracy no number of
        // frames improves: in quadrature, in the log.
        let sys = if name.ends_with(".rate") {
            (1.0 + AMPLITUDE_ACCURACY).ln()
        } else {
            0.0
        };
        let ci = se_z
            .filter(|s| s.is_finite())
            .map(|s| (tq * s).hypot(sys))
            .map(|h| [v * (-h).exp(), v * h.exp()]);
        out.insert(
            name.to_string(),
            ParamValue {
                ci95: ci,
                ci95_method: ci.map(|_| crate::estimate::intervals::IntervalMethod::TimeBlocks),
                stderr: se_z.map(|s| s * v),
                unit: unit.to_string(),
                value: *v,
            },
        );
    }
    out
}

/// Each joint as gain · command(t − delay) + offset: delay scanned at 5 ms within
/// [−0.1, 0.5] s, gain and offset by least squares at each; the normalised residuals.
fn describe(series: &[Series], nj: usize) -> (Vec<JointDescription>, Vec<Vec<f64>>) {
    let delays: Vec<f64> = (-20..=100).map(|k| k as f64 * 0.005).collect();
    // Commands at every delay: [delay][run][frame][joint].
    let cmds: Vec<Vec<Vec<Vec<f64>>>> = delays
        .par_iter()
        .map(|d| {
            series
                .iter()
                .map(|s| {
                    let mut js = JointState::zeros(nj);
                    s.t.iter()
                        .map(|&t| {
                            s.gait.eval(t - d, &mut js);
                            js.phi.clone()
                        })
                        .collect()
                })
                .collect()
        })
        .collect();
    let mut out = Vec::new();
    let mut best_params = Vec::new();
    for j in 0..nj {
        let mut best = (f64::INFINITY, 0usize, 1.0, 0.0);
        for (di, c) in cmds.iter().enumerate() {
            // Weighted (1/σ²) least squares of m = g c + o.
            let (mut sw, mut sc, mut sm, mut scc, mut scm, mut smm) =
                (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
            for (s, cr) in series.iter().zip(c) {
                let w = 1.0 / (s.sigma[j] * s.sigma[j]);
                for (m, cc) in s.phi.iter().zip(cr) {
                    let (x, y) = (cc[j], m[j]);
                    sw += w;
                    sc += w * x;
                    sm += w * y;
                    scc += w * x * x;
                    scm += w * x * y;
                    smm += w * y * y;
                }
            }
            let det = sw * scc - sc * sc;
            if det.abs() < 1e-300 {
                continue;
            }
            let g = (sw * scm - sc * sm) / det;
            let o = (sm - g * sc) / sw;
            let rss =
                smm - 2.0 * g * scm - 2.0 * o * sm + g * g * scc + 2.0 * g * o * sc + o * o * sw;
            if rss < best.0 {
                best = (rss, di, g, o);
            }
        }
        best_params.push(best);
        out.push(JointDescription {
            joint: j + 1,
            gain: best.2,
            delay_ms: delays[best.1] * 1e3,
            offset_rad: best.3,
        });
    }
    let resid = series
        .iter()
        .enumerate()
        .map(|(ri, s)| {
            let mut r = Vec::with_capacity(s.t.len() * nj);
            for (fi, m) in s.phi.iter().enumerate() {
                for (j, b) in best_params.iter().enumerate() {
                    let c = cmds[b.1][ri][fi][j];
                    r.push((m[j] - (b.2 * c + b.3)) / s.sigma[j]);
                }
            }
            r
        })
        .collect();
    (out, resid)
}

/// The posture's amplitude is read to about this from the video (amplitude ratios 1.00–1.02
/// on joints that follow their commands exactly: our renders, the practice runs), as a 95 %
/// half-width: a slew rate's interval carries it.
pub const AMPLITUDE_ACCURACY: f64 = 0.02;

/// A joint's gain on its command is read to about this from the video (the posture's
/// amplitude bias: 0–2 % on the practice runs and our renders): a description outside it is
/// a finding, inside it the tracker's accuracy, however decisive its ΔBIC on a small noise.
pub const GAIN_ACCURACY: f64 = 0.05;
/// The same for a joint's mean offset \[rad\] (1°).
pub const OFFSET_ACCURACY_RAD: f64 = std::f64::consts::PI / 180.0;

/// The 95th percentile of |Δφ/Δt| over every joint and run (central differences over two
/// frames) of the angles `pick` gives \[rad/s\].
fn peak_rate(
    series: &[Series],
    nj: usize,
    pick: impl Fn(&Series, usize) -> Vec<(f64, f64)>,
) -> f64 {
    let mut rates = Vec::new();
    for s in series {
        for j in 0..nj {
            let v = pick(s, j);
            for w in v.windows(3) {
                let dt = w[2].0 - w[0].0;
                if dt > 0.0 && dt < 0.3 {
                    rates.push((wrap(w[2].1 - w[0].1) / dt).abs());
                }
            }
        }
    }
    rates.sort_by(f64::total_cmp);
    rates.get(rates.len() * 95 / 100).copied().unwrap_or(1.0)
}

/// Fewest frames with an `ok` posture for a joints stage.
pub const MIN_FRAMES: usize = 30;

/// Every run's joint data (the frames with an `ok` posture); `None` when a run has another
/// joint count.
fn series_of(runs: &[Run], nj: usize) -> Option<Vec<Series<'_>>> {
    let mut series = Vec::new();
    for r in runs {
        let Some(p) = &r.posture else { continue };
        if r.model.body.n_joints() != nj || nj == 0 {
            return None;
        }
        let fixes: Vec<_> = r.track.ok().copied().collect();
        let mut t = Vec::with_capacity(p.fixes.len());
        let mut phi = Vec::with_capacity(p.fixes.len());
        for (i, f) in &p.fixes {
            if let Some(fx) = fixes.get(*i) {
                t.push(fx.t);
                phi.push(f.clone());
            }
        }
        series.push(Series {
            gait: &r.gait,
            t,
            phi,
            sigma: p.sigma_rad.clone(),
        });
    }
    Some(series)
}

/// What the description says beyond the tracker's accuracy, joint by joint.
fn beyond_accuracy(description: &[JointDescription]) -> Vec<String> {
    let mut out = Vec::new();
    for d in description {
        let mut what = Vec::new();
        if (d.gain - 1.0).abs() > GAIN_ACCURACY {
            what.push(format!("reaches {:.0} % of its command", 100.0 * d.gain));
        }
        if d.offset_rad.abs() > OFFSET_ACCURACY_RAD {
            what.push(format!("sits {:+.1}° off it", d.offset_rad.to_degrees()));
        }
        if !what.is_empty() {
            out.push(format!(
                "joint {} {} (delay {:.0} ms)",
                d.joint,
                what.join(" and "),
                d.delay_ms
            ));
        }
    }
    out
}

/// The stage's sentence.
fn finding_of(adopted: Option<&ServoFit>, none: &ServoFit, not_in_library: &[String]) -> String {
    match (adopted, not_in_library.is_empty()) {
        (Some(a), _) => format!(
            "{} ({}), joint RMS {:.2}° → {:.2}° (ΔBIC {:.0})",
            a.model,
            a.params
                .iter()
                .map(|(k, p)| super::figures::param_text(k, p.value, p.ci95, &p.unit))
                .collect::<Vec<_>>()
                .join(", "),
            none.rms_rad.to_degrees(),
            a.rms_rad.to_degrees(),
            a.delta_bic
        ),
        (None, false) => format!(
            "not explained by the library's servo effects: {}",
            not_in_library.join("; ")
        ),
        (None, true) => format!(
            "the joints follow their commands (RMS {:.2}° from them; no servo model decisive)",
            none.rms_rad.to_degrees()
        ),
    }
}

/// The joints stage over runs with postures; `None` when they have fewer than
/// [`MIN_FRAMES`] posture frames together or different joint counts.
pub fn joint_stage(runs: &[Run]) -> Option<JointStage> {
    let nj = runs.first()?.model.body.n_joints();
    let series = series_of(runs, nj)?;
    let frames: usize = series.iter().map(|s| s.t.len()).sum();
    if frames < MIN_FRAMES {
        return None;
    }
    let noise_rad: Vec<f64> = (0..nj)
        .map(|j| {
            (series.iter().map(|s| s.sigma[j].powi(2)).sum::<f64>() / series.len() as f64).sqrt()
        })
        .collect();
    // Starts from the data: the fastest measured joint rate, the measured delay.
    let measured_peak = peak_rate(&series, nj, |s, j| {
        s.t.iter().zip(&s.phi).map(|(t, p)| (*t, p[j])).collect()
    });
    let commanded_peak = peak_rate(&series, nj, |s, j| {
        let mut js = JointState::zeros(nj);
        s.t.iter()
            .map(|&t| {
                s.gait.eval(t, &mut js);
                (t, js.phi[j])
            })
            .collect()
    });
    let (description, desc_resid) = describe(&series, nj);
    let lag0 = description.iter().map(|d| d.delay_ms * 1e-3).sum::<f64>() / nj as f64;
    let tau0 = lag0.clamp(0.01, 0.5);
    let rate0 = measured_peak.clamp(0.06, 900.0);
    let kinds = [
        (Kind::None, vec![]),
        (Kind::Lag, vec![tau0.ln()]),
        (Kind::Limit, vec![rate0.ln()]),
        (
            Kind::LimitLag,
            vec![rate0.ln(), (0.5 * tau0).max(0.005).ln()],
        ),
    ];
    // The four fits are independent (each one's simulations already run in parallel over the
    // runs; together they fill both cores between one fit's serial parts).
    let fitted: Vec<(Kind, Vec<f64>, Vec<Vec<f64>>)> = kinds
        .par_iter()
        .map(|(k, z0)| {
            let (z, r) = fit_kind(&series, *k, z0);
            (*k, z, r)
        })
        .collect();
    let n: usize = fitted[0].2.iter().map(Vec::len).sum();
    let sq = |r: &[Vec<f64>]| r.iter().flatten().map(|v| v * v).sum::<f64>();
    let rms_rad = |kind: Kind, z: &[f64]| -> f64 {
        let limit = kind.limit(z);
        let mut s2 = 0.0;
        let mut c = 0usize;
        for s in &series {
            for (m, p) in s.phi.iter().zip(response(s, limit)) {
                for j in 0..nj {
                    s2 += wrap(m[j] - p[j]).powi(2);
                    c += 1;
                }
            }
        }
        (s2 / c.max(1) as f64).sqrt()
    };
    let rss0 = sq(&fitted[0].2);
    let candidates: Vec<ServoFit> = fitted
        .par_iter()
        .map(|(kind, z, r)| {
            let rss = sq(r);
            let n_eff = (n as f64 / autocorrelation_time(r, nj)).clamp(10.0, n as f64);
            let delta_bic = bic(rss, n, kind.k(), n_eff) - bic(rss0, n, 0, n_eff);
            let params = intervals(&series, *kind, z, r);
            let limit_reached = matches!(kind, Kind::Limit | Kind::LimitLag)
                .then(|| kind.limit(z).rate < 0.95 * commanded_peak);
            ServoFit {
                model: kind.label().to_string(),
                params,
                rms_rad: rms_rad(*kind, z),
                rss,
                n,
                n_eff,
                delta_bic,
                limit_reached,
            }
        })
        .collect();
    // The best of the library: lowest ΔBIC; a slew limit only where it is reached.
    let best = candidates
        .iter()
        .enumerate()
        .skip(1)
        .filter(|(_, c)| c.limit_reached != Some(false))
        .min_by(|a, b| a.1.delta_bic.total_cmp(&b.1.delta_bic))
        .map(|(i, _)| i)
        .filter(|&i| candidates[i].delta_bic < DECISIVE_BIC);
    let reference = best.map_or(&fitted[0], |i| &fitted[i]);
    let ref_rss = sq(&reference.2);
    let desc_rss = sq(&desc_resid);
    let desc_neff = (n as f64 / autocorrelation_time(&desc_resid, nj)).clamp(10.0, n as f64);
    let description_delta_bic =
        bic(desc_rss, n, 3 * nj, desc_neff) - bic(ref_rss, n, reference.0.k(), desc_neff);
    let not_in_library = if description_delta_bic < DECISIVE_BIC {
        beyond_accuracy(&description)
    } else {
        Vec::new()
    };
    let adopted = best
        .filter(|_| not_in_library.is_empty())
        .map(|i| candidates[i].clone());
    let finding = finding_of(adopted.as_ref(), &candidates[0], &not_in_library);
    Some(JointStage {
        frames,
        noise_rad,
        candidates,
        adopted,
        description,
        description_delta_bic,
        not_in_library,
        finding,
    })
}

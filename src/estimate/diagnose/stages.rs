//! The diagnosis by stages, in the order an experimentalist works: is the body what the
//! model file says (measured from the silhouettes: [`crate::vision::link_lengths`]), do the
//! joints do what they were commanded (measured against the commands:
//! [`crate::estimate::joints`]), and only then what the water does (the effect search on the
//! path, with the body and the servos held at their measurements). Each stage's result is
//! typed and serialised as one entry of the diagnosis JSON's `stages`.

use crate::dynamics::body::Body;
use crate::estimate::joints::JointStage;
use crate::estimate::run::Run;
use crate::vision::link_lengths::BodyMeasurement;
use serde::{Deserialize, Serialize};

/// The body stage: each link's length over all runs. JSON keys are an interface.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct BodyStage {
    /// Head to tail \[m\].
    pub link_lengths_m: Vec<f64>,
    /// 95 % intervals \[m\]: the narrowest run's (the reading's resolution, which dominates,
    /// is the same in every run), widened to every run's estimate when runs disagree.
    pub link_lengths_ci95: Vec<[f64; 2]>,
    /// The model's (the model file's body with its body-changing effects) \[m\].
    pub model_link_lengths_m: Vec<f64>,
    /// Equivalent widths \[m\] (√12 × RMS distance from the axis: a rectangle's width).
    pub link_widths_m: Vec<f64>,
    /// Runs measured and frames used.
    pub runs: Vec<String>,
    pub frames: usize,
    /// Links (1 = head) whose model length lies outside its interval.
    pub differing_links: Vec<usize>,
    /// Whether the measured lengths replace the model file's for the later stages.
    pub adopted: bool,
    /// How each run was measured.
    pub method: String,
    pub finding: String,
}

/// The body a run's model simulates: the model file's with every effect that changes the
/// body (an asymmetric body's factors) applied.
pub fn effective_body(run: &Run) -> Body {
    crate::dynamics::effects::catalog::build(&run.model.body, &run.model.effects).0
}

impl BodyStage {
    /// The run's model with the measured lengths: the body its model simulates, each link's
    /// half-length replaced and its mass and inertia scaled as a uniform link's (mass ∝
    /// length, inertia ∝ length³); the effects that changed the body are then part of it and
    /// leave the effect list.
    pub fn apply(&self, run: &mut Run) {
        let mut b = effective_body(run);
        for (l, m) in b.links.iter_mut().zip(&self.link_lengths_m) {
            let f = m / (2.0 * l.half_length);
            if f.is_finite() && f > 0.0 {
                l.scale_length(f);
            }
        }
        run.model.body = b;
        run.model
            .effects
            .retain(|e| !super::BODY_EFFECTS.contains(&e.def.name));
    }
}

/// The body stage over the runs whose sidecars carry a measurement of a body like theirs.
pub fn body_stage(runs: &[Run]) -> Option<BodyStage> {
    let measured: Vec<(&Run, &BodyMeasurement)> = runs
        .iter()
        .filter_map(|r| Some((r, r.body_measured.as_ref()?)))
        .collect();
    let (first, m0) = measured.first()?;
    let n = m0.link_lengths_m.len();
    let model: Vec<f64> = effective_body(first)
        .links
        .iter()
        .map(|l| 2.0 * l.half_length)
        .collect();
    if model.len() != n {
        return None;
    }
    let mut lengths = Vec::with_capacity(n);
    let mut ci = Vec::with_capacity(n);
    let mut widths = Vec::with_capacity(n);
    for k in 0..n {
        // Inverse-variance mean (σ from each run's half-width).
        let (mut sw, mut swx) = (0.0, 0.0);
        let mut best_half = f64::INFINITY;
        let mut wsum = 0.0;
        let mut wn = 0.0;
        for (_, m) in &measured {
            let [lo, hi] = m.link_lengths_ci95[k];
            let half = 0.5 * (hi - lo);
            if !(half > 0.0 && half.is_finite()) {
                continue;
            }
            let w = 1.0 / (half * half);
            sw += w;
            swx += w * m.link_lengths_m[k];
            best_half = best_half.min(half);
            if m.link_widths_m[k].is_finite() {
                wsum += m.link_widths_m[k];
                wn += 1.0;
            }
        }
        if sw <= 0.0 {
            return None;
        }
        let mean = swx / sw;
        let spread = measured
            .iter()
            .map(|(_, m)| (m.link_lengths_m[k] - mean).abs())
            .fold(0.0f64, f64::max);
        let half = best_half.max(spread);
        lengths.push(mean);
        ci.push([mean - half, mean + half]);
        widths.push(if wn > 0.0 { wsum / wn } else { f64::NAN });
    }
    let differing_links: Vec<usize> = (0..n)
        .filter(|&k| model[k] < ci[k][0] || model[k] > ci[k][1])
        .map(|k| k + 1)
        .collect();
    let adopted = !differing_links.is_empty();
    let mm = |v: &[f64]| {
        v.iter()
            .map(|x| format!("{:.0}", 1e3 * x))
            .collect::<Vec<_>>()
            .join("/")
    };
    let halves: Vec<f64> = ci.iter().map(|c| 0.5 * (c[1] - c[0])).collect();
    let frames = measured.iter().map(|(_, m)| m.frames).sum();
    let finding = format!(
        "link lengths head to tail {} mm (95 % ± {} mm) against the model file's {} mm: {}",
        mm(&lengths),
        mm(&halves),
        mm(&model),
        if adopted {
            format!(
                "link{} {} differ{} — the measured lengths are used from here on",
                if differing_links.len() > 1 { "s" } else { "" },
                differing_links
                    .iter()
                    .map(|k| k.to_string())
                    .collect::<Vec<_>>()
                    .join(", "),
                if differing_links.len() > 1 { "" } else { "s" }
            )
        } else {
            "every model length lies inside its interval — the model file's body is kept".into()
        }
    );
    Some(BodyStage {
        link_lengths_m: lengths,
        link_lengths_ci95: ci,
        model_link_lengths_m: model,
        link_widths_m: widths,
        runs: measured.iter().map(|(r, _)| r.name.clone()).collect(),
        frames,
        differing_links,
        adopted,
        method: m0.method.clone(),
        finding,
    })
}

/// The physics stage: the effect search on the path. JSON keys are an interface.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PhysicsStage {
    /// Runs whose measured joint angles were replayed instead of their commands (the joints
    /// stage found what no servo model of the library explains).
    #[serde(default)]
    pub joints_replayed: Vec<String>,
    /// Effects not searched because an earlier stage measured them.
    pub not_searched: Vec<String>,
    /// The effects adopted (as the diagnosis' `selected`).
    pub selected: Vec<String>,
    /// The final model's fitted parameters (every adopted effect's and the baseline's, as
    /// fitted together at the last step), with 95 % intervals.
    pub params: super::ParamValues,
    pub finding: String,
}

/// One stage of the diagnosis; JSON `{"stage": "body" | "joints" | "physics", …}`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(tag = "stage", rename_all = "snake_case")]
pub enum Stage {
    Body(BodyStage),
    Joints(JointStage),
    Physics(PhysicsStage),
}

impl Stage {
    /// "body (measured): …" — the stage's line of the verdict.
    pub fn line(&self) -> String {
        match self {
            Stage::Body(b) => format!("body (measured from the video): {}", b.finding),
            Stage::Joints(j) => format!(
                "joints (measured against the commands, no fluid model): {}",
                j.finding
            ),
            Stage::Physics(p) => {
                format!("environment and fluid (fitted on the path): {}", p.finding)
            }
        }
    }
}

//! The parsed arguments (`cli`, the low level: what the user typed) turned into the library's
//! typed job configurations (the high level), after ripgrep's low-/high-level arguments: the
//! free-form values (`--effect`, `--inject`, `--init`, `--param`, the gait flags) are parsed
//! here, once, and every default a flag implies is decided by the job. An argument that cannot
//! be read is an error naming the flag (exit 1, as any other refused input).

use crate::cli::{
    BatchArgs, CalibrateArgs, CompareArgs, DiagnoseArgs, FitArgs, GaitArgs, LossArg, MethodArg,
    ProcessArgs, RenderArgs, SimulateArgs,
};
use anyhow::{Context, Result};
use eeltrack::dynamics::effects::catalog::EffectInstance;
use eeltrack::dynamics::Method;
use eeltrack::estimate::fit::Loss;
use eeltrack::jobs::batch::BatchJob;
use eeltrack::jobs::compare::CompareJob;
use eeltrack::jobs::diagnose::{DiagnoseJob, SelfTestJob};
use eeltrack::jobs::fit::{parse_params, FitJob};
use eeltrack::jobs::process::{ProcessConfigFile, ProcessRequest};
use eeltrack::jobs::render::RenderJob;
use eeltrack::jobs::simulate::{SimSetup, SimulateJob};

/// `--effect NAME[:P=V,…]` specs.
fn effects(specs: &[String]) -> Result<Vec<EffectInstance>> {
    specs
        .iter()
        .map(|s| Ok(EffectInstance::parse(s)?))
        .collect()
}

/// `--init NAME=VALUE` pairs.
fn inits(specs: &[String]) -> Result<Vec<(String, f64)>> {
    specs
        .iter()
        .map(|s| {
            let (n, v) = s
                .split_once('=')
                .with_context(|| format!("--init `{s}`: expected NAME=VALUE"))?;
            let v: f64 = v
                .trim()
                .parse()
                .with_context(|| format!("--init `{s}`: `{v}` is not a number"))?;
            Ok((n.trim().to_string(), v))
        })
        .collect()
}

/// A `--config` thresholds file, or the defaults.
fn config(path: Option<&std::path::Path>) -> Result<ProcessConfigFile> {
    Ok(match path {
        Some(p) => ProcessConfigFile::load(p)?,
        None => ProcessConfigFile::default(),
    })
}

impl ProcessArgs {
    /// The request; no video: the shipped sample with its calibration.
    pub fn request(&self) -> Result<ProcessRequest> {
        let (input, default_calib) = match &self.input {
            Some(p) => (p.clone(), None),
            None => {
                let (v, c) = eeltrack::jobs::process::sample();
                (v, Some(c))
            }
        };
        let mut cfg = config(self.config.as_deref())?;
        self.apply(&mut cfg);
        Ok(ProcessRequest {
            input,
            config: cfg,
            travel_given: self.travel.is_some(),
            run: self.run.clone(),
            calib: self.calib.clone().or(default_calib),
            output: self.output.clone(),
            overlay: self.overlay.clone(),
            fps: self.fps,
        })
    }
}

impl CompareArgs {
    pub fn job(&self) -> Result<CompareJob> {
        Ok(CompareJob {
            track: self.track.clone(),
            run: self.run.clone(),
            model: self.model.clone(),
            effects: effects(&self.effects.effect)?,
            json: self.json.clone(),
            report: self.report.clone(),
            residuals: self.residuals.clone(),
            overlay: self.overlay.clone(),
        })
    }
}

impl FitArgs {
    pub fn job(&self) -> Result<FitJob> {
        Ok(FitJob {
            params: parse_params(&self.params)?,
            init: inits(&self.init)?,
            effects: effects(&self.effects.effect)?,
            train: self.runs.iter().chain(&self.train).cloned().collect(),
            test: self.test.clone(),
            model: self.model.clone(),
            loss: match self.loss {
                LossArg::Squared => Loss::Squared,
                LossArg::Huber => Loss::Huber(self.huber_scale),
            },
            json: self.json.clone(),
            report: self.report.clone(),
        })
    }
}

impl DiagnoseArgs {
    pub fn job(&self) -> Result<DiagnoseJob> {
        let names = if self.params.is_empty() {
            vec!["mu_w".to_string()]
        } else {
            self.params.clone()
        };
        let self_test = if self.self_test {
            Some(SelfTestJob {
                repeats: self.repeats,
                inject: self
                    .inject
                    .iter()
                    .map(|s| {
                        EffectInstance::parse(s).map_err(|e| anyhow::anyhow!("--inject `{s}`: {e}"))
                    })
                    .collect::<Result<_>>()?,
            })
        } else {
            None
        };
        Ok(DiagnoseJob {
            params: parse_params(&names)?,
            runs: self.runs.clone(),
            model: self.model.clone(),
            options: eeltrack::estimate::diagnose::Options {
                max_steps: self.max_steps,
                refit: self.refit.0,
            },
            json: self.json.clone(),
            report: self.report.clone(),
            self_test,
        })
    }
}

impl BatchArgs {
    /// The batch over a folder or a manifest (not for `--merge`).
    pub fn job(&self) -> Result<BatchJob> {
        let input = self
            .input
            .as_deref()
            .context("give a folder or a manifest")?;
        BatchJob::new(
            input,
            self.out.clone(),
            self.jobs,
            self.force,
            self.shard,
            config(self.config.as_deref())?,
        )
    }
}

impl GaitArgs {
    /// The gait, model, solver and start as one setup.
    pub fn setup(&self) -> Result<SimSetup> {
        Ok(SimSetup {
            gait: self.spec(),
            model: self.model.clone(),
            drag: self.drag.map(Into::into),
            effects: effects(&self.effects.effect)?,
            method: match self.method {
                MethodArg::Dopri5 => Method::Dopri5 {
                    rtol: self.rtol,
                    atol: self.atol,
                    max_step: 0.1,
                },
                MethodArg::Rk4 => Method::Rk4 { dt: self.dt },
            },
            duration: self.duration,
            x0: self.x0,
            y0: self.y0,
            theta0: self.theta0,
            start_middle: self.start_middle,
        })
    }
}

impl SimulateArgs {
    pub fn job(&self) -> Result<SimulateJob> {
        Ok(SimulateJob {
            setup: self.gait.setup()?,
            rate: self.rate,
            output: self.output.clone(),
            plot: self.plot.clone(),
        })
    }
}

impl RenderArgs {
    pub fn job(&self) -> Result<RenderJob> {
        Ok(RenderJob {
            setup: self.gait.setup()?,
            output: self.output.clone(),
            truth: self.truth.clone(),
            calib: self.calib.clone(),
            glare: self.glare,
            drop: self.drop,
            lose: self.lose,
            noise: self.noise,
            quality: self.quality,
            seed: self.seed,
            realistic: self.realistic,
        })
    }
}

impl CalibrateArgs {
    /// The calibration job (not for `--page`): the picture goes beside the calibration.
    pub fn job(&self) -> eeltrack::jobs::calibrate::CalibrateJob {
        use eeltrack::jobs::calibrate::{default_outputs, picture_beside, CalibrateJob};
        let (output, picture) = match &self.output {
            Some(o) => (o.clone(), picture_beside(o)),
            None => default_outputs(&self.video),
        };
        CalibrateJob {
            video: self.video.clone(),
            layout: self.layout.clone(),
            output,
            picture,
            hints: self.hints.clone(),
            force: self.force,
        }
    }
}

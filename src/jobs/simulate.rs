//! `eeltrack simulate`: a gait and a model as a [`SimSetup`] (shared with `render`), the job
//! that simulates it, and its outputs: the sampled path as CSV and its figures.

use crate::dynamics::effects::catalog::EffectInstance;
use crate::dynamics::gait::{Gait, GaitSpec, SpecSource};
use crate::dynamics::{simulate, Body, DragMode, EffectSet, Method, SimConfig, SimResult, Start};
use crate::output::{atomic_write, WriteError};
use crate::report::figure::{colour, save, Figure, Outline, Series};
use crate::report::ReportError;
use plotters::style::RGBColor;
use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};

/// What a simulation is made of, as `simulate` and `render` take it: a gait, the model file
/// (default the built-in `reel2`) with its drag law overridden and effects added, the solver
/// and the start.
#[derive(Debug, Clone)]
pub struct SimSetup {
    /// The gait (a replay names its command log in `commands`).
    pub gait: GaitSpec,
    /// Model TOML (body, fluid, `[[effect]]`s); `None`: the built-in `reel2`.
    pub model: Option<PathBuf>,
    /// Overrides the model file's drag evaluation.
    pub drag: Option<DragMode>,
    /// Effects added to the model file's (`--effect`).
    pub effects: Vec<EffectInstance>,
    pub method: Method,
    /// Simulated time \[s\]; `None`: the gait's.
    pub duration: Option<f64>,
    /// Start pose: x, y \[m\] (`None`: the job's default) and heading \[rad\].
    pub x0: Option<f64>,
    pub y0: Option<f64>,
    pub theta0: f64,
    /// The start pose is the middle link's, not the observed silhouette's.
    pub start_middle: bool,
}

/// A [`SimSetup`] made ready to integrate.
pub struct Prepared {
    pub body: Body,
    pub effects: EffectSet,
    pub gait: Gait,
    pub config: SimConfig,
}

impl SimSetup {
    /// The files a simulation reads: the command log and the model file.
    pub fn inputs(&self) -> Vec<&Path> {
        self.gait
            .commands
            .iter()
            .chain(&self.model)
            .map(PathBuf::as_path)
            .collect()
    }

    /// Read the model file once, build the gait, and the solver's settings sampling at `rate`
    /// \[Hz\], starting at `default_xy` \[m\] where `x0`, `y0` are not given. A `duration`
    /// past a replay's log is refused (it would replay the log from its start again).
    pub fn prepare(&self, rate: f64, default_xy: [f64; 2]) -> anyhow::Result<Prepared> {
        let m = crate::dynamics::model::Model::load(self.model.as_deref())?;
        let mut body = m.body;
        if let Some(d) = self.drag {
            body.fluid.drag = d;
        }
        let gait = self
            .gait
            .build(Path::new(""), body.n_joints(), SpecSource::Flags)?;
        if let (Gait::Replay(r), Some(d)) = (&gait, self.duration) {
            let len = gait.duration();
            if d > len + 1e-9 {
                anyhow::bail!(
                    "{}: the command log is {len:.3} s long; --duration {d} s would replay it from its start again past its end: give --duration {len:.3} or less, or leave it out (the log's length)",
                    r.source().display()
                );
            }
        }
        let pose = [
            self.x0.unwrap_or(default_xy[0]),
            self.y0.unwrap_or(default_xy[1]),
            self.theta0,
        ];
        let config = SimConfig {
            duration: self.duration.unwrap_or_else(|| gait.duration()),
            rate,
            method: self.method,
            start: if self.start_middle {
                Start::Middle(pose)
            } else {
                Start::Observed(pose)
            },
        };
        let mut list = m.effects;
        super::add_effects(&mut list, &self.effects)?;
        let (body, effects) = crate::dynamics::effects::catalog::build(&body, &list);
        Ok(Prepared {
            body,
            effects,
            gait,
            config,
        })
    }
}

/// `eeltrack simulate`: the samples CSV and, with `plot`, the path's figures.
#[derive(Debug, Clone)]
pub struct SimulateJob {
    pub setup: SimSetup,
    /// Output samples per second \[Hz\].
    pub rate: f64,
    pub output: PathBuf,
    pub plot: Option<PathBuf>,
}

/// What a finished simulation hands back.
pub struct Simulated {
    pub result: SimResult,
    pub body: Body,
}

/// Run a [`SimulateJob`]: check its outputs, simulate, write the samples and the figures.
pub fn run_simulate(job: &SimulateJob) -> anyhow::Result<Simulated> {
    let companions: Vec<PathBuf> = job
        .plot
        .as_deref()
        .map(|p| crate::names::plot_companions(p).to_vec())
        .unwrap_or_default();
    let mut outputs = vec![
        (Some(job.output.as_path()), "-o"),
        (job.plot.as_deref(), "--plot"),
    ];
    outputs.extend(companions.iter().map(|p| (Some(p.as_path()), "--plot")));
    super::check_outputs(&outputs, &job.setup.inputs())?;
    let p = job.setup.prepare(job.rate, [0.0, 0.0])?;
    let result = simulate(&p.body, &p.effects, &p.gait, &p.config)?;
    write_samples(&job.output, &result, p.body.n_joints())?;
    if let Some(plot) = &job.plot {
        let title = format!(
            "{} gait, {} s ({})",
            job.setup.gait.name, p.config.duration, p.body.name
        );
        write_path_figure(plot, &result, &p.body, title)?;
    }
    if result.samples.is_empty() {
        anyhow::bail!("the simulation gave no samples");
    }
    Ok(Simulated {
        result,
        body: p.body,
    })
}

/// Write `t,x,y,theta,x_mid,y_mid,theta_mid,phi1..phi{N-1}` (s; m; rad), one row per sample:
/// t to the µs, the rest to 1e-9. One line buffer for the whole file (the start-up of a short
/// simulation is mostly this formatting).
pub fn write_samples(path: &Path, res: &SimResult, n_joints: usize) -> Result<(), WriteError> {
    atomic_write(path, |w| -> std::io::Result<()> {
        let mut w = std::io::BufWriter::new(w);
        let mut line = String::from("t,x,y,theta,x_mid,y_mid,theta_mid");
        for i in 1..=n_joints {
            let _ = write!(line, ",phi{i}");
        }
        line.push('\n');
        w.write_all(line.as_bytes())?;
        for s in &res.samples {
            line.clear();
            let _ = write!(line, "{:.6}", s.t);
            for v in s.obs.iter().chain(&s.mid).chain(&s.phi) {
                let _ = write!(line, ",{v:.9}");
            }
            line.push('\n');
            w.write_all(line.as_bytes())?;
        }
        w.flush()
    })
}

/// The paper's figures of a simulation: the path (silhouette centroid and middle link, the
/// body outlined every second; equal axes in m) at `path`, and beside it
/// `<stem>.heading.<ext>` (heading θ against time) and `<stem>.joints.<ext>` (each joint angle
/// against time); PNG, or SVG by the extension. Returns the files written.
pub fn write_path_figure(
    path: &Path,
    res: &SimResult,
    body: &crate::dynamics::Body,
    title: String,
) -> Result<Vec<std::path::PathBuf>, ReportError> {
    // The body every second (the samples nearest to t = 0, 1, 2, … s).
    let mut outlines = Vec::new();
    let mut next = res.samples.first().map_or(0.0, |s| s.t);
    for s in &res.samples {
        if s.t + 1e-9 >= next {
            outlines.push(Outline {
                points: crate::dynamics::observe::sample_outline(body, s)
                    .iter()
                    .map(|p| (p.x, p.y))
                    .collect(),
                color: RGBColor(110, 110, 110),
            });
            next += 1.0;
        }
    }
    let obs: Vec<(f64, f64)> = res.samples.iter().map(|s| (s.obs[0], s.obs[1])).collect();
    let mid: Vec<(f64, f64)> = res.samples.iter().map(|s| (s.mid[0], s.mid[1])).collect();
    let fig = Figure {
        title,
        x_label: "x [m]".into(),
        y_label: "y [m]".into(),
        series: vec![
            Series {
                label: "silhouette centroid (observed)".into(),
                points: obs,
                color: RGBColor(20, 60, 200),
                dashed: false,
            },
            Series {
                label: "middle link".into(),
                points: mid,
                color: RGBColor(200, 60, 20),
                dashed: true,
            },
        ],
        equal_axes: true,
        outlines,
    };
    save(&fig, path, (1000, 700))?;
    let heading = Figure::lines(
        "heading against time".into(),
        "t [s]",
        "θ [rad]",
        vec![Series {
            label: "heading θ (silhouette axis)".into(),
            points: res.samples.iter().map(|s| (s.t, s.obs[2])).collect(),
            color: RGBColor(20, 60, 200),
            dashed: false,
        }],
    );
    let n_joints = res.samples.first().map_or(0, |s| s.phi.len());
    let joints = Figure::lines(
        "joint angles against time (joint 1 at the head)".into(),
        "t [s]",
        "φ [rad]",
        (0..n_joints)
            .map(|j| Series {
                label: format!("φ{}", j + 1),
                points: res.samples.iter().map(|s| (s.t, s.phi[j])).collect(),
                color: colour(j),
                dashed: false,
            })
            .collect(),
    );
    let [hp, jp] = crate::names::plot_companions(path);
    save(&heading, &hp, (1000, 450))?;
    save(&joints, &jp, (1000, 450))?;
    Ok(vec![path.to_path_buf(), hp, jp])
}

//! Drawings on a run's own video: the ghost overlay (every frame, the simulated body over the
//! tracked robot), and the report's stills — a tracking QA frame and one frame with the bodies
//! of one or more models.

use crate::dynamics::observe::sample_outline;
use crate::dynamics::SimResult;
use crate::estimate::model::{Model, Nuisance};
use crate::estimate::run::Run;
use crate::output::{atomic_write, commit, temp_sibling};
use crate::vision::calib::Calibration;
use crate::vision::cv::{Canvas, FrameSource, VideoOut};
use nalgebra::Vector2;
use std::path::{Path, PathBuf};

/// Colours of the drawings (BGR): the tracked robot green, the models red, then cyan.
pub const TRACKED: [f64; 3] = [0.0, 220.0, 0.0];
pub const MODEL_COLOURS: [[f64; 3]; 3] = [
    [40.0, 40.0, 255.0],
    [255.0, 200.0, 0.0],
    [255.0, 0.0, 255.0],
];

/// The run's video and calibration, from its track's sidecar.
fn video_of(run: &Run) -> anyhow::Result<(PathBuf, Calibration)> {
    let Some((video, calib_path)) = &run.video else {
        return Err(anyhow::anyhow!(
            "{}: no video recorded in the track's .track.json sidecar; drawing on the video needs it",
            run.track.path.display()
        ));
    };
    let calib = Calibration::load(calib_path).map_err(anyhow::Error::from)?;
    Ok((video.clone(), calib))
}

/// A model's simulation at every frame time `k / fps`, k < `count`.
fn simulate_frames(
    run: &Run,
    model: &Model,
    n: &Nuisance,
    fps: f64,
    count: usize,
) -> anyhow::Result<(crate::dynamics::Body, SimResult)> {
    let times: Vec<f64> = (0..count).map(|i| i as f64 / fps).collect();
    Ok(crate::estimate::model::simulate_fitted(
        model,
        &run.gait,
        n,
        &times,
        crate::dynamics::Plan::Adaptive,
    )?)
}

/// Draw a simulated body (outline and centroid) at sample `k`, with its path up to `k` when
/// `trail`.
fn draw_model(
    canvas: &mut Canvas,
    calib: &Calibration,
    body: &crate::dynamics::Body,
    sim: &SimResult,
    k: usize,
    colour: [f64; 3],
    trail: bool,
) -> anyhow::Result<()> {
    let Some(s) = sim.samples.get(k) else {
        return Ok(());
    };
    if trail {
        let path: Vec<Vector2<f64>> = sim.samples[..=k]
            .iter()
            .map(|s| calib.pixel_from_pool(Vector2::new(s.obs[0], s.obs[1])))
            .collect();
        canvas.polyline(&path, false, colour, 1)?;
    }
    let px: Vec<Vector2<f64>> = sample_outline(body, s)
        .iter()
        .map(|p| calib.pixel_from_pool(*p))
        .collect();
    canvas.polyline(&px, true, colour, 1)?;
    canvas.disc(
        calib.pixel_from_pool(Vector2::new(s.obs[0], s.obs[1])),
        2.5,
        colour,
    )?;
    Ok(())
}

/// The tracked pose as an arrow along the heading (0.15 m), and the tracked path up to frame
/// `k` when `trail`.
fn draw_tracked(
    canvas: &mut Canvas,
    calib: &Calibration,
    run: &Run,
    k: usize,
    trail: bool,
) -> anyhow::Result<()> {
    if trail {
        let path: Vec<Vector2<f64>> = run
            .track
            .fixes
            .iter()
            .filter(|f| f.frame <= k)
            .map(|f| calib.pixel_from_pool(Vector2::new(f.pose[0], f.pose[1])))
            .collect();
        canvas.polyline(&path, false, TRACKED, 1)?;
    }
    if let Some(p) = run
        .track
        .fixes
        .iter()
        .find(|f| f.frame == k)
        .map(|f| f.pose)
    {
        let c = Vector2::new(p[0], p[1]);
        let tip = c + 0.15 * Vector2::new(p[2].cos(), p[2].sin());
        canvas.arrow(
            calib.pixel_from_pool(c),
            calib.pixel_from_pool(tip),
            TRACKED,
            2,
        )?;
    }
    Ok(())
}

/// The ghost overlay: every frame of the run's video with the simulated body (projected back
/// into the image through the inverse homography) beside the tracked robot.
pub fn ghost_overlay(run: &Run, model: &Model, n: &Nuisance, out: &Path) -> anyhow::Result<()> {
    let (video, calib) = video_of(run)?;
    let (mut src, info) = FrameSource::open(&video)
        .map_err(|e| anyhow::anyhow!("{}: cannot open: {e}", video.display()))?;
    let fps = if info.fps > 0.0 { info.fps } else { 15.0 };
    let count = info.frame_count.max(1);
    let (body, sim) = simulate_frames(run, model, n, fps, count)?;
    let tmp = temp_sibling(out).map_err(anyhow::Error::from)?;
    let mut w = VideoOut::create(&tmp, fps, info.width, info.height, 85)?;
    let mut k = 0;
    let result = (|| -> anyhow::Result<()> {
        while let Some(f) = src
            .next_frame()
            .map_err(|e| anyhow::anyhow!("{}: decode failed: {e}", video.display()))?
        {
            let mut canvas = Canvas::from_frame(&f.image);
            draw_model(&mut canvas, &calib, &body, &sim, k, MODEL_COLOURS[0], false)?;
            draw_tracked(&mut canvas, &calib, run, k, false)?;
            canvas.text(
                Vector2::new(8.0, 18.0),
                &format!(
                    "{}  t={:.2}s  green: tracked  red: simulated",
                    run.name,
                    k as f64 / fps
                ),
                [255.0, 255.0, 255.0],
            )?;
            w.write(&canvas.mat)?;
            k += 1;
        }
        Ok(())
    })();
    let fin = w.finish().map_err(|e| e.naming(out));
    if let Err(e) = result.and(fin.map_err(anyhow::Error::from)) {
        let _ = std::fs::remove_file(&tmp);
        return Err(e);
    }
    commit(tmp, out).map_err(anyhow::Error::from)
}

/// Frame `k` of the run's video (decoded in order up to it), with its frame rate and count.
fn frame_of(video: &Path, k: usize) -> anyhow::Result<(Canvas, f64, usize)> {
    let (mut src, info) = FrameSource::open(video)
        .map_err(|e| anyhow::anyhow!("{}: cannot open: {e}", video.display()))?;
    let fps = if info.fps > 0.0 { info.fps } else { 15.0 };
    let mut i = 0;
    while let Some(f) = src
        .next_frame()
        .map_err(|e| anyhow::anyhow!("{}: decode failed: {e}", video.display()))?
    {
        if i == k {
            return Ok((
                Canvas::from_frame(&f.image),
                fps,
                info.frame_count.max(k + 1),
            ));
        }
        i += 1;
    }
    Err(anyhow::anyhow!(
        "{}: has {i} frames, no frame {k}",
        video.display()
    ))
}

/// A caption at the top left, white with a dark shadow (readable on a bright pool floor).
fn caption(canvas: &mut Canvas, text: &str) -> anyhow::Result<()> {
    canvas.text(Vector2::new(9.0, 19.0), text, [0.0, 0.0, 0.0])?;
    canvas.text(Vector2::new(8.0, 18.0), text, [255.0, 255.0, 255.0])?;
    Ok(())
}

fn write_png(canvas: &Canvas, out: &Path) -> anyhow::Result<()> {
    let bytes = canvas.png()?;
    atomic_write(out, |w| w.write_all(&bytes)).map_err(anyhow::Error::from)
}

/// The tracking QA still: frame `k` with the tracked path up to it and the tracked pose.
pub fn qa_still(run: &Run, k: usize, out: &Path) -> anyhow::Result<()> {
    let (video, calib) = video_of(run)?;
    let (mut canvas, fps, _) = frame_of(&video, k)?;
    draw_tracked(&mut canvas, &calib, run, k, true)?;
    caption(
        &mut canvas,
        &format!(
            "{}  frame {k}  t={:.2}s  green: tracked",
            run.name,
            k as f64 / fps
        ),
    )?;
    write_png(&canvas, out)
}

/// A still of frame `k` with the simulated body and path of each model (in
/// [`MODEL_COLOURS`] order, labelled) beside the tracked robot and path.
pub fn models_still(
    run: &Run,
    models: &[(&str, &Model, &Nuisance)],
    k: usize,
    out: &Path,
) -> anyhow::Result<()> {
    let (video, calib) = video_of(run)?;
    let (mut canvas, fps, count) = frame_of(&video, k)?;
    let mut legend = vec!["green: tracked".to_string()];
    for (i, (label, model, n)) in models.iter().enumerate() {
        let colour = MODEL_COLOURS[i % MODEL_COLOURS.len()];
        let (body, sim) = simulate_frames(run, model, n, fps, count.min(k + 1))?;
        draw_model(&mut canvas, &calib, &body, &sim, k, colour, true)?;
        legend.push(format!("{}: {label}", ["red", "cyan", "magenta"][i % 3]));
    }
    draw_tracked(&mut canvas, &calib, run, k, true)?;
    caption(
        &mut canvas,
        &format!(
            "{}  t={:.2}s  {}",
            run.name,
            k as f64 / fps,
            legend.join("  ")
        ),
    )?;
    write_png(&canvas, out)
}

//! Synthetic pool videos with exact ground truth: the test bench of the vision.
//!
//! A scene is a pool seen by a tilted camera (a homography with real perspective), a deck
//! around it, reference markers on the floor, a floor texture, moving caustic ripples, a
//! lighting gradient, sensor noise, optional glare blobs and dropped frames. The robot is the
//! body outline of [`crate::dynamics::observe::body_outline`] at each frame's simulated pose,
//! mapped into the image vertex by vertex (straight edges stay straight under a homography)
//! and filled anti-aliased. OpenCV draws and encodes (MJPG). The ground truth is the outline's
//! exact moments in pool coordinates: what the tracker is meant to measure.

use crate::calib::{apply, Calibration, RefPoint};
use crate::dynamics::body::Body;
use crate::dynamics::gait::JointState;
use crate::dynamics::kinematics::{link_states, LinkState};
use crate::dynamics::observe::{body_outline, observe};
use crate::dynamics::simulate::SimResult;
use crate::output::{atomic_write, atomic_write_str, commit, temp_sibling, WriteError};
use crate::vision::cv::{self, Canvas, VideoOut};
use nalgebra::{Matrix3, Vector2};
use rayon::prelude::*;
use serde::Serialize;
use std::path::Path;
use thiserror::Error;

#[derive(Debug, Error)]
pub enum RenderError {
    #[error(transparent)]
    Write(#[from] WriteError),
    #[error("render: {0}")]
    Cv(String),
}

/// The camera and the pool.
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    /// Pool size along x and y [m].
    pub pool_m: [f64; 2],
    /// Image size [px].
    pub image_px: [i32; 2],
    /// Image positions of the pool corners (0,0), (L,0), (L,W), (0,W) [px]; a trapezoid means
    /// a tilted camera.
    pub corners_px: [[f64; 2]; 4],
    /// Reference markers (name, pool position [m]); they also make the calibration file.
    pub markers: Vec<(String, [f64; 2])>,
    /// Marker radius [m].
    pub marker_radius_m: f64,
    /// Frames per second [Hz].
    pub fps: f64,
    /// Sensor noise σ [gray levels].
    pub noise_sigma: f64,
    /// Caustic ripple amplitude [gray levels] (0: none).
    pub caustics: f64,
    /// Frames that show a glare blob.
    pub glare_frames: Vec<usize>,
    /// Frames the camera drops (the previous frame is written again, as capture cards do).
    pub dropped_frames: Vec<usize>,
    /// JPEG quality of the MJPG stream (0–100).
    pub quality: i32,
    pub seed: u64,
}

impl Default for Scene {
    /// A 3.0 m × 2.0 m pool on 640×480 at 15 fps from a tilted camera (the far side 25 %
    /// narrower), 8 markers, noise σ = 3, caustics, no glare, no drops.
    fn default() -> Self {
        let (l, w) = (3.0, 2.0);
        let mut markers = Vec::new();
        let pos = [
            (0.12, 0.12),
            (1.5, 0.10),
            (2.88, 0.12),
            (2.90, 1.0),
            (2.88, 1.88),
            (1.5, 1.90),
            (0.12, 1.88),
            (0.10, 1.0),
        ];
        for (i, (x, y)) in pos.iter().enumerate() {
            markers.push((format!("M{}", i + 1), [*x, *y]));
        }
        Scene {
            pool_m: [l, w],
            image_px: [640, 480],
            // World y points up the image (away from the camera): v decreases with y.
            corners_px: [[28.0, 462.0], [612.0, 462.0], [548.0, 40.0], [92.0, 40.0]],
            markers,
            marker_radius_m: 0.02,
            fps: 15.0,
            noise_sigma: 3.0,
            caustics: 8.0,
            glare_frames: vec![],
            dropped_frames: vec![],
            quality: 80,
            seed: 1,
        }
    }
}

impl Scene {
    /// Pool → image homography from the corners.
    pub fn image_from_pool(&self) -> Result<Matrix3<f64>, RenderError> {
        let [l, w] = self.pool_m;
        let world = [[0.0, 0.0], [l, 0.0], [l, w], [0.0, w]];
        cv::find_homography(&world, &self.corners_px, false, 1.0)
            .map(|(h, _)| h)
            .map_err(RenderError::Cv)
    }

    /// The reference points of this scene.
    pub fn reference_points(&self) -> Result<Vec<RefPoint>, RenderError> {
        let h = self.image_from_pool()?;
        Ok(self
            .markers
            .iter()
            .map(|(name, w)| {
                let p = apply(&h, Vector2::new(w[0], w[1]));
                RefPoint {
                    name: name.clone(),
                    pixel: [p.x, p.y],
                    world_m: *w,
                }
            })
            .collect())
    }

    /// The calibration file text for this scene.
    pub fn calibration_toml(&self) -> Result<String, RenderError> {
        Ok(Calibration::to_toml(&self.reference_points()?))
    }
}

/// Ground truth of one frame.
#[derive(Debug, Clone, Serialize, serde::Deserialize)]
pub struct TruthRow {
    pub frame: usize,
    /// [s]
    pub t: f64,
    /// Silhouette centroid [m] and axis towards the head [rad]: what the tracker should report.
    pub x: f64,
    pub y: f64,
    pub theta: f64,
    /// Middle link pose [m, m, rad].
    pub x_mid: f64,
    pub y_mid: f64,
    pub theta_mid: f64,
    /// Silhouette area [m²].
    pub area: f64,
    /// 1 when the frame shows glare.
    pub glare: u8,
    /// 1 when the camera dropped this frame (the video repeats the previous one).
    pub dropped: u8,
}

/// Small deterministic generator (SplitMix64) for scene randomness.
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E3779B97F4A7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58476D1CE4E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D049BB133111EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// Link states of the body for every video frame, from a simulation sampled at the video's
/// frame rate.
pub fn frames_from_simulation(body: &Body, sim: &SimResult) -> Vec<(f64, Vec<LinkState>)> {
    let n = body.n_links();
    sim.samples
        .iter()
        .map(|s| {
            let mut shape = JointState::zeros(n - 1);
            shape.phi.clone_from(&s.phi);
            let mut links = vec![LinkState::default(); n];
            link_states(body, s.mid, s.mid_rate, &shape, &mut links);
            (s.t, links)
        })
        .collect()
}

/// Gray background (deck, pool floor texture, caustics at time t, lighting gradient).
fn background(scene: &Scene, pool_from_image: &Matrix3<f64>, t: f64, phase: [f64; 4]) -> Vec<f32> {
    let [wpx, hpx] = scene.image_px;
    let [l, w] = scene.pool_m;
    let mut buf = vec![0f32; (wpx * hpx) as usize];
    buf.par_chunks_mut(wpx as usize)
        .enumerate()
        .for_each(|(v, row)| {
            for (u, px) in row.iter_mut().enumerate() {
                let p = apply(pool_from_image, Vector2::new(u as f64, v as f64));
                let light =
                    12.0 * (u as f64 / wpx as f64 - 0.5) - 8.0 * (v as f64 / hpx as f64 - 0.5);
                let value = if p.x < 0.0 || p.y < 0.0 || p.x > l || p.y > w {
                    205.0 + light
                } else {
                    // Floor: faint fixed texture plus slow moving caustic ripples (wavelength ≈ 0.3 m).
                    let tex = 2.5 * ((37.0 * p.x + phase[0]).sin() * (29.0 * p.y + phase[1]).sin());
                    let c1 = (21.0 * p.x + 13.0 * p.y + 1.3 * t + phase[2]).sin();
                    let c2 = (-11.0 * p.x + 19.0 * p.y - 0.9 * t + phase[3]).sin();
                    let caustic = scene.caustics * (0.5 * (c1 + c2)).powi(2);
                    150.0 + tex + caustic + light
                };
                *px = value as f32;
            }
        });
    buf
}

/// Render `frames` (time, link states) of `body` into `video`, with ground truth CSV and the
/// calibration file. Every output is written to a temporary file and renamed.
pub fn render(
    scene: &Scene,
    body: &Body,
    frames: &[(f64, Vec<LinkState>)],
    video: &Path,
    truth_csv: &Path,
    calib_toml: &Path,
) -> Result<Vec<TruthRow>, RenderError> {
    let h = scene.image_from_pool()?;
    let inv = h
        .try_inverse()
        .ok_or_else(|| RenderError::Cv("singular scene homography".into()))?;
    let mut rng = Rng(scene.seed);
    let phase = [
        rng.next() * 6.3,
        rng.next() * 6.3,
        rng.next() * 6.3,
        rng.next() * 6.3,
    ];
    let to_px = |p: &Vector2<f64>| apply(&h, *p);
    let [wpx, hpx] = scene.image_px;
    let tmp_video = temp_sibling(video)?;
    let mut out = VideoOut::create(&tmp_video, scene.fps, wpx, hpx, scene.quality)
        .map_err(RenderError::Cv)?;
    let mut truth = Vec::with_capacity(frames.len());
    let mut last: Option<opencv::core::Mat> = None;
    let mut prev_theta = None;
    let result = (|| -> Result<(), RenderError> {
        for (i, (t, links)) in frames.iter().enumerate() {
            let outline = body_outline(body, links);
            let (obs, m) = observe(body, links, prev_theta);
            prev_theta = Some(obs[2]);
            let m_mid = &links[body.middle()];
            let dropped = scene.dropped_frames.contains(&i) && last.is_some();
            let glare = scene.glare_frames.contains(&i);
            truth.push(TruthRow {
                frame: i,
                t: *t,
                x: obs[0],
                y: obs[1],
                theta: obs[2],
                x_mid: m_mid.pos.x,
                y_mid: m_mid.pos.y,
                theta_mid: m_mid.theta,
                area: m.area,
                glare: glare as u8,
                dropped: dropped as u8,
            });
            if dropped {
                if let Some(prev) = &last {
                    out.write(prev).map_err(RenderError::Cv)?;
                }
                continue;
            }
            let bg = background(scene, &inv, *t, phase);
            let mut canvas = Canvas::from_gray(wpx, hpx, &bg).map_err(RenderError::Cv)?;
            for (_, w) in &scene.markers {
                let c = Vector2::new(w[0], w[1]);
                let circle: Vec<_> = (0..24)
                    .map(|k| {
                        let a = k as f64 * std::f64::consts::TAU / 24.0;
                        to_px(&(c + scene.marker_radius_m * Vector2::new(a.cos(), a.sin())))
                    })
                    .collect();
                canvas
                    .fill_poly(&circle, [40.0, 40.0, 40.0])
                    .map_err(RenderError::Cv)?;
            }
            let px: Vec<_> = outline.iter().map(to_px).collect();
            canvas
                .fill_poly(&px, [58.0, 52.0, 45.0])
                .map_err(RenderError::Cv)?;
            if glare {
                // A glare spot on the water, at least 0.3 m from the robot.
                let centre = loop {
                    let c = Vector2::new(
                        0.2 + rng.next() * (scene.pool_m[0] - 0.4),
                        0.2 + rng.next() * (scene.pool_m[1] - 0.4),
                    );
                    if (c - Vector2::new(obs[0], obs[1])).norm() > 0.3 + 0.5 * body.total_length() {
                        break c;
                    }
                };
                let cp = to_px(&centre);
                let r = 10.0 + rng.next() * 14.0;
                canvas
                    .ellipse(
                        cp,
                        (r, r * (0.6 + 0.4 * rng.next())),
                        rng.next() * 180.0,
                        [250.0, 250.0, 250.0],
                    )
                    .map_err(RenderError::Cv)?;
            }
            canvas
                .add_noise(
                    scene.noise_sigma,
                    (scene.seed as i32)
                        .wrapping_mul(7919)
                        .wrapping_add(i as i32),
                )
                .map_err(RenderError::Cv)?;
            out.write(&canvas.mat).map_err(RenderError::Cv)?;
            last = Some(canvas.mat);
        }
        Ok(())
    })();
    let finished = out.finish().map_err(RenderError::Cv);
    if let Err(e) = result.and(finished) {
        let _ = std::fs::remove_file(&tmp_video);
        return Err(e);
    }
    atomic_write(truth_csv, |w| -> Result<(), csv::Error> {
        let mut wr = csv::Writer::from_writer(w);
        for r in &truth {
            wr.serialize(r)?;
        }
        wr.flush()?;
        Ok(())
    })?;
    atomic_write_str(calib_toml, &scene.calibration_toml()?)?;
    commit(&tmp_video, video)?;
    Ok(truth)
}

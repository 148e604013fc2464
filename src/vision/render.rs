//! Synthetic pool videos with exact ground truth: the test bench of the vision.
//!
//! A scene is a pool seen by a tilted camera (a homography with real perspective), a deck
//! around it, reference markers on the floor, a floor texture, moving caustic ripples, a
//! lighting gradient, sensor noise, optional glare blobs and dropped frames. The robot is the
//! body outline of [`crate::dynamics::observe::body_outline`] at each frame's simulated pose,
//! mapped into the image vertex by vertex (straight edges stay straight under a homography)
//! and filled anti-aliased. OpenCV draws and encodes (MJPG). The ground truth is the outline's
//! exact moments in pool coordinates: what the tracker is meant to measure.

use crate::dynamics::body::Body;
use crate::dynamics::gait::JointState;
use crate::dynamics::kinematics::{link_states, LinkState};
use crate::dynamics::observe::{body_outline, observe};
use crate::dynamics::simulate::SimResult;
use crate::output::{atomic_write, atomic_write_str, commit, temp_sibling, WriteError};
use crate::vision::calib::{apply, Calibration, RefPoint};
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
    Cv(#[from] super::cv::CvError),
    #[error("render: singular scene homography")]
    SingularCamera,
    #[error("render: frame {frame}: the body's outline has no area (non-finite link poses)")]
    NoOutline { frame: usize },
}

/// The camera and the pool.
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    /// Pool size along x and y \[m\].
    pub pool_m: [f64; 2],
    /// Image size \[px\].
    pub image_px: [i32; 2],
    /// Image positions of the pool corners (0,0), (L,0), (L,W), (0,W) \[px\]; a trapezoid means
    /// a tilted camera.
    pub corners_px: [[f64; 2]; 4],
    /// Reference markers (name, pool position \[m\]); they also make the calibration file.
    pub markers: Vec<(String, [f64; 2])>,
    /// Marker radius \[m\].
    pub marker_radius_m: f64,
    /// Frames per second \[Hz\].
    pub fps: f64,
    /// Sensor noise σ [gray levels].
    pub noise_sigma: f64,
    /// Caustic ripple amplitude [gray levels] (0: none).
    pub caustics: f64,
    /// Frames that show a glare blob.
    pub glare_frames: Vec<usize>,
    /// Frames the camera drops (the previous frame is written again, as capture cards do).
    pub dropped_frames: Vec<usize>,
    /// Capture slots the camera misses and the container does not record: nothing is written
    /// for them, so every later frame's number in the file is that many slots early (the
    /// truth's `frame` is the number in the file, its `t` the true capture time).
    pub lost_slots: Vec<usize>,
    /// JPEG quality of the MJPG stream (0–100).
    pub quality: i32,
    pub seed: u64,
    /// What real pool footage has and a plain render lacks (all off by default).
    pub realism: Realism,
}

/// Conditions of real pool footage, each off at its default (`Realism::pool()` switches all
/// on with values like the independent practice footage's).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Realism {
    /// Tiles of this side \[m\] with dark grout lines between them (0: none).
    pub tile_m: f64,
    /// Grout line width \[m\] and darkness [gray levels].
    pub grout_m: f64,
    pub grout_darkness: f64,
    /// Caustics as sharp bright lines of this contrast [gray levels] (0: the plain render's
    /// soft ripples of `Scene::caustics`).
    pub caustic_lines: f64,
    /// The robot's shadow on the floor: offset \[m\] and opacity (0: none).
    pub shadow_offset_m: [f64; 2],
    pub shadow_opacity: f64,
    /// Exposure time centred on the frame's time \[s\]: motion blur (0: none).
    pub exposure_s: f64,
    /// Round joint housings of this radius \[m\] (0: none); they are part of the silhouette
    /// and of the ground truth.
    pub housing_radius_m: f64,
    /// Body opacity (0: the plain render's opaque body); below 1 the floor shows through.
    pub body_opacity: f64,
    /// σ of the noise added to the calibration file's pixels, like a user's clicks \[px\].
    pub click_noise_px: f64,
    /// A dropped frame repeats the previous one re-encoded (not bit-exact), as capture
    /// pipelines that re-compress do.
    pub reencode_drops: bool,
}

impl Realism {
    /// Every condition on.
    pub fn pool() -> Realism {
        Realism {
            tile_m: 0.15,
            grout_m: 0.008,
            grout_darkness: 22.0,
            caustic_lines: 40.0,
            shadow_offset_m: [0.02, -0.015],
            shadow_opacity: 0.15,
            exposure_s: 1.0 / 30.0,
            housing_radius_m: 0.014,
            body_opacity: 0.8,
            click_noise_px: 0.3,
            reencode_drops: true,
        }
    }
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
            lost_slots: vec![],
            quality: 80,
            seed: 1,
            realism: Realism::default(),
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

    /// The calibration file text for this scene (with click noise when the realism asks).
    pub fn calibration_toml(&self) -> Result<String, RenderError> {
        let mut pts = self.reference_points()?;
        let sigma = self.realism.click_noise_px;
        if sigma > 0.0 {
            let mut rng = Rng(self.seed ^ 0xC11C);
            for p in &mut pts {
                for v in &mut p.pixel {
                    *v += sigma * rng.gauss();
                }
            }
        }
        Ok(Calibration::to_toml(&pts))
    }
}

/// Ground truth of one frame.
#[derive(Debug, Clone, Serialize, serde::Deserialize)]
pub struct TruthRow {
    pub frame: usize,
    /// \[s\]
    pub t: f64,
    /// Silhouette centroid \[m\] and axis towards the head \[rad\]: what the tracker should report.
    pub x: f64,
    pub y: f64,
    pub theta: f64,
    /// Middle link pose [m, m, rad].
    pub x_mid: f64,
    pub y_mid: f64,
    pub theta_mid: f64,
    /// Silhouette area \[m²\].
    pub area: f64,
    /// The silhouette's equivalent length along its principal axis, √(12 λ₁/A) \[m\] (the last
    /// column of the truth CSV; 0 in files written before it).
    #[serde(default)]
    pub axis_length: f64,
    /// 1 when the frame shows glare.
    pub glare: u8,
    /// 1 when the camera dropped this frame (the video repeats the previous one).
    pub dropped: u8,
    /// Joint angles φ₁…φ_{N−1}, head to tail \[rad\] (columns `phi1`… of the truth CSV).
    #[serde(skip)]
    pub phi: Vec<f64>,
}

/// Read a ground-truth CSV that [`render`] wrote, joint angles (`phi1`…) included; files
/// written before a column was added read it as its default.
pub fn read_truth_csv(path: &Path) -> Result<Vec<TruthRow>, crate::vision::track_csv::CsvError> {
    use crate::vision::track_csv::CsvError;
    let line = |line: u64, message: String| CsvError::Line {
        path: path.to_path_buf(),
        line,
        message,
    };
    let file = std::fs::File::open(path).map_err(|source| CsvError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let mut rdr = csv::Reader::from_reader(file);
    let headers = rdr.headers().map_err(|e| line(1, e.to_string()))?.clone();
    let phi_cols: Vec<usize> = (1..)
        .map_while(|j| headers.iter().position(|h| h == format!("phi{j}")))
        .collect();
    let mut rows = Vec::new();
    for (i, rec) in rdr.records().enumerate() {
        let n = i as u64 + 2;
        let rec = rec.map_err(|e| line(n, e.to_string()))?;
        let mut row: TruthRow = rec
            .deserialize(Some(&headers))
            .map_err(|e| line(n, e.to_string()))?;
        row.phi = phi_cols
            .iter()
            .map(|&k| {
                let f = rec.get(k).unwrap_or("");
                f.parse::<f64>()
                    .map_err(|_| line(n, format!("`{}` = `{f}` is not a number", &headers[k])))
            })
            .collect::<Result<_, _>>()?;
        rows.push(row);
    }
    Ok(rows)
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
    /// Standard normal (Box–Muller).
    fn gauss(&mut self) -> f64 {
        let u = self.next().max(1e-12);
        let v = self.next();
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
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
fn background(
    scene: &Scene,
    pool_from_image: &Matrix3<f64>,
    t: f64,
    phase: [f64; 4],
    mpp: &[f64],
) -> Vec<f32> {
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
                    let r = &scene.realism;
                    // Caustic lines drift three times slower than the soft ripples: real
                    // caustics change over 1–2 s (the practice footage's decorrelation time).
                    let tc = if r.caustic_lines > 0.0 { t / 3.0 } else { t };
                    let c1 = (21.0 * p.x + 13.0 * p.y + 1.3 * tc + phase[2]).sin();
                    let c2 = (-11.0 * p.x + 19.0 * p.y - 0.9 * tc + phase[3]).sin();
                    let caustic = if r.caustic_lines > 0.0 {
                        // Bright lines where the two ripples cancel: the net of real caustics.
                        r.caustic_lines * (1.0 - (0.5 * (c1 + c2)).abs()).powi(6)
                    } else {
                        scene.caustics * (0.5 * (c1 + c2)).powi(2)
                    };
                    let grout = if r.tile_m > 0.0 {
                        // Distance to the nearest grout line, anti-aliased over one pixel.
                        let px_m = mpp[(v * wpx as usize + u).min(mpp.len() - 1)];
                        let dist = |q: f64| {
                            let f = (q / r.tile_m).rem_euclid(1.0);
                            f.min(1.0 - f) * r.tile_m
                        };
                        let d = dist(p.x).min(dist(p.y));
                        let cover = ((0.5 * r.grout_m - d) / px_m + 0.5).clamp(0.0, 1.0);
                        let (i, j) = (
                            (p.x / r.tile_m).floor() as i64,
                            (p.y / r.tile_m).floor() as i64,
                        );
                        let shade = (((i * 73 + j * 151) % 7) as f64 - 3.0) * 1.5;
                        shade - r.grout_darkness * cover
                    } else {
                        0.0
                    };
                    150.0 + tex + caustic + light + grout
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
    let inv = h.try_inverse().ok_or(RenderError::SingularCamera)?;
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
    let real = scene.realism;
    // Metres per pixel at every pixel (the grout's anti-aliasing needs it).
    let mpp: Vec<f64> = if real.tile_m > 0.0 {
        (0..(wpx * hpx) as usize)
            .map(|i| {
                let (u, v) = ((i % wpx as usize) as f64, (i / wpx as usize) as f64);
                let q = inv * nalgebra::Vector3::new(u, v, 1.0);
                (inv.determinant().abs() / q.z.abs().powi(3)).sqrt()
            })
            .collect()
    } else {
        Vec::new()
    };
    // The silhouette's polygons at one instant: the outline and the joint housings [m].
    let silhouette = |links: &[LinkState]| -> Vec<Vec<Vector2<f64>>> {
        let mut polys = vec![body_outline(body, links)];
        if real.housing_radius_m > 0.0 {
            for (l, spec) in links.iter().zip(&body.links).take(links.len() - 1) {
                let joint = l.pos - spec.half_length * l.axis;
                polys.push(
                    (0..32)
                        .map(|j| {
                            let a = j as f64 * std::f64::consts::TAU / 32.0;
                            joint + real.housing_radius_m * Vector2::new(a.cos(), a.sin())
                        })
                        .collect(),
                );
            }
        }
        polys
    };
    // Link states at time `t` between frames (linear in position and angle).
    let at_time = |t: f64| -> Vec<LinkState> {
        let k = frames
            .partition_point(|f| f.0 <= t)
            .clamp(1, frames.len().max(2) - 1);
        let (a, b) = (&frames[k - 1], &frames[k.min(frames.len() - 1)]);
        let s = if b.0 > a.0 {
            ((t - a.0) / (b.0 - a.0)).clamp(0.0, 1.0)
        } else {
            0.0
        };
        a.1.iter()
            .zip(&b.1)
            .map(|(p, q)| {
                let theta = p.theta + s * (q.theta - p.theta);
                let axis = Vector2::new(theta.cos(), theta.sin());
                LinkState {
                    theta,
                    pos: p.pos + s * (q.pos - p.pos),
                    axis,
                    normal: Vector2::new(-axis.y, axis.x),
                    ..*p
                }
            })
            .collect()
    };
    let mut prev_theta = None;
    let mut in_file = 0usize;
    let result = (|| -> Result<(), RenderError> {
        for (i, (t, links)) in frames.iter().enumerate() {
            if scene.lost_slots.contains(&i) {
                continue;
            }
            let file_frame = in_file;
            in_file += 1;
            let polys = silhouette(links);
            let (mut obs, mut m) =
                observe(body, links, prev_theta).ok_or(RenderError::NoOutline { frame: i })?;
            if polys.len() > 1 {
                // Housings make the silhouette a union: its moments by fine rasterisation.
                if let Some(u) = cv::union_moments(&polys, 0.0005).map_err(RenderError::Cv)? {
                    obs = [
                        u.centroid.x,
                        u.centroid.y,
                        crate::geometry::unwrap_near(u.axis_angle(), obs[2], std::f64::consts::PI),
                    ];
                    m = u;
                }
            }
            prev_theta = Some(obs[2]);
            let m_mid = &links[body.middle()];
            let dropped = scene.dropped_frames.contains(&i) && last.is_some();
            let glare = scene.glare_frames.contains(&i);
            truth.push(TruthRow {
                frame: file_frame,
                t: *t,
                x: obs[0],
                y: obs[1],
                theta: obs[2],
                x_mid: m_mid.pos.x,
                y_mid: m_mid.pos.y,
                theta_mid: m_mid.theta,
                area: m.area,
                axis_length: m.axis_length(),
                glare: glare as u8,
                dropped: dropped as u8,
                phi: links
                    .windows(2)
                    .map(|w| crate::vision::posture::wrap(w[1].theta - w[0].theta))
                    .collect(),
            });
            if dropped {
                if let Some(prev) = &last {
                    if real.reencode_drops {
                        // Re-compressed: the same picture, not the same bytes.
                        let mut again = Canvas::from_frame(prev);
                        again
                            .add_noise(
                                0.8,
                                (scene.seed as i32)
                                    .wrapping_mul(104729)
                                    .wrapping_add(i as i32),
                            )
                            .map_err(RenderError::Cv)?;
                        out.write(&again.mat).map_err(RenderError::Cv)?;
                    } else {
                        out.write(prev).map_err(RenderError::Cv)?;
                    }
                }
                continue;
            }
            let bg = background(scene, &inv, *t, phase, &mpp);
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
            // The silhouette at the instants of the exposure (one without blur).
            let instants: Vec<Vec<Vec<Vector2<f64>>>> = if real.exposure_s > 0.0 {
                (0..5)
                    .map(|j| silhouette(&at_time(*t + (j as f64 / 4.0 - 0.5) * real.exposure_s)))
                    .collect()
            } else {
                vec![polys.clone()]
            };
            let project = |shift: Vector2<f64>| -> Vec<Vec<Vec<Vector2<f64>>>> {
                instants
                    .iter()
                    .map(|l| {
                        l.iter()
                            .map(|p| p.iter().map(|q| to_px(&(q + shift))).collect())
                            .collect()
                    })
                    .collect()
            };
            if real.shadow_opacity > 0.0 {
                let off = Vector2::new(real.shadow_offset_m[0], real.shadow_offset_m[1]);
                canvas
                    .fill_layers(&project(off), [30.0, 30.0, 30.0], real.shadow_opacity)
                    .map_err(RenderError::Cv)?;
            }
            let opacity = if real.body_opacity > 0.0 {
                real.body_opacity
            } else {
                1.0
            };
            canvas
                .fill_layers(&project(Vector2::zeros()), [58.0, 52.0, 45.0], opacity)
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
    let finished = out.finish().map_err(|e| RenderError::Cv(e.naming(video)));
    if let Err(e) = result.and(finished) {
        let _ = std::fs::remove_file(&tmp_video);
        return Err(e);
    }
    atomic_write(truth_csv, |w| -> Result<(), csv::Error> {
        let mut wr = csv::Writer::from_writer(w);
        let n_joints = body.n_joints();
        let mut header: Vec<String> = [
            "frame",
            "t",
            "x",
            "y",
            "theta",
            "x_mid",
            "y_mid",
            "theta_mid",
            "area",
            "glare",
            "dropped",
        ]
        .map(String::from)
        .to_vec();
        header.extend((1..=n_joints).map(|j| format!("phi{j}")));
        header.push("axis_length".into());
        wr.write_record(&header)?;
        for r in &truth {
            let mut rec = vec![
                r.frame.to_string(),
                r.t.to_string(),
                r.x.to_string(),
                r.y.to_string(),
                r.theta.to_string(),
                r.x_mid.to_string(),
                r.y_mid.to_string(),
                r.theta_mid.to_string(),
                r.area.to_string(),
                r.glare.to_string(),
                r.dropped.to_string(),
            ];
            rec.extend(r.phi.iter().map(|p| p.to_string()));
            rec.push(r.axis_length.to_string());
            wr.write_record(&rec)?;
        }
        wr.flush()?;
        Ok(())
    })?;
    atomic_write_str(calib_toml, &scene.calibration_toml()?)?;
    commit(tmp_video, video)?;
    Ok(truth)
}

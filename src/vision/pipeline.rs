//! The per-video pipeline: decode (sequential) → detect (parallel, rayon) → track → rows.
//!
//! Decoding runs on its own thread and hands frames through a bounded channel to rayon's
//! workers, which run the edge/blob stage with OpenCV single-threaded and map every outline
//! into the pool through the homography. Dropped frames are found while decoding: a frame
//! identical to the previous one pixel for pixel (capture pipelines repeat the last frame
//! when they drop one), a gap in the container's timestamps, or a gap in an image folder's
//! numbering.

use super::cv::{self, EdgeParams, FrameSource, SourceError, SourceInfo};
use super::track::{Candidate, FrameObs};
use crate::calib::{apply, CalibError, Calibration};
use crate::geometry::polygon_moments;
use crate::output::WriteError;
use rayon::prelude::*;
use std::path::{Path, PathBuf};
use thiserror::Error;

#[derive(Debug, Error)]
pub enum VisionError {
    #[error("{}: no such file or folder; check the path", path.display())]
    NotFound { path: PathBuf },
    #[error("{}: cannot open as a video: {message}", path.display())]
    NotVideo { path: PathBuf, message: String },
    #[error("{}: the video has no frames", path.display())]
    NoFrames { path: PathBuf },
    #[error("{}: truncated: the container announces {announced} frames but only {decoded} decode; re-copy or re-export the file", path.display())]
    Truncated {
        path: PathBuf,
        announced: usize,
        decoded: usize,
    },
    #[error("{}: frame {frame}: {message}", path.display())]
    Frame {
        path: PathBuf,
        frame: usize,
        message: String,
    },
    #[error("{}: no frame rate in the container; pass --fps", path.display())]
    NoFps { path: PathBuf },
    #[error(transparent)]
    Calib(#[from] CalibError),
    #[error(transparent)]
    Write(#[from] WriteError),
    #[error("{0}")]
    Other(String),
}

/// Settings of decoding and detection.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct DetectConfig {
    pub edges: EdgeParams,
    /// Frame rate to use when the source has none (image folders) or to override it [Hz].
    pub fps: Option<f64>,
    /// Keep every candidate's image outline (the QA overlay needs them).
    pub keep_contours: bool,
    /// Detector threads (default: one per core).
    pub workers: Option<usize>,
    /// The tracker's absolute gates (area [m²], elongation): only blobs near them are refined.
    pub min_area_m2: f64,
    pub max_area_m2: f64,
    pub min_elongation: f64,
}

/// Everything decoding and detection found.
#[derive(Debug, Clone)]
pub struct Detections {
    pub info: SourceInfo,
    /// Frame rate used for time stamps [Hz].
    pub fps: f64,
    pub frames: Vec<FrameObs>,
    /// Frame numbers found dropped, with why.
    pub dropped: Vec<(usize, String)>,
    /// The frame number given to each decoded frame, in decode order.
    pub decoded_numbers: Vec<usize>,
}

enum Item {
    Frame {
        frame: usize,
        t: f64,
        image: opencv::core::Mat,
    },
    Lost {
        frame: usize,
        t: f64,
        why: String,
    },
}

/// 64-bit fingerprint of a frame's pixels (FNV-style, four independent lanes over 8-byte
/// words so that it runs at memory speed). Equal fingerprints of consecutive frames mean a
/// repeated frame; two different frames collide with probability ~2⁻⁶⁴.
fn fingerprint(bytes: &[u8]) -> u64 {
    const P: u64 = 0x100000001b3;
    let mut lanes = [
        0xcbf29ce484222325u64,
        0x84222325cbf29ce4,
        0x9e3779b97f4a7c15,
        0xbf58476d1ce4e5b9,
    ];
    let mut chunks = bytes.chunks_exact(32);
    for c in &mut chunks {
        for (k, lane) in lanes.iter_mut().enumerate() {
            let o = 8 * k;
            let w = u64::from_le_bytes([
                c[o],
                c[o + 1],
                c[o + 2],
                c[o + 3],
                c[o + 4],
                c[o + 5],
                c[o + 6],
                c[o + 7],
            ]);
            *lane = (*lane ^ w).wrapping_mul(P).rotate_left(29);
        }
    }
    let mut h = lanes
        .iter()
        .fold(0u64, |h, l| (h ^ l).wrapping_mul(P).rotate_left(17));
    for &b in chunks.remainder() {
        h = (h ^ b as u64).wrapping_mul(P);
    }
    h
}

fn source_error(path: &Path, e: SourceError) -> VisionError {
    match e {
        SourceError::NotFound => VisionError::NotFound {
            path: path.to_path_buf(),
        },
        SourceError::CannotOpen(message) => VisionError::NotVideo {
            path: path.to_path_buf(),
            message,
        },
        SourceError::Empty => VisionError::NoFrames {
            path: path.to_path_buf(),
        },
        SourceError::Decode { frame, message } => VisionError::Frame {
            path: path.to_path_buf(),
            frame,
            message,
        },
    }
}

/// Open a source and read its properties (cheap; used to fail early).
pub fn probe(path: &Path) -> Result<SourceInfo, VisionError> {
    FrameSource::open(path)
        .map(|(_, info)| info)
        .map_err(|e| source_error(path, e))
}

/// Detect blob candidates in every frame of `path`, in pool coordinates.
pub fn detect(
    path: &Path,
    calib: &Calibration,
    cfg: &DetectConfig,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<Detections, VisionError> {
    let (mut source, info) = FrameSource::open(path).map_err(|e| source_error(path, e))?;
    let is_folder = matches!(source, FrameSource::Images { .. });
    let fps = match cfg.fps {
        Some(f) => f,
        None if info.fps > 0.0 => info.fps,
        None => {
            return Err(VisionError::NoFps {
                path: path.to_path_buf(),
            })
        }
    };
    let (tx, rx) = std::sync::mpsc::sync_channel::<Item>(32);
    let mut dropped: Vec<(usize, String)> = Vec::new();
    let mut decoded_numbers: Vec<usize> = Vec::new();
    type DecoderOut = (usize, Vec<(usize, String)>, Vec<usize>);
    let decoded = std::thread::scope(|scope| -> Result<(usize, Vec<FrameObs>), VisionError> {
        let decoder = scope.spawn(|| -> Result<DecoderOut, VisionError> {
            let mut drops = Vec::new();
            let mut numbers = Vec::new();
            let mut expected = 0usize; // next frame number
            let mut count = 0usize;
            let mut last_t: Option<f64> = None;
            while let Some(f) = source.next_frame().map_err(|e| source_error(path, e))? {
                count += 1;
                // Frame number: from the folder's numbering, the container's clock, or order.
                let number = if is_folder {
                    f.index
                } else {
                    match f.timestamp {
                        Some(ts) if cfg.fps.is_none() && last_t.is_some_and(|l| ts > l) => {
                            (ts * fps).round() as usize
                        }
                        _ => expected,
                    }
                };
                let number = number.max(expected);
                for gap in expected..number {
                    let why = "dropped (gap in the frame sequence)".to_string();
                    drops.push((gap, why.clone()));
                    if tx
                        .send(Item::Lost {
                            frame: gap,
                            t: gap as f64 / fps,
                            why,
                        })
                        .is_err()
                    {
                        return Ok((count, drops, numbers));
                    }
                }
                numbers.push(number);
                let t = number as f64 / fps;
                last_t = f.timestamp.or(Some(t));
                expected = number + 1;
                let item = Item::Frame {
                    frame: number,
                    t,
                    image: f.image,
                };
                if tx.send(item).is_err() {
                    break;
                }
            }
            drop(tx);
            Ok((count, drops, numbers))
        });
        // (observation, fingerprint of the decoded pixels; None for frames never decoded)
        type Obs = Result<(FrameObs, Option<u64>), VisionError>;
        // One detector per core: decoding itself is partly multi-threaded (FFmpeg), and the
        // detectors fill what it leaves (measured: 2 workers beat 1 on 2 cores by ~10 %).
        let workers = cfg.workers.unwrap_or_else(|| {
            std::thread::available_parallelism()
                .map_or(1, |n| n.get().saturating_sub(1))
                .max(1)
        });
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(workers)
            .build()
            .map_err(|e| VisionError::Other(format!("cannot start the detector threads: {e}")))?;
        let mut obs: Vec<Obs> = pool.install(|| {
            rx.into_iter()
                .par_bridge()
                .map(|item| {
                    let r = match item {
                        Item::Lost { frame, t, why } => Ok((
                            FrameObs {
                                frame,
                                t,
                                lost: Some(why),
                                candidates: vec![],
                            },
                            None,
                        )),
                        Item::Frame { frame, t, image } => {
                            let fp = cv::pixels(&image).map(fingerprint);
                            detect_frame(&image, calib, cfg)
                                .map(|candidates| {
                                    let f = FrameObs {
                                        frame,
                                        t,
                                        lost: None,
                                        candidates,
                                    };
                                    (f, fp)
                                })
                                .map_err(|message| VisionError::Frame {
                                    path: path.to_path_buf(),
                                    frame,
                                    message,
                                })
                        }
                    };
                    progress(1);
                    r
                })
                .collect()
        });
        let (count, drops, numbers) = decoder
            .join()
            .map_err(|_| VisionError::Other("the decoder thread panicked".into()))??;
        dropped = drops;
        decoded_numbers = numbers;
        obs.sort_by_key(|r| r.as_ref().map(|f| f.0.frame).unwrap_or(0));
        let mut frames = Vec::with_capacity(obs.len());
        let mut last_fp: Option<u64> = None;
        for o in obs {
            let (mut f, fp) = o?;
            // A frame identical to the previous decoded one is a repeat: the camera dropped it.
            if fp.is_some() && fp == last_fp {
                let why = "dropped (repeats the previous frame)".to_string();
                dropped.push((f.frame, why.clone()));
                f.lost = Some(why);
                f.candidates.clear();
            }
            if fp.is_some() {
                last_fp = fp;
            }
            frames.push(f);
        }
        Ok((count, frames))
    })?;
    let (count, mut frames) = decoded;
    if count == 0 {
        return Err(VisionError::NoFrames {
            path: path.to_path_buf(),
        });
    }
    if !is_folder && info.frame_count > 0 && count < info.frame_count {
        return Err(VisionError::Truncated {
            path: path.to_path_buf(),
            announced: info.frame_count,
            decoded: count,
        });
    }
    frames.sort_by_key(|f| f.frame);
    dropped.sort();
    Ok(Detections {
        info,
        fps,
        frames,
        dropped,
        decoded_numbers,
    })
}

/// Blobs of one frame as candidates with world moments.
pub fn detect_frame(
    image: &opencv::core::Mat,
    calib: &Calibration,
    cfg: &DetectConfig,
) -> Result<Vec<Candidate>, String> {
    let (gray, contours) = cv::blob_contours(image, &cfg.edges)?;
    let mut out = Vec::with_capacity(contours.len());
    for c in contours {
        // Moments of the silhouette in pool coordinates: map the outline, not the centroid
        // (the image centroid mapped through a perspective homography is biased); then refine
        // them from the gray levels when the blob stands out from its surroundings.
        let world: Vec<_> = c
            .iter()
            .map(|p| apply(&calib.pool_from_image, *p))
            .collect();
        let Some(outline) = polygon_moments(&world) else {
            continue;
        };
        // Only blobs that pass the robot's absolute gates are worth refining (the pool's own
        // outline, markers and glare are not).
        let plausible = outline.area >= 0.5 * cfg.min_area_m2
            && outline.area <= 2.0 * cfg.max_area_m2
            && outline.elongation() >= 0.7 * cfg.min_elongation;
        let refined = if cfg.edges.subpixel && plausible {
            cv::refine_moments(&gray, &c, &calib.pool_from_image)?
        } else {
            None
        };
        // The refinement fills the outline; when the edge ring was broken (a gap closing did
        // not bridge) the outline encloses only the edge pixels and its fill is wrong. A closed
        // ring's outline is ~10–20 % larger than the true silhouette: anything far from that
        // keeps the outline's moments, which the tracker's area gate then refuses.
        let refined = refined.filter(|r| {
            let ratio = outline.area / r.area;
            (0.8..1.6).contains(&ratio)
        });
        out.push(Candidate {
            moments: refined.unwrap_or(outline),
            contour_px: if cfg.keep_contours { c } else { Vec::new() },
        });
    }
    Ok(out)
}

//! The per-video pipeline: decode (sequential) → detect (parallel, rayon) → track → rows.
//!
//! Decoding runs on its own thread and hands frames through a bounded channel to rayon's
//! workers, which run the edge/blob stage with OpenCV single-threaded and map every outline
//! into the pool through the homography. Dropped frames are found while decoding: a frame
//! identical to the previous one pixel for pixel (capture pipelines repeat the last frame
//! when they drop one), a gap in the container's timestamps, or a gap in an image folder's
//! numbering.

use super::cv::{self, DetectorKind, EdgeParams, FrameSource, SourceError, SourceInfo};
use super::detect;
use super::track::{Candidate, FrameObs};
use crate::geometry::polygon_moments;
use crate::output::WriteError;
use crate::vision::calib::{apply, CalibError, Calibration};
use nalgebra::Vector2;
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
    #[error("{}: decoding stopped after {decoded} of the {announced} frames the container announces: the file is truncated (cut off) or damaged there, and this codec's decoder does not resume past it (a Motion-JPEG AVI skips a damaged frame and goes on); re-copy or re-export the file, or keep its first {decoded} frames (`ffmpeg -i IN -frames:v {decoded} -c copy OUT`)", path.display())]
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
    /// OpenCV failed on one frame.
    #[error("{}: frame {frame}: {source}", path.display())]
    FrameCv {
        path: PathBuf,
        frame: usize,
        source: cv::CvError,
    },
    #[error("{}: no plausible frame rate in the container (it says {fps} Hz); pass --fps", path.display())]
    NoFps { path: PathBuf, fps: f64 },
    #[error(transparent)]
    Calib(#[from] CalibError),
    #[error(transparent)]
    Write(#[from] WriteError),
    /// Drawing or writing the QA overlay video failed.
    #[error("{}: overlay: {source}", path.display())]
    Overlay { path: PathBuf, source: cv::CvError },
    /// A process config file that cannot be read or parsed.
    #[error("{}: {message}", path.display())]
    Config { path: PathBuf, message: String },
    /// A threshold outside its range.
    #[error("{0}")]
    Limit(#[from] crate::limits::LimitError),
    /// Thresholds that contradict each other.
    #[error("{0}")]
    Settings(String),
    #[error("{0}")]
    Other(String),
}

/// Settings of decoding and detection.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct DetectConfig {
    pub edges: EdgeParams,
    /// Frame rate to use when the source has none (image folders) or to override it \[Hz\].
    pub fps: Option<f64>,
    /// Keep every candidate's image outline (the QA overlay needs them).
    pub keep_contours: bool,
    /// Detector threads (default: one per core).
    pub workers: Option<usize>,
    /// The tracker's absolute gates (area \[m²\], elongation): only blobs near them are refined.
    pub min_area_m2: f64,
    pub max_area_m2: f64,
    pub min_elongation: f64,
    /// What the robot looks like (from the model): its size sets the kernels and the gates.
    pub body: BodyPrior,
}

/// The robot's size as the camera sees it from above, from the model's links.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct BodyPrior {
    /// Widest link \[m\].
    pub width_m: f64,
    /// Sum of the links' lengths \[m\].
    pub length_m: f64,
    /// Σ length × width of the links \[m²\]: the straight body's silhouette.
    pub area_m2: f64,
    /// Each link's length, head to tail \[m\]: the chain the posture stage fits.
    pub link_lengths_m: Vec<f64>,
}

impl BodyPrior {
    pub fn of(body: &crate::dynamics::Body) -> BodyPrior {
        BodyPrior {
            width_m: body.links.iter().map(|l| l.width).fold(0.0, f64::max),
            length_m: body.total_length(),
            area_m2: body
                .links
                .iter()
                .map(|l| 2.0 * l.half_length * l.width)
                .sum(),
            link_lengths_m: body.links.iter().map(|l| 2.0 * l.half_length).collect(),
        }
    }
}

/// Everything decoding and detection found.
#[derive(Debug, Clone)]
pub struct Detections {
    pub info: SourceInfo,
    /// Frame rate used for time stamps \[Hz\].
    pub fps: f64,
    pub frames: Vec<FrameObs>,
    /// Frame numbers found dropped, with why.
    pub dropped: Vec<(usize, String)>,
    /// The frame number given to each decoded frame, in decode order.
    pub decoded_numbers: Vec<usize>,
}

enum Item {
    /// A frame read: decoded, or (a Motion-JPEG frame) to be decoded by the first stage.
    Frame {
        frame: usize,
        t: f64,
        read: cv::Frame,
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
///
/// Frames are read on one thread and handed over in order (a Motion-JPEG frame still
/// compressed); the main thread cuts them into batches. Each batch's frames go through the
/// first stage in parallel (decoding, then the background detector's coarse stage or the
/// whole edge pipeline); with the background detector, a frame's fine stage runs once the
/// `half_window` frames after it have had their coarse stage, in parallel beside the next
/// batch's first stage, and frames leave the window when no later frame needs them. Memory is
/// bounded by two batches plus twice the half window, whatever the video's length.
pub fn detect(
    path: &Path,
    calib: &Calibration,
    cfg: &DetectConfig,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<Detections, VisionError> {
    let (mut source, info) = FrameSource::open_luma(path).map_err(|e| source_error(path, e))?;
    let is_folder = matches!(source, FrameSource::Images { .. });
    calib.check_image(info.width, info.height)?;
    let fps = match cfg.fps {
        Some(f) => f,
        None if (crate::limits::MIN_FPS..=crate::limits::MAX_FPS).contains(&info.fps) => info.fps,
        None => {
            return Err(VisionError::NoFps {
                path: path.to_path_buf(),
                fps: info.fps,
            })
        }
    };
    let background = match cfg.edges.detector {
        DetectorKind::Background => Some(BackgroundSetup::new(calib, cfg, &info)?),
        DetectorKind::Edges => None,
    };
    let (tx, rx) = std::sync::mpsc::sync_channel::<Item>(48);
    // Decoded images go back to the decoder once the first stage is done with them, and
    // finished coarse frames back to the first stage: buffers are reused, not reallocated.
    let (recycle_tx, recycle_rx) = std::sync::mpsc::channel::<opencv::core::Mat>();
    let spare: std::sync::Mutex<Vec<cv::CoarseFrame>> = std::sync::Mutex::new(Vec::new());
    type DecoderOut = (usize, Vec<(usize, String)>, Vec<usize>);
    let workers = cfg.workers.unwrap_or_else(|| {
        std::thread::available_parallelism()
            .map_or(1, |n| n.get())
            .max(1)
    });
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(workers)
        .build()
        .map_err(|e| VisionError::Other(format!("cannot start the detector threads: {e}")))?;
    let half_window = background.as_ref().map_or(0, |_| {
        (cfg.edges.background_half_window_s * fps).round().max(2.0) as usize
    });
    let decoded = std::thread::scope(
        |scope| -> Result<(DecoderOut, Vec<FrameObs>), VisionError> {
            let decoder = scope.spawn(move || -> Result<DecoderOut, VisionError> {
                let mut drops = Vec::new();
                let mut numbers = Vec::new();
                let mut expected = 0usize; // next frame number
                let mut count = 0usize;
                let mut last_t: Option<f64> = None;
                while let Some(mut f) = source
                    .next_frame_deferred(recycle_rx.try_recv().unwrap_or_default())
                    .map_err(|e| source_error(path, e))?
                {
                    count += 1;
                    // One video, one frame size (a deferred frame's is checked once decoded).
                    check_size(&f, (info.width, info.height), path)?;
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
                    let item = match f.damaged.take() {
                        Some(why) => Item::Lost {
                            frame: number,
                            t,
                            why: undecodable(&why),
                        },
                        None => Item::Frame {
                            frame: number,
                            t,
                            read: f,
                        },
                    };
                    if tx.send(item).is_err() {
                        break;
                    }
                }
                drop(tx);
                Ok((count, drops, numbers))
            });
            let mut out: Vec<FrameObs> = Vec::new();
            let consumed = (|| -> Result<(), VisionError> {
                let mut window: std::collections::VecDeque<Staged> =
                    std::collections::VecDeque::new();
                // Index (in `window`) of the first frame whose fine stage has not run.
                let mut next_fine = 0usize;
                let mut last_fp: Option<u64> = None;
                // Recent mean absolute differences between consecutive decoded frames [gray levels].
                let mut diffs: Vec<f64> = Vec::new();
                let mut batch: Vec<Item> = Vec::with_capacity(BATCH);
                let mut rx_iter = rx.into_iter();
                // The fine stage of the frames `range` of `window`, in parallel.
                let fine = |window: &std::collections::VecDeque<Staged>,
                            range: std::ops::Range<usize>|
                 -> Vec<Result<FrameObs, VisionError>> {
                    if range.is_empty() {
                        return Vec::new();
                    }
                    let frames: Vec<&Staged> = window.iter().collect();
                    range
                        .into_par_iter()
                        .map(|i| {
                            let r = second_stage(
                                &frames,
                                i,
                                half_window,
                                path,
                                calib,
                                cfg,
                                background.as_ref(),
                            );
                            progress(1);
                            r
                        })
                        .collect()
                };
                loop {
                    batch.clear();
                    for item in rx_iter.by_ref() {
                        batch.push(item);
                        if batch.len() == BATCH {
                            break;
                        }
                    }
                    let finished = batch.len() < BATCH;
                    // The first stage of this batch, in parallel, beside the fine stage of the
                    // frames whose window the frames before it complete: no worker waits for
                    // the other stage.
                    let ready_end = window.len().saturating_sub(half_window);
                    let (staged, done): (Vec<Result<StagedItem, VisionError>>, _) =
                        pool.install(|| {
                            rayon::join(
                                || {
                                    std::mem::take(&mut batch)
                                        .into_par_iter()
                                        .map(|item| {
                                            first_stage(
                                                item,
                                                (info.width, info.height),
                                                path,
                                                calib,
                                                cfg,
                                                background.as_ref(),
                                                &recycle_tx,
                                                &spare,
                                            )
                                        })
                                        .collect()
                                },
                                || fine(&window, next_fine..ready_end),
                            )
                        });
                    for d in done {
                        out.push(d?);
                    }
                    next_fine = next_fine.max(ready_end);
                    // Each frame's mean difference from the frame before it (the window's last
                    // for the batch's first), in parallel: the loop below only compares them.
                    let differences: Vec<Option<f64>> = {
                        let mut prev: Option<Option<&[u8]>> = window
                            .back()
                            .map(|b| b.coarse.as_ref().map(|c| &c.gray[..]));
                        let mut pairs: Vec<(usize, &[u8], &[u8])> = Vec::new();
                        for (i, st) in staged.iter().enumerate() {
                            if let Ok(StagedItem::Frame(f)) = st {
                                let cur = f.coarse.as_ref().map(|c| &c.gray[..]);
                                if let (Some(c), Some(Some(p))) = (cur, prev) {
                                    pairs.push((i, c, p));
                                }
                                prev = Some(cur);
                            }
                        }
                        let mut d = vec![None; staged.len()];
                        let found: Vec<(usize, f64)> = pool.install(|| {
                            pairs
                                .par_iter()
                                .map(|&(i, c, p)| (i, mean_abs_difference(c, p)))
                                .collect()
                        });
                        for (i, v) in found {
                            d[i] = Some(v);
                        }
                        d
                    };
                    for (st, difference) in staged.into_iter().zip(differences) {
                        match st? {
                            StagedItem::Lost(obs) => {
                                progress(1);
                                out.push(obs);
                            }
                            StagedItem::Frame(mut f) => {
                                // A frame identical to the previous decoded one is a repeat: the
                                // camera dropped it.
                                if f.fingerprint.is_some() && f.fingerprint == last_fp {
                                    f.repeat = true;
                                }
                                // A re-compressed repeat is not bit-exact, but it differs from
                                // the previous frame far less than consecutive frames do
                                // (noise, caustics and the robot all move between two
                                // captures): below half the running median difference.
                                if let Some(d) = difference {
                                    if diffs.len() >= 8 {
                                        let mut sorted = diffs.clone();
                                        sorted.sort_by(f64::total_cmp);
                                        if d < 0.5 * sorted[sorted.len() / 2] {
                                            f.repeat = true;
                                        }
                                    }
                                    if !f.repeat {
                                        diffs.push(d);
                                        if diffs.len() > 64 {
                                            diffs.remove(0);
                                        }
                                    }
                                }
                                if f.fingerprint.is_some() {
                                    last_fp = f.fingerprint;
                                }
                                window.push_back(f);
                            }
                        }
                    }
                    // The last frames: their windows are as complete as they will be.
                    if finished {
                        let end = window.len();
                        for d in pool.install(|| fine(&window, next_fine..end)) {
                            out.push(d?);
                        }
                        break;
                    }
                    // Frames no later frame's window reaches.
                    let keep_from = next_fine.saturating_sub(half_window);
                    for _ in 0..keep_from {
                        window.pop_front();
                    }
                    next_fine -= keep_from;
                }
                Ok(())
            })();
            // The receiver is gone with the closure: a decoder still sending stops.
            let dec = decoder
                .join()
                .map_err(|_| VisionError::Other("the decoder thread panicked".into()))?;
            consumed?;
            Ok((dec?, out))
        },
    )?;
    let ((count, mut dropped, decoded_numbers), mut frames) = decoded;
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
    for f in &frames {
        if f.lost.as_deref() == Some(REPEAT) {
            dropped.push((f.frame, REPEAT.to_string()));
        }
    }
    frames.sort_by_key(|f| f.frame);
    dropped.sort();
    for c in frames.iter_mut().flat_map(|f| f.candidates.iter_mut()) {
        c.outside_region = !calib.in_region(c.moments.centroid);
    }
    Ok(Detections {
        info,
        fps,
        frames,
        dropped,
        decoded_numbers,
    })
}

/// Mean absolute difference of two gray images of one size \[gray levels\].
fn mean_abs_difference(a: &[u8], b: &[u8]) -> f64 {
    if a.len() != b.len() || a.is_empty() {
        return f64::INFINITY;
    }
    // Blocks whose sum fits a u32 (4096 × 255), each summed in SIMD lanes by the compiler.
    let sum: u64 = a
        .chunks(4096)
        .zip(b.chunks(4096))
        .map(|(x, y)| {
            x.iter()
                .zip(y)
                .map(|(p, q)| p.abs_diff(*q) as u32)
                .sum::<u32>() as u64
        })
        .sum();
    sum as f64 / a.len() as f64
}

/// Frames per batch of the first stage.
const BATCH: usize = 32;
const REPEAT: &str = "dropped (repeats the previous frame)";

/// A frame after the first stage.
struct Staged {
    frame: usize,
    t: f64,
    fingerprint: Option<u64>,
    repeat: bool,
    /// Background detector: the coarse frame.
    coarse: Option<cv::CoarseFrame>,
    /// Edge detector: the finished candidates.
    candidates: Vec<Candidate>,
}

enum StagedItem {
    Lost(FrameObs),
    Frame(Staged),
}

thread_local! {
    static SCRATCH: std::cell::RefCell<(cv::Scratch, detect::FineScratch)> =
        std::cell::RefCell::new(Default::default());
}

/// A frame that could not be decoded: lost, with why.
fn undecodable(why: &str) -> String {
    format!("undecodable frame ({why})")
}

/// One video, one frame size: a frame of another size would be mapped through a calibration
/// made for the first. A frame not decoded yet passes.
fn check_size(f: &cv::Frame, video: (i32, i32), path: &Path) -> Result<(), VisionError> {
    match f.size() {
        Some((w, h)) if (w, h) != video => Err(VisionError::Frame {
            path: path.to_path_buf(),
            frame: f.index,
            message: format!(
                "the frame is {w}×{h} px, but the video's frames are {}×{} px; a video must keep one frame size (cut it where the size changes and calibrate each part)",
                video.0, video.1
            ),
        }),
        _ => Ok(()),
    }
}

/// The first stage of one item: a Motion-JPEG frame decoded, then the background detector's
/// coarse stage or the whole edge pipeline.
#[allow(clippy::too_many_arguments)]
fn first_stage(
    item: Item,
    video: (i32, i32),
    path: &Path,
    calib: &Calibration,
    cfg: &DetectConfig,
    bg: Option<&BackgroundSetup>,
    recycle: &std::sync::mpsc::Sender<opencv::core::Mat>,
    spare: &std::sync::Mutex<Vec<cv::CoarseFrame>>,
) -> Result<StagedItem, VisionError> {
    match item {
        Item::Lost { frame, t, why } => Ok(StagedItem::Lost(FrameObs {
            frame,
            t,
            lost: Some(why),
            candidates: vec![],
        })),
        Item::Frame { frame, t, mut read } => {
            read.decode();
            if let Some(why) = read.damaged.take() {
                return Ok(StagedItem::Lost(FrameObs {
                    frame,
                    t,
                    lost: Some(undecodable(&why)),
                    candidates: vec![],
                }));
            }
            check_size(&read, video, path)?;
            let image = read.image;
            let frame_err = |source: cv::CvError| VisionError::FrameCv {
                path: path.to_path_buf(),
                frame,
                source,
            };
            let (coarse, candidates) = match bg {
                Some(b) => {
                    let reuse = spare.lock().ok().and_then(|mut v| v.pop());
                    let c = SCRATCH
                        .with(|s| {
                            cv::coarse_detect(&image, &b.coarse, &mut s.borrow_mut().0, reuse)
                        })
                        .map_err(frame_err)?;
                    (Some(c), Vec::new())
                }
                None => (None, detect_frame(&image, calib, cfg).map_err(frame_err)?),
            };
            // Bit-exact repeats: the gray levels (a third of the bytes) when the coarse stage
            // made them, else the decoded pixels.
            let fingerprint = match &coarse {
                Some(c) => Some(fingerprint(&c.gray)),
                None => cv::pixels(&image).map(fingerprint),
            };
            // The decoder may fill this buffer again (it is gone when decoding has ended).
            let _ = recycle.send(image);
            Ok(StagedItem::Frame(Staged {
                frame,
                t,
                fingerprint,
                repeat: false,
                coarse,
                candidates,
            }))
        }
    }
}

fn second_stage(
    frames: &[&Staged],
    i: usize,
    half_window: usize,
    path: &Path,
    calib: &Calibration,
    cfg: &DetectConfig,
    bg: Option<&BackgroundSetup>,
) -> Result<FrameObs, VisionError> {
    let f = frames[i];
    let mut obs = FrameObs {
        frame: f.frame,
        t: f.t,
        lost: None,
        candidates: Vec::new(),
    };
    if f.repeat {
        obs.lost = Some(REPEAT.to_string());
        return Ok(obs);
    }
    let (Some(b), Some(coarse)) = (bg, f.coarse.as_ref()) else {
        obs.candidates = f.candidates.clone();
        return Ok(obs);
    };
    let lo = i.saturating_sub(half_window);
    let hi = (i + half_window + 1).min(frames.len());
    let window: Vec<&cv::CoarseFrame> = frames[lo..hi]
        .iter()
        .filter(|s| !s.repeat || std::ptr::eq(**s, f))
        .filter_map(|s| s.coarse.as_ref())
        .collect();
    let center = window
        .iter()
        .position(|c| std::ptr::eq(*c, coarse))
        .unwrap_or(0);
    for blob in detect::cluster(&coarse.blobs, b.cluster_gap_px) {
        // Only clusters that could be the robot are worth the fine stage.
        let c = Vector2::new(
            0.5 * (blob.bbox[0] + blob.bbox[2]) as f64,
            0.5 * (blob.bbox[1] + blob.bbox[3]) as f64,
        );
        let area_m2 = blob.area_px * pixel_area_m2(&calib.pool_from_image, c);
        if area_m2 < 0.2 * cfg.body.area_m2 || area_m2 > 4.0 * cfg.body.area_m2 {
            continue;
        }
        let r = SCRATCH.with(|s| {
            detect::refine(
                &window,
                center,
                &blob,
                &calib.pool_from_image,
                &b.fine,
                &mut s.borrow_mut().1,
            )
        });
        match r {
            Ok(Some(cand)) => obs.candidates.push(cand),
            Ok(None) => {}
            Err(source) => {
                return Err(VisionError::FrameCv {
                    path: path.to_path_buf(),
                    frame: f.frame,
                    source,
                })
            }
        }
    }
    Ok(obs)
}

/// Area of one image pixel in the pool at image point `p` \[m²\]: |det J| of the homography.
pub fn pixel_area_m2(pool_from_image: &nalgebra::Matrix3<f64>, p: Vector2<f64>) -> f64 {
    let q = pool_from_image * nalgebra::Vector3::new(p.x, p.y, 1.0);
    pool_from_image.determinant().abs() / q.z.abs().powi(3)
}

/// The background detector's fixed inputs for one video.
struct BackgroundSetup {
    coarse: cv::CoarseSpec,
    fine: detect::FineSpec,
    cluster_gap_px: i32,
}

impl BackgroundSetup {
    fn new(
        calib: &Calibration,
        cfg: &DetectConfig,
        info: &SourceInfo,
    ) -> Result<Self, VisionError> {
        let region = calib.region_px();
        let centre =
            region.iter().fold(Vector2::zeros(), |a, p| a + p) / region.len().max(1) as f64;
        let m_per_px = pixel_area_m2(&calib.pool_from_image, centre).sqrt();
        let width_px = (cfg.body.width_m / m_per_px).max(1.0);
        let cuts: Vec<(Vector2<f64>, f64)> = calib
            .markers_px()
            .into_iter()
            .map(|(c, r)| (c, r.unwrap_or(cfg.edges.marker_mask_m / m_per_px)))
            .collect();
        let region_half = cv::region_mask_half(info.width, info.height, &region, &cuts)
            .map_err(|m| VisionError::Other(format!("region mask: {m}")))?;
        Ok(BackgroundSetup {
            coarse: cv::CoarseSpec::new(
                region_half,
                (1.25 * width_px).round() as i32,
                (0.5 * width_px).round() as i32 + 3,
                cfg.edges.min_contrast,
            )
            .map_err(|m| VisionError::Other(format!("region mask: {m}")))?,
            fine: detect::FineSpec {
                body_width_px: width_px,
                min_contrast: cfg.edges.min_contrast,
                glare_share: 0.01,
                keep_contours: cfg.keep_contours,
                posture: cfg.edges.posture.then(|| super::posture::PostureSpec {
                    lengths_m: cfg.body.link_lengths_m.clone(),
                    width_m: cfg.body.width_m,
                }),
            },
            cluster_gap_px: (1.5 * width_px).ceil() as i32 + 2,
        })
    }
}

/// Blobs of one frame as candidates with world moments.
pub fn detect_frame(
    image: &opencv::core::Mat,
    calib: &Calibration,
    cfg: &DetectConfig,
) -> Result<Vec<Candidate>, cv::CvError> {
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
            glare: false,
            outside_region: false,
            posture: None,
        });
    }
    Ok(out)
}

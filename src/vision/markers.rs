//! Reference markers found in a video, without clicks: the still background of its first
//! seconds (a per-pixel median, so the robot moving over a marker does not hide it), dark
//! round blobs on it (OpenCV's `SimpleBlobDetector`: thresholds swept over the gray levels,
//! blobs that persist across them, filtered by roundness and convexity), each refined to the
//! sub-pixel centre of its dark core ([`cv::refine_marker`]).
//!
//! Invariant: every candidate is a dark, round, convex blob darker than its surroundings by
//! at least the refinement's contrast, at a sub-pixel centre inside the image; nothing here
//! knows the pool's layout (matching is `vision::layout`).

use crate::vision::cv::{self, CvError, FrameSource, SourceError, SourceInfo};
use nalgebra::Vector2;
use opencv::core::Mat;
use opencv::prelude::*;
use std::path::Path;

/// How many frames the background's median takes, spread over [`BACKGROUND_SPAN_S`].
pub const BACKGROUND_FRAMES: usize = 9;
/// The span of the video's start the background frames are taken from \[s\].
pub const BACKGROUND_SPAN_S: f64 = 10.0;

/// A dark round blob that may be a reference marker.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Candidate {
    /// Sub-pixel centre \[px\].
    pub px: Vector2<f64>,
    /// Radius of its dark core \[px\].
    pub radius_px: f64,
    /// The detector's blob diameter \[px\].
    pub size_px: f64,
}

/// The per-pixel median of [`BACKGROUND_FRAMES`] frames spread over the video's first
/// [`BACKGROUND_SPAN_S`] seconds (all of it when shorter), in gray levels; also the source's
/// properties and how many frames went in. Damaged frames are skipped.
pub fn background(video: &Path) -> Result<(Mat, SourceInfo, usize), SourceError> {
    let (mut src, info) = FrameSource::open_luma(video)?;
    let fps = if info.fps > 0.0 { info.fps } else { 15.0 };
    let span = (BACKGROUND_SPAN_S * fps).round().max(1.0) as usize;
    let span = if info.frame_count > 0 {
        span.min(info.frame_count)
    } else {
        span
    };
    let step = (span / BACKGROUND_FRAMES).max(1);
    let mut frames: Vec<Vec<u8>> = Vec::new();
    let (mut width, mut height) = (0, 0);
    let mut index = 0usize;
    while frames.len() < BACKGROUND_FRAMES && index < span {
        let Some(frame) = src.next_frame()? else {
            break;
        };
        let take = index.is_multiple_of(step);
        index += 1;
        if !take || frame.size().is_none() {
            continue;
        }
        let gray = cv::to_gray(&frame.image).map_err(|e| SourceError::Decode {
            frame: frame.index,
            message: e.to_string(),
        })?;
        if width == 0 {
            (width, height) = (gray.cols(), gray.rows());
        } else if gray.cols() != width || gray.rows() != height {
            continue;
        }
        match cv::gray_bytes(&gray) {
            Ok(bytes) => frames.push(bytes),
            Err(e) => {
                return Err(SourceError::Decode {
                    frame: frame.index,
                    message: e.to_string(),
                })
            }
        }
    }
    if frames.is_empty() {
        return Err(SourceError::Decode {
            frame: 0,
            message: "no frame of the video's first seconds could be decoded".into(),
        });
    }
    let n = frames.len();
    let mut median = vec![0u8; frames[0].len()];
    let mut column = vec![0u8; n];
    for (i, out) in median.iter_mut().enumerate() {
        for (c, f) in column.iter_mut().zip(&frames) {
            *c = f[i];
        }
        column.sort_unstable();
        *out = column[n / 2];
    }
    let mat = cv::gray_mat(width, height, &median).map_err(|e| SourceError::Decode {
        frame: 0,
        message: e.to_string(),
    })?;
    Ok((mat, info, n))
}

/// Every dark round blob of `gray` that the sub-pixel refinement confirms as a marker-like
/// dark core, darkest-contrast order not implied; duplicates (two blobs refined to one
/// centre) are merged.
pub fn candidates(gray: &Mat) -> Result<Vec<Candidate>, CvError> {
    let mut out: Vec<Candidate> = Vec::new();
    for (at, size) in cv::dark_round_blobs(gray)? {
        let window = (1.5 * size).ceil().max(6.0) as i32 + 3;
        let Some((c, r)) = cv::refine_marker(gray, at, window, cv::MARKER_WEIGHT_TOP)? else {
            continue;
        };
        if (c - at).norm() > 0.5 * size.max(2.0) {
            continue;
        }
        if out.iter().any(|o| (o.px - c).norm() < 1.5) {
            continue;
        }
        out.push(Candidate {
            px: c,
            radius_px: r,
            size_px: size,
        });
    }
    Ok(out)
}

/// An image's width and height \[px\].
pub fn size_of(gray: &Mat) -> (i32, i32) {
    (gray.cols(), gray.rows())
}

//! The one place that talks to OpenCV, by concept: video in and out (`video`), the
//! silhouette by edges (`edges`), the background detector (`coarse`), the calibration's
//! homography and markers (`calib`), drawing (`draw`); here, what they share: the error, the
//! one-time initialisation and the gray-image conversions. `opencv::Error` never leaves this
//! module.

use opencv::core::{self, Mat};
use opencv::imgproc;
use opencv::prelude::*;
use std::path::PathBuf;

mod calib;
mod coarse;
mod draw;
mod edges;
mod video;

pub use calib::{
    dark_round_blobs, find_homography, refine_marker, CLICK_WEIGHT_TOP, MARKER_WEIGHT_TOP,
};
pub use coarse::{
    coarse_detect, half_size, region_mask_half, CoarseBlob, CoarseFrame, CoarseSpec, Scratch,
};
pub use draw::Canvas;
pub use edges::{
    blob_contours, closing_within, outlines_of, refine_moments, union_moments, DetectorKind,
    EdgeParams,
};
pub use video::{
    first_gray_frame, is_mp4, why_unopenable, Frame, FrameSource, SourceError, SourceInfo, VideoOut,
};

/// An OpenCV call that failed, or an image this module cannot use.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CvError {
    /// OpenCV's own error: its code (`cv::Error::Code`) and message.
    #[error("{message}")]
    OpenCv { code: i32, message: String },
    /// A JPEG frame that does not decode.
    #[error("{0}")]
    Jpeg(String),
    /// Four or more point pairs that fix no homography.
    #[error("OpenCV found no homography (degenerate points)")]
    NoHomography,
    /// An output video OpenCV cannot open.
    #[error("cannot open {} for writing an MJPG video", path.display())]
    CannotWrite { path: PathBuf },
    /// A video written that does not read back whole: a write failed unseen (a full disk, a
    /// file-size limit).
    #[error("{}: the video written does not read back whole ({readable} of {written} frames): the disk may be full or a file-size limit reached; free space and run again", path.display())]
    Incomplete {
        path: PathBuf,
        written: usize,
        readable: usize,
    },
    /// A frame of another size than the video's first.
    #[error("the frame is {width}×{height} px, but the video started at another size")]
    FrameSize { width: i32, height: i32 },
}

impl CvError {
    /// The error of a video written to a temporary file, naming the file the user asked for.
    pub fn naming(self, output: &std::path::Path) -> CvError {
        match self {
            CvError::Incomplete {
                written, readable, ..
            } => CvError::Incomplete {
                path: output.to_path_buf(),
                written,
                readable,
            },
            CvError::CannotWrite { .. } => CvError::CannotWrite {
                path: output.to_path_buf(),
            },
            e => e,
        }
    }
}

type CvResult<T> = Result<T, CvError>;

fn msg(e: opencv::Error) -> CvError {
    CvError::OpenCv {
        code: e.code,
        message: e.message,
    }
}

static INIT: std::sync::Once = std::sync::Once::new();

/// Make OpenCV single-threaded, once per process and before any other OpenCV call (every
/// public entry here calls it first). Parallelism is ours (rayon); OpenCV's own thread pool
/// inside rayon workers would oversubscribe the cores, and `setNumThreads` racing with a
/// parallel region running elsewhere can crash, hence once and first.
pub fn init() {
    INIT.call_once(|| {
        let _ = core::set_num_threads(1);
    });
}

/// `r` grown by `by` pixels on every side, clipped to a `w`×`h` image.
pub(crate) fn grown_within(r: core::Rect, by: i32, w: i32, h: i32) -> core::Rect {
    let (x0, y0) = ((r.x - by).max(0), (r.y - by).max(0));
    let (x1, y1) = ((r.x + r.width + by).min(w), (r.y + r.height + by).min(h));
    core::Rect::new(x0, y0, x1 - x0, y1 - y0)
}

/// The pixel bytes of a continuous frame.
pub fn pixels(m: &Mat) -> Option<&[u8]> {
    m.data_bytes().ok()
}

/// Grayscale version of a frame.
pub fn to_gray(frame: &Mat) -> CvResult<Mat> {
    init();
    let mut gray = Mat::default();
    if frame.channels() == 3 {
        imgproc::cvt_color(frame, &mut gray, imgproc::COLOR_BGR2GRAY, 0).map_err(msg)?;
    } else {
        gray = frame.clone();
    }
    Ok(gray)
}

/// A gray image's bytes, row after row (a copy).
pub fn gray_bytes(gray: &Mat) -> CvResult<Vec<u8>> {
    let m = if gray.is_continuous() {
        gray.clone()
    } else {
        gray.try_clone().map_err(msg)?
    };
    Ok(m.data_bytes().map_err(msg)?.to_vec())
}

/// A gray image of `width` × `height` from its bytes, row after row.
pub fn gray_mat(width: i32, height: i32, bytes: &[u8]) -> CvResult<Mat> {
    init();
    Mat::new_rows_cols_with_data(height, width, bytes)
        .and_then(|m| m.try_clone())
        .map_err(msg)
}

//! The one place that talks to OpenCV: video in and out, the per-frame edge/blob pipeline, the
//! homography estimate and the drawing primitives. `opencv::Error` never leaves this module.

use nalgebra::{Matrix3, Vector2};
use opencv::core::{self, Mat, Point, Point2d, Scalar, Size, Vector};
use opencv::prelude::*;
use opencv::{calib3d, imgcodecs, imgproc, videoio};
use std::path::{Path, PathBuf};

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
    /// A frame of another size than the video's first.
    #[error("the frame is {width}×{height} px, but the video started at another size")]
    FrameSize { width: i32, height: i32 },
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

/// Homography dst ← src (3×3) from point pairs, with RANSAC (threshold in dst units) when
/// `ransac`; also which pairs it kept.
pub fn find_homography(
    src: &[[f64; 2]],
    dst: &[[f64; 2]],
    ransac: bool,
    threshold: f64,
) -> CvResult<(Matrix3<f64>, Vec<bool>)> {
    init();
    let s: Vector<Point2d> = src.iter().map(|p| Point2d::new(p[0], p[1])).collect();
    let d: Vector<Point2d> = dst.iter().map(|p| Point2d::new(p[0], p[1])).collect();
    let mut mask = Mat::default();
    let method = if ransac { calib3d::RANSAC } else { 0 };
    let h = calib3d::find_homography(&s, &d, &mut mask, method, threshold).map_err(msg)?;
    if h.rows() != 3 || h.cols() != 3 {
        return Err(CvError::NoHomography);
    }
    let mut m = Matrix3::zeros();
    for r in 0..3 {
        for c in 0..3 {
            m[(r, c)] = *h.at_2d::<f64>(r as i32, c as i32).map_err(msg)?;
        }
    }
    let keep = (0..src.len())
        .map(|i| mask.at::<u8>(i as i32).map(|v| *v != 0).unwrap_or(true))
        .collect();
    Ok((m, keep))
}

/// Properties of an opened source.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SourceInfo {
    /// Frames per second from the container (0 when unknown) \[Hz\].
    pub fps: f64,
    /// Frame count the container announces (0 when unknown).
    pub frame_count: usize,
    pub width: i32,
    pub height: i32,
}

/// A decoded frame.
pub struct Frame {
    /// Position in the sequence: decode order for video, the file's number for image folders.
    pub index: usize,
    /// Container timestamp \[s\], when the container has one.
    pub timestamp: Option<f64>,
    pub image: Mat,
    /// Why the frame's image could not be decoded (it is then empty): a damaged frame in the
    /// middle of a luma-decoded video is a lost frame, not the end of the video (as FFmpeg
    /// skips a packet it cannot decode).
    pub damaged: Option<String>,
}

impl Frame {
    /// The decoded image's width and height \[px\], `None` for a damaged (empty) frame.
    pub fn size(&self) -> Option<(i32, i32)> {
        (self.damaged.is_none() && !self.image.empty())
            .then(|| (self.image.cols(), self.image.rows()))
    }
}

/// Why FFmpeg could not open `path`, from the file's own structure: empty, an MP4/MOV cut
/// off before its index (the `moov` box, written last, so a recording that was interrupted
/// has none), an AVI or MP4 with an unsupported codec, or not a video at all.
pub fn why_unopenable(path: &Path) -> String {
    use std::io::{Read, Seek, SeekFrom};
    let unknown = "OpenCV's FFmpeg backend cannot decode it (not a video, or an unsupported codec)";
    let Ok(mut f) = std::fs::File::open(path) else {
        return unknown.into();
    };
    let len = f.metadata().map(|m| m.len()).unwrap_or(0);
    if len == 0 {
        return "the file is empty (0 bytes): nothing was recorded, or the copy failed".into();
    }
    let mut head = [0u8; 12];
    if f.read_exact(&mut head).is_err() {
        return format!("the file has only {len} bytes: no video header");
    }
    if &head[0..4] == b"RIFF" && &head[8..12] == b"AVI " {
        return "an AVI file that FFmpeg cannot open: a damaged header or a codec this OpenCV build lacks".into();
    }
    if &head[4..8] != b"ftyp" {
        return unknown.into();
    }
    // An ISO media file (MP4, MOV): walk its top-level boxes.
    let (mut at, mut moov, mut cut) = (0u64, false, false);
    while at + 8 <= len {
        let mut hdr = [0u8; 16];
        if f.seek(SeekFrom::Start(at)).is_err() || f.read_exact(&mut hdr[..8]).is_err() {
            break;
        }
        let size32 = u32::from_be_bytes([hdr[0], hdr[1], hdr[2], hdr[3]]) as u64;
        let kind = [hdr[4], hdr[5], hdr[6], hdr[7]];
        let size = match size32 {
            0 => len - at,
            1 => {
                if f.read_exact(&mut hdr[8..16]).is_err() {
                    cut = true;
                    break;
                }
                u64::from_be_bytes(hdr[8..16].try_into().unwrap_or([0; 8]))
            }
            s => s,
        };
        if size < 8 {
            break;
        }
        moov |= &kind == b"moov";
        if at + size > len {
            cut = true;
            break;
        }
        at += size;
    }
    if !moov {
        return format!(
            "an MP4/MOV file without its index (the `moov` box){}: the recording was cut off before it was finalised, so no frame can be located. The file is truncated; a recovery tool (e.g. untrunc, with an intact file from the same camera) can rebuild the index",
            if cut {
                format!(", its last box running past the end of the file ({len} bytes)")
            } else {
                String::new()
            }
        );
    }
    "an MP4/MOV file that FFmpeg cannot open: a codec this OpenCV build lacks, or a damaged index"
        .into()
}

/// Where frames come from: a video file or a folder of numbered images.
pub enum FrameSource {
    Video {
        cap: videoio::VideoCapture,
        next: usize,
    },
    /// A Motion-JPEG video read as its compressed frames, each decoded to its luma plane only
    /// (`zune-jpeg`): no chroma, no colour conversion, gray frames.
    Luma {
        cap: videoio::VideoCapture,
        next: usize,
        packet: Mat,
        /// The first frame, decoded when the source was opened (to check that it can be).
        first: Option<Frame>,
        /// The container's frame rate [frames/s]: frame times are frame numbers over it.
        fps: f64,
    },
    Images {
        files: Vec<(usize, PathBuf)>,
        pos: usize,
    },
}

/// Why a source could not be opened or read.
#[derive(Debug, thiserror::Error)]
pub enum SourceError {
    #[error("no such file or folder")]
    NotFound,
    #[error("{0}")]
    CannotOpen(String),
    #[error("no frames")]
    Empty,
    #[error("frame {frame}: {message}")]
    Decode { frame: usize, message: String },
}

fn numbered_images(dir: &Path) -> Result<Vec<(usize, PathBuf)>, SourceError> {
    let rd = std::fs::read_dir(dir).map_err(|e| SourceError::CannotOpen(e.to_string()))?;
    let mut files = Vec::new();
    for entry in rd.flatten() {
        let p = entry.path();
        let ext = p
            .extension()
            .map(|e| e.to_string_lossy().to_lowercase())
            .unwrap_or_default();
        if !["png", "jpg", "jpeg", "bmp", "tif", "tiff", "pgm", "ppm"].contains(&ext.as_str()) {
            continue;
        }
        let stem = p
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        let digits: String = stem
            .chars()
            .rev()
            .take_while(|c| c.is_ascii_digit())
            .collect::<Vec<_>>()
            .into_iter()
            .rev()
            .collect();
        if let Ok(n) = digits.parse::<usize>() {
            files.push((n, p));
        }
    }
    files.sort();
    Ok(files)
}

impl FrameSource {
    pub fn open(path: &Path) -> Result<(FrameSource, SourceInfo), SourceError> {
        init();
        if !path.exists() {
            return Err(SourceError::NotFound);
        }
        if path.is_dir() {
            let files = numbered_images(path)?;
            let first = files.first().ok_or(SourceError::Empty)?;
            let img = imgcodecs::imread(&first.1, imgcodecs::IMREAD_COLOR)
                .map_err(|e| SourceError::CannotOpen(msg(e).to_string()))?;
            if img.empty() {
                return Err(SourceError::Decode {
                    frame: first.0,
                    message: format!("{} is not a readable image", first.1.display()),
                });
            }
            let info = SourceInfo {
                fps: 0.0,
                frame_count: files.len(),
                width: img.cols(),
                height: img.rows(),
            };
            return Ok((FrameSource::Images { files, pos: 0 }, info));
        }
        let cap =
            videoio::VideoCapture::from_file(path.to_string_lossy().as_ref(), videoio::CAP_FFMPEG)
                .map_err(|e| SourceError::CannotOpen(msg(e).to_string()))?;
        if !cap.is_opened().unwrap_or(false) {
            return Err(SourceError::CannotOpen(why_unopenable(path)));
        }
        let get = |p| cap.get(p).unwrap_or(0.0);
        let info = SourceInfo {
            fps: get(videoio::CAP_PROP_FPS),
            frame_count: get(videoio::CAP_PROP_FRAME_COUNT).max(0.0) as usize,
            width: get(videoio::CAP_PROP_FRAME_WIDTH) as i32,
            height: get(videoio::CAP_PROP_FRAME_HEIGHT) as i32,
        };
        Ok((FrameSource::Video { cap, next: 0 }, info))
    }

    /// As [`FrameSource::open`], but frames come as gray levels (one channel). A Motion-JPEG
    /// video (every frame a JPEG image: the usual format of lab cameras and of MJPG AVIs) is
    /// decoded to its luma plane alone, a third to a half faster than a colour decode and its
    /// conversion to gray; the luma differs from `cvtColor(BGR→GRAY)` of the colour decode by
    /// rounding only (under a gray level on average). Other codecs, folders, and an MJPG stream
    /// whose first frame libjpeg cannot read alone (no Huffman tables), decode as by
    /// [`FrameSource::open`]: their frames are in colour.
    pub fn open_luma(path: &Path) -> Result<(FrameSource, SourceInfo), SourceError> {
        let (source, info) = Self::open(path)?;
        let FrameSource::Video { cap, .. } = &source else {
            return Ok((source, info));
        };
        let fourcc = cap.get(videoio::CAP_PROP_FOURCC).unwrap_or(0.0) as u32;
        // An AVI's frame times are its frame numbers: nothing is lost by not asking the decoder
        // for them (it has none for compressed frames). Other containers may time-stamp each
        // frame, which shows dropped frames: those keep the colour decode.
        let avi = path
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("avi"));
        if !avi
            || !matches!(
                &fourcc.to_le_bytes(),
                b"MJPG" | b"mjpg" | b"MJPA" | b"AVRN" | b"jpeg"
            )
        {
            return Ok((source, info));
        }
        let raw = || -> Option<FrameSource> {
            let params: Vector<i32> = [videoio::CAP_PROP_FORMAT, -1].into_iter().collect();
            let cap = videoio::VideoCapture::from_file_with_params(
                path.to_string_lossy().as_ref(),
                videoio::CAP_FFMPEG,
                &params,
            )
            .ok()?;
            if !cap.is_opened().unwrap_or(false) {
                return None;
            }
            let mut luma = FrameSource::Luma {
                cap,
                next: 0,
                packet: Mat::default(),
                first: None,
                fps: info.fps,
            };
            // The first frame must decode, at the announced size.
            let first = luma.next_frame().ok()??;
            if first.image.cols() != info.width || first.image.rows() != info.height {
                return None;
            }
            if let FrameSource::Luma { first: slot, .. } = &mut luma {
                *slot = Some(first);
            }
            Some(luma)
        };
        match raw() {
            Some(luma) => Ok((luma, info)),
            None => Ok((source, info)),
        }
    }

    /// The next frame, or `None` at the end.
    pub fn next_frame(&mut self) -> Result<Option<Frame>, SourceError> {
        self.next_frame_into(Mat::default())
    }

    /// As [`FrameSource::next_frame`], decoding into `image`'s buffer when it has the frame's
    /// size (a `Mat` handed back by a consumer: no allocation per frame).
    pub fn next_frame_into(&mut self, image: Mat) -> Result<Option<Frame>, SourceError> {
        match self {
            FrameSource::Video { cap, next } => {
                let mut image = image;
                let ok = cap.read(&mut image).map_err(|e| SourceError::Decode {
                    frame: *next,
                    message: msg(e).to_string(),
                })?;
                if !ok || image.empty() {
                    return Ok(None);
                }
                let ms = cap.get(videoio::CAP_PROP_POS_MSEC).unwrap_or(-1.0);
                let f = Frame {
                    index: *next,
                    timestamp: (ms >= 0.0 && ms.is_finite()).then_some(ms / 1000.0),
                    image,
                    damaged: None,
                };
                *next += 1;
                Ok(Some(f))
            }
            FrameSource::Luma {
                cap,
                next,
                packet,
                first,
                fps,
            } => {
                if let Some(f) = first.take() {
                    return Ok(Some(f));
                }
                let decode_err = |message: String| SourceError::Decode {
                    frame: *next,
                    message,
                };
                let ok = cap
                    .read(packet)
                    .map_err(|e| decode_err(msg(e).to_string()))?;
                if !ok || packet.empty() {
                    return Ok(None);
                }
                let (image, damaged) = match decode_luma(
                    packet
                        .data_bytes()
                        .map_err(|e| decode_err(msg(e).to_string()))?,
                    image,
                ) {
                    Ok(m) => (m, None),
                    Err(e) => (Mat::default(), Some(e.to_string())),
                };
                let f = Frame {
                    index: *next,
                    timestamp: (*fps > 0.0).then(|| *next as f64 / *fps),
                    image,
                    damaged,
                };
                *next += 1;
                Ok(Some(f))
            }
            FrameSource::Images { files, pos } => {
                let Some((n, p)) = files.get(*pos) else {
                    return Ok(None);
                };
                let image = imgcodecs::imread(p, imgcodecs::IMREAD_COLOR).map_err(|e| {
                    SourceError::Decode {
                        frame: *n,
                        message: msg(e).to_string(),
                    }
                })?;
                if image.empty() {
                    return Err(SourceError::Decode {
                        frame: *n,
                        message: format!("{} is not a readable image", p.display()),
                    });
                }
                *pos += 1;
                Ok(Some(Frame {
                    index: *n,
                    timestamp: None,
                    image,
                    damaged: None,
                }))
            }
        }
    }
}

/// The luma plane of one JPEG image (`zune-jpeg`: only the Y component is decoded, not the
/// chroma), into `image`'s buffer when it has the size.
fn decode_luma(jpeg: &[u8], image: Mat) -> CvResult<Mat> {
    use zune_jpeg::zune_core::{colorspace::ColorSpace, options::DecoderOptions};
    let options = DecoderOptions::new_fast().jpeg_set_out_colorspace(ColorSpace::Luma);
    let mut decoder = zune_jpeg::JpegDecoder::new_with_options(jpeg, options);
    decoder
        .decode_headers()
        .map_err(|e| CvError::Jpeg(format!("not a readable JPEG image ({e})")))?;
    let (w, h) = decoder
        .dimensions()
        .ok_or_else(|| CvError::Jpeg("a JPEG image without dimensions".to_string()))?;
    let (w, h) = (w as i32, h as i32);
    let mut image = image;
    if image.rows() != h || image.cols() != w || image.typ() != core::CV_8UC1 {
        image =
            Mat::new_rows_cols_with_default(h, w, core::CV_8UC1, Scalar::all(0.0)).map_err(msg)?;
    }
    let out = image.data_bytes_mut().map_err(msg)?;
    decoder
        .decode_into(out)
        .map_err(|e| CvError::Jpeg(format!("a damaged JPEG image ({e})")))?;
    Ok(image)
}

/// The pixel bytes of a continuous frame.
pub fn pixels(m: &Mat) -> Option<&[u8]> {
    m.data_bytes().ok()
}

/// Which detector finds the robot's blob.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize, clap::ValueEnum,
)]
#[serde(rename_all = "snake_case")]
pub enum DetectorKind {
    /// Darkness against the video's own background (the default; see `vision::detect`).
    Background,
    /// The first version's edge pipeline: Canny → closing → contours (plain floors only).
    Edges,
}

/// Settings of the blob stage. Pixels are image pixels.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EdgeParams {
    /// The detector (default `background`).
    pub detector: DetectorKind,
    /// Background detector: frames within ± this time lend their uncovered pixels to a
    /// frame's background \[s\].
    pub background_half_window_s: f64,
    /// Background detector: the faintest robot, darkness against the background [gray levels].
    pub min_contrast: f64,
    /// Radius masked around a reference marker whose size could not be measured \[m\].
    pub marker_mask_m: f64,
    /// Refine the clicked reference points to the markers' centres in the first frame.
    pub refine_markers: bool,
    /// σ of the Gaussian blur before Canny \[px\] (0: none).
    pub blur_sigma: f64,
    /// Canny hysteresis thresholds (gray levels of gradient).
    pub canny_low: f64,
    pub canny_high: f64,
    /// Diameter of the elliptical closing kernel \[px\].
    pub close_px: i32,
    /// Outer contours enclosing less than this are dropped before any other test \[px²\].
    pub min_area_px: f64,
    /// Refine each blob's moments from gray levels (see [`refine_moments`]).
    pub subpixel: bool,
    /// Background detector: fit the model's chain to each blob (joint angles, the posture
    /// CSV); `false` skips it (every posture row `missing`).
    pub posture: bool,
}

impl Default for EdgeParams {
    fn default() -> Self {
        EdgeParams {
            detector: DetectorKind::Background,
            background_half_window_s: 1.0,
            min_contrast: 12.0,
            marker_mask_m: 0.05,
            refine_markers: true,
            blur_sigma: 1.0,
            canny_low: 20.0,
            canny_high: 60.0,
            close_px: 5,
            min_area_px: 30.0,
            subpixel: true,
            posture: true,
        }
    }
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

/// Grayscale → blur → Canny → closing → outer boundaries at every nesting level (pixels).
/// Returns the grayscale image too, for [`refine_moments`].
pub fn blob_contours(frame: &Mat, p: &EdgeParams) -> CvResult<(Mat, Vec<Vec<Vector2<f64>>>)> {
    init();
    let gray = to_gray(frame)?;
    let mut blurred = Mat::default();
    if p.blur_sigma > 0.0 {
        // Kernel radius 2σ (OpenCV's default for 8-bit images is 3σ): the tails add nothing
        // an edge detector can see and cost a third of the time.
        let k = 2 * (2.0 * p.blur_sigma).ceil() as i32 + 1;
        imgproc::gaussian_blur(
            &gray,
            &mut blurred,
            Size::new(k, k),
            p.blur_sigma,
            p.blur_sigma,
            core::BORDER_REPLICATE,
        )
        .map_err(msg)?;
    } else {
        blurred = gray.clone();
    }
    let mut edges = Mat::default();
    imgproc::canny(&blurred, &mut edges, p.canny_low, p.canny_high, 3, false).map_err(msg)?;
    let mut closed = Mat::default();
    let k = p.close_px.max(1);
    let kernel = imgproc::get_structuring_element(
        imgproc::MORPH_ELLIPSE,
        Size::new(k, k),
        Point::new(-1, -1),
    )
    .map_err(msg)?;
    imgproc::morphology_ex(
        &edges,
        &mut closed,
        imgproc::MORPH_CLOSE,
        &kernel,
        Point::new(-1, -1),
        1,
        core::BORDER_CONSTANT,
        imgproc::morphology_default_border_value().map_err(msg)?,
    )
    .map_err(msg)?;
    // The whole hierarchy: a robot inside a closed edge loop (the pool's wall, a shadow line)
    // is an outer boundary at an even depth, not at depth 0.
    let mut contours: Vector<Vector<Point>> = Vector::new();
    let mut hierarchy: Vector<core::Vec4i> = Vector::new();
    imgproc::find_contours_with_hierarchy(
        &closed,
        &mut contours,
        &mut hierarchy,
        imgproc::RETR_TREE,
        imgproc::CHAIN_APPROX_NONE,
        Point::new(0, 0),
    )
    .map_err(msg)?;
    let parent: Vec<i32> = hierarchy.iter().map(|h| h[3]).collect();
    let depth = |mut i: usize| {
        let mut d = 0;
        while parent[i] >= 0 {
            i = parent[i] as usize;
            d += 1;
        }
        d
    };
    let mut out = Vec::new();
    for (i, c) in contours.iter().enumerate() {
        if depth(i) % 2 == 1 {
            continue; // a hole
        }
        let area = imgproc::contour_area(&c, false).map_err(msg)?;
        if area < p.min_area_px {
            continue;
        }
        out.push(
            c.iter()
                .map(|q| Vector2::new(q.x as f64, q.y as f64))
                .collect(),
        );
    }
    Ok((gray, out))
}

fn morph(src: &Mat, op: i32, diameter: i32) -> CvResult<Mat> {
    let kernel = imgproc::get_structuring_element(
        imgproc::MORPH_ELLIPSE,
        Size::new(diameter, diameter),
        Point::new(-1, -1),
    )
    .map_err(msg)?;
    let mut dst = Mat::default();
    imgproc::morphology_ex(
        src,
        &mut dst,
        op,
        &kernel,
        Point::new(-1, -1),
        1,
        core::BORDER_CONSTANT,
        Scalar::all(0.0),
    )
    .map_err(msg)?;
    Ok(dst)
}

fn median_u8(v: &mut [u8]) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let mid = v.len() / 2;
    Some(*v.select_nth_unstable(mid).1 as f64)
}

/// Sub-pixel moments of a blob in pool coordinates, from gray levels.
///
/// The contour of closed Canny edges is quantised to whole pixels and sits about a pixel
/// outside the true outline. Around the blob each pixel's coverage is estimated from its gray
/// level between the local background B (normalised convolution of the pixels ≥ 4 px outside
/// the blob) and the blob's own level (the median of its core), w = (I − B)/(I_obj − B); the moments are Σ w·|det J|·(1, X, X Xᵀ) with X the
/// pixel centre mapped into the pool and |det J| = |det H| / (h₃·p̃)³ the pixel's area there, so
/// perspective is accounted for exactly to first order. Coverage is not clipped at 0, so
/// zero-mean noise on the background does not bias the result.
pub fn refine_moments(
    gray: &Mat,
    contour: &[Vector2<f64>],
    pool_from_image: &Matrix3<f64>,
) -> CvResult<Option<crate::geometry::Moments>> {
    init();
    const PAD: i32 = 8;
    let pts: Vector<Point> = contour
        .iter()
        .map(|p| Point::new(p.x as i32, p.y as i32))
        .collect();
    let r = imgproc::bounding_rect(&pts).map_err(msg)?;
    let x0 = (r.x - PAD).max(0);
    let y0 = (r.y - PAD).max(0);
    let x1 = (r.x + r.width + PAD).min(gray.cols());
    let y1 = (r.y + r.height + PAD).min(gray.rows());
    let (w, h) = (x1 - x0, y1 - y0);
    if w <= 0 || h <= 0 {
        return Ok(None);
    }
    let roi = Mat::roi(gray, core::Rect::new(x0, y0, w, h))
        .map_err(msg)?
        .try_clone()
        .map_err(msg)?;
    let mut filled =
        Mat::new_rows_cols_with_default(h, w, core::CV_8UC1, Scalar::all(0.0)).map_err(msg)?;
    let shifted: Vector<Vector<Point>> =
        std::iter::once(pts.iter().map(|p| Point::new(p.x - x0, p.y - y0)).collect()).collect();
    imgproc::fill_poly(
        &mut filled,
        &shifted,
        Scalar::all(255.0),
        imgproc::LINE_8,
        0,
        Point::new(0, 0),
    )
    .map_err(msg)?;
    let core_m = morph(&filled, imgproc::MORPH_ERODE, 5)?;
    let region = morph(&filled, imgproc::MORPH_DILATE, 5)?;
    let near = morph(&filled, imgproc::MORPH_DILATE, 9)?;
    let far = morph(&filled, imgproc::MORPH_DILATE, 13)?;
    let (g, core_b, reg_b, near_b, far_b) = (
        roi.data_bytes().map_err(msg)?,
        core_m.data_bytes().map_err(msg)?,
        region.data_bytes().map_err(msg)?,
        near.data_bytes().map_err(msg)?,
        far.data_bytes().map_err(msg)?,
    );
    let fill_b = filled.data_bytes().map_err(msg)?;
    // Local background by normalised convolution of the pixels ≥ 4 px outside the blob: it
    // follows lighting gradients and caustics across the blob, which a single level would not.
    let mut bg_mask = Mat::default();
    core::compare(&near, &Scalar::all(0.0), &mut bg_mask, core::CMP_EQ).map_err(msg)?;
    let mut mask_f = Mat::default();
    bg_mask
        .convert_to(&mut mask_f, core::CV_32F, 1.0 / 255.0, 0.0)
        .map_err(msg)?;
    let mut img_f = Mat::default();
    roi.convert_to(&mut img_f, core::CV_32F, 1.0, 0.0)
        .map_err(msg)?;
    let mut masked = Mat::default();
    core::multiply(&img_f, &mask_f, &mut masked, 1.0, -1).map_err(msg)?;
    let (mut num, mut den) = (Mat::default(), Mat::default());
    imgproc::gaussian_blur(
        &masked,
        &mut num,
        Size::new(0, 0),
        5.0,
        5.0,
        core::BORDER_REPLICATE,
    )
    .map_err(msg)?;
    imgproc::gaussian_blur(
        &mask_f,
        &mut den,
        Size::new(0, 0),
        5.0,
        5.0,
        core::BORDER_REPLICATE,
    )
    .map_err(msg)?;
    let num_b: &[f32] = num.data_typed().map_err(msg)?;
    let den_b: &[f32] = den.data_typed().map_err(msg)?;
    let mut obj = Vec::new();
    let mut bg_levels = Vec::new();
    for i in 0..g.len() {
        if core_b[i] != 0 {
            obj.push(g[i]);
        }
        if far_b[i] != 0 && near_b[i] == 0 {
            bg_levels.push(g[i]);
        }
    }
    if obj.is_empty() {
        for i in 0..g.len() {
            if fill_b[i] != 0 {
                obj.push(g[i]);
            }
        }
    }
    let (Some(i_bg), Some(i_obj)) = (median_u8(&mut bg_levels), median_u8(&mut obj)) else {
        return Ok(None);
    };
    if (i_obj - i_bg).abs() < 10.0 {
        return Ok(None);
    }
    let mut sum = crate::geometry::MomentSum::new(
        pool_from_image,
        Vector2::new((x0 + w / 2) as f64, (y0 + h / 2) as f64),
    );
    for row in 0..h {
        for col in 0..w {
            let i = (row * w + col) as usize;
            if reg_b[i] == 0 {
                continue;
            }
            let b = if den_b[i] > 1e-3 {
                (num_b[i] / den_b[i]) as f64
            } else {
                i_bg
            };
            if (i_obj - b).abs() < 5.0 {
                continue;
            }
            let cover = ((g[i] as f64 - b) / (i_obj - b)).clamp(-0.5, 1.5);
            sum.add((x0 + col) as f64, (y0 + row) as f64, cover);
        }
    }
    Ok(sum.moments())
}

/// An 8-bit BGR image to draw on, with sub-pixel anti-aliased primitives.
pub struct Canvas {
    pub mat: Mat,
}

const SHIFT: i32 = 6;
fn fixed(p: Vector2<f64>) -> Point {
    let s = (1 << SHIFT) as f64;
    Point::new((p.x * s).round() as i32, (p.y * s).round() as i32)
}

fn bgr(c: [f64; 3]) -> Scalar {
    Scalar::new(c[0], c[1], c[2], 0.0)
}

impl Canvas {
    /// A canvas from rows of gray levels per pixel, or a copy of a frame.
    pub fn from_gray(width: i32, height: i32, gray: &[f32]) -> CvResult<Canvas> {
        init();
        let m = Mat::new_rows_cols_with_data(height, width, gray).map_err(msg)?;
        let mut u8m = Mat::default();
        m.convert_to(&mut u8m, core::CV_8U, 1.0, 0.0).map_err(msg)?;
        let mut c = Mat::default();
        imgproc::cvt_color(&u8m, &mut c, imgproc::COLOR_GRAY2BGR, 0).map_err(msg)?;
        Ok(Canvas { mat: c })
    }
    pub fn from_frame(frame: &Mat) -> Canvas {
        init();
        Canvas { mat: frame.clone() }
    }
    /// A colour canvas of a frame, gray or colour (drawings on a gray frame keep their colour).
    pub fn colour_of(frame: &Mat) -> CvResult<Canvas> {
        init();
        if frame.channels() == 3 {
            return Ok(Canvas::from_frame(frame));
        }
        let mut mat = Mat::default();
        imgproc::cvt_color(frame, &mut mat, imgproc::COLOR_GRAY2BGR, 0).map_err(msg)?;
        Ok(Canvas { mat })
    }
    /// Fill a polygon with exact-area anti-aliasing: rasterised at 8× resolution, then the
    /// coverage is averaged down (INTER_AREA) and blended. (OpenCV's LINE_AA fill grows a
    /// polygon by about half a pixel, which would bias every ground truth.)
    pub fn fill_poly(&mut self, poly: &[Vector2<f64>], color: [f64; 3]) -> CvResult<()> {
        self.fill_layers(&[vec![poly.to_vec()]], color, 1.0)
    }

    /// Blend `color` with `opacity` over the mean coverage of `layers`, each layer the union
    /// of its polygons, rasterised with exact-area anti-aliasing like [`Canvas::fill_poly`].
    /// One layer per instant of an exposure gives motion blur; a layer's polygons (links,
    /// joint housings) are one silhouette, blended once however they overlap.
    pub fn fill_layers(
        &mut self,
        layers: &[Vec<Vec<Vector2<f64>>>],
        color: [f64; 3],
        opacity: f64,
    ) -> CvResult<()> {
        const SS: i32 = 8;
        let (mut lo, mut hi) = (
            Vector2::new(f64::MAX, f64::MAX),
            Vector2::new(f64::MIN, f64::MIN),
        );
        for p in layers.iter().flatten().flatten() {
            lo = lo.inf(p);
            hi = hi.sup(p);
        }
        if layers.is_empty() || lo.x > hi.x {
            return Ok(());
        }
        let x0 = (lo.x.floor() as i32 - 1).max(0);
        let y0 = (lo.y.floor() as i32 - 1).max(0);
        let x1 = (hi.x.ceil() as i32 + 2).min(self.mat.cols());
        let y1 = (hi.y.ceil() as i32 + 2).min(self.mat.rows());
        let (w, h) = (x1 - x0, y1 - y0);
        if w <= 0 || h <= 0 {
            return Ok(());
        }
        // Pixel centre (i, j) covers [i − ½, i + ½]; at SS× the sub-pixel centres sit at
        // SS·(x − x0 + ½) − ½.
        let s = (1 << SHIFT) as f64;
        let mut alpha =
            Mat::new_rows_cols_with_default(h, w, core::CV_32F, Scalar::all(0.0)).map_err(msg)?;
        for layer in layers {
            let mut big =
                Mat::new_rows_cols_with_default(h * SS, w * SS, core::CV_8UC1, Scalar::all(0.0))
                    .map_err(msg)?;
            let pts: Vector<Vector<Point>> = layer
                .iter()
                .map(|poly| {
                    poly.iter()
                        .map(|p| {
                            let q = (p - Vector2::new(x0 as f64, y0 as f64)
                                + Vector2::new(0.5, 0.5))
                                * SS as f64
                                - Vector2::new(0.5, 0.5);
                            Point::new((q.x * s).round() as i32, (q.y * s).round() as i32)
                        })
                        .collect()
                })
                .collect();
            for one in pts.iter() {
                let single: Vector<Vector<Point>> = std::iter::once(one).collect();
                imgproc::fill_poly(
                    &mut big,
                    &single,
                    Scalar::all(255.0),
                    imgproc::LINE_8,
                    SHIFT,
                    Point::new(0, 0),
                )
                .map_err(msg)?;
            }
            let mut cover = Mat::default();
            imgproc::resize(
                &big,
                &mut cover,
                Size::new(w, h),
                0.0,
                0.0,
                imgproc::INTER_AREA,
            )
            .map_err(msg)?;
            let mut cover_f = Mat::default();
            cover
                .convert_to(
                    &mut cover_f,
                    core::CV_32F,
                    opacity / (255.0 * layers.len() as f64),
                    0.0,
                )
                .map_err(msg)?;
            let mut sum = Mat::default();
            core::add(&alpha, &cover_f, &mut sum, &core::no_array(), -1).map_err(msg)?;
            alpha = sum;
        }
        let mut roi = Mat::roi_mut(&mut self.mat, core::Rect::new(x0, y0, w, h)).map_err(msg)?;
        for r in 0..h {
            for c in 0..w {
                let a = *alpha.at_2d::<f32>(r, c).map_err(msg)? as f64;
                if a <= 0.0 {
                    continue;
                }
                let px = roi.at_2d_mut::<core::Vec3b>(r, c).map_err(msg)?;
                for k in 0..3 {
                    px[k] = (px[k] as f64 * (1.0 - a) + color[k] * a)
                        .round()
                        .clamp(0.0, 255.0) as u8;
                }
            }
        }
        Ok(())
    }
    pub fn polyline(
        &mut self,
        pts: &[Vector2<f64>],
        closed: bool,
        color: [f64; 3],
        thickness: i32,
    ) -> CvResult<()> {
        let v: Vector<Vector<Point>> =
            std::iter::once(pts.iter().map(|p| fixed(*p)).collect()).collect();
        imgproc::polylines(
            &mut self.mat,
            &v,
            closed,
            bgr(color),
            thickness,
            imgproc::LINE_AA,
            SHIFT,
        )
        .map_err(msg)
    }
    pub fn disc(&mut self, c: Vector2<f64>, radius: f64, color: [f64; 3]) -> CvResult<()> {
        let r = (radius * (1 << SHIFT) as f64).round() as i32;
        imgproc::circle(
            &mut self.mat,
            fixed(c),
            r,
            bgr(color),
            -1,
            imgproc::LINE_AA,
            SHIFT,
        )
        .map_err(msg)
    }
    pub fn ellipse(
        &mut self,
        c: Vector2<f64>,
        axes: (f64, f64),
        angle_deg: f64,
        color: [f64; 3],
    ) -> CvResult<()> {
        let s = (1 << SHIFT) as f64;
        let ax = Size::new((axes.0 * s) as i32, (axes.1 * s) as i32);
        imgproc::ellipse(
            &mut self.mat,
            fixed(c),
            ax,
            angle_deg,
            0.0,
            360.0,
            bgr(color),
            -1,
            imgproc::LINE_AA,
            SHIFT,
        )
        .map_err(msg)
    }
    pub fn arrow(
        &mut self,
        a: Vector2<f64>,
        b: Vector2<f64>,
        color: [f64; 3],
        thickness: i32,
    ) -> CvResult<()> {
        imgproc::arrowed_line(
            &mut self.mat,
            fixed(a),
            fixed(b),
            bgr(color),
            thickness,
            imgproc::LINE_AA,
            SHIFT,
            0.25,
        )
        .map_err(msg)
    }
    /// The canvas encoded as PNG (for stills in reports).
    pub fn png(&self) -> CvResult<Vec<u8>> {
        let mut buf: Vector<u8> = Vector::new();
        imgcodecs::imencode(".png", &self.mat, &mut buf, &Vector::new()).map_err(msg)?;
        Ok(buf.to_vec())
    }
    pub fn text(&mut self, at: Vector2<f64>, text: &str, color: [f64; 3]) -> CvResult<()> {
        imgproc::put_text(
            &mut self.mat,
            text,
            Point::new(at.x as i32, at.y as i32),
            imgproc::FONT_HERSHEY_SIMPLEX,
            0.45,
            bgr(color),
            1,
            imgproc::LINE_AA,
            false,
        )
        .map_err(msg)
    }
    /// Add zero-mean Gaussian luminance noise of σ gray levels (OpenCV's RNG, seeded by the caller).
    pub fn add_noise(&mut self, sigma: f64, seed: i32) -> CvResult<()> {
        core::set_rng_seed(seed).map_err(msg)?;
        // Luminance noise (the same on every channel), as a sensor's dominant noise.
        let mut noise1 = Mat::new_size_with_default(
            self.mat.size().map_err(msg)?,
            core::CV_32FC1,
            Scalar::all(0.0),
        )
        .map_err(msg)?;
        core::randn(&mut noise1, &Scalar::all(0.0), &Scalar::all(sigma)).map_err(msg)?;
        let mut noise = Mat::default();
        imgproc::cvt_color(&noise1, &mut noise, imgproc::COLOR_GRAY2BGR, 0).map_err(msg)?;
        let mut acc = Mat::default();
        self.mat
            .convert_to(&mut acc, core::CV_32FC3, 1.0, 0.0)
            .map_err(msg)?;
        let mut sum = Mat::default();
        core::add(&acc, &noise, &mut sum, &core::no_array(), -1).map_err(msg)?;
        sum.convert_to(&mut self.mat, core::CV_8UC3, 1.0, 0.0)
            .map_err(msg)
    }
}

/// A video writer: Motion-JPEG in an AVI (every frame a JPEG of the given quality), or, for a
/// path ending in `.mp4`, MPEG-4 Part 2 in an MP4 through FFmpeg (inter-frame compression:
/// about a quarter of the MJPG size at quality 12 on pool footage; FFmpeg's default bit rate, the
/// quality is not used).
pub struct VideoOut {
    writer: videoio::VideoWriter,
}

/// Whether `path` names an MP4 (by its extension, case-insensitive).
pub fn is_mp4(path: &Path) -> bool {
    path.extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("mp4"))
}

impl VideoOut {
    pub fn create(
        path: &Path,
        fps: f64,
        width: i32,
        height: i32,
        quality: i32,
    ) -> CvResult<VideoOut> {
        init();
        let mp4 = is_mp4(path);
        let (fourcc, backend) = if mp4 {
            (
                videoio::VideoWriter::fourcc('m', 'p', '4', 'v').map_err(msg)?,
                videoio::CAP_FFMPEG,
            )
        } else {
            (
                videoio::VideoWriter::fourcc('M', 'J', 'P', 'G').map_err(msg)?,
                videoio::CAP_OPENCV_MJPEG,
            )
        };
        // OpenCV's own MJPEG encoder takes a quality setting (FFmpeg's writer does not, in
        // OpenCV 4.6); FFmpeg's decoder reads its files.
        let params: Vector<i32> = if mp4 {
            Vector::new()
        } else {
            Vector::from_slice(&[videoio::VIDEOWRITER_PROP_QUALITY, quality])
        };
        let writer = videoio::VideoWriter::new_with_backend_params(
            path.to_string_lossy().as_ref(),
            backend,
            fourcc,
            fps,
            Size::new(width, height),
            &params,
        )
        .map_err(msg)?;
        if !writer.is_opened().map_err(msg)? {
            return Err(CvError::CannotWrite {
                path: path.to_path_buf(),
            });
        }
        let mut writer = writer;
        if !mp4 {
            writer
                .set(videoio::VIDEOWRITER_PROP_QUALITY, quality as f64)
                .map_err(msg)?;
        }
        Ok(VideoOut { writer })
    }
    pub fn write(&mut self, frame: &Mat) -> CvResult<()> {
        self.writer.write(frame).map_err(msg)
    }
    pub fn finish(mut self) -> CvResult<()> {
        self.writer.release().map_err(msg)
    }
}

/// Per-thread images of the background detector, reused from frame to frame (OpenCV only
/// reallocates a `Mat` whose size or type changes).
#[derive(Default)]
pub struct Scratch {
    gray: Mat,
    half: Mat,
    blackhat: Mat,
    masked: Mat,
    binary: Mat,
    dilated: Mat,
    labels: Mat,
    boxes: Vec<[i32; 5]>,
}

/// What the coarse stage needs of a video, fixed for the whole video.
pub struct CoarseSpec {
    /// Where the robot can be, at half resolution (255 inside; markers cut out).
    pub region_half: Mat,
    /// Side of the square black-hat kernel at half resolution \[px\]: wider than the body.
    pub kernel_half_px: i32,
    /// Diameter of the dilation that turns the blobs into a background exclusion mask [px,
    /// half resolution].
    pub dilate_half_px: i32,
    /// Smallest darkness of a robot against its surroundings [gray levels].
    pub min_contrast: f64,
}

/// One dark blob of the coarse stage: bounding box in full-resolution pixels (x0, y0
/// inclusive; x1, y1 exclusive) and area [px², full resolution].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CoarseBlob {
    pub bbox: [i32; 4],
    pub area_px: f64,
}

/// A frame after the coarse stage: its gray levels and where it has dark blobs.
pub struct CoarseFrame {
    pub width: i32,
    pub height: i32,
    pub gray: Vec<u8>,
    /// Half-resolution masks: the blobs (`own_half`) and the blobs dilated (`mask_half`, the
    /// pixels this frame cannot lend to the background).
    pub half_width: i32,
    pub own_half: Vec<u8>,
    pub mask_half: Vec<u8>,
    pub blobs: Vec<CoarseBlob>,
}

fn copy_bytes(m: &Mat, out: &mut Vec<u8>) -> CvResult<()> {
    out.clear();
    out.extend_from_slice(m.data_bytes().map_err(msg)?);
    Ok(())
}

/// Half-resolution size of a frame.
pub fn half_size(width: i32, height: i32) -> Size {
    Size::new((width / 2).max(1), (height / 2).max(1))
}

/// The region mask at half resolution: the polygon (image px, full resolution) filled, minus
/// discs of `cut_radius_px` around every `cuts` point.
pub fn region_mask_half(
    width: i32,
    height: i32,
    polygon_px: &[Vector2<f64>],
    cuts: &[(Vector2<f64>, f64)],
) -> CvResult<Mat> {
    init();
    let s = half_size(width, height);
    let mut m = Mat::new_size_with_default(s, core::CV_8UC1, Scalar::all(0.0)).map_err(msg)?;
    let poly: Vector<Vector<Point>> = std::iter::once(
        polygon_px
            .iter()
            .map(|p| fixed(Vector2::new(p.x * 0.5, p.y * 0.5)))
            .collect(),
    )
    .collect();
    imgproc::fill_poly(
        &mut m,
        &poly,
        Scalar::all(255.0),
        imgproc::LINE_8,
        SHIFT,
        Point::new(0, 0),
    )
    .map_err(msg)?;
    for (c, r) in cuts {
        imgproc::circle(
            &mut m,
            fixed(c * 0.5),
            ((r * 0.5) * (1 << SHIFT) as f64).round() as i32,
            Scalar::all(0.0),
            -1,
            imgproc::LINE_8,
            SHIFT,
        )
        .map_err(msg)?;
    }
    Ok(m)
}

/// The coarse stage of the background detector, one frame: gray levels at full resolution,
/// then at half resolution a black-hat (closing minus image: dark structures narrower than
/// the kernel, i.e. the body, stand out; the tiles' brightness, caustics and lighting do
/// not), restricted to the region, thresholded at half its peak, and its connected components.
/// `reuse` is a finished frame whose buffers are filled anew (no allocation once warm).
pub fn coarse_detect(
    frame: &Mat,
    spec: &CoarseSpec,
    s: &mut Scratch,
    reuse: Option<CoarseFrame>,
) -> CvResult<CoarseFrame> {
    init();
    let gray = if frame.channels() == 1 {
        frame
    } else {
        imgproc::cvt_color(frame, &mut s.gray, imgproc::COLOR_BGR2GRAY, 0).map_err(msg)?;
        &s.gray
    };
    let (width, height) = (gray.cols(), gray.rows());
    let hs = half_size(width, height);
    if spec.region_half.size().map_err(msg)? != hs {
        return Err(CvError::FrameSize { width, height });
    }
    imgproc::resize(gray, &mut s.half, hs, 0.0, 0.0, imgproc::INTER_AREA).map_err(msg)?;
    let k = spec.kernel_half_px.max(3) | 1;
    let kernel =
        imgproc::get_structuring_element(imgproc::MORPH_RECT, Size::new(k, k), Point::new(-1, -1))
            .map_err(msg)?;
    imgproc::morphology_ex(
        &s.half,
        &mut s.blackhat,
        imgproc::MORPH_BLACKHAT,
        &kernel,
        Point::new(-1, -1),
        1,
        core::BORDER_REPLICATE,
        imgproc::morphology_default_border_value().map_err(msg)?,
    )
    .map_err(msg)?;
    core::bitwise_and(
        &s.blackhat,
        &spec.region_half,
        &mut s.masked,
        &core::no_array(),
    )
    .map_err(msg)?;
    let mut peak = 0.0;
    core::min_max_loc(
        &s.masked,
        None,
        Some(&mut peak),
        None,
        None,
        &core::no_array(),
    )
    .map_err(msg)?;
    let thr = (0.5 * peak).max(spec.min_contrast);
    imgproc::threshold(&s.masked, &mut s.binary, thr, 255.0, imgproc::THRESH_BINARY)
        .map_err(msg)?;
    // Labels only: OpenCV's statistics pass visits every pixel for every label including the
    // background and costs four times the labelling; the blobs' boxes and areas are gathered
    // here in one pass over the labels instead.
    let n = imgproc::connected_components_with_algorithm(
        &s.binary,
        &mut s.labels,
        8,
        core::CV_32S,
        imgproc::CCL_DEFAULT,
    )
    .map_err(msg)?;
    let mut out = reuse.unwrap_or(CoarseFrame {
        width,
        height,
        gray: Vec::new(),
        half_width: hs.width,
        own_half: Vec::new(),
        mask_half: Vec::new(),
        blobs: Vec::new(),
    });
    out.width = width;
    out.height = height;
    out.half_width = hs.width;
    out.blobs.clear();
    // Per label: x0, y0, x1, y1 (inclusive, half resolution) and the pixel count.
    let n = n.max(1) as usize;
    s.boxes.clear();
    s.boxes
        .resize(n, [i32::MAX, i32::MAX, i32::MIN, i32::MIN, 0]);
    let labels: &[i32] = s.labels.data_typed().map_err(msg)?;
    let hw = hs.width as usize;
    for (y, row) in labels.chunks_exact(hw).enumerate() {
        for (x, &l) in row.iter().enumerate() {
            if l > 0 {
                let b = &mut s.boxes[l as usize];
                let (x, y) = (x as i32, y as i32);
                b[0] = b[0].min(x);
                b[1] = b[1].min(y);
                b[2] = b[2].max(x);
                b[3] = b[3].max(y);
                b[4] += 1;
            }
        }
    }
    for b in s.boxes.iter().skip(1).filter(|b| b[4] > 0) {
        out.blobs.push(CoarseBlob {
            bbox: [
                2 * b[0],
                2 * b[1],
                (2 * (b[2] + 1)).min(width),
                (2 * (b[3] + 1)).min(height),
            ],
            area_px: 4.0 * b[4] as f64,
        });
    }
    let d = spec.dilate_half_px.max(1) | 1;
    let dk = imgproc::get_structuring_element(
        imgproc::MORPH_ELLIPSE,
        Size::new(d, d),
        Point::new(-1, -1),
    )
    .map_err(msg)?;
    imgproc::dilate(
        &s.binary,
        &mut s.dilated,
        &dk,
        Point::new(-1, -1),
        1,
        core::BORDER_CONSTANT,
        imgproc::morphology_default_border_value().map_err(msg)?,
    )
    .map_err(msg)?;
    copy_bytes(gray, &mut out.gray)?;
    copy_bytes(&s.binary, &mut out.own_half)?;
    copy_bytes(&s.dilated, &mut out.mask_half)?;
    Ok(out)
}

/// Morphological closing of a gray patch (row-major `w`×`h`) with an elliptical kernel of
/// diameter `k` px: the patch with its dark structures narrower than `k` filled in from
/// around them (the spatial stand-in for a background no frame shows).
pub fn closing_of(patch: &[u8], w: i32, h: i32, k: i32) -> CvResult<Vec<u8>> {
    init();
    let src = Mat::new_rows_cols_with_data(h, w, patch).map_err(msg)?;
    let k = k.max(3) | 1;
    let kernel = imgproc::get_structuring_element(
        imgproc::MORPH_ELLIPSE,
        Size::new(k, k),
        Point::new(-1, -1),
    )
    .map_err(msg)?;
    let mut dst = Mat::default();
    imgproc::morphology_ex(
        &src,
        &mut dst,
        imgproc::MORPH_CLOSE,
        &kernel,
        Point::new(-1, -1),
        1,
        core::BORDER_REPLICATE,
        imgproc::morphology_default_border_value().map_err(msg)?,
    )
    .map_err(msg)?;
    Ok(dst.data_bytes().map_err(msg)?.to_vec())
}

/// Outer outlines of a binary patch (row-major `w`×`h`, non-zero = inside), shifted by
/// `offset` into frame pixels; the largest first.
pub fn outlines_of(
    binary: &[u8],
    w: i32,
    h: i32,
    offset: (i32, i32),
) -> CvResult<Vec<Vec<Vector2<f64>>>> {
    init();
    let src = Mat::new_rows_cols_with_data(h, w, binary)
        .map_err(msg)?
        .try_clone()
        .map_err(msg)?;
    let mut contours: Vector<Vector<Point>> = Vector::new();
    imgproc::find_contours(
        &src,
        &mut contours,
        imgproc::RETR_EXTERNAL,
        imgproc::CHAIN_APPROX_NONE,
        Point::new(offset.0, offset.1),
    )
    .map_err(msg)?;
    let mut out: Vec<(f64, Vec<Vector2<f64>>)> = contours
        .iter()
        .map(|c| {
            let a = imgproc::contour_area(&c, false).unwrap_or(0.0);
            (
                a,
                c.iter()
                    .map(|q| Vector2::new(q.x as f64, q.y as f64))
                    .collect(),
            )
        })
        .collect();
    out.sort_by(|a, b| b.0.total_cmp(&a.0));
    Ok(out.into_iter().map(|c| c.1).collect())
}

/// The weights of a marker's centroid ([`refine_marker`]) ramp from the dark core's level
/// (1) to this share of the way to its surroundings' level (0). `calibrate` uses 0.7: a pixel
/// less than 30 % as dark as the marker weighs nothing, so a grout line or a caustic beside a
/// marker does not pull its centre (the ramp is a symmetric function of a pixel's coverage by
/// the marker: unbiased for a round one). On the shipped renders (tiles 0.15 m, markers 2–5 cm
/// from grout) it puts the centres 0.03–0.05 px RMS from the truth, where the full ramp gave
/// 0.15–0.17 px.
pub const MARKER_WEIGHT_TOP: f64 = 0.7;
/// The full ramp, to the surroundings' level: `process`'s refinement of clicked points, kept
/// as it was measured (switching it to [`MARKER_WEIGHT_TOP`] improved the practice tracks by
/// 0.03–0.07 mm but changes what the diagnosis of the practice runs p3 + p4 adopts; see the
/// closing note of issue 29).
pub const CLICK_WEIGHT_TOP: f64 = 1.0;

/// Sub-pixel centre of a dark reference marker near a clicked pixel, and the radius of its
/// dark core \[px\]: within a window of `radius` px, Otsu's threshold splits dark from light,
/// the dark component nearest the click is the marker, and its darkness-weighted centroid over
/// the component grown by 2 px (weights ramping from the core's level to `top` of the way to
/// its surroundings': [`MARKER_WEIGHT_TOP`], [`CLICK_WEIGHT_TOP`]) is the centre. `None` when
/// nothing marker-like is there.
pub fn refine_marker(
    gray: &Mat,
    click: Vector2<f64>,
    radius: i32,
    top: f64,
) -> CvResult<Option<(Vector2<f64>, f64)>> {
    init();
    let (u0, v0) = (click.x.round() as i32, click.y.round() as i32);
    let (x0, y0) = (u0 - radius, v0 - radius);
    let side = 2 * radius + 1;
    if x0 < 0 || y0 < 0 || x0 + side > gray.cols() || y0 + side > gray.rows() {
        return Ok(None);
    }
    let roi = Mat::roi(gray, core::Rect::new(x0, y0, side, side))
        .map_err(msg)?
        .try_clone()
        .map_err(msg)?;
    let mut dark = Mat::default();
    imgproc::threshold(
        &roi,
        &mut dark,
        0.0,
        255.0,
        imgproc::THRESH_BINARY_INV | imgproc::THRESH_OTSU,
    )
    .map_err(msg)?;
    let (mut labels, mut stats, mut cents) = (Mat::default(), Mat::default(), Mat::default());
    let n = imgproc::connected_components_with_stats(
        &dark,
        &mut labels,
        &mut stats,
        &mut cents,
        8,
        core::CV_32S,
    )
    .map_err(msg)?;
    let mut best: Option<(i32, f64)> = None;
    for i in 1..n {
        let cx = *cents.at_2d::<f64>(i, 0).map_err(msg)?;
        let cy = *cents.at_2d::<f64>(i, 1).map_err(msg)?;
        let area = *stats.at_2d::<i32>(i, imgproc::CC_STAT_AREA).map_err(msg)?;
        let dist = ((cx - radius as f64).powi(2) + (cy - radius as f64).powi(2)).sqrt();
        if area >= 4 && dist < 0.6 * radius as f64 && best.is_none_or(|b| dist < b.1) {
            best = Some((i, dist));
        }
    }
    let Some((label, _)) = best else {
        return Ok(None);
    };
    let g = roi.data_bytes().map_err(msg)?;
    let lab: &[i32] = labels.data_typed().map_err(msg)?;
    let s = side as usize;
    let inside: Vec<bool> = lab.iter().map(|&l| l == label).collect();
    // Rings of 2 px (region) and 4 px (surroundings) around the component.
    let near = |i: usize, r: i64| {
        let (y, x) = ((i / s) as i64, (i % s) as i64);
        for dy in -r..=r {
            for dx in -r..=r {
                let (yy, xx) = (y + dy, x + dx);
                if yy >= 0
                    && xx >= 0
                    && (yy as usize) < s
                    && (xx as usize) < s
                    && inside[yy as usize * s + xx as usize]
                {
                    return true;
                }
            }
        }
        false
    };
    let mut core_levels = Vec::new();
    let mut around = Vec::new();
    let mut region = vec![false; s * s];
    for i in 0..s * s {
        if inside[i] {
            core_levels.push(g[i]);
            region[i] = true;
        } else if near(i, 2) {
            region[i] = true;
        } else if near(i, 4) {
            around.push(g[i]);
        }
    }
    let (Some(lo), Some(hi)) = (median_u8(&mut core_levels), median_u8(&mut around)) else {
        return Ok(None);
    };
    if hi - lo < 20.0 {
        return Ok(None);
    }
    let (mut a, mut sx, mut sy) = (0.0, 0.0, 0.0);
    for i in 0..s * s {
        if !region[i] {
            continue;
        }
        let level = lo + top * (hi - lo);
        let w = ((level - g[i] as f64) / (level - lo)).clamp(0.0, 1.0);
        a += w;
        sx += w * (i % s) as f64;
        sy += w * (i / s) as f64;
    }
    if a <= 0.0 {
        return Ok(None);
    }
    let r = (core_levels.len() as f64 / std::f64::consts::PI).sqrt();
    Ok(Some((
        Vector2::new(x0 as f64 + sx / a, y0 as f64 + sy / a),
        r,
    )))
}

/// Dark round blobs of a gray image (OpenCV's `SimpleBlobDetector`): centre \[px\] and
/// diameter \[px\]. Thresholds 10, 20, …, 230 gray levels, a blob kept when it persists over
/// at least two; 3 px² up to 1 % of the image; round (circularity ≥ 0.6; a circle seen by a
/// tilted camera is an ellipse, so inertia ratio ≥ 0.25) and convex (≥ 0.85).
pub fn dark_round_blobs(gray: &Mat) -> CvResult<Vec<(Vector2<f64>, f64)>> {
    use opencv::features2d::{SimpleBlobDetector, SimpleBlobDetector_Params};
    init();
    let mut p = SimpleBlobDetector_Params::default().map_err(msg)?;
    p.threshold_step = 10.0;
    p.min_threshold = 10.0;
    p.max_threshold = 230.0;
    p.min_repeatability = 2;
    p.min_dist_between_blobs = 3.0;
    p.filter_by_color = true;
    p.blob_color = 0;
    p.filter_by_area = true;
    p.min_area = 3.0;
    p.max_area = (0.01 * gray.cols() as f64 * gray.rows() as f64) as f32;
    p.filter_by_circularity = true;
    p.min_circularity = 0.6;
    p.max_circularity = f32::MAX;
    p.filter_by_inertia = true;
    p.min_inertia_ratio = 0.25;
    p.max_inertia_ratio = f32::MAX;
    p.filter_by_convexity = true;
    p.min_convexity = 0.85;
    p.max_convexity = f32::MAX;
    let mut det = SimpleBlobDetector::create(p).map_err(msg)?;
    let mut kps: Vector<core::KeyPoint> = Vector::new();
    det.detect(gray, &mut kps, &core::no_array()).map_err(msg)?;
    Ok(kps
        .iter()
        .map(|k| {
            (
                Vector2::new(k.pt().x as f64, k.pt().y as f64),
                k.size() as f64,
            )
        })
        .collect())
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

/// The first frame of a video (or image folder), in gray levels, for the marker refinement.
pub fn first_gray_frame(path: &Path) -> CvResult<Option<Mat>> {
    let Ok((mut src, _)) = FrameSource::open_luma(path) else {
        return Ok(None);
    };
    match src.next_frame() {
        Ok(Some(f)) => Ok(Some(to_gray(&f.image)?)),
        _ => Ok(None),
    }
}

/// Moments of the union of `polys` (pool metres), rasterised on a grid of `cell` m with
/// sub-cell vertex precision: the ground truth of a silhouette that is not one simple polygon
/// (links and round joint housings). Its error is a small fraction of `cell`.
pub fn union_moments(
    polys: &[Vec<Vector2<f64>>],
    cell: f64,
) -> CvResult<Option<crate::geometry::Moments>> {
    init();
    let (mut lo, mut hi) = (
        Vector2::new(f64::MAX, f64::MAX),
        Vector2::new(f64::MIN, f64::MIN),
    );
    for p in polys.iter().flatten() {
        lo = lo.inf(p);
        hi = hi.sup(p);
    }
    if lo.x > hi.x {
        return Ok(None);
    }
    let w = ((hi.x - lo.x) / cell).ceil() as i32 + 2;
    let h = ((hi.y - lo.y) / cell).ceil() as i32 + 2;
    let mut m =
        Mat::new_rows_cols_with_default(h, w, core::CV_8UC1, Scalar::all(0.0)).map_err(msg)?;
    let s = (1 << SHIFT) as f64;
    for poly in polys {
        let pts: Vector<Vector<Point>> = std::iter::once(
            poly.iter()
                .map(|p| {
                    // Cell (i, j) is centred at lo + (i, j)·cell.
                    let q = (p - lo) / cell;
                    Point::new((q.x * s).round() as i32, (q.y * s).round() as i32)
                })
                .collect(),
        )
        .collect();
        imgproc::fill_poly(
            &mut m,
            &pts,
            Scalar::all(1.0),
            imgproc::LINE_8,
            SHIFT,
            Point::new(0, 0),
        )
        .map_err(msg)?;
    }
    let mo = imgproc::moments(&m, true).map_err(msg)?;
    if mo.m00 <= 0.0 {
        return Ok(None);
    }
    let a = cell * cell;
    let (cx, cy) = (mo.m10 / mo.m00, mo.m01 / mo.m00);
    Ok(Some(crate::geometry::Moments {
        area: mo.m00 * a,
        centroid: lo + Vector2::new(cx, cy) * cell,
        mu20: mo.mu20 * a * cell * cell,
        mu02: mo.mu02 * a * cell * cell,
        mu11: mo.mu11 * a * cell * cell,
    }))
}

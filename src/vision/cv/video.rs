//! OpenCV for video in and out: the frame source (a video file or a folder of numbered
//! images; decoding on its own thread, Motion-JPEG frames decoded to luma directly), why a
//! file does not open, and the writer of overlay and rendered videos (MJPG AVI, MPEG-4 MP4).

use super::to_gray;
use super::{init, msg, CvError, CvResult};
use opencv::core::{self, Mat, Scalar, Size, Vector};
use opencv::prelude::*;
use opencv::{imgcodecs, videoio};
use std::path::{Path, PathBuf};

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
    /// A Motion-JPEG frame read but not decoded yet ([`FrameSource::next_frame_deferred`]): its
    /// compressed bytes; `image` is then a buffer to decode into, and [`Frame::decode`] decodes.
    pub jpeg: Option<Vec<u8>>,
}

impl Frame {
    /// The decoded image's width and height \[px\], `None` for a damaged (empty) frame or one
    /// not decoded yet.
    pub fn size(&self) -> Option<(i32, i32)> {
        (self.damaged.is_none() && self.jpeg.is_none() && !self.image.empty())
            .then(|| (self.image.cols(), self.image.rows()))
    }

    /// Decode a deferred frame to its luma plane, into `image`'s buffer when it has the size:
    /// afterwards `image` holds it, or `damaged` says why it could not be decoded (`image` is
    /// then empty). A decoded frame is left as it is.
    pub fn decode(&mut self) {
        if let Some(jpeg) = self.jpeg.take() {
            match decode_luma(&jpeg, std::mem::take(&mut self.image)) {
                Ok(m) => self.image = m,
                Err(e) => self.damaged = Some(e.to_string()),
            }
        }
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

pub(super) fn numbered_images(dir: &Path) -> Result<Vec<(usize, PathBuf)>, SourceError> {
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
            let cap = open_raw(path)?;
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

    /// As [`FrameSource::next_frame_into`], but a Motion-JPEG frame of a luma source comes
    /// still compressed ([`Frame::jpeg`], `image` the buffer to decode into) for
    /// [`Frame::decode`] to decode on any thread: the frames of a Motion-JPEG video are
    /// independent images, so a pipeline decodes them in parallel. Other sources decode here.
    pub fn next_frame_deferred(&mut self, image: Mat) -> Result<Option<Frame>, SourceError> {
        let FrameSource::Luma {
            cap,
            next,
            packet,
            first,
            fps,
        } = self
        else {
            return self.next_frame_into(image);
        };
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
        let jpeg = packet
            .data_bytes()
            .map_err(|e| decode_err(msg(e).to_string()))?
            .to_vec();
        let f = Frame {
            index: *next,
            timestamp: (*fps > 0.0).then(|| *next as f64 / *fps),
            image,
            damaged: None,
            jpeg: Some(jpeg),
        };
        *next += 1;
        Ok(Some(f))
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
                    jpeg: None,
                };
                *next += 1;
                Ok(Some(f))
            }
            FrameSource::Luma { .. } => {
                let mut f = self.next_frame_deferred(image)?;
                if let Some(f) = f.as_mut() {
                    f.decode();
                }
                Ok(f)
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
                    jpeg: None,
                }))
            }
        }
    }
}

/// The luma plane of one JPEG image (`zune-jpeg`: only the Y component is decoded, not the
/// chroma), into `image`'s buffer when it has the size.
pub(super) fn decode_luma(jpeg: &[u8], image: Mat) -> CvResult<Mat> {
    use zune_jpeg::zune_core::{colorspace::ColorSpace, options::DecoderOptions};
    let options = DecoderOptions::new_fast().jpeg_set_out_colorspace(ColorSpace::Luma);
    let mut decoder = zune_jpeg::JpegDecoder::new_with_options(
        zune_jpeg::zune_core::bytestream::ZCursor::new(jpeg),
        options,
    );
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

/// A video writer: Motion-JPEG in an AVI (every frame a JPEG of the given quality), or, for a
/// path ending in `.mp4`, MPEG-4 Part 2 in an MP4 through FFmpeg (inter-frame compression:
/// about a quarter of the MJPG size at quality 12 on pool footage; FFmpeg's default bit rate, the
/// quality is not used).
pub struct VideoOut {
    writer: videoio::VideoWriter,
    path: PathBuf,
    frames: usize,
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
        Ok(VideoOut {
            writer,
            path: path.to_path_buf(),
            frames: 0,
        })
    }
    pub fn write(&mut self, frame: &Mat) -> CvResult<()> {
        self.writer.write(frame).map_err(msg)?;
        self.frames += 1;
        Ok(())
    }
    /// Close the file and read it back: OpenCV's writers do not report a write that failed
    /// (a full disk, a file-size limit), so a video that does not hold every frame written
    /// is an error here (its callers then remove it) instead of a truncated file.
    pub fn finish(mut self) -> CvResult<()> {
        self.writer.release().map_err(msg)?;
        let readable = frames_in(&self.path);
        if readable != Some(self.frames) {
            return Err(CvError::Incomplete {
                path: self.path.clone(),
                written: self.frames,
                readable: readable.unwrap_or(0),
            });
        }
        Ok(())
    }
}

/// A video opened by FFmpeg in raw mode: each `grab`/`read` yields a compressed packet, not a
/// decoded frame; `None` when it does not open.
fn open_raw(path: &Path) -> Option<videoio::VideoCapture> {
    let params: Vector<i32> = [videoio::CAP_PROP_FORMAT, -1].into_iter().collect();
    let cap = videoio::VideoCapture::from_file_with_params(
        path.to_string_lossy().as_ref(),
        videoio::CAP_FFMPEG,
        &params,
    )
    .ok()?;
    cap.is_opened().unwrap_or(false).then_some(cap)
}

/// How many frames a video file holds, counted packet by packet without decoding (FFmpeg's raw
/// mode); `None` when it does not open.
fn frames_in(path: &Path) -> Option<usize> {
    let mut cap = open_raw(path)?;
    let mut n = 0;
    while cap.grab().unwrap_or(false) {
        n += 1;
    }
    Some(n)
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

//! OpenCV for the background detector: the frame at half size against the background, the
//! region of the pool, the coarse blobs with their closed outlines.

use super::draw::{fixed, SHIFT};
use super::{grown_within, init, msg, CvError, CvResult};
use nalgebra::Vector2;
use opencv::core::{self, Mat, Point, Scalar, Size, Vector};
use opencv::imgproc;
use opencv::prelude::*;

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
    /// The box of `region_half`'s non-zero pixels.
    region_box: core::Rect,
    /// Side of the square black-hat kernel at half resolution \[px\]: wider than the body.
    pub kernel_half_px: i32,
    /// Diameter of the dilation that turns the blobs into a background exclusion mask [px,
    /// half resolution].
    pub dilate_half_px: i32,
    /// Smallest darkness of a robot against its surroundings [gray levels].
    pub min_contrast: f64,
}

impl CoarseSpec {
    pub fn new(
        region_half: Mat,
        kernel_half_px: i32,
        dilate_half_px: i32,
        min_contrast: f64,
    ) -> CvResult<Self> {
        let region_box = imgproc::bounding_rect(&region_half).map_err(msg)?;
        Ok(Self {
            region_half,
            region_box,
            kernel_half_px,
            dilate_half_px,
            min_contrast,
        })
    }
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

pub(super) fn copy_bytes(m: &Mat, out: &mut Vec<u8>) -> CvResult<()> {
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
    black_hat_in_region(
        &s.half,
        &spec.region_half,
        spec.region_box,
        spec.kernel_half_px.max(3) | 1,
        &mut s.blackhat,
        &mut s.masked,
    )?;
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
    // The blobs exist only within the box of the thresholded pixels (`occupied`, its origin
    // even so that the labelling's 2×2 blocks fall as on the whole frame): the labelling and
    // the dilation run there, and everything outside it is 0, the dilation's neutral value.
    let occupied = even_origin(imgproc::bounding_rect(&s.binary).map_err(msg)?);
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
    blob_boxes(&s.binary, occupied, &mut s.labels, &mut s.boxes)?;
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
    dilate_within(&s.binary, occupied, d, &mut s.dilated)?;
    copy_bytes(gray, &mut out.gray)?;
    copy_bytes(&s.binary, &mut out.own_half)?;
    copy_bytes(&s.dilated, &mut out.mask_half)?;
    Ok(out)
}

/// The black-hat of `half` (closing by a `k`×`k` square minus the image, borders replicated)
/// within `region` (non-zero pixels all inside `region_box`), 0 outside it, into `masked`
/// (`half`'s size). Computed on the region's box grown by the kernel's radius, a region of
/// interest of `half`: the dilation reads the pixels around it from `half` (OpenCV
/// extrapolates only at `half`'s own edges), and the erosion of the grown box is exact
/// within the radius of its edges' inside, so the box's values equal the whole frame's.
fn black_hat_in_region(
    half: &Mat,
    region: &Mat,
    region_box: core::Rect,
    k: i32,
    blackhat: &mut Mat,
    masked: &mut Mat,
) -> CvResult<()> {
    let size = half.size().map_err(msg)?;
    zero_filled(masked, size)?;
    if region_box.width <= 0 || region_box.height <= 0 {
        return Ok(());
    }
    let grown = grown_within(region_box, (k - 1) / 2, size.width, size.height);
    let kernel =
        imgproc::get_structuring_element(imgproc::MORPH_RECT, Size::new(k, k), Point::new(-1, -1))
            .map_err(msg)?;
    let from = Mat::roi(half, grown).map_err(msg)?;
    imgproc::morphology_ex(
        &from,
        blackhat,
        imgproc::MORPH_BLACKHAT,
        &kernel,
        Point::new(-1, -1),
        1,
        core::BORDER_REPLICATE,
        imgproc::morphology_default_border_value().map_err(msg)?,
    )
    .map_err(msg)?;
    let inner = core::Rect::new(
        region_box.x - grown.x,
        region_box.y - grown.y,
        region_box.width,
        region_box.height,
    );
    let hat = Mat::roi(blackhat, inner).map_err(msg)?;
    let within = Mat::roi(region, region_box).map_err(msg)?;
    let mut to = Mat::roi_mut(masked, region_box).map_err(msg)?;
    core::bitwise_and(&hat, &within, &mut to, &core::no_array()).map_err(msg)
}

/// `out` made a zero `size` image of bytes (reallocated only when its size or type differs).
fn zero_filled(out: &mut Mat, size: Size) -> CvResult<()> {
    if out.size().map_err(msg)? != size || out.typ() != core::CV_8UC1 {
        *out = Mat::new_size_with_default(size, core::CV_8UC1, Scalar::all(0.0)).map_err(msg)?;
    } else {
        out.set_to(&Scalar::all(0.0), &core::no_array())
            .map_err(msg)?;
    }
    Ok(())
}

/// `r` with its origin moved down to even coordinates (and its far corner kept).
fn even_origin(r: core::Rect) -> core::Rect {
    let (x0, y0) = (r.x & !1, r.y & !1);
    core::Rect::new(x0, y0, r.x + r.width - x0, r.y + r.height - y0)
}

/// Per 8-connected blob of `binary` (all of whose non-zero pixels lie in `within`): x0, y0,
/// x1, y1 (inclusive, `binary`'s pixels) and the pixel count, indexed by label (0, the
/// background, unused). Labels only: OpenCV's statistics pass visits every pixel for every
/// label including the background and costs four times the labelling; the boxes and areas
/// are gathered here in one pass over the labels instead.
fn blob_boxes(
    binary: &Mat,
    within: core::Rect,
    labels: &mut Mat,
    boxes: &mut Vec<[i32; 5]>,
) -> CvResult<()> {
    boxes.clear();
    if within.width <= 0 || within.height <= 0 {
        return Ok(());
    }
    let roi = Mat::roi(binary, within).map_err(msg)?;
    let n = imgproc::connected_components_with_algorithm(
        &roi,
        labels,
        8,
        core::CV_32S,
        imgproc::CCL_DEFAULT,
    )
    .map_err(msg)?;
    let n = n.max(1) as usize;
    boxes.resize(n, [i32::MAX, i32::MAX, i32::MIN, i32::MIN, 0]);
    let labels: &[i32] = labels.data_typed().map_err(msg)?;
    for (y, row) in labels.chunks_exact(within.width as usize).enumerate() {
        for (x, &l) in row.iter().enumerate() {
            if l > 0 {
                let b = &mut boxes[l as usize];
                let (x, y) = (within.x + x as i32, within.y + y as i32);
                b[0] = b[0].min(x);
                b[1] = b[1].min(y);
                b[2] = b[2].max(x);
                b[3] = b[3].max(y);
                b[4] += 1;
            }
        }
    }
    Ok(())
}

/// `binary` dilated by an elliptical kernel of diameter `d` (odd) into `out` (`binary`'s
/// size), computed on `within` (which holds every non-zero pixel) grown by the kernel's
/// radius: elsewhere the dilation of zeros is zero, and so is the border value OpenCV uses.
fn dilate_within(binary: &Mat, within: core::Rect, d: i32, out: &mut Mat) -> CvResult<()> {
    let size = binary.size().map_err(msg)?;
    zero_filled(out, size)?;
    if within.width <= 0 || within.height <= 0 {
        return Ok(());
    }
    let grown = grown_within(within, (d - 1) / 2, size.width, size.height);
    let kernel = imgproc::get_structuring_element(
        imgproc::MORPH_ELLIPSE,
        Size::new(d, d),
        Point::new(-1, -1),
    )
    .map_err(msg)?;
    let from = Mat::roi(binary, grown).map_err(msg)?;
    let mut to = Mat::roi_mut(out, grown).map_err(msg)?;
    imgproc::dilate(
        &from,
        &mut to,
        &kernel,
        Point::new(-1, -1),
        1,
        core::BORDER_CONSTANT,
        imgproc::morphology_default_border_value().map_err(msg)?,
    )
    .map_err(msg)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A binary half frame with blobs at odd and even places, one touching the frame's edge.
    fn binary(width: i32, height: i32, rects: &[[i32; 4]]) -> Mat {
        let mut m = Mat::new_rows_cols_with_default(height, width, core::CV_8UC1, Scalar::all(0.0))
            .unwrap();
        for r in rects {
            let mut roi = Mat::roi_mut(&mut m, core::Rect::new(r[0], r[1], r[2], r[3])).unwrap();
            roi.set_to(&Scalar::all(255.0), &core::no_array()).unwrap();
        }
        m
    }

    #[test]
    fn blobs_and_dilation_within_the_occupied_box_equal_the_whole_frames() {
        let whole = |m: &Mat| core::Rect::new(0, 0, m.cols(), m.rows());
        let cases: [&[[i32; 4]]; 4] = [
            &[[41, 17, 9, 3], [60, 18, 2, 7], [43, 31, 1, 1]],
            &[[0, 0, 5, 4], [70, 50, 10, 10]],
            &[[33, 29, 1, 1]],
            &[],
        ];
        for rects in cases {
            let b = binary(80, 60, rects);
            let occupied = even_origin(imgproc::bounding_rect(&b).unwrap());
            let (mut labels, mut boxes_all, mut boxes_in) = (Mat::default(), vec![], vec![]);
            blob_boxes(&b, whole(&b), &mut labels, &mut boxes_all).unwrap();
            blob_boxes(&b, occupied, &mut labels, &mut boxes_in).unwrap();
            let real = |v: &[[i32; 5]]| {
                v.iter()
                    .skip(1)
                    .filter(|b| b[4] > 0)
                    .copied()
                    .collect::<Vec<_>>()
            };
            assert_eq!(real(&boxes_all), real(&boxes_in), "{rects:?}");
            assert_eq!(real(&boxes_in).len(), rects.len(), "{rects:?}");
            for d in [3, 9, 15] {
                let (mut all, mut within) = (Mat::default(), Mat::default());
                dilate_within(&b, whole(&b), d, &mut all).unwrap();
                dilate_within(&b, occupied, d, &mut within).unwrap();
                let mut reference = Mat::default();
                let k = imgproc::get_structuring_element(
                    imgproc::MORPH_ELLIPSE,
                    Size::new(d, d),
                    Point::new(-1, -1),
                )
                .unwrap();
                imgproc::dilate(
                    &b,
                    &mut reference,
                    &k,
                    Point::new(-1, -1),
                    1,
                    core::BORDER_CONSTANT,
                    imgproc::morphology_default_border_value().unwrap(),
                )
                .unwrap();
                assert_eq!(
                    within.data_bytes().unwrap(),
                    reference.data_bytes().unwrap()
                );
                assert_eq!(all.data_bytes().unwrap(), reference.data_bytes().unwrap());
                // Reused: a second frame with other blobs leaves nothing of the first.
                let other = binary(80, 60, &[[10, 10, 2, 2]]);
                let occ = even_origin(imgproc::bounding_rect(&other).unwrap());
                dilate_within(&other, occ, d, &mut within).unwrap();
                let nonzero = core::count_non_zero(&within).unwrap();
                assert!(nonzero > 0 && nonzero < (2 + d) * (2 + d), "{nonzero}");
            }
        }
    }

    /// The black-hat within the region's box equals the whole frame's black-hat masked by the
    /// region, for regions inside the frame, touching its edges, one pixel, and empty.
    #[test]
    fn the_black_hat_within_the_regions_box_equals_the_whole_frames() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(3);
        let (w, h) = (96, 70);
        let bytes: Vec<u8> = (0..w * h).map(|_| rng.random_range(0..=255u8)).collect();
        let half = Mat::new_rows_cols_with_data(h, w, &bytes)
            .unwrap()
            .try_clone()
            .unwrap();
        for rect in [
            [20, 11, 40, 30],
            [0, 0, 50, 70],
            [60, 40, 36, 30],
            [33, 33, 1, 1],
            [0, 0, 96, 70],
        ] {
            let region = binary(w, h, &[rect]);
            // A region that is not a rectangle: a hole cut in it.
            let mut region = region;
            if rect[2] > 10 {
                let mut hole =
                    Mat::roi_mut(&mut region, core::Rect::new(rect[0] + 3, rect[1] + 3, 4, 4))
                        .unwrap();
                hole.set_to(&Scalar::all(0.0), &core::no_array()).unwrap();
            }
            let region_box = imgproc::bounding_rect(&region).unwrap();
            for k in [3, 9, 15] {
                let (mut bh, mut masked) = (Mat::default(), Mat::default());
                black_hat_in_region(&half, &region, region_box, k, &mut bh, &mut masked).unwrap();
                let kernel = imgproc::get_structuring_element(
                    imgproc::MORPH_RECT,
                    Size::new(k, k),
                    Point::new(-1, -1),
                )
                .unwrap();
                let (mut whole, mut reference) = (Mat::default(), Mat::default());
                imgproc::morphology_ex(
                    &half,
                    &mut whole,
                    imgproc::MORPH_BLACKHAT,
                    &kernel,
                    Point::new(-1, -1),
                    1,
                    core::BORDER_REPLICATE,
                    imgproc::morphology_default_border_value().unwrap(),
                )
                .unwrap();
                core::bitwise_and(&whole, &region, &mut reference, &core::no_array()).unwrap();
                // Not vacuous: the black-hat of random levels is mostly positive.
                assert!(rect[2] * rect[3] < 100 || core::count_non_zero(&reference).unwrap() > 0);
                assert_eq!(
                    masked.data_bytes().unwrap(),
                    reference.data_bytes().unwrap(),
                    "{rect:?} k {k}"
                );
            }
        }
        let (mut bh, mut masked) = (Mat::default(), Mat::default());
        let empty = binary(w, h, &[]);
        let none = imgproc::bounding_rect(&empty).unwrap();
        black_hat_in_region(&half, &empty, none, 9, &mut bh, &mut masked).unwrap();
        assert_eq!(core::count_non_zero(&masked).unwrap(), 0);
    }
}

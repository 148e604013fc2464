use opencv::prelude::*;
use opencv::{core, imgcodecs, imgproc, videoio};
fn main() -> opencv::Result<()> {
    let a: Vec<String> = std::env::args().collect();
    let mut cap = videoio::VideoCapture::from_file(&a[1], videoio::CAP_FFMPEG)?;
    let want: i32 = a[2].parse().unwrap();
    let mut f = Mat::default();
    for _ in 0..=want {
        cap.read(&mut f)?;
    }
    let mut g = Mat::default();
    imgproc::cvt_color(&f, &mut g, imgproc::COLOR_BGR2GRAY, 0)?;
    let mut b = Mat::default();
    imgproc::gaussian_blur(
        &g,
        &mut b,
        core::Size::new(0, 0),
        1.0,
        1.0,
        core::BORDER_REPLICATE,
    )?;
    let mut e = Mat::default();
    imgproc::canny(&b, &mut e, 20.0, 60.0, 3, true)?;
    let mut big = Mat::default();
    let roi = Mat::roi(
        &f,
        core::Rect::new(a[3].parse().unwrap(), a[4].parse().unwrap(), 160, 120),
    )?;
    imgproc::resize(
        &roi,
        &mut big,
        core::Size::new(640, 480),
        0.0,
        0.0,
        imgproc::INTER_NEAREST,
    )?;
    imgcodecs::imwrite("/tmp/r/frame.png", &big, &core::Vector::new())?;
    let roi = Mat::roi(
        &e,
        core::Rect::new(a[3].parse().unwrap(), a[4].parse().unwrap(), 160, 120),
    )?;
    imgproc::resize(
        &roi,
        &mut big,
        core::Size::new(640, 480),
        0.0,
        0.0,
        imgproc::INTER_NEAREST,
    )?;
    imgcodecs::imwrite("/tmp/r/edges.png", &big, &core::Vector::new())?;
    Ok(())
}

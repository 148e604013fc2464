use eeltrack::vision::cv::FrameSource;
use std::time::Instant;
fn main() {
    let a: Vec<String> = std::env::args().collect();
    let t = Instant::now();
    let (mut src, _) = FrameSource::open(std::path::Path::new(&a[1])).unwrap();
    let mut n = 0;
    while let Some(_f) = src.next_frame().unwrap() {
        n += 1;
    }
    println!(
        "{n} frames {:?} -> {:.0} fps",
        t.elapsed(),
        n as f64 / t.elapsed().as_secs_f64()
    );
}

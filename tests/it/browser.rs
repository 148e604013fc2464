//! Headless Chromium for the report tests: Debian's `chromium` (scripts/setup.sh installs it).

use std::path::Path;

/// Flags for a headless run that touches nothing outside its profile folder.
pub const FLAGS: [&str; 8] = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
];

pub fn chromium() -> Option<&'static str> {
    ["chromium", "chromium-browser"].into_iter().find(|c| {
        std::process::Command::new(c)
            .arg("--version")
            .output()
            .is_ok()
    })
}

/// Open `html` in a window `width` px wide and read what the page's own script found once it
/// loaded: "decoded/total" images and how many elements stick out of their parent (or the
/// page out of the window).
pub fn open(html: &Path, scratch: &Path, width: u32) -> (String, usize) {
    let browser = chromium()
        .expect("Debian's chromium is needed for this test: scripts/setup.sh installs it");
    let profile = scratch.join("chromium-profile");
    let out = std::process::Command::new(browser)
        .args(FLAGS)
        .arg(format!("--user-data-dir={}", profile.display()))
        .arg(format!("--window-size={width},900"))
        .args(["--virtual-time-budget=10000", "--dump-dom"])
        .arg(format!("file://{}", html.display()))
        .output()
        .unwrap();
    let dom = String::from_utf8_lossy(&out.stdout);
    let attr = |name: &str| -> Option<String> {
        let key = format!("{name}=\"");
        let i = dom.find(&key)? + key.len();
        let j = dom[i..].find('"')?;
        Some(dom[i..i + j].to_string())
    };
    let decoded = attr("data-images-decoded").unwrap_or_else(|| {
        panic!(
            "the page's script did not run: {}",
            &dom[..dom.len().min(400)]
        )
    });
    let overflowing = attr("data-overflowing")
        .and_then(|s| s.parse().ok())
        .expect("the page reports what overflows");
    (decoded, overflowing)
}

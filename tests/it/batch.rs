//! `eeltrack batch` (issue 6): failure isolation, resumability, kill-and-resume, shards.

use assert_cmd::Command;
use eeltrack::batch::Summary;
use std::path::Path;

/// 8 runs: 6 good (two with a run description), one corrupt video, one without calibration.
fn make_batch(dir: &Path) {
    for i in 0..8 {
        let stem = format!("run{i}");
        let v = super::cli::small_video_secs(dir, &stem, 3.0, i as u64 + 1);
        match i {
            3 => {
                let bytes = std::fs::read(&v).unwrap();
                std::fs::write(&v, &bytes[..bytes.len() / 3]).unwrap();
            }
            5 => std::fs::remove_file(dir.join(format!("{stem}.calib.toml"))).unwrap(),
            1 | 6 => std::fs::write(
                dir.join(format!("{stem}.run.toml")),
                "[gait]\nname = \"forward\"\n",
            )
            .unwrap(),
            _ => {}
        }
        std::fs::remove_file(dir.join(format!("{stem}.truth.csv"))).unwrap();
    }
}

fn batch(args: &[&str]) -> (Option<i32>, String) {
    let o = Command::cargo_bin("eeltrack")
        .unwrap()
        .arg("batch")
        .args(args)
        .output()
        .unwrap();
    (
        o.status.code(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

fn summary(out: &Path) -> Summary {
    serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap()
}

/// The parts of a summary that do not depend on where or when it ran.
fn essence(s: &Summary) -> Vec<String> {
    s.videos
        .iter()
        .map(|e| {
            format!(
                "{} {} {} {} {} {:?} {:?}",
                e.video.display(),
                e.status,
                e.reason,
                e.frames,
                e.ok,
                e.position_rmse_m,
                e.speed_ratio
            )
        })
        .collect()
}

fn mtime(p: &Path) -> std::time::SystemTime {
    std::fs::metadata(p).unwrap().modified().unwrap()
}

#[test]
fn failures_are_isolated_and_reruns_recompute_only_what_changed() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    make_batch(d);
    let out = d.join("out");
    let (code, err) = batch(&[
        d.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--jobs",
        "2",
        "--report",
        d.join("rep").to_str().unwrap(),
    ]);
    assert_eq!(code, Some(1), "{err}");
    let s = summary(&out);
    assert_eq!(s.videos.len(), 8);
    // Six computed, one attempted (the corrupt one), one with nothing to compute.
    assert_eq!((s.succeeded, s.failed, s.recomputed), (6, 2, 7), "{err}");
    let by = |n: &str| {
        s.videos
            .iter()
            .find(|e| e.video.ends_with(format!("{n}.avi")))
            .unwrap()
            .clone()
    };
    assert!(
        by("run3").reason.contains("truncated"),
        "{}",
        by("run3").reason
    );
    assert!(
        by("run5").reason.contains("no calibration found"),
        "{}",
        by("run5").reason
    );
    assert!(by("run1").position_rmse_m.unwrap() < 5e-3 && by("run1").gait == "forward");
    assert!(
        std::fs::read_to_string(out.join("summary.csv"))
            .unwrap()
            .lines()
            .count()
            == 9
    );
    assert!(d.join("rep/report.html").exists());
    // Two runs have run descriptions: the batch is diagnosed across them.
    let diag = s
        .diagnosis
        .clone()
        .expect("a diagnosis across the compared runs");
    assert_eq!(diag.runs.len(), 2);
    assert!(
        !diag.verdict.is_empty() && out.join("diagnosis.json").exists(),
        "{:?}",
        diag.verdict
    );
    // Nothing changed: nothing is recomputed.
    let t0 = mtime(&out.join("run0.track.csv"));
    let (code, _) = batch(&[d.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert_eq!(code, Some(1));
    let s2 = summary(&out);
    assert_eq!(s2.recomputed, 0);
    assert_eq!(essence(&s2), essence(&s));
    assert_eq!(mtime(&out.join("run0.track.csv")), t0);
    // One calibration changes: that run alone is recomputed.
    let c = d.join("run2.calib.toml");
    let text = std::fs::read_to_string(&c).unwrap();
    std::fs::write(&c, format!("# re-measured\n{text}")).unwrap();
    batch(&[d.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    let s3 = summary(&out);
    let recomputed: Vec<_> = s3
        .videos
        .iter()
        .filter(|e| e.recomputed)
        .map(|e| e.video.clone())
        .collect();
    assert_eq!(recomputed, vec![d.join("run2.avi")]);
    assert_eq!(mtime(&out.join("run0.track.csv")), t0);
}

#[test]
fn two_shards_merged_equal_the_whole_batch() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    make_batch(d);
    let (whole, a, b, m) = (d.join("whole"), d.join("a"), d.join("b"), d.join("m"));
    batch(&[d.to_str().unwrap(), "--out", whole.to_str().unwrap()]);
    batch(&[
        d.to_str().unwrap(),
        "--out",
        a.to_str().unwrap(),
        "--shard",
        "1/2",
    ]);
    batch(&[
        d.to_str().unwrap(),
        "--out",
        b.to_str().unwrap(),
        "--shard",
        "2/2",
    ]);
    assert_eq!(summary(&a).videos.len(), 4);
    let (code, _) = batch(&[
        "--merge",
        a.to_str().unwrap(),
        b.to_str().unwrap(),
        "--out",
        m.to_str().unwrap(),
    ]);
    assert_eq!(code, Some(1), "the merged batch has failures too");
    assert_eq!(essence(&summary(&m)), essence(&summary(&whole)));
}

#[test]
fn a_batch_killed_mid_way_resumes_to_the_same_outputs() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    make_batch(d);
    let (whole, killed) = (d.join("whole"), d.join("killed"));
    batch(&[
        d.to_str().unwrap(),
        "--out",
        whole.to_str().unwrap(),
        "--jobs",
        "1",
    ]);
    let mut child = std::process::Command::new(assert_cmd::cargo::cargo_bin("eeltrack"))
        .args([
            "batch",
            d.to_str().unwrap(),
            "--out",
            killed.to_str().unwrap(),
            "--jobs",
            "1",
        ])
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // Kill it once the first video is finished and while others are running.
    let start = std::time::Instant::now();
    while !killed.join("run0.batch.json").exists() && start.elapsed().as_secs() < 60 {
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    std::thread::sleep(std::time::Duration::from_millis(150));
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(
        !killed.join("summary.json").exists(),
        "the batch finished before it was killed"
    );
    // Whatever was written is complete: every track parses to the end.
    for e in std::fs::read_dir(&killed).unwrap().flatten() {
        let p = e.path();
        if p.to_string_lossy().ends_with(".track.csv") {
            let text = std::fs::read_to_string(&p).unwrap();
            assert!(
                text.ends_with('\n') && text.lines().count() == 47,
                "{} is partial",
                p.display()
            );
        }
    }
    batch(&[
        d.to_str().unwrap(),
        "--out",
        killed.to_str().unwrap(),
        "--jobs",
        "1",
    ]);
    let s = summary(&killed);
    assert!(
        s.recomputed < 7,
        "the finished videos were reused ({} recomputed)",
        s.recomputed
    );
    assert_eq!(essence(&s), essence(&summary(&whole)));
    for e in std::fs::read_dir(&killed).unwrap().flatten() {
        assert!(
            !e.file_name().to_string_lossy().starts_with(".eeltrack-"),
            "temporary {:?} left",
            e.file_name()
        );
    }
    for stem in ["run0", "run4"] {
        let a = std::fs::read_to_string(killed.join(format!("{stem}.track.csv"))).unwrap();
        let b = std::fs::read_to_string(whole.join(format!("{stem}.track.csv"))).unwrap();
        assert_eq!(a, b);
    }
}

//! `eeltrack batch` (issue 6): failure isolation, resumability, kill-and-resume, shards.

use assert_cmd::Command;
use eeltrack::jobs::batch::Summary;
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
    // Issue 30: only one complete split of one batch merges; the rest is refused by name,
    // and no summary is written.
    let c = d.join("c");
    batch(&[
        d.to_str().unwrap(),
        "--out",
        c.to_str().unwrap(),
        "--shard",
        "1/3",
    ]);
    let only_summary = d.join("only_summary");
    std::fs::create_dir_all(&only_summary).unwrap();
    std::fs::copy(a.join("summary.json"), only_summary.join("summary.json")).unwrap();
    let a_summary = std::fs::read(a.join("summary.json")).unwrap();
    let s = |p: &std::path::PathBuf| p.to_str().unwrap().to_string();
    let cases: Vec<(Vec<String>, &str)> = vec![
        (vec![s(&a)], "shard 2/2 is missing"),
        (vec![s(&a), s(&a)], "given twice"),
        (vec![s(&c), s(&b)], "different splits"),
        (vec![s(&only_summary), s(&b)], "is not there"),
    ];
    for (i, (dirs, says)) in cases.iter().enumerate() {
        let out = d.join(format!("refused{i}"));
        let mut args = vec!["--merge".to_string()];
        args.extend(dirs.iter().cloned());
        args.extend(["--out".to_string(), s(&out)]);
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let (code, err) = batch(&args);
        assert_eq!(code, Some(1), "{args:?}: {err}");
        assert!(err.contains(says), "{args:?} should say `{says}`: {err}");
        assert!(!out.join("summary.json").exists(), "{args:?}");
    }
    let (code, err) = batch(&["--merge", &s(&a), &s(&b), "--out", &s(&a)]);
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("is one of the shards"), "{err}");
    assert_eq!(std::fs::read(a.join("summary.json")).unwrap(), a_summary);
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

/// Three 3 s runs, the first two with run descriptions; the first names a model file.
fn make_small_batch(dir: &Path) {
    for i in 0..3 {
        let stem = format!("run{i}");
        super::cli::small_video_secs(dir, &stem, 3.0, i as u64 + 11);
        std::fs::remove_file(dir.join(format!("{stem}.truth.csv"))).unwrap();
    }
    std::fs::write(dir.join("m.toml"), "name = \"bench\"\n").unwrap();
    std::fs::write(
        dir.join("run0.run.toml"),
        "[gait]\nname = \"forward\"\n[model]\nfile = \"m.toml\"\n",
    )
    .unwrap();
    std::fs::write(dir.join("run1.run.toml"), "[gait]\nname = \"forward\"\n").unwrap();
}

#[test]
fn a_batch_is_up_to_date_only_when_every_output_and_input_is_unchanged() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    make_small_batch(d);
    let out = d.join("out");
    let args = [
        d.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--jobs",
        "1",
    ];
    let (code, log) = batch(&args);
    assert_eq!(code, Some(0), "{log}");
    // --jobs 1: each video finishes before the next starts.
    let mut in_flight = 0i32;
    for l in log.lines() {
        if l.starts_with("batch: start") {
            in_flight += 1;
            assert!(in_flight <= 1, "two videos in flight with --jobs 1:\n{log}");
        } else if l.starts_with("batch: done") || l.starts_with("batch: FAILED") {
            in_flight -= 1;
        }
    }
    assert_eq!(summary(&out).recomputed, 3);
    batch(&args);
    assert_eq!(summary(&out).recomputed, 0, "nothing changed");
    // A truncated track is not up to date.
    let t0 = out.join("run2.track.csv");
    let full = std::fs::read_to_string(&t0).unwrap();
    std::fs::write(&t0, &full[..full.len() / 2]).unwrap();
    batch(&args);
    assert_eq!(summary(&out).recomputed, 1);
    assert_eq!(std::fs::read_to_string(&t0).unwrap(), full);
    // A deleted comparison is not up to date.
    std::fs::remove_file(out.join("run1.compare.json")).unwrap();
    batch(&args);
    assert_eq!(summary(&out).recomputed, 1);
    assert!(out.join("run1.compare.json").is_file());
    // The model file a run description names is part of the key.
    std::fs::write(d.join("m.toml"), "name = \"bench\"\n[fluid]\nmu_w = 2.5\n").unwrap();
    batch(&args);
    let s = summary(&out);
    assert_eq!(s.recomputed, 1);
    assert!(s
        .videos
        .iter()
        .any(|e| e.recomputed && e.video.ends_with("run0.avi")));
}

#[test]
fn merged_shards_find_their_outputs_after_the_folders_moved() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    make_small_batch(d);
    for (i, name) in [(1, "a"), (2, "b")] {
        let shard = format!("{i}/2");
        let (code, log) = batch(&[
            d.to_str().unwrap(),
            "--out",
            d.join(name).to_str().unwrap(),
            "--shard",
            &shard,
        ]);
        assert_eq!(code, Some(0), "{log}");
    }
    let moved = d.join("moved");
    std::fs::create_dir(&moved).unwrap();
    for name in ["a", "b"] {
        std::fs::rename(d.join(name), moved.join(name)).unwrap();
    }
    let m = d.join("m");
    let (code, log) = batch(&[
        "--merge",
        moved.join("a").to_str().unwrap(),
        moved.join("b").to_str().unwrap(),
        "--out",
        m.to_str().unwrap(),
    ]);
    assert_eq!(code, Some(0), "{log}");
    let s = summary(&m);
    assert_eq!(s.videos.len(), 3);
    for e in &s.videos {
        assert!(e.track_csv.is_file(), "{} not found", e.track_csv.display());
    }
    let diag = s.diagnosis.expect("two compared runs make a diagnosis");
    assert!(
        !diag.verdict.iter().any(|v| v.contains("could not run")),
        "{:?}",
        diag.verdict
    );
}

#[test]
fn the_slurm_script_shards_and_merges_like_one_batch() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    make_small_batch(d);
    let videos = d.to_str().unwrap();
    let whole = d.join("whole");
    let (code, log) = batch(&[videos, "--out", whole.to_str().unwrap()]);
    assert_eq!(code, Some(0), "{log}");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/slurm-batch.sh");
    let bin = assert_cmd::cargo::cargo_bin("eeltrack");
    let out = d.join("cluster");
    // Each array task as its own process, with the variables Slurm sets.
    for i in 1..=2 {
        let o = std::process::Command::new("bash")
            .arg(&script)
            .args(["shard", videos, out.to_str().unwrap()])
            .env("EELTRACK", &bin)
            .env("SLURM_ARRAY_TASK_ID", i.to_string())
            .env("SLURM_ARRAY_TASK_COUNT", "2")
            .env("SLURM_CPUS_PER_TASK", "2")
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    let o = std::process::Command::new("bash")
        .arg(&script)
        .args(["merge", out.to_str().unwrap(), "2"])
        .env("EELTRACK", &bin)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let merged = summary(&out.join("merged"));
    let single = summary(&whole);
    assert_eq!(essence(&merged), essence(&single));
    let (dm, ds) = (merged.diagnosis.unwrap(), single.diagnosis.unwrap());
    assert_eq!((dm.selected, dm.verdict), (ds.selected, ds.verdict));
    assert!(out.join("merged/report/report.html").is_file());
    // `submit` makes an array and a merge job that waits for all of it.
    let fake = d.join("bin");
    std::fs::create_dir(&fake).unwrap();
    let record = d.join("sbatch.log");
    std::fs::write(
        fake.join("sbatch"),
        format!(
            "#!/bin/sh\necho \"$@\" >> {}\necho 4242\n",
            record.display()
        ),
    )
    .unwrap();
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(fake.join("sbatch"), std::fs::Permissions::from_mode(0o755)).unwrap();
    let path = format!("{}:{}", fake.display(), std::env::var("PATH").unwrap());
    let o = std::process::Command::new("bash")
        .arg(&script)
        .args(["submit", videos, d.join("sub").to_str().unwrap(), "8"])
        .env("PATH", path)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let calls = std::fs::read_to_string(&record).unwrap();
    let calls: Vec<&str> = calls.lines().collect();
    assert_eq!(calls.len(), 2, "{calls:?}");
    assert!(
        calls[0].contains("--array=1-8") && calls[0].contains(" shard "),
        "{calls:?}"
    );
    assert!(
        calls[1].contains("--dependency=afterany:4242") && calls[1].contains(" merge "),
        "{calls:?}"
    );
}

/// Issue 30: two videos with one stem (`day1/forward.avi`, `day2/forward.avi` in a manifest;
/// likewise `forward.mp4` beside `forward.avi`) get outputs of their own — the folder's name,
/// then the extension, made part of the name — so neither video's results are lost, and a
/// rerun recomputes nothing.
#[test]
fn videos_that_share_a_stem_keep_their_own_outputs() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    for (day, seed) in [("day1", 1), ("day2", 2)] {
        let sub = d.join(day);
        std::fs::create_dir_all(&sub).unwrap();
        super::cli::small_video_secs(&sub, "forward", 2.0, seed);
        std::fs::remove_file(sub.join("forward.truth.csv")).ok();
    }
    let manifest = d.join("videos.txt");
    std::fs::write(&manifest, "day1/forward.avi\nday2/forward.avi\n").unwrap();
    let out = d.join("out");
    let (code, err) = batch(&[manifest.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert_eq!(code, Some(0), "{err}");
    let s = summary(&out);
    assert_eq!((s.succeeded, s.recomputed), (2, 2), "{err}");
    let tracks: Vec<_> = s.videos.iter().map(|e| e.track_csv.clone()).collect();
    assert_ne!(tracks[0], tracks[1], "{tracks:?}");
    for (t, day) in tracks.iter().zip(["day1", "day2"]) {
        assert!(t.is_file(), "{}", t.display());
        let name = t.file_name().unwrap().to_string_lossy().into_owned();
        assert_eq!(name, format!("{day}-forward-avi.track.csv"));
    }
    let (code, err) = batch(&[manifest.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert_eq!(code, Some(0), "{err}");
    assert_eq!(summary(&out).recomputed, 0, "{err}");
    // The naming rule on its own: a stem shared across extensions takes the extension.
    let names = |v: &[&str]| -> Vec<String> {
        let paths: Vec<std::path::PathBuf> = v.iter().map(std::path::PathBuf::from).collect();
        paths
            .iter()
            .map(|p| eeltrack::jobs::batch::output_name(&paths, p))
            .collect()
    };
    assert_eq!(
        names(&["/a/forward.mp4", "/a/forward.avi", "/a/back.avi"]),
        ["forward-mp4", "forward-avi", "back"]
    );
    assert_eq!(
        names(&["/x/a/f.avi", "/x/b/f.avi", "/y/a/f.avi"]),
        ["a-f-avi-1", "b-f-avi", "a-f-avi-3"]
    );
}

/// Issue 30: two batches into one `--out` at once: the second is refused at once (it would
/// redo the work and remove the first's temporaries), naming the lock; once the first has
/// ended — however it ended — the folder is free again.
#[test]
fn a_second_batch_into_the_same_folder_is_refused_while_the_first_runs() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    super::cli::small_video_secs(d, "long", 20.0, 1);
    std::fs::remove_file(d.join("long.truth.csv")).ok();
    let out = d.join("out");
    let mut first = std::process::Command::new(assert_cmd::cargo::cargo_bin("eeltrack"))
        .args(["batch", d.to_str().unwrap(), "--out", out.to_str().unwrap()])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let t0 = std::time::Instant::now();
    while !out.join(".batch.lock").exists() && t0.elapsed().as_secs() < 60 {
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let (code, err) = batch(&[d.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    let still_running = first.try_wait().unwrap().is_none();
    if still_running {
        assert_eq!(code, Some(1), "{err}");
        assert!(
            err.contains("another batch is writing into this folder"),
            "{err}"
        );
    }
    first.kill().ok();
    first.wait().unwrap();
    // The lock went with the process: a new batch runs.
    let (code, err) = batch(&[d.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert_eq!(code, Some(0), "{err}");
    assert!(
        still_running,
        "the first batch ended before the second started: no overlap tested"
    );
}

/// Issue 30: messages that point the right way. A video given where a folder or manifest
/// belongs; a manifest with a byte-order mark, a line that is not a video, a video that is
/// not there (that one fails alone, named); `--report` naming a file (refused before any
/// work); `process --overlay` with a path that is no video container (refused before
/// tracking, no track written).
#[test]
fn batch_and_process_inputs_say_what_is_wrong() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let v = super::cli::small_video_secs(d, "a", 2.0, 1);
    std::fs::remove_file(d.join("a.truth.csv")).ok();
    let out = d.join("out");
    let o = out.to_str().unwrap();
    let (code, err) = batch(&[v.to_str().unwrap(), "--out", o]);
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("a video, not a folder or a manifest"), "{err}");
    let m = d.join("m.txt");
    std::fs::write(&m, "a.avi\nnotes.txt\n").unwrap();
    let (code, err) = batch(&[m.to_str().unwrap(), "--out", o]);
    assert_eq!(code, Some(1), "{err}");
    assert!(
        err.contains("line 2") && err.contains("is not a video"),
        "{err}"
    );
    std::fs::write(&m, "\u{feff}a.avi\ngone.avi\n").unwrap();
    let report_file = d.join("report.html");
    std::fs::write(&report_file, "x").unwrap();
    let (code, err) = batch(&[
        m.to_str().unwrap(),
        "--out",
        o,
        "--report",
        report_file.to_str().unwrap(),
    ]);
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("exists and is not a folder"), "{err}");
    assert!(!out.exists(), "refused before any work");
    let (code, err) = batch(&[m.to_str().unwrap(), "--out", o]);
    assert_eq!(code, Some(1), "one video is missing: {err}");
    let s = summary(&out);
    let by = |n: &str| s.videos.iter().find(|e| e.video.ends_with(n)).unwrap();
    assert_eq!(
        by("a.avi").status.to_string(),
        "ok",
        "the BOM is not part of the path"
    );
    assert!(
        by("gone.avi").reason.contains("no such video"),
        "{:?}",
        by("gone.avi")
    );
    let track = d.join("a.track.csv");
    let (code, err) = {
        let o = Command::cargo_bin("eeltrack")
            .unwrap()
            .args(["process", v.to_str().unwrap(), "--overlay"])
            .arg(d.join("y.txt"))
            .output()
            .unwrap();
        (
            o.status.code(),
            String::from_utf8_lossy(&o.stderr).into_owned(),
        )
    };
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains(".avi or an MPEG-4 .mp4"), "{err}");
    assert!(!track.exists(), "refused before tracking");
}

/// Issue 31: a batch reads each run description once — for the video's input key, its
/// tracking, its comparison, the diagnosis across the batch and the report — and a rerun (a
/// new job) once more; `eeltrack::loads` counts by path.
#[test]
fn a_batch_reads_each_run_description_once() {
    use eeltrack::jobs::batch::{report, run_batch, BatchJob};
    use eeltrack::jobs::process::ProcessConfigFile;
    use eeltrack::loads::times_parsed;
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let mut runs = Vec::new();
    for i in 0..2 {
        let stem = format!("once{i}");
        super::cli::small_video_secs(d, &stem, 3.0, i + 7);
        let run = d.join(format!("{stem}.run.toml"));
        std::fs::write(&run, "[gait]\nname = \"forward\"\nduration = 3.0\n").unwrap();
        runs.push(run);
    }
    let job = || {
        BatchJob::new(
            d,
            Some(d.join("out")),
            Some(1),
            false,
            None,
            ProcessConfigFile::default(),
        )
        .unwrap()
    };
    // The diagnosis says when it starts and ends (the terminal shows a spinner; without one a
    // line), and that it is kept when its runs are unchanged.
    #[derive(Default)]
    struct Heard(std::sync::Mutex<Vec<String>>);
    impl eeltrack::jobs::batch::BatchHooks for Heard {
        fn diagnosis_start(&self, runs: usize, reused: bool) {
            self.0
                .lock()
                .unwrap()
                .push(format!("start {runs} {reused}"));
        }
        fn diagnosis_done(&self, seconds: f64) {
            assert!(seconds > 0.0);
            self.0.lock().unwrap().push("done".into());
        }
    }
    let first = job();
    let heard = Heard::default();
    let s = run_batch(&first, &heard).unwrap();
    assert_eq!(*heard.0.lock().unwrap(), ["start 2 false", "done"]);
    assert_eq!(s.succeeded, 2, "{s:?}");
    let diagnosis = s
        .diagnosis
        .as_ref()
        .expect("two compared runs are diagnosed");
    assert_eq!(diagnosis.runs.len(), 2, "{diagnosis:?}");
    report(&d.join("report"), &s, &first.specs).unwrap();
    for r in &runs {
        assert_eq!(times_parsed(r), 1, "{}: once per batch", r.display());
    }
    // A rerun is another job: every output up to date, each run description read once more.
    let again = job();
    let heard = Heard::default();
    let s = run_batch(&again, &heard).unwrap();
    assert_eq!(s.recomputed, 0);
    assert_eq!(
        *heard.0.lock().unwrap(),
        ["start 2 true"],
        "the diagnosis is kept"
    );
    // The report of an up-to-date batch is kept, not rebuilt (nor its run descriptions read
    // again); a file of it changed or removed, or an input changed, rebuilds it.
    let html = d.join("report/report.html");
    let mtime = |p: &Path| std::fs::metadata(p).unwrap().modified().unwrap();
    let built = (mtime(&html), std::fs::read(&html).unwrap());
    report(&d.join("report"), &s, &again.specs).unwrap();
    assert_eq!(mtime(&html), built.0, "an up-to-date report is kept");
    for r in &runs {
        assert_eq!(
            times_parsed(r),
            2,
            "{}: once more for the rerun",
            r.display()
        );
    }
    std::fs::write(&html, "damaged").unwrap();
    report(&d.join("report"), &s, &again.specs).unwrap();
    assert_eq!(
        std::fs::read(&html).unwrap(),
        built.1,
        "a damaged report is rebuilt"
    );
    let kept = mtime(&html);
    let png = std::fs::read_dir(d.join("report"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.extension().is_some_and(|x| x == "png"))
        .expect("the report has stills");
    std::fs::remove_file(&png).unwrap();
    report(&d.join("report"), &s, &again.specs).unwrap();
    assert!(png.is_file(), "a removed still is rebuilt");
    assert_ne!(mtime(&html), kept);
    let kept = mtime(&html);
    let text = std::fs::read_to_string(&runs[0]).unwrap();
    std::fs::write(&runs[0], format!("# edited\n{text}")).unwrap();
    report(&d.join("report"), &s, &again.specs).unwrap();
    assert_ne!(
        mtime(&html),
        kept,
        "a changed run description rebuilds the report"
    );
}

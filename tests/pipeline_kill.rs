//! A run killed with SIGKILL in the middle resumes: finished jobs are reused, nothing
//! half-written is read, a job killed in the middle continues from its checkpoint, and the
//! final results equal those of an uninterrupted run.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn replicate(results: &Path, extra: &[&str]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_replicate"));
    c.args([
        "run",
        "rake_speed_gap",
        "--profile",
        "ci",
        "--jobs",
        "1",
        "--pipeline",
    ])
    .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/pipeline/tiny.yaml"))
    .arg("--results")
    .arg(results)
    .args(extra);
    c
}

fn results_of(results: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    let stage = results.join("ci/rake_speed_gap");
    let mut dirs: Vec<_> = std::fs::read_dir(&stage)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.is_dir())
        .collect();
    dirs.sort();
    for d in dirs {
        out.push((
            d.file_name().unwrap().to_string_lossy().into(),
            std::fs::read(d.join("result.json")).unwrap(),
        ));
    }
    out
}

/// The stage's results in `results` equal those of an uninterrupted run from an empty store.
fn assert_same_as_a_clean_run(results: &Path) {
    let clean = tempfile::tempdir().unwrap();
    let out = replicate(clean.path(), &[]).output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(
        results_of(results),
        results_of(clean.path()),
        "resumed results differ from a clean run"
    );
}

#[test]
fn sigkill_then_rerun_resumes_and_matches_an_uninterrupted_run() {
    let killed = tempfile::tempdir().unwrap();
    let mut child = replicate(killed.path(), &[])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // Kill it once the first job is in place (and the second is under way).
    let stage = killed.path().join("ci/rake_speed_gap");
    let t0 = Instant::now();
    loop {
        let done = std::fs::read_dir(&stage)
            .map(|r| {
                r.filter(|e| e.as_ref().unwrap().path().join("manifest.json").exists())
                    .count()
            })
            .unwrap_or(0);
        if done >= 1 {
            break;
        }
        assert!(t0.elapsed() < Duration::from_secs(300), "no job finished");
        std::thread::sleep(Duration::from_millis(50));
    }
    std::thread::sleep(Duration::from_millis(300));
    child.kill().unwrap();
    child.wait().unwrap();
    let before = results_of(killed.path());
    assert!(
        !before.is_empty() && before.len() < 4,
        "kill came too late: {} jobs done",
        before.len()
    );

    let out = replicate(killed.path(), &[]).output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let table = String::from_utf8_lossy(&out.stdout);
    let row = table
        .lines()
        .find(|l| l.starts_with("| rake_speed_gap"))
        .unwrap()
        .to_string();
    let cols: Vec<&str> = row.split('|').map(str::trim).collect();
    let (ran, reused): (usize, usize) = (cols[2].parse().unwrap(), cols[3].parse().unwrap());
    assert_eq!(reused, before.len(), "{row}");
    assert_eq!(ran + reused, 4, "{row}");
    // The killed run's temporary directory was removed; the rerun's own were moved into place.
    let tmp = killed.path().join(".tmp");
    let left = std::fs::read_dir(&tmp).map(|r| r.count()).unwrap_or(0);
    assert_eq!(left, 0, "leftovers remain in {}", tmp.display());

    assert_same_as_a_clean_run(killed.path());
}

#[test]
fn a_job_killed_mid_run_continues_from_its_checkpoint_and_matches_an_uninterrupted_run() {
    let killed = tempfile::tempdir().unwrap();
    let mut child = replicate(killed.path(), &[])
        .env("RAKEDEM_CHECKPOINT_EVERY", "100ms")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // Kill it once the first job has saved a checkpoint, before any job is committed.
    let ckpts = killed.path().join(".checkpoints");
    let t0 = Instant::now();
    let saved = |d: &Path| {
        std::fs::read_dir(d)
            .map(|r| {
                r.flatten()
                    .filter(|e| e.path().extension().is_some_and(|x| x == "ckpt"))
                    .count()
            })
            .unwrap_or(0)
    };
    while saved(&ckpts) == 0 {
        assert!(
            child.try_wait().unwrap().is_none(),
            "finished before a checkpoint"
        );
        assert!(t0.elapsed() < Duration::from_secs(300), "no checkpoint");
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let stage = killed.path().join("ci/rake_speed_gap");
    let done = std::fs::read_dir(&stage).map(|r| r.count()).unwrap_or(0);
    assert_eq!(done, 0, "killed too late");

    // `status` says how far the killed job got, and that no process is running it any more.
    let st = Command::new(env!("CARGO_BIN_EXE_replicate"))
        .args(["status", "--profile", "ci", "--pipeline"])
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/pipeline/tiny.yaml"))
        .arg("--results")
        .arg(killed.path())
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&st.stdout);
    assert!(
        st.status.success(),
        "{}",
        String::from_utf8_lossy(&st.stderr)
    );
    let line = text
        .lines()
        .find(|l| l.contains("checkpoint at step "))
        .unwrap_or_else(|| panic!("no checkpoint in status:\n{text}"));
    assert!(line.trim_start().starts_with("missing "), "{line}");
    assert!(line.contains(" of ") && line.contains(" %)"), "{line}");
    assert!(!text.contains("running here"), "{text}");

    let out = replicate(killed.path(), &[]).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(err.contains("continuing from its checkpoint"), "{err}");
    assert_eq!(saved(&ckpts), 0, "committed jobs keep no checkpoint");
    // Nor the record of their segments' time (`<key>.ckpt.seconds`).
    let records: Vec<_> = std::fs::read_dir(&ckpts)
        .unwrap()
        .flatten()
        .filter(|e| e.path().extension().is_some_and(|x| x == "seconds"))
        .collect();
    assert!(records.is_empty(), "left in .checkpoints: {records:?}");

    assert_same_as_a_clean_run(killed.path());
}

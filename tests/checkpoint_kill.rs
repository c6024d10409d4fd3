//! A `replicate sim` run killed with SIGKILL after a checkpoint continues with `--resume` and
//! writes exactly the bytes of a run never interrupted: an explicit scenario (trajectory, dump,
//! log, final state, summary) and a raking experiment (its measurements). A checkpoint of
//! another scenario is refused.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn fixture(p: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(p)
}

fn sim(scenario: &Path, out: &Path, extra: &[&str]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_replicate"));
    c.arg("sim").arg(scenario).arg("--out").arg(out).args(extra);
    c
}

/// Starts a run with checkpoints every 100 ms and kills it once `ready(out)` holds.
fn kill_after_checkpoint(scenario: &Path, out: &Path, ready: impl Fn(&Path) -> bool) {
    let mut child = sim(scenario, out, &["--checkpoint-every", "100ms"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    while !(out.join("checkpoint.ckpt").exists() && ready(out)) {
        assert!(
            child.try_wait().unwrap().is_none(),
            "the run finished before it could be killed"
        );
        assert!(t0.elapsed() < Duration::from_secs(120), "no checkpoint");
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().unwrap();
    child.wait().unwrap();
}

fn files(dir: &Path, names: &[&str]) -> Vec<(String, Vec<u8>)> {
    names
        .iter()
        .map(|n| (n.to_string(), std::fs::read(dir.join(n)).unwrap()))
        .collect()
}

/// Resumes the killed run in `dir/killed`, runs the scenario uninterrupted into `dir/clean`, and
/// compares the named outputs byte for byte.
fn resume_matches_a_clean_run(scenario: &Path, dir: &Path, names: &[&str]) {
    let killed = dir.join("killed");
    let o = sim(
        scenario,
        &killed,
        &["--resume", "--checkpoint-every", "100ms"],
    )
    .output()
    .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(
        !killed.join("checkpoint.ckpt").exists(),
        "a finished run keeps no checkpoint"
    );
    let clean = dir.join("clean");
    assert!(
        sim(scenario, &clean, &[])
            .output()
            .unwrap()
            .status
            .success()
    );
    assert_eq!(files(&killed, names), files(&clean, names));
}

#[test]
fn an_explicit_scenario_killed_mid_run_resumes_to_the_same_bytes() {
    let scenario = fixture("snapshot/settle.yaml");
    let dir = tempfile::tempdir().unwrap();
    let killed = dir.path().join("killed");
    // Killed after a few frames, well before the end (8 frames).
    kill_after_checkpoint(&scenario, &killed, |out| {
        std::fs::read_to_string(out.join("log.csv"))
            .map(|t| t.lines().count() >= 3)
            .unwrap_or(false)
    });
    assert!(!killed.join("summary.json").exists(), "killed too late");
    let names = [
        "trajectory.csv",
        "dump.lammpstrj",
        "log.csv",
        "final.csv",
        "summary.json",
    ];
    resume_matches_a_clean_run(&scenario, dir.path(), &names);
}

#[test]
fn a_raking_run_killed_mid_run_resumes_to_the_same_measurements() {
    let scenario = fixture("lammps/rake_small.yaml");
    let dir = tempfile::tempdir().unwrap();
    let killed = dir.path().join("killed");
    kill_after_checkpoint(&scenario, &killed, |_| true);
    assert!(
        !killed.join("measurements.json").exists(),
        "killed too late"
    );
    let names = ["measurements.json", "final.csv", "dump.lammpstrj"];
    resume_matches_a_clean_run(&scenario, dir.path(), &names);
}

#[test]
fn a_checkpoint_of_another_scenario_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    kill_after_checkpoint(&fixture("snapshot/settle.yaml"), &out, |_| true);
    let o = sim(&fixture("lammps/rake_small.yaml"), &out, &["--resume"])
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("belongs to another run"), "{err}");
}

#[test]
fn a_zero_checkpoint_interval_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let o = sim(
        &fixture("snapshot/settle.yaml"),
        &dir.path().join("out"),
        &["--checkpoint-every", "0s"],
    )
    .output()
    .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("too short"), "{err}");
}

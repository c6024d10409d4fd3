//! The Slurm executor on a real one-node Slurm cluster (ci/slurm/): the `ci` pipeline run
//! through `--executor slurm` (its cheaper jobs, over a store holding the others) writes the
//! same bytes as a local run, a rerun submits nothing, and a failed task is reported with its
//! log and can be resubmitted alone.
//!
//! Ignored by a plain `cargo test` because it needs root and Slurm; `scripts/test` runs it with
//! `cargo test --release --test slurm_executor -- --ignored`. When `SLURM_CONF` is not set it
//! starts the cluster itself with `ci/slurm/start.sh` and stops it again with `ci/slurm/stop.sh`
//! (also when the test fails). If Slurm cannot be started, the test fails and says why.
//! `RAKEDEM_LOCAL_CI=DIR` names the results of a local `replicate all --profile ci` to compare
//! with (DIR/results, DIR/figures); without it the local run is made here.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

/// Stops the daemons this test started, whatever happens.
struct Cluster {
    started: bool,
}

impl Drop for Cluster {
    fn drop(&mut self) {
        if self.started {
            let st = Command::new("bash")
                .arg(Path::new(ROOT).join("ci/slurm/stop.sh"))
                .status();
            eprintln!("ci/slurm/stop.sh: {st:?}");
        }
    }
}

fn cluster() -> Cluster {
    if std::env::var_os("SLURM_CONF").is_some() {
        let ok = Command::new("sinfo")
            .arg("-h")
            .output()
            .map(|o| o.status.success())
            .unwrap_or(false);
        assert!(
            ok,
            "SLURM_CONF is set but `sinfo` does not answer: start the cluster with \
             `eval \"$(ci/slurm/start.sh)\"` (as root)"
        );
        return Cluster { started: false };
    }
    let out = Command::new("bash")
        .arg(Path::new(ROOT).join("ci/slurm/start.sh"))
        .output()
        .expect("running ci/slurm/start.sh");
    let guard = Cluster { started: true };
    assert!(
        out.status.success(),
        "Slurm could not be started on this machine, so the Slurm executor is untested:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let line = String::from_utf8_lossy(&out.stdout);
    let conf = line
        .trim()
        .strip_prefix("export SLURM_CONF=")
        .unwrap_or_else(|| panic!("start.sh printed `{line}`"));
    // SAFETY: set before any thread of this test binary reads the environment.
    unsafe { std::env::set_var("SLURM_CONF", conf) };
    guard
}

fn replicate(args: &[&str]) -> Output {
    let out = Command::new(env!("CARGO_BIN_EXE_replicate"))
        .current_dir(ROOT)
        .args(args)
        .output()
        .unwrap();
    eprintln!(
        "$ replicate {}\n{}{}",
        args.join(" "),
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn ok(args: &[&str]) -> String {
    let out = replicate(args);
    assert!(out.status.success(), "replicate {} failed", args.join(" "));
    format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    )
}

/// Every file under `dir` (relative path → bytes), without the store's bookkeeping.
fn files(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    fn walk(base: &Path, d: &Path, out: &mut BTreeMap<String, Vec<u8>>) {
        for e in std::fs::read_dir(d).unwrap() {
            let p = e.unwrap().path();
            let rel = p.strip_prefix(base).unwrap().to_string_lossy().to_string();
            if rel.starts_with(".slurm") || rel.starts_with(".tmp") || rel == ".lock" {
                continue;
            }
            if p.is_dir() {
                walk(base, &p, out);
            } else {
                out.insert(rel, std::fs::read(&p).unwrap());
            }
        }
    }
    let mut out = BTreeMap::new();
    walk(dir, dir, &mut out);
    out
}

/// A manifest without the fields that describe the run rather than its result.
fn manifest_core(bytes: &[u8]) -> serde_json::Value {
    let mut v: serde_json::Value = serde_json::from_slice(bytes).unwrap();
    let o = v.as_object_mut().unwrap();
    o.remove("seconds");
    o.remove("threads");
    v
}

fn assert_same_tree(local: &Path, slurm: &Path) {
    let a = files(local);
    let b = files(slurm);
    assert!(!a.is_empty(), "{} is empty", local.display());
    assert_eq!(
        a.keys().collect::<Vec<_>>(),
        b.keys().collect::<Vec<_>>(),
        "the Slurm run wrote other files than the local run"
    );
    for (name, bytes) in &a {
        if name.ends_with("manifest.json") {
            assert_eq!(
                manifest_core(bytes),
                manifest_core(&b[name]),
                "{name}: manifests differ beyond wall time and threads"
            );
        } else {
            assert!(
                *bytes == b[name],
                "{name}: the Slurm run wrote different bytes"
            );
        }
    }
    eprintln!(
        "{} files identical between {} and {}",
        a.len(),
        local.display(),
        slurm.display()
    );
}

/// Copies the store `from` (without its run-time files) into `to`, then removes every
/// summary and the jobs of the cheaper part of each simulating stage. Returns the stage of
/// each removed job.
fn seed_partial_store(from: &Path, to: &Path) -> Vec<String> {
    for (rel, bytes) in files(from) {
        let dest = to.join(&rel);
        std::fs::create_dir_all(dest.parent().unwrap()).unwrap();
        std::fs::write(dest, bytes).unwrap();
    }
    let mut removed = Vec::new();
    let profile = to.join("ci");
    for stage in std::fs::read_dir(&profile).unwrap() {
        let stage = stage.unwrap().path();
        let name = stage.file_name().unwrap().to_string_lossy().to_string();
        let _ = std::fs::remove_file(stage.join("summary.json"));
        for job in std::fs::read_dir(&stage).unwrap() {
            let job = job.unwrap().path();
            let Ok(text) = std::fs::read_to_string(job.join("manifest.json")) else {
                continue;
            };
            let m: serde_json::Value = serde_json::from_str(&text).unwrap();
            let label = m["label"].as_str().unwrap_or_default();
            // The coarse range, the fast blade, the sweep from 0.1 mm up (0.0001 to 0.00015).
            let cheap = ["range=106-150", "speed=0.15", "diameter=0.0001"];
            if cheap.iter().any(|c| label.contains(c)) {
                std::fs::remove_dir_all(&job).unwrap();
                removed.push(name.clone());
            }
        }
    }
    removed
}

fn submissions(results: &Path) -> usize {
    std::fs::read_to_string(results.join(".slurm/ci/submissions.jsonl"))
        .map(|t| t.lines().filter(|l| !l.trim().is_empty()).count())
        .unwrap_or(0)
}

#[test]
#[ignore = "needs root and Slurm: run by scripts/test with --ignored"]
fn slurm_executor_matches_local_runs_and_reports_failed_tasks() {
    let _cluster = cluster();
    let work = tempfile::tempdir().unwrap();

    // 1. A failed task: submit held, spoil one task file, release; status names the failure and
    //    its log; the job is resubmitted alone and the stage completes.
    let tiny = format!("{ROOT}/tests/fixtures/pipeline/tiny.yaml");
    let res = work.path().join("tiny");
    let res_s = res.to_str().unwrap();
    let common = ["--pipeline", &tiny, "--profile", "ci", "--results", res_s];
    let mut args = vec!["run", "rake_speed_gap"];
    args.extend(common);
    args.extend([
        "--executor",
        "slurm",
        "--detach",
        "--sbatch-arg=--hold",
        "--poll",
        "0.5",
    ]);
    ok(&args);
    let jobs_dir = res.join(".slurm/ci/jobs");
    let mut task_files: Vec<PathBuf> = std::fs::read_dir(&jobs_dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    task_files.sort();
    assert_eq!(task_files.len(), 4, "one task file per job of the stage");
    let spoiled = &task_files[0];
    let key = spoiled.file_stem().unwrap().to_string_lossy().to_string();
    let good = std::fs::read(spoiled).unwrap();
    std::fs::write(spoiled, b"not a task file").unwrap();
    let rec = std::fs::read_to_string(res.join(".slurm/ci/submissions.jsonl")).unwrap();
    let first: serde_json::Value = serde_json::from_str(rec.lines().next().unwrap()).unwrap();
    let array = first["array"].as_str().unwrap().to_string();
    let st = Command::new("scontrol")
        .args(["release", &array])
        .status()
        .unwrap();
    assert!(st.success(), "scontrol release {array}");
    // Wait until status reports the spoiled task failed and the others finished.
    let mut status_args = vec!["status"];
    status_args.extend(common);
    let t0 = Instant::now();
    let status = loop {
        let s = ok(&status_args);
        if s.contains("3 finished") && s.contains("1 failed") {
            break s;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(120),
            "tasks did not end within 2 min:\n{s}"
        );
        std::thread::sleep(Duration::from_millis(500));
    };
    let failed_line = status
        .lines()
        .find(|l| l.contains(&key[..16]))
        .expect("status lists the failed job by key");
    assert!(failed_line.contains("FAILED"), "{failed_line}");
    let log = failed_line
        .split("log ")
        .nth(1)
        .and_then(|t| t.split(';').next())
        .expect("the failed task's log path");
    let log_text = std::fs::read_to_string(log).expect("the Slurm log exists");
    assert!(
        log_text.contains("not a task file"),
        "the log says why: {log_text}"
    );
    std::fs::write(spoiled, good).unwrap();
    let mut re = vec!["resubmit", &key[..16]];
    re.extend(common);
    let said = ok(&re);
    assert!(said.contains("resubmitted"), "{said}");
    assert_eq!(submissions(&res), 5, "only the failed job was resubmitted");
    // The runner waits for the resubmitted task instead of submitting it again.
    let mut wait = vec!["run", "rake_speed_gap"];
    wait.extend(common);
    wait.extend(["--executor", "slurm", "--poll", "0.5"]);
    ok(&wait);
    assert_eq!(
        submissions(&res),
        5,
        "a job in flight is not submitted twice"
    );
    let s = ok(&status_args);
    assert!(s.contains("4 fresh"), "{s}");

    // 2. The ci pipeline: local and Slurm runs write the same bytes.
    let local = match std::env::var_os("RAKEDEM_LOCAL_CI") {
        Some(d) => PathBuf::from(d),
        None => {
            let d = work.path().join("local");
            let r = d.join("results");
            let f = d.join("figures");
            ok(&[
                "all",
                "--profile",
                "ci",
                "--results",
                r.to_str().unwrap(),
                "--figures",
                f.to_str().unwrap(),
            ]);
            d
        }
    };
    // The Slurm run starts from a copy of the local store with a part of every simulating
    // stage removed (the coarse range, the fast blade, the sweep's large diameters) and every
    // summary: it must recompute just those jobs, in two waves (calibration, then the raking
    // and sweep jobs that read its summary), and then write every summary and figure. Running
    // the whole ci pipeline again here would cost CI minutes and test nothing more: every job
    // goes through the same task path.
    let sr = work.path().join("slurm/results");
    let sf = work.path().join("slurm/figures");
    let removed = seed_partial_store(&local.join("results"), &sr);
    assert!(
        removed.len() >= 8 && removed.iter().any(|s| s == "calibrate_gamma"),
        "the partial store leaves calibration and raking jobs to Slurm: {removed:?}"
    );
    let t0 = Instant::now();
    ok(&[
        "all",
        "--profile",
        "ci",
        "--results",
        sr.to_str().unwrap(),
        "--figures",
        sf.to_str().unwrap(),
        "--executor",
        "slurm",
        "--max-parallel",
        "2",
        "--poll",
        "1",
    ]);
    eprintln!(
        "replicate all --profile ci --executor slurm: {:.0} s",
        t0.elapsed().as_secs_f64()
    );
    assert_same_tree(&local.join("results"), &sr);
    assert_same_tree(&local.join("figures"), &sf);
    let n = submissions(&sr);
    assert_eq!(
        n,
        removed.len(),
        "the Slurm run submits the removed jobs and only those: {removed:?}"
    );
    // Every log of a finished task is there.
    let logs = std::fs::read_dir(sr.join(".slurm/ci/logs"))
        .unwrap()
        .count();
    assert_eq!(logs, n, "one log per task");

    // 3. A rerun submits nothing: everything is in the store.
    ok(&[
        "all",
        "--profile",
        "ci",
        "--results",
        sr.to_str().unwrap(),
        "--figures",
        sf.to_str().unwrap(),
        "--executor",
        "slurm",
        "--require-cached",
    ]);
    assert_eq!(submissions(&sr), n, "a rerun submitted jobs again");
}

//! The replication pipeline: stage definitions (`pipeline.yaml`, [`config`]), the DAG derived
//! from their `needs` ([`config::Pipeline::topological_order`]), jobs per stage and profile
//! ([`plan`]), cache keys ([`key`]), the store ([`store`]), stage summaries ([`stages`]) and the
//! tolerance bands ([`check`]). Four things kept apart, as DVC and Snakemake do.

pub mod check;
pub mod config;
pub mod key;
pub mod plan;
pub mod stages;
pub mod store;

use anyhow::{Context, Result, anyhow};
use std::collections::{BTreeMap, VecDeque};
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Instant;

use config::Pipeline;
use plan::{Job, JobSpec};
use stages::{JobResult, Summary};
use store::{Manifest, Store};

/// Options of `replicate all` / `replicate run`.
#[derive(Debug, Clone)]
pub struct RunOptions {
    pub profile: String,
    /// Simulations run at once.
    pub jobs: usize,
    /// Rerun jobs even when their output is stored.
    pub force: bool,
    /// Only say what would run.
    pub dry_run: bool,
    /// Stages to bring up to date (with what they need); all when empty.
    pub stages: Vec<String>,
    /// The results directory.
    pub results: PathBuf,
    /// Fail instead of running anything (CI: a second run must reuse every job).
    pub require_cached: bool,
}

/// A planned job with its key.
#[derive(Debug, Clone)]
pub struct Keyed {
    pub job: Job,
    pub key: String,
    pub inputs: serde_json::Value,
}

/// What happened to the jobs of one stage.
#[derive(Debug, Clone, Default)]
pub struct StageReport {
    pub stage: String,
    pub ran: usize,
    pub reused: usize,
    pub failed: usize,
    pub seconds: f64,
    pub note: String,
}

/// The stages to bring up to date: the named ones and everything they need, in DAG order.
pub fn selection(pipe: &Pipeline, stages: &[String]) -> Result<Vec<String>> {
    let order = pipe.topological_order();
    if stages.is_empty() {
        return Ok(order);
    }
    let mut want: Vec<String> = Vec::new();
    let mut stack: Vec<String> = stages.to_vec();
    while let Some(s) = stack.pop() {
        let def = pipe
            .file
            .stages
            .get(&s)
            .ok_or_else(|| anyhow!("unknown stage `{s}`; stages: {}", order.join(", ")))?;
        if !want.contains(&s) {
            want.push(s.clone());
            stack.extend(def.needs().iter().cloned());
        }
    }
    Ok(order.into_iter().filter(|s| want.contains(s)).collect())
}

/// Keys the jobs of a stage.
pub fn keyed(pipe: &Pipeline, profile: &str, jobs: Vec<Job>) -> Vec<Keyed> {
    jobs.into_iter()
        .map(|job| {
            let kind = pipe.file.stages[&job.stage].kind();
            let inputs = key::key_inputs(&job, kind, profile, key::ENGINE_FINGERPRINT);
            let key = key::sha256_hex(key::canonical(&inputs).as_bytes());
            Keyed { job, key, inputs }
        })
        .collect()
}

/// Runs one job into a temporary directory of the store and moves it into place.
pub fn execute(
    store: &Store,
    profile: &str,
    k: &Keyed,
    threads: usize,
) -> Result<(JobResult, PathBuf)> {
    let tmp = store.temp_dir(&k.key)?;
    let started = Instant::now();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()?;
    let (result, sim) = pool.install(|| -> Result<(JobResult, crate::dem::Simulation)> {
        Ok(match &k.job.spec {
            JobSpec::Drop(d) => {
                let (r, s) = d.run(|_| {})?;
                (JobResult::Drop(r), s)
            }
            JobSpec::Rake(r) => {
                let (x, s) = r.run(|_| {})?;
                (JobResult::Rake(x), s)
            }
        })
    })?;
    let seconds = started.elapsed().as_secs_f64();
    let result_bytes = serde_json::to_vec_pretty(&result)?;
    let mut outputs = BTreeMap::new();
    outputs.insert(
        "result.json".into(),
        store::write_hashed(&tmp, "result.json", &result_bytes)?,
    );
    let mut snap = Vec::new();
    snap.extend_from_slice(crate::output::SNAPSHOT_HEADER.as_bytes());
    snap.push(b'\n');
    crate::output::write_snapshot_rows(&sim, &mut snap)?;
    let mut artifacts = BTreeMap::new();
    artifacts.insert(
        "final.csv".into(),
        store::write_hashed(&tmp, "final.csv", &snap)?,
    );
    let spec_bytes = serde_json::to_vec_pretty(&k.inputs)?;
    store::write_hashed(&tmp, "job.json", &spec_bytes)?;
    let mut versions = BTreeMap::new();
    versions.insert("rakedem".into(), env!("CARGO_PKG_VERSION").into());
    versions.insert("engine".into(), key::ENGINE_FINGERPRINT.into());
    versions.insert(
        "target".into(),
        format!("{}-{}", std::env::consts::ARCH, std::env::consts::OS),
    );
    let manifest = Manifest {
        key: k.key.clone(),
        stage: k.job.stage.clone(),
        label: k.job.label(),
        inputs: k.inputs.clone(),
        outputs,
        artifacts,
        seconds,
        threads,
        versions,
    };
    // The manifest last: a directory with a manifest is complete.
    store::write_hashed(
        &tmp,
        "manifest.json",
        &serde_json::to_vec_pretty(&manifest)?,
    )?;
    let dest = store.commit(&tmp, profile, &k.job.stage, &k.key)?;
    Ok((result, dest))
}

/// Reads a stored job result.
pub fn load_result(store: &Store, profile: &str, k: &Keyed) -> Result<JobResult> {
    let p = store
        .job_dir(profile, &k.job.stage, &k.key)
        .join("result.json");
    Ok(serde_json::from_slice(
        &std::fs::read(&p).with_context(|| format!("reading {}", p.display()))?,
    )?)
}

/// Reads a stored stage summary, if present, with its hash.
pub fn load_summary(store: &Store, profile: &str, stage: &str) -> Option<Summary> {
    let bytes = std::fs::read(store.summary_path(profile, stage)).ok()?;
    let mut s: Summary = serde_json::from_slice(&bytes).ok()?;
    s.hash = key::sha256_hex(&bytes);
    Some(s)
}

fn summary_bytes(s: &Summary) -> Vec<u8> {
    let mut b =
        serde_json::to_vec_pretty(&serde_json::to_value(s).expect("summary")).expect("summary");
    b.push(b'\n');
    b
}

/// Runs (or, with `dry_run`, plans) the selected stages; returns a report per stage.
pub fn run(pipe: &Pipeline, opts: &RunOptions) -> Result<Vec<StageReport>> {
    let profile = pipe
        .file
        .profiles
        .get(&opts.profile)
        .ok_or_else(|| {
            anyhow!(
                "unknown profile `{}`; profiles: {}",
                opts.profile,
                pipe.file
                    .profiles
                    .keys()
                    .cloned()
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        })?
        .clone();
    let selected = selection(pipe, &opts.stages)?;
    let store = if opts.dry_run {
        Store::open_read(&opts.results)
    } else {
        Store::open_write(&opts.results)?
    };
    let terminal = std::io::stderr().is_terminal();
    let mut summaries: BTreeMap<String, Summary> = BTreeMap::new();
    let mut reports: BTreeMap<String, StageReport> = BTreeMap::new();
    let mut failed_stages: Vec<String> = Vec::new();
    let threads_total = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1);
    let workers = opts.jobs.max(1);
    let per_job_threads = (threads_total / workers).max(1);

    let mut remaining = selected.clone();
    while !remaining.is_empty() {
        // A wave: every remaining stage whose upstream summaries exist.
        let wave: Vec<String> = remaining
            .iter()
            .filter(|s| {
                pipe.file.stages[*s]
                    .needs()
                    .iter()
                    .all(|n| summaries.contains_key(n))
            })
            .cloned()
            .collect();
        if wave.is_empty() {
            for s in &remaining {
                let waiting: Vec<&String> = pipe.file.stages[s]
                    .needs()
                    .iter()
                    .filter(|n| !summaries.contains_key(*n))
                    .collect();
                reports.insert(
                    s.clone(),
                    StageReport {
                        stage: s.clone(),
                        note: format!("skipped: {waiting:?} did not complete"),
                        ..Default::default()
                    },
                );
            }
            break;
        }
        remaining.retain(|s| !wave.contains(s));
        let mut planned: Vec<(String, Vec<Keyed>)> = Vec::new();
        for s in &wave {
            let jobs = plan::expand(pipe, s, &profile, &summaries)
                .map_err(|e| anyhow!("stage {s}: {e}"))?
                .unwrap_or_default();
            planned.push((s.clone(), keyed(pipe, &opts.profile, jobs)));
        }
        // Fresh, stale or missing.
        let mut todo: Vec<Keyed> = Vec::new();
        for (s, ks) in &planned {
            let rep = reports.entry(s.clone()).or_insert_with(|| StageReport {
                stage: s.clone(),
                ..Default::default()
            });
            for k in ks {
                let state = if opts.force {
                    Ok(false)
                } else {
                    store.verify(&opts.profile, s, &k.key)
                };
                match state {
                    Ok(true) => rep.reused += 1,
                    Ok(false) => todo.push(k.clone()),
                    Err(why) => {
                        eprintln!("warning: {why}; rerunning {s} {}", k.job.label());
                        todo.push(k.clone());
                    }
                }
            }
        }
        if opts.require_cached && !todo.is_empty() {
            let names: Vec<String> = todo
                .iter()
                .map(|k| format!("{} {}", k.job.stage, k.job.label()))
                .collect();
            return Err(anyhow!(
                "--require-cached: {} jobs are not in the store: {}",
                names.len(),
                names.join("; ")
            ));
        }
        if opts.dry_run {
            for k in &todo {
                println!(
                    "would run {} {} (key {})",
                    k.job.stage,
                    k.job.label(),
                    &k.key[..16]
                );
                reports.get_mut(&k.job.stage).unwrap().ran += 1;
            }
            // Downstream planning needs summaries: use stored ones where they exist.
            for (s, _) in &planned {
                match load_summary(&store, &opts.profile, s) {
                    Some(sum) => {
                        summaries.insert(s.clone(), sum);
                    }
                    None => failed_stages.push(s.clone()),
                }
            }
            continue;
        }
        // Longest first, then run with `workers` threads pulling from a queue.
        todo.sort_by(|a, b| {
            b.job
                .spec
                .cost()
                .total_cmp(&a.job.spec.cost())
                .then(a.key.cmp(&b.key))
        });
        let total = todo.len();
        let queue = Mutex::new(todo.into_iter().collect::<VecDeque<Keyed>>());
        let outcomes: Mutex<Vec<(Keyed, Result<f64, String>)>> = Mutex::new(Vec::new());
        let bar = if terminal && total > 0 {
            let b = indicatif::ProgressBar::new(total as u64);
            b.set_style(
                indicatif::ProgressStyle::with_template(
                    "{bar:30} {pos}/{len} jobs  {elapsed} < {eta}  {msg}",
                )
                .expect("template"),
            );
            b
        } else {
            indicatif::ProgressBar::hidden()
        };
        std::thread::scope(|scope| {
            for _ in 0..workers.min(total.max(1)) {
                scope.spawn(|| {
                    loop {
                        let next = queue.lock().unwrap().pop_front();
                        let Some(k) = next else { break };
                        bar.set_message(format!("{} {}", k.job.stage, k.job.label()));
                        let t0 = Instant::now();
                        let out = execute(&store, &opts.profile, &k, per_job_threads)
                            .map(|_| t0.elapsed().as_secs_f64())
                            .map_err(|e| format!("{e:#}"));
                        let mut o = outcomes.lock().unwrap();
                        let done = o.len() + 1;
                        match &out {
                            Ok(sec) if !terminal => eprintln!(
                                "[{done}/{total}] ran {} {} in {sec:.1} s",
                                k.job.stage,
                                k.job.label()
                            ),
                            Err(e) => {
                                let log = store
                                    .root
                                    .join(&opts.profile)
                                    .join(&k.job.stage)
                                    .join(format!("failed-{}.log", &k.key[..16]));
                                std::fs::create_dir_all(log.parent().unwrap()).ok();
                                std::fs::write(
                                    &log,
                                    format!(
                                        "{}\n{e}\n",
                                        serde_json::to_string_pretty(&k.inputs).unwrap_or_default()
                                    ),
                                )
                                .ok();
                                bar.suspend(|| {
                                    eprintln!(
                                        "error: job {} {} failed: {e}\n  parameters and error: {}",
                                        k.job.stage,
                                        k.job.label(),
                                        log.display()
                                    )
                                });
                            }
                            _ => {}
                        }
                        o.push((k, out));
                        bar.inc(1);
                    }
                });
            }
        });
        bar.finish_and_clear();
        for (k, out) in outcomes.into_inner().unwrap() {
            let rep = reports.get_mut(&k.job.stage).unwrap();
            match out {
                Ok(sec) => {
                    rep.ran += 1;
                    rep.seconds += sec;
                }
                Err(_) => rep.failed += 1,
            }
        }
        // Summaries of the stages whose jobs all succeeded.
        for (s, ks) in &planned {
            if reports[s].failed > 0 {
                failed_stages.push(s.clone());
                continue;
            }
            let mut results = Vec::with_capacity(ks.len());
            for k in ks {
                results.push((
                    k.job.clone(),
                    k.key.clone(),
                    load_result(&store, &opts.profile, k)?,
                ));
            }
            let mut sum = stages::summarise(pipe, s, &opts.profile, &results, &summaries);
            sum.hash = store.write_summary(&opts.profile, s, &summary_bytes(&sum))?;
            summaries.insert(s.clone(), sum);
        }
    }
    let _ = failed_stages;
    Ok(selected
        .iter()
        .filter_map(|s| reports.get(s).cloned())
        .collect())
}

/// One line per stage and job: fresh, stale (and what changed) or missing.
pub fn status(pipe: &Pipeline, profile_name: &str, results: &Path) -> Result<Vec<String>> {
    let profile = pipe
        .file
        .profiles
        .get(profile_name)
        .ok_or_else(|| anyhow!("unknown profile `{profile_name}`"))?;
    let store = Store::open_read(results);
    let mut lines = Vec::new();
    let mut summaries: BTreeMap<String, Summary> = BTreeMap::new();
    for s in pipe.topological_order() {
        let jobs =
            plan::expand(pipe, &s, profile, &summaries).map_err(|e| anyhow!("stage {s}: {e}"))?;
        let Some(jobs) = jobs else {
            let waiting: Vec<&String> = pipe.file.stages[&s]
                .needs()
                .iter()
                .filter(|n| !summaries.contains_key(*n))
                .collect();
            lines.push(format!(
                "{s}: waiting for {waiting:?} (its jobs depend on their results)"
            ));
            continue;
        };
        let ks = keyed(pipe, profile_name, jobs);
        let old = store.manifests_of(profile_name, &s);
        let (mut fresh, mut stale, mut missing) = (0, 0, 0);
        let mut detail = Vec::new();
        for k in &ks {
            match store.verify(profile_name, &s, &k.key) {
                Ok(true) => fresh += 1,
                Err(why) => {
                    stale += 1;
                    detail.push(format!("  stale  {}: {why}", k.job.label()));
                }
                Ok(false) => match old.iter().rev().find(|m| m.label == k.job.label()) {
                    Some(m) => {
                        stale += 1;
                        detail.push(format!(
                            "  stale  {}: changed {}",
                            k.job.label(),
                            key::diff(&m.inputs, &k.inputs).join(", ")
                        ));
                    }
                    None => {
                        missing += 1;
                        detail.push(format!("  missing {}", k.job.label()));
                    }
                },
            }
        }
        let all_fresh = fresh == ks.len();
        let sum = load_summary(&store, profile_name, &s);
        lines.push(format!(
            "{s}: {} jobs — {fresh} fresh, {stale} stale, {missing} missing; summary {}",
            ks.len(),
            match (&sum, all_fresh) {
                (Some(_), true) => "fresh",
                (Some(_), false) => "stale",
                (None, _) => "missing",
            }
        ));
        lines.extend(detail);
        if let (Some(sm), true) = (sum, all_fresh) {
            summaries.insert(s.clone(), sm);
        }
    }
    Ok(lines)
}

/// The DAG, one line per stage with what it needs and its job count per profile.
pub fn dag(pipe: &Pipeline) -> Vec<String> {
    pipe.topological_order()
        .into_iter()
        .map(|s| {
            let d = &pipe.file.stages[&s];
            let needs = d.needs();
            format!(
                "{s} ({}){}",
                d.kind(),
                if needs.is_empty() {
                    String::new()
                } else {
                    format!(" <- {}", needs.join(", "))
                }
            )
        })
        .collect()
}

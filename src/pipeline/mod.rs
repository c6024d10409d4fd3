//! The replication pipeline: stage definitions (`pipeline.yaml`, [`config`]), the DAG derived
//! from their `needs` ([`config::Pipeline::topological_order`]), jobs per stage and profile
//! ([`plan`]), cache keys ([`key`]), the store ([`store`]), stage summaries ([`stages`]) and the
//! tolerance bands ([`check`]). Four things kept apart, as DVC and Snakemake do.

pub mod check;
pub mod config;
pub mod cost;
pub mod execute;
pub mod job;
pub mod key;
pub mod plan;
pub mod slurm;
pub mod stages;
pub mod store;
pub mod summary;

use std::collections::{BTreeMap, BTreeSet};
use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Instant;

use config::{Pipeline, StageDef, UnknownProfile};
use execute::summary_bytes;
pub use execute::{ExecuteError, Keyed, execute, keyed, keyed_as, load_result, load_summary};
use job::JobSpec;
use plan::PlanError;
use store::Store;
pub use store::{IntervalError, StoreError, StoreIoError};
use summary::{PileSizeConvergence, Summary};

/// Why the runner cannot plan, run, cost or report the stages. A variant that wraps another
/// error says its text in its own message and does not also give it as its `source` (a
/// printed chain would repeat it); a transparent variant is the inner error unchanged.
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    /// A stage name that `pipeline.yaml` does not define (`stages`: those it does, in DAG
    /// order).
    #[error("unknown stage `{stage}`; stages: {}", .stages.join(", "))]
    UnknownStage { stage: String, stages: Vec<String> },
    /// A stage that cannot be expanded into jobs.
    #[error("stage {stage}: {error}")]
    Plan { stage: String, error: PlanError },
    /// `--require-cached` with jobs that are not in the store (`jobs`: stage and label of each).
    #[error(
        "--require-cached: {} jobs are not in the store: {}",
        .jobs.len(),
        .jobs.join("; ")
    )]
    NotCached { jobs: Vec<String> },
    /// `replicate scenarios` for a stage whose upstream stages (`needs`) have no summaries.
    #[error(
        "stage {stage} needs the results of {needs:?} first: run `replicate run {} --profile {profile}`",
        .needs.join(" ")
    )]
    Upstream {
        stage: String,
        needs: Vec<String>,
        profile: String,
    },
    /// The directory for the scenario files cannot be created.
    #[error("creating {}: {error}", .path.display())]
    Create {
        path: PathBuf,
        error: std::io::Error,
    },
    /// The pipeline file (`pipeline`) has no `calibrate_gamma` stage.
    #[error("{} has no calibrate_gamma stage; pass --gamma", .pipeline.display())]
    NoCalibrationStage { pipeline: PathBuf },
    /// No stored `calibrate_gamma` summary of `profile` (stage `stage`) under `results`.
    #[error(
        "no calibrated surface energy for profile {profile} in {}: run `replicate run {stage} --profile {profile}` first, or pass --gamma",
        .results.display()
    )]
    NotCalibrated {
        profile: String,
        results: PathBuf,
        stage: String,
    },
    /// A profile borrows a stage (`borrow` in `pipeline.yaml`) from a profile whose summary of
    /// it is not in the store.
    #[error(
        "profile {profile} takes {stage} from profile {from} (`profiles.{profile}.borrow`), and {} holds no {stage} summary of {from}: run `replicate run {stage} --profile {from}` first",
        .results.display()
    )]
    NotBorrowable {
        profile: String,
        stage: String,
        from: String,
        results: PathBuf,
    },
    #[error(transparent)]
    Profile(#[from] UnknownProfile),
    #[error(transparent)]
    Store(#[from] StoreIoError),
    #[error(transparent)]
    Execute(#[from] ExecuteError),
    #[error(transparent)]
    Cost(#[from] cost::CostError),
    #[error(transparent)]
    Slurm(#[from] slurm::SlurmError),
    #[error(transparent)]
    Yaml(#[from] serde_yaml::Error),
    #[error(transparent)]
    Atomic(#[from] crate::atomic::AtomicError),
    #[error(transparent)]
    Bands(#[from] check::BandsError),
    /// `--only` texts that no job label of the planned stages contains (`example`: a label
    /// that was planned; `unplanned`: stages not expanded because they wait for a stage that
    /// `--only` left incomplete).
    #[error(
        "--only {}: no job of the stages planned has a label containing {}; a label looks like `{}`{}",
        .only.join(" --only "),
        if .only.len() == 1 { "it" } else { "any of them" },
        .example.as_deref().unwrap_or("(no job was planned)"),
        if .unplanned.is_empty() {
            String::new()
        } else {
            format!(
                " (not planned, as they wait for a stage --only left incomplete: {})",
                .unplanned.join(", ")
            )
        }
    )]
    OnlyMatchedNothing {
        only: Vec<String>,
        example: Option<String>,
        unplanned: Vec<String>,
    },
}

type Result<T, E = PipelineError> = std::result::Result<T, E>;

/// The error of expanding `stage` into jobs.
fn planning(stage: &str) -> impl FnOnce(PlanError) -> PipelineError {
    let stage = stage.to_string();
    move |error| PipelineError::Plan { stage, error }
}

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
    /// Where the jobs run.
    pub executor: Executor,
    /// Run only the jobs whose label contains one of these texts (all when empty), e.g.
    /// `range=106-150` to compute a paper-scale stage a few jobs per session. A stage with jobs
    /// left out gets no summary, so nothing after it runs.
    pub only: Vec<String>,
}

impl RunOptions {
    /// Whether `--only` leaves the job out.
    fn left_out(&self, k: &Keyed) -> bool {
        let label = k.job.label();
        !self.only.is_empty() && !self.only.iter().any(|o| label.contains(o.as_str()))
    }
}

/// Which `--only` texts a job label of the planned stages contains: a text that matches none
/// (a typo, `range=106–150` for `range=106-150`) would otherwise leave every job out silently.
struct OnlyTally<'a> {
    only: &'a [String],
    matched: Vec<bool>,
    example: Option<String>,
}

impl<'a> OnlyTally<'a> {
    fn new(only: &'a [String]) -> Self {
        Self {
            only,
            matched: vec![false; only.len()],
            example: None,
        }
    }

    fn see(&mut self, ks: &[Keyed]) {
        for k in ks {
            let label = k.job.label();
            for (m, o) in self.matched.iter_mut().zip(self.only) {
                *m |= label.contains(o.as_str());
            }
            self.example.get_or_insert(label);
        }
    }

    /// An error when no text matched; a warning for each text that matched nothing while
    /// others did. `unplanned`: the stages whose jobs were never expanded.
    fn check(self, unplanned: Vec<String>) -> Result<()> {
        if self.only.is_empty() {
            return Ok(());
        }
        if !self.matched.iter().any(|m| *m) {
            return Err(PipelineError::OnlyMatchedNothing {
                only: self.only.to_vec(),
                example: self.example,
                unplanned,
            });
        }
        for (o, _) in self.only.iter().zip(&self.matched).filter(|(_, m)| !**m) {
            eprintln!("warning: --only {o}: no job of the stages planned has it in its label");
        }
        Ok(())
    }
}

/// Where the jobs of a run are executed.
#[derive(Debug, Clone)]
pub enum Executor {
    /// Threads of this process.
    Local,
    /// Tasks of Slurm job arrays ([`slurm`]).
    Slurm(slurm::SlurmOptions),
}

/// What happened to the jobs of one stage.
#[derive(Debug, Clone, Default)]
pub struct StageReport {
    pub stage: String,
    pub ran: usize,
    pub reused: usize,
    /// Jobs not run but copied from a stored job of the same simulation
    /// ([`key::simulation_key`]).
    pub twins: usize,
    pub failed: usize,
    /// Jobs left out by `--only` (the stage stays without a summary).
    pub left_out: usize,
    /// Not planned: a stage it needs was left incomplete by `--only`.
    pub waits_for_only: bool,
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
            .ok_or_else(|| PipelineError::UnknownStage {
                stage: s.clone(),
                stages: order.clone(),
            })?;
        if !want.contains(&s) {
            want.push(s.clone());
            stack.extend(def.needs().iter().cloned());
        }
    }
    Ok(order.into_iter().filter(|s| want.contains(s)).collect())
}

/// The summaries a profile takes from other profiles' stores instead of running their stages
/// (`borrow`), by stage; an error names the stage to run first.
pub fn borrowed(
    pipe: &Pipeline,
    results: &Path,
    profile: &str,
) -> Result<BTreeMap<String, Summary>> {
    let store = Store::open_read(results);
    let mut out = BTreeMap::new();
    for (stage, from) in &pipe.profile(profile)?.borrow {
        let s = load_summary(&store, from, stage).ok_or_else(|| PipelineError::NotBorrowable {
            profile: profile.to_string(),
            stage: stage.clone(),
            from: from.clone(),
            results: results.to_path_buf(),
        })?;
        out.insert(stage.clone(), s);
    }
    Ok(out)
}

/// What planning a profile's jobs reads: its stored summaries and the ones it borrows
/// ([`borrowed`]).
pub fn planning_summaries(
    pipe: &Pipeline,
    results: &Path,
    profile: &str,
) -> Result<BTreeMap<String, Summary>> {
    let mut s = summaries(pipe, results, profile);
    s.extend(borrowed(pipe, results, profile)?);
    Ok(s)
}

/// Surface energy [J/m²] that stands in for a calibration not yet run, so that the stages that
/// read it can be planned and costed (their particles and steps do not depend on it; their keys
/// do, and are not used).
const PENDING_GAMMA: f64 = 1e-4;

/// The summary of a stage that has not run yet, as far as planning what follows needs it: the
/// calibrated γ is [`PENDING_GAMMA`].
fn pending_summary(pipe: &Pipeline, stage: &str, profile: &str) -> Summary {
    Summary {
        stage: stage.to_string(),
        kind: pipe.file.stages[stage].kind().to_string(),
        profile: profile.to_string(),
        rows: Vec::new(),
        extra: serde_json::Value::Null,
        calibrated_gamma: Some(PENDING_GAMMA),
        particles: Vec::new(),
        seeds: Vec::new(),
        job_keys: Vec::new(),
        borrowed: Default::default(),
        hash: "pending".to_string(),
        engines: Vec::new(),
    }
}

/// What `run` would do, and its cost (`--dry-run`): every job of the selected stages, cached
/// (in the store, and the stages it reads are all cached too) or to run, with its particles,
/// steps and estimated wall time on `opts.jobs` workers ([`cost`]). A stage whose jobs are all
/// cached gets the summary the run would write, from the stored results, so the keys of what
/// follows are exact; the jobs after a stage that still has to run wait for it and are costed
/// with [`PENDING_GAMMA`].
pub fn dry_run(pipe: &Pipeline, opts: &RunOptions) -> Result<cost::Estimate> {
    let profile = pipe.profile(&opts.profile)?.clone();
    let mut known = borrowed(pipe, &opts.results, &opts.profile)?;
    let mut selected = selection(pipe, &opts.stages)?;
    selected.retain(|s| !known.contains_key(s));
    let store = Store::open_read(&opts.results);
    let mut wave: BTreeMap<String, usize> = BTreeMap::new();
    let mut planned = Vec::new();
    // Twins (see `take_twins`): simulations stored under another key, and those planned
    // already in this run, by simulation key → `stage label`.
    let stored = if opts.force {
        BTreeMap::new()
    } else {
        store.simulations(&opts.profile)
    };
    let mut first: BTreeMap<String, String> = BTreeMap::new();
    let mut only = OnlyTally::new(&opts.only);
    for s in &selected {
        let needs = pipe.file.stages[s].needs();
        // A borrowed stage is done before the first wave.
        let w = needs
            .iter()
            .map(|n| wave.get(n).map_or(0, |w| w + 1))
            .max()
            .unwrap_or(0);
        wave.insert(s.clone(), w);
        let mut upstream = BTreeMap::new();
        let mut waits_for = Vec::new();
        for n in needs {
            let sum = known.get(n).cloned().unwrap_or_else(|| {
                waits_for.push(n.clone());
                pending_summary(pipe, n, &opts.profile)
            });
            upstream.insert(n.clone(), sum);
        }
        let jobs = plan::expand(pipe, s, &profile, &upstream)
            .map_err(planning(s))?
            .unwrap_or_default();
        let mut results = Vec::new();
        let ks = keyed(pipe, &opts.profile, jobs);
        only.see(&ks);
        let stage_jobs = ks.len();
        for k in ks {
            let cached = waits_for.is_empty()
                && !opts.force
                && match store.verify(&opts.profile, s, &k.key) {
                    Ok(fresh) => fresh,
                    Err(why) => {
                        eprintln!("warning: {why}; {s} {} would rerun", k.job.label());
                        false
                    }
                };
            let mut twin_of = None;
            if cached {
                results.push((
                    k.job.clone(),
                    k.key.clone(),
                    load_result(&store, &opts.profile, &k)?,
                ));
            } else if opts.left_out(&k) {
                // `--only` leaves it out: not run, not costed.
                continue;
            } else if let Some(sim) = key::simulation_key(&k.inputs) {
                // A job waiting for a summary has a provisional γ, the same for every job
                // planned from it, so its twins in this run are still found; a stored twin
                // needs its key's real γ.
                let here = format!("{s} {}", k.job.label());
                let stored_twin = stored
                    .get(&sim)
                    .filter(|_| waits_for.is_empty())
                    .into_iter()
                    .flat_map(|c| execute::others(c, &k))
                    .find_map(|(st, key)| {
                        let m = store.manifest(&opts.profile, st, key)?;
                        if !matches!(store.verify(&opts.profile, st, key), Ok(true)) {
                            return None;
                        }
                        let path = store.job_dir(&opts.profile, st, key).join("result.json");
                        let r: job::JobResult =
                            serde_json::from_slice(&std::fs::read(path).ok()?).ok()?;
                        Some((format!("{st} {}", m.label), r))
                    });
                if let Some((from, r)) = stored_twin {
                    // Its result is the twin's: the stage can be summarised as after the run.
                    results.push((k.job.clone(), k.key.clone(), r));
                    twin_of = Some(from);
                } else {
                    twin_of = first.get(&sim).cloned();
                }
                first.entry(sim).or_insert(here);
            }
            planned.push(cost::Planned {
                keyed: k,
                cached: cached || twin_of.is_some(),
                twin_of,
                waits_for: waits_for.clone(),
                wave: w,
            });
        }
        if waits_for.is_empty() && results.len() == stage_jobs {
            let mut sum = stages::summarise(pipe, s, &opts.profile, &results, &known);
            sum.hash = key::sha256_hex(&summary_bytes(&sum));
            known.insert(s.clone(), sum);
        }
    }
    only.check(Vec::new())?;
    Ok(cost::estimate(
        &opts.results,
        &opts.profile,
        &pipe.topological_order(),
        opts.jobs,
        &planned,
    )?)
}

/// Runs the selected stages; returns a report per stage. With `dry_run`, runs nothing: the
/// report counts what [`dry_run`] would run and reuse.
pub fn run(pipe: &Pipeline, opts: &RunOptions) -> Result<Vec<StageReport>> {
    if opts.dry_run {
        let est = dry_run(pipe, opts)?;
        return Ok(selection(pipe, &opts.stages)?
            .into_iter()
            .map(|s| {
                let of = || est.jobs.iter().filter(|j| j.stage == s);
                StageReport {
                    ran: of().filter(|j| !j.cached).count(),
                    reused: of().filter(|j| j.cached).count(),
                    stage: s,
                    ..Default::default()
                }
            })
            .collect());
    }
    let profile = pipe.profile(&opts.profile)?.clone();
    let mut summaries = borrowed(pipe, &opts.results, &opts.profile)?;
    let mut selected = selection(pipe, &opts.stages)?;
    selected.retain(|s| !summaries.contains_key(s));
    for (stage, s) in &summaries {
        eprintln!(
            "{stage}: taken from profile {} (summary {}), not run for profile {}",
            s.profile,
            &s.hash[..12],
            opts.profile
        );
    }
    let store = Store::open_write(&opts.results)?;
    let terminal = std::io::stderr().is_terminal();
    let mut reports: BTreeMap<String, StageReport> = BTreeMap::new();
    let workers = opts.jobs.max(1);
    let per_job_threads = crate::parallel::threads_per_worker(workers);

    let mut remaining = selected.clone();
    let mut only = OnlyTally::new(&opts.only);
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
                // After a stage that `--only` left incomplete, waiting is what was asked for.
                // (`remaining` is in DAG order, so a need waiting here has its report already.)
                let by_only = waiting.iter().all(|n| {
                    reports
                        .get(*n)
                        .is_some_and(|r| r.left_out > 0 || r.waits_for_only)
                });
                reports.insert(
                    s.clone(),
                    if by_only {
                        StageReport {
                            stage: s.clone(),
                            waits_for_only: true,
                            ..Default::default()
                        }
                    } else {
                        StageReport {
                            stage: s.clone(),
                            note: format!("skipped: {waiting:?} did not complete"),
                            ..Default::default()
                        }
                    },
                );
            }
            break;
        }
        remaining.retain(|s| !wave.contains(s));
        let mut planned: Vec<(String, Vec<Keyed>)> = Vec::new();
        for s in &wave {
            let jobs = plan::expand(pipe, s, &profile, &summaries)
                .map_err(planning(s))?
                .unwrap_or_default();
            let ks = keyed(pipe, &opts.profile, jobs);
            only.see(&ks);
            planned.push((s.clone(), ks));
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
                    Ok(false) if opts.left_out(k) => rep.left_out += 1,
                    Ok(false) => todo.push(k.clone()),
                    Err(why) if opts.left_out(k) => {
                        eprintln!("warning: {why}; left out by --only");
                        rep.left_out += 1;
                    }
                    Err(why) => {
                        eprintln!("warning: {why}; rerunning {s} {}", k.job.label());
                        todo.push(k.clone());
                    }
                }
            }
        }
        let (mut todo, later) = take_twins(&store, opts, todo, &mut reports)?;
        if opts.require_cached && !(todo.is_empty() && later.is_empty()) {
            let jobs: Vec<String> = todo
                .iter()
                .chain(later.iter().map(|(k, _)| k))
                .map(|k| format!("{} {}", k.job.stage, k.job.label()))
                .collect();
            return Err(PipelineError::NotCached { jobs });
        }
        // Longest first, then run with `workers` threads pulling from a queue.
        todo.sort_by(|a, b| {
            b.job
                .spec
                .cost()
                .total_cmp(&a.job.spec.cost())
                .then(a.key.cmp(&b.key))
        });
        if let Executor::Slurm(so) = &opts.executor {
            match slurm_wave(&store, opts, so, todo, terminal)? {
                Some(outcomes) => {
                    tally(&mut reports, outcomes);
                    copy_later_twins(&store, opts, &later, &mut reports)?;
                }
                None => {
                    // Detached: what depends on this wave cannot be planned yet.
                    for (s, ks) in &planned {
                        let r = reports.get_mut(s).unwrap();
                        if r.reused + r.twins < ks.len() {
                            r.note = "submitted to Slurm (detached)".into();
                        }
                    }
                    for s in &remaining {
                        reports.insert(
                            s.clone(),
                            StageReport {
                                stage: s.clone(),
                                note: "waits for the submitted stages".into(),
                                ..Default::default()
                            },
                        );
                    }
                    break;
                }
            }
            finish_wave(pipe, &store, opts, &planned, &reports, &mut summaries)?;
            continue;
        }
        let total = todo.len();
        let outcomes: Mutex<Vec<Outcome>> = Mutex::new(Vec::new());
        let bar = progress_bar(
            terminal,
            total,
            "{bar:30} {pos}/{len} jobs  {elapsed} < {eta}  {msg}",
        );
        crate::parallel::for_each_queued(todo, workers, |k| {
            bar.set_message(format!("{} {}", k.job.stage, k.job.label()));
            let t0 = Instant::now();
            let out = execute(&store, &opts.profile, &k, per_job_threads)
                .map(|_| t0.elapsed().as_secs_f64())
                .map_err(JobFailure::Failed);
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
                    let text = format!(
                        "{}\n{e}\n",
                        serde_json::to_string_pretty(&k.inputs).unwrap_or_default()
                    );
                    crate::atomic::write(&log, |w| w.write_all(text.as_bytes())).ok();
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
        });
        bar.finish_and_clear();
        tally(&mut reports, outcomes.into_inner().unwrap());
        copy_later_twins(&store, opts, &later, &mut reports)?;
        finish_wave(pipe, &store, opts, &planned, &reports, &mut summaries)?;
    }
    only.check(
        reports
            .values()
            .filter(|r| r.waits_for_only)
            .map(|r| r.stage.clone())
            .collect(),
    )?;
    Ok(selected
        .iter()
        .filter_map(|s| reports.get(s).cloned())
        .collect())
}

/// A progress bar on a terminal, hidden otherwise (plain lines are printed instead).
fn progress_bar(terminal: bool, total: usize, template: &str) -> indicatif::ProgressBar {
    if !terminal || total == 0 {
        return indicatif::ProgressBar::hidden();
    }
    let b = indicatif::ProgressBar::new(total as u64);
    b.set_style(indicatif::ProgressStyle::with_template(template).expect("template"));
    b
}

/// Why a job of a wave left no output.
#[derive(Debug, thiserror::Error)]
enum JobFailure {
    /// The job's error, printed with its chain of causes (as its failure log keeps it).
    #[error("{0}")]
    Failed(ExecuteError),
    /// A Slurm task that ended (`state`: how) without committing the job's output.
    #[error("Slurm task {task} {state}; log: {}", .log.display())]
    SlurmTask {
        task: String,
        state: String,
        log: PathBuf,
    },
}

/// A job and how it ended: its run time [s] or why it failed.
type Outcome = (Keyed, Result<f64, JobFailure>);

/// A wave's jobs to run, without their twins ([`key::simulation_key`]: the same engine and
/// spec, so the same outputs bit for bit). A job whose simulation the profile's store holds
/// under another key (another stage's job, or one planned from an older summary) is copied
/// from it now and counted as a twin; of several jobs to run with the same simulation the
/// first is run and each other is returned with it, to be copied once it has run
/// ([`copy_later_twins`]). `--force` copies nothing stored (it reruns), but still runs one of
/// each simulation.
fn take_twins(
    store: &Store,
    opts: &RunOptions,
    todo: Vec<Keyed>,
    reports: &mut BTreeMap<String, StageReport>,
) -> Result<(Vec<Keyed>, Vec<LaterTwin>)> {
    let stored = if opts.force {
        BTreeMap::new()
    } else {
        store.simulations(&opts.profile)
    };
    let mut first: BTreeMap<String, Keyed> = BTreeMap::new();
    let (mut run, mut later) = (Vec::new(), Vec::new());
    for k in todo {
        let Some(sim) = key::simulation_key(&k.inputs) else {
            run.push(k);
            continue;
        };
        if let Some(candidates) = stored.get(&sim)
            && let Some(from) = execute::copy_from_any(store, &opts.profile, &k, candidates)?
        {
            eprintln!(
                "{} {}: the same simulation as {from}, copied",
                k.job.stage,
                k.job.label()
            );
            reports.get_mut(&k.job.stage).unwrap().twins += 1;
            continue;
        }
        match first.get(&sim) {
            Some(f) => later.push((k, f.clone())),
            None => {
                first.insert(sim, k.clone());
                run.push(k);
            }
        }
    }
    Ok((run, later))
}

/// A job to copy once its twin (the second) has run in the same wave.
type LaterTwin = (Keyed, Keyed);

/// Copies each job of `later` from the twin that ran in its wave; a job whose twin did not
/// complete fails with it (its stage gets no summary).
fn copy_later_twins(
    store: &Store,
    opts: &RunOptions,
    later: &[LaterTwin],
    reports: &mut BTreeMap<String, StageReport>,
) -> Result<()> {
    for (k, twin) in later {
        let copied = execute::copy_twin(store, &opts.profile, k, &twin.job.stage, &twin.key)?;
        let rep = reports.get_mut(&k.job.stage).unwrap();
        if copied.is_some() {
            rep.twins += 1;
        } else {
            eprintln!(
                "error: job {} {} not run: the same simulation as {} {}, which did not complete",
                k.job.stage,
                k.job.label(),
                twin.job.stage,
                twin.job.label()
            );
            rep.failed += 1;
        }
    }
    Ok(())
}

/// Counts the outcomes of a wave's jobs into the stage reports.
fn tally(reports: &mut BTreeMap<String, StageReport>, outcomes: Vec<Outcome>) {
    for (k, out) in outcomes {
        let rep = reports.get_mut(&k.job.stage).unwrap();
        match out {
            Ok(sec) => {
                rep.ran += 1;
                rep.seconds += sec;
            }
            Err(_) => rep.failed += 1,
        }
    }
}

/// Writes the summaries of the wave's stages whose jobs all succeeded (a stage with a failed job
/// gets none, so the stages that need it are skipped and say why).
fn finish_wave(
    pipe: &Pipeline,
    store: &Store,
    opts: &RunOptions,
    planned: &[(String, Vec<Keyed>)],
    reports: &BTreeMap<String, StageReport>,
    summaries: &mut BTreeMap<String, Summary>,
) -> Result<()> {
    for (s, ks) in planned {
        if reports[s].failed > 0 || reports[s].left_out > 0 {
            continue;
        }
        let mut results = Vec::with_capacity(ks.len());
        for k in ks {
            results.push((
                k.job.clone(),
                k.key.clone(),
                load_result(store, &opts.profile, k)?,
            ));
        }
        let mut sum = stages::summarise(pipe, s, &opts.profile, &results, summaries);
        sum.hash = store.write_summary(&opts.profile, s, &summary_bytes(&sum))?;
        summaries.insert(s.clone(), sum);
    }
    Ok(())
}

/// The summary a stage's stored jobs give (what the runner would write now, with its hash),
/// when every one of its current jobs `ks` is in the store and fresh; `None` otherwise.
fn expected_summary(
    pipe: &Pipeline,
    store: &Store,
    profile: &str,
    stage: &str,
    ks: &[Keyed],
    upstream: &BTreeMap<String, Summary>,
) -> Option<Summary> {
    let mut results = Vec::with_capacity(ks.len());
    for k in ks {
        if !matches!(store.verify(profile, stage, &k.key), Ok(true)) {
            return None;
        }
        results.push((
            k.job.clone(),
            k.key.clone(),
            load_result(store, profile, k).ok()?,
        ));
    }
    let mut sum = stages::summarise(pipe, stage, profile, &results, upstream);
    sum.hash = key::sha256_hex(&summary_bytes(&sum));
    Some(sum)
}

/// Runs one wave's missing jobs as Slurm array tasks and waits for them (see [`slurm`]).
/// `None` when detached after submitting.
fn slurm_wave(
    store: &Store,
    opts: &RunOptions,
    so: &slurm::SlurmOptions,
    todo: Vec<Keyed>,
    terminal: bool,
) -> Result<Option<Vec<Outcome>>> {
    use slurm::TaskState;
    if todo.is_empty() {
        return Ok(Some(Vec::new()));
    }
    let latest = slurm::latest_submissions(&opts.results, &opts.profile);
    let earlier: Vec<&slurm::Submission> = todo.iter().filter_map(|k| latest.get(&k.key)).collect();
    let states = slurm::task_states(&earlier)?;
    let mut waiting: BTreeMap<String, slurm::Submission> = BTreeMap::new();
    let mut submit = Vec::new();
    for k in &todo {
        match latest.get(&k.key) {
            Some(s) if states.get(&s.task_id()).is_some_and(|t| t.in_flight()) => {
                waiting.insert(k.key.clone(), s.clone());
            }
            _ => submit.push(k.clone()),
        }
    }
    let subs = slurm::submit(&opts.results, &opts.profile, &submit, so)?;
    if let Some(first) = subs.first() {
        eprintln!(
            "submitted {} jobs as Slurm array {} (at most {} at once); logs in {}",
            subs.len(),
            first.array,
            so.max_parallel,
            first.log.parent().unwrap().display()
        );
    }
    if !waiting.is_empty() {
        eprintln!(
            "{} jobs are already queued or running under Slurm; not submitted again",
            waiting.len()
        );
    }
    for s in subs {
        waiting.insert(s.key.clone(), s);
    }
    if so.detach {
        return Ok(None);
    }
    let by_key: BTreeMap<String, Keyed> = todo.into_iter().map(|k| (k.key.clone(), k)).collect();
    let total = waiting.len();
    let bar = progress_bar(
        terminal,
        total,
        "{bar:30} {pos}/{len} Slurm tasks  {elapsed}  {msg}",
    );
    let mut outcomes = Vec::new();
    let stored = |k: &Keyed| -> Option<f64> {
        match store.verify(&opts.profile, &k.job.stage, &k.key) {
            Ok(true) => Some(
                store
                    .manifest(&opts.profile, &k.job.stage, &k.key)
                    .map(|m| m.seconds)
                    .unwrap_or(0.0),
            ),
            _ => None,
        }
    };
    while !waiting.is_empty() {
        let mut done = Vec::new();
        for (key, _) in waiting.iter() {
            if let Some(sec) = stored(&by_key[key]) {
                done.push((key.clone(), Ok(sec)));
            }
        }
        let rest: Vec<&slurm::Submission> = waiting
            .iter()
            .filter(|(k, _)| !done.iter().any(|(d, _)| d == *k))
            .map(|(_, s)| s)
            .collect();
        let states = slurm::task_states(&rest)?;
        let (mut pending, mut running) = (0, 0);
        for s in rest {
            match &states[&s.task_id()] {
                TaskState::Pending(_) => pending += 1,
                TaskState::Running => running += 1,
                ended => {
                    // The task may have committed its output just before it ended.
                    let k = &by_key[&s.key];
                    let out = match stored(k) {
                        Some(sec) => Ok(sec),
                        None => Err(JobFailure::SlurmTask {
                            task: s.task_id(),
                            state: match ended {
                                TaskState::Ended { state, ok: true } => {
                                    format!("{state} without writing its output")
                                }
                                TaskState::Ended { state, .. } => state.clone(),
                                _ => "is no longer known to Slurm and left no output".into(),
                            },
                            log: s.log.clone(),
                        }),
                    };
                    done.push((s.key.clone(), out));
                }
            }
        }
        for (key, out) in done {
            let s = waiting.remove(&key).unwrap();
            let k = by_key[&key].clone();
            let n = total - waiting.len();
            match &out {
                Ok(sec) if !terminal => eprintln!(
                    "[{n}/{total}] Slurm task {} finished {} {} in {sec:.1} s",
                    s.task_id(),
                    k.job.stage,
                    k.job.label()
                ),
                Err(e) => bar.suspend(|| {
                    eprintln!(
                        "error: job {} {} failed: {e}
  resubmit it alone: replicate resubmit {} --profile {} --results {}",
                        k.job.stage,
                        k.job.label(),
                        &key[..16],
                        opts.profile,
                        opts.results.display()
                    )
                }),
                _ => {}
            }
            bar.inc(1);
            outcomes.push((k, out));
        }
        bar.set_message(format!("{running} running, {pending} pending"));
        if !waiting.is_empty() {
            std::thread::sleep(std::time::Duration::from_secs_f64(so.poll_seconds));
        }
    }
    bar.finish_and_clear();
    Ok(Some(outcomes))
}

/// Writes every job of `stage` as a scenario file (`kind: rake` or `kind: drop`) into `out`,
/// named by the job's conditions; returns the paths. The stages it needs must have summaries.
pub fn write_scenarios(
    pipe: &Pipeline,
    profile_name: &str,
    stage: &str,
    summaries: &BTreeMap<String, Summary>,
    out: &Path,
) -> Result<Vec<PathBuf>> {
    let profile = pipe.profile(profile_name)?;
    if !pipe.file.stages.contains_key(stage) {
        return Err(PipelineError::UnknownStage {
            stage: stage.to_string(),
            stages: pipe.topological_order(),
        });
    }
    let jobs = plan::expand(pipe, stage, profile, summaries)
        .map_err(planning(stage))?
        .ok_or_else(|| PipelineError::Upstream {
            stage: stage.to_string(),
            needs: pipe.file.stages[stage].needs().to_vec(),
            profile: profile_name.to_string(),
        })?;
    std::fs::create_dir_all(out).map_err(|error| PipelineError::Create {
        path: out.to_path_buf(),
        error,
    })?;
    let mut files = Vec::new();
    for j in jobs {
        let (kind, mut value) = match &j.spec {
            JobSpec::Rake(r) => ("rake", serde_yaml::to_value(r)?),
            JobSpec::Drop(d) => ("drop", serde_yaml::to_value(d)?),
        };
        if let Some(m) = value.as_mapping_mut() {
            m.insert("kind".into(), kind.into());
        }
        let name: String = j
            .label()
            .chars()
            .map(|c| {
                if c.is_ascii_alphanumeric() || c == '.' || c == '-' {
                    c
                } else {
                    '_'
                }
            })
            .collect();
        let p = out.join(format!("{stage}__{name}.yaml"));
        let text = format!(
            "# Job of stage `{stage}`, profile `{profile_name}`: {} (written by `replicate scenarios`).\n{}",
            j.label(),
            serde_yaml::to_string(&value)?
        );
        crate::atomic::write(&p, |w| w.write_all(text.as_bytes()))?;
        files.push(p);
    }
    Ok(files)
}

/// One line per stage and job: fresh, stale (and what changed) or missing.
pub fn status(pipe: &Pipeline, profile_name: &str, results: &Path) -> Result<Vec<String>> {
    let profile = pipe.profile(profile_name)?;
    let store = Store::open_read(results);
    let mut lines = Vec::new();
    let mut summaries: BTreeMap<String, Summary> = BTreeMap::new();
    let submitted = slurm::latest_submissions(results, profile_name);
    let mut slurm_counts: BTreeMap<&'static str, usize> = BTreeMap::new();
    let sims = store.simulations(profile_name);
    // A job not stored under its key whose simulation is (a twin; see `take_twins`).
    let twin_note = |k: &Keyed| -> String {
        let Some(c) = key::simulation_key(&k.inputs).and_then(|sim| sims.get(&sim)) else {
            return String::new();
        };
        execute::others(c, k)
            .find_map(|(st, key)| {
                let m = store.manifest(profile_name, st, key)?;
                Some(format!(
                    " — the same simulation is stored as {st} {}: the next run copies it",
                    m.label
                ))
            })
            .unwrap_or_default()
    };
    for s in pipe.topological_order() {
        if let Some(from) = profile.borrow.get(&s) {
            match load_summary(&store, from, &s) {
                Some(b) => {
                    lines.push(format!(
                        "{s}: taken from profile {from} (summary {}; `replicate status --profile {from}` says whether it is fresh)",
                        &b.hash[..12]
                    ));
                    summaries.insert(s.clone(), b);
                }
                None => lines.push(format!(
                    "{s}: taken from profile {from}, which has no summary of it yet: run `replicate run {s} --profile {from}` first"
                )),
            }
            continue;
        }
        let jobs = plan::expand(pipe, &s, profile, &summaries).map_err(planning(&s))?;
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
        // Slurm tasks of this stage's jobs that are not in the store (one squeue call).
        let open: Vec<&slurm::Submission> = ks
            .iter()
            .filter(|k| !matches!(store.verify(profile_name, &s, &k.key), Ok(true)))
            .filter_map(|k| submitted.get(&k.key))
            .collect();
        let states = match slurm::task_states(&open) {
            Ok(st) => st,
            Err(e) => {
                detail.push(format!("  (Slurm task states unavailable: {e})"));
                BTreeMap::new()
            }
        };
        let slurm_note = |k: &Keyed, counts: &mut BTreeMap<&'static str, usize>| -> String {
            let Some(sub) = submitted.get(&k.key) else {
                return String::new();
            };
            let (what, text) = match states.get(&sub.task_id()) {
                Some(slurm::TaskState::Pending(why)) => ("pending", format!("pending ({why})")),
                Some(slurm::TaskState::Running) => ("running", "running".to_string()),
                Some(slurm::TaskState::Ended { state, ok }) => (
                    "failed",
                    format!(
                        "{}; log {}; resubmit alone: replicate resubmit {} --profile {profile_name}",
                        if *ok {
                            format!("{state} but no output in the store")
                        } else {
                            state.clone()
                        },
                        sub.log.display(),
                        &k.key[..16]
                    ),
                ),
                Some(slurm::TaskState::Unknown) | None => (
                    "failed",
                    format!(
                        "FAILED (unknown to Slurm, no output); log {}; resubmit alone: replicate resubmit {} --profile {profile_name}",
                        sub.log.display(),
                        &k.key[..16]
                    ),
                ),
            };
            *counts.entry(what).or_default() += 1;
            format!(" — Slurm task {}: {text}", sub.task_id())
        };
        let note_of = |k: &Keyed, counts: &mut BTreeMap<&'static str, usize>| {
            slurm_note(k, counts) + &progress_note(&store, k) + &twin_note(k)
        };
        for k in &ks {
            match store.verify(profile_name, &s, &k.key) {
                Ok(true) => {
                    fresh += 1;
                    if submitted.contains_key(&k.key) {
                        *slurm_counts.entry("finished").or_default() += 1;
                    }
                }
                Err(why) => {
                    stale += 1;
                    let note = note_of(k, &mut slurm_counts);
                    detail.push(format!("  stale  {}: {why}{note}", k.job.label()));
                }
                Ok(false) => match old.iter().rev().find(|m| m.label == k.job.label()) {
                    Some(m) => {
                        stale += 1;
                        let note = note_of(k, &mut slurm_counts);
                        detail.push(format!(
                            "  stale  {}: changed {}{note}",
                            k.job.label(),
                            key::diff(&m.inputs, &k.inputs).join(", ")
                        ));
                    }
                    None => {
                        missing += 1;
                        let note = note_of(k, &mut slurm_counts);
                        detail.push(format!(
                            "  missing {} (key {}){note}",
                            k.job.label(),
                            &k.key[..16]
                        ));
                    }
                },
            }
        }
        // The summary is fresh when it is the one the stage's current jobs give (for a stage
        // without jobs of its own, the one the current upstream summaries give).
        let stored = load_summary(&store, profile_name, &s);
        let expected = expected_summary(pipe, &store, profile_name, &s, &ks, &summaries);
        lines.push(format!(
            "{s}: {} jobs — {fresh} fresh, {stale} stale, {missing} missing; summary {}",
            ks.len(),
            match (&stored, &expected) {
                (Some(st), Some(e)) if st.hash == e.hash => "fresh",
                (Some(_), Some(_)) =>
                    "stale (what it is made of is fresh: the next run rewrites it)",
                (Some(_), None) => "stale",
                (None, _) => "missing",
            }
        ));
        lines.extend(detail);
        // What follows is planned on the summary a run would write now.
        if let Some(e) = expected {
            summaries.insert(s.clone(), e);
        }
    }
    if !submitted.is_empty() {
        let c = |k: &str| slurm_counts.get(k).copied().unwrap_or(0);
        lines.insert(
            0,
            format!(
                "Slurm tasks of the current jobs: {} finished (in the store), {} running, {} pending, {} failed ({} submissions recorded in {})",
                c("finished"),
                c("running"),
                c("pending"),
                c("failed"),
                slurm::submissions(results, profile_name).len(),
                slurm::slurm_dir(results, profile_name).join("submissions.jsonl").display()
            ),
        );
    }
    Ok(lines)
}

/// What `status` adds to a job that is not in the store: whether a run on this machine is
/// computing it now, and how far its checkpoint has got (of its steps, which for a drop are an
/// upper bound: a pile ends when it has settled).
fn progress_note(store: &Store, k: &Keyed) -> String {
    let mut out = String::new();
    let pids = store.running_here(&k.key);
    if !pids.is_empty() {
        let pids: Vec<String> = pids.iter().map(u32::to_string).collect();
        out += &format!(" — running here (pid {})", pids.join(", "));
    }
    match store.checkpoint_progress(&k.key) {
        None => {}
        Some(Err(e)) => {
            out += &format!(" — checkpoint not usable ({e}): the next run starts it afresh")
        }
        Some(Ok(p)) => {
            let of = match cost::steps_of(&k.job.spec) {
                Ok(st) => format!(
                    " of {}{} ({:.1} %)",
                    if st.upper_bound { "at most " } else { "" },
                    st.steps,
                    100.0 * p.steps as f64 / st.steps.max(1) as f64
                ),
                Err(_) => String::new(),
            };
            let ago = p
                .saved
                .and_then(|t| t.elapsed().ok())
                .map(|d| format!(", saved {} min ago", d.as_secs() / 60))
                .unwrap_or_default();
            out += &format!(
                " — checkpoint at step {}{of}, t = {:.4} s{ago}",
                p.steps, p.time
            );
        }
    }
    out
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

/// The job directories of a profile that no current job uses (`replicate prune`): in every
/// stage whose current jobs are all in the store and fresh, the other directories (jobs of an
/// older engine, pipeline or calibration, whose keys no longer occur). Stages that are not
/// complete are left alone: their results are still being made. Removes them unless `dry_run`;
/// returns them, sorted.
pub fn prune(
    pipe: &Pipeline,
    profile_name: &str,
    results: &Path,
    dry_run: bool,
) -> Result<Vec<PathBuf>> {
    let profile = pipe.profile(profile_name)?;
    let mut summaries = borrowed(pipe, results, profile_name)?;
    let store = if dry_run {
        Store::open_read(results)
    } else {
        Store::open_write(results)?
    };
    let mut unused = Vec::new();
    for s in pipe.topological_order() {
        if summaries.contains_key(&s) {
            continue;
        }
        let Some(jobs) = plan::expand(pipe, &s, profile, &summaries).map_err(planning(&s))? else {
            continue;
        };
        let ks = keyed(pipe, profile_name, jobs);
        // Complete: every current job fresh, and the stored summary the one they give (the
        // stages after it are planned on it).
        let Some(sum) = expected_summary(pipe, &store, profile_name, &s, &ks, &summaries)
            .filter(|e| load_summary(&store, profile_name, &s).is_some_and(|st| st.hash == e.hash))
        else {
            continue;
        };
        let current: BTreeSet<PathBuf> = ks
            .iter()
            .map(|k| store.job_dir(profile_name, &s, &k.key))
            .collect();
        let dir = results.join(profile_name).join(&s);
        if let Ok(entries) = std::fs::read_dir(&dir) {
            for e in entries.flatten() {
                let p = e.path();
                if p.is_dir() && p.join("manifest.json").exists() && !current.contains(&p) {
                    unused.push(p);
                }
            }
        }
        summaries.insert(s.clone(), sum);
    }
    unused.sort();
    if !dry_run {
        for p in &unused {
            std::fs::remove_dir_all(p).map_err(|error| StoreIoError::Remove {
                path: p.clone(),
                error,
            })?;
        }
    }
    Ok(unused)
}

/// The stored summaries of a profile, by stage (stages without one are left out).
pub fn summaries(pipe: &Pipeline, results: &Path, profile: &str) -> BTreeMap<String, Summary> {
    let store = Store::open_read(results);
    let mut out: BTreeMap<String, Summary> = BTreeMap::new();
    for stage in pipe.topological_order() {
        let Some(mut s) = load_summary(&store, profile, &stage) else {
            continue;
        };
        // The engines its jobs ran on (a borrowed stage's jobs are under the profile that ran
        // them), else those of the summaries it reads.
        let mut engines: BTreeSet<String> = s
            .job_keys
            .iter()
            .filter_map(|k| store.manifest(&s.profile, &stage, k))
            .filter_map(|m| Some(m.inputs.get("engine")?.as_str()?.get(..12)?.to_string()))
            .collect();
        if s.job_keys.is_empty() {
            for n in pipe.file.stages[&stage].needs() {
                if let Some(u) = out.get(n) {
                    engines.extend(u.engines.iter().cloned());
                }
            }
        }
        s.engines = engines.into_iter().collect();
        out.insert(stage, s);
    }
    out
}

/// The calibrated surface energy [J/m²] of a profile, from its stored `calibrate_gamma` summary;
/// the error says what to run first (or to pass `--gamma`).
pub fn calibrated_gamma(pipe: &Pipeline, results: &Path, profile: &str) -> Result<f64> {
    let store = Store::open_read(results);
    let stage = pipe
        .topological_order()
        .into_iter()
        .find(|s| pipe.file.stages[s].kind() == "calibrate_gamma")
        .ok_or_else(|| PipelineError::NoCalibrationStage {
            pipeline: pipe.path.clone(),
        })?;
    load_summary(&store, profile, &stage)
        .and_then(|s| s.calibrated_gamma)
        .ok_or_else(|| PipelineError::NotCalibrated {
            profile: profile.to_string(),
            results: results.to_path_buf(),
            stage,
        })
}

/// `gamma` where given, else the profile's calibrated surface energy ([`calibrated_gamma`]).
pub fn gamma_or_calibrated(
    gamma: Option<f64>,
    pipe: &Pipeline,
    results: &Path,
    profile: &str,
) -> Result<f64> {
    match gamma {
        Some(g) => Ok(g),
        None => calibrated_gamma(pipe, results, profile),
    }
}

/// What the entries of a bands file may name in `pipe`: its profiles, its size ranges and the
/// surface energies its calibration runs (`check::load` refuses any other).
pub fn bands_known(pipe: &Pipeline) -> check::Known {
    check::Known {
        profiles: pipe.file.profiles.keys().cloned().collect(),
        ranges: pipe.file.size_ranges.keys().cloned().collect(),
        gammas: pipe
            .file
            .stages
            .values()
            .filter_map(|d| match d {
                StageDef::CalibrateGamma {
                    surface_energies, ..
                } => Some(surface_energies.clone()),
                _ => None,
            })
            .flatten()
            .collect(),
    }
}

/// The bands file `replicate all` checks, and the default of `replicate check --bands`.
pub const BANDS_FILE: &str = "bands.yaml";

/// What `replicate check` says: the comparison table (with the stages a profile borrows and
/// the pile-size rule's notes) and the bands that failed.
#[derive(Debug, Clone)]
pub struct CheckReport {
    /// The text to print.
    pub text: String,
    /// The bands that failed (none: every band holds).
    pub failed: Vec<String>,
    /// The entries not run: none of the stages they read has a summary in the profile yet.
    pub not_run: Vec<String>,
    /// The stages those entries read (what `replicate run … --profile P` would compute).
    pub not_run_stages: Vec<String>,
}

/// Checks a profile's stage summaries against the bands in `bands` (`replicate check`). A
/// borrowed stage is judged on the summary the profile's jobs read.
pub fn check_profile(
    pipe: &Pipeline,
    results: &Path,
    profile: &str,
    bands: &Path,
) -> Result<CheckReport> {
    let sums = planning_summaries(pipe, results, profile)?;
    let b = check::load(bands, &bands_known(pipe))?;
    let out = check::evaluate(&b, profile, &sums);
    let lent: Vec<String> = sums
        .values()
        .filter(|s| s.profile != profile)
        .map(|s| format!("{} from profile {}", s.stage, s.profile))
        .collect();
    let mut text = format!(
        "check of profile {profile} ({} stage summaries{}):\n{}",
        sums.len(),
        if lent.is_empty() {
            String::new()
        } else {
            format!("; {}", lent.join(", "))
        },
        check::table(&out)
    );
    let notes = pile_size_notes(pipe, results, profile);
    if !notes.is_empty() {
        text.push_str("\npile-size rule (a finding, not a band):");
        for n in &notes {
            text.push_str(&format!("\n  {n}"));
        }
    }
    Ok(CheckReport {
        text,
        failed: check::failed(&out).into_iter().map(String::from).collect(),
        not_run: check::not_run(&out).into_iter().map(String::from).collect(),
        not_run_stages: out
            .iter()
            .filter(|o| !o.evaluated)
            .flat_map(|o| o.missing_stages.iter().cloned())
            .collect::<BTreeSet<_>>()
            .into_iter()
            .collect(),
    })
}

/// The pile-size study (`pile_size_convergence`, issue #15 item 1) as stored: the profile it
/// ran in and its summary, from the first of its profiles whose summary is stored; `None`
/// where the pipeline has no such stage or none of its profiles has a summary yet.
pub fn pile_size_study(pipe: &Pipeline, results: &Path) -> Option<(String, PileSizeConvergence)> {
    let store = Store::open_read(results);
    pipe.topological_order().into_iter().find_map(|stage| {
        let StageDef::PileSizeConvergence { profiles, .. } = &pipe.file.stages[&stage] else {
            return None;
        };
        let names: Vec<String> = if profiles.is_empty() {
            pipe.file.profiles.keys().cloned().collect()
        } else {
            profiles.clone()
        };
        names.into_iter().find_map(|p| {
            let study = load_summary(&store, &p, &stage)?.pile_size_convergence()?;
            (!study.series.is_empty()).then_some((p, study))
        })
    })
}

/// The pile-size rule applied to a profile's calibration, one line per size range: its pile
/// count against the converged count of the pile-size study for its range and pour method
/// (`pile_size_study`). A finding to read beside Table 1, not a check that fails: the study
/// runs at the long profile and may come after the calibration. A borrowed calibration is
/// judged in the profile it is borrowed from. Empty without a study or a calibration stage.
pub fn pile_size_notes(pipe: &Pipeline, results: &Path, profile: &str) -> Vec<String> {
    let Some((study_profile, study)) = pile_size_study(pipe, results) else {
        return Vec::new();
    };
    let mut notes = Vec::new();
    for (stage, def) in &pipe.file.stages {
        let StageDef::CalibrateGamma {
            ranges,
            counts,
            method,
            ..
        } = def
        else {
            continue;
        };
        let own = pipe.profile(profile).ok();
        let lender = own
            .and_then(|p| p.borrow.get(stage))
            .map(String::as_str)
            .unwrap_or(profile);
        let Ok(prof) = pipe.profile(lender) else {
            continue;
        };
        let kind = job::method_name(method);
        for r in ranges {
            let Some(&n) = counts.get(r) else { continue };
            let count = ((n as f64 * prof.drop.count_scale).round() as usize).max(1);
            let series = study
                .series
                .iter()
                .find(|x| &x.range == r && x.method == kind);
            let verdict = match series.map(|x| x.verdict.converged_count) {
                None => "not in the pile-size study".to_string(),
                Some(None) => {
                    let x = series.expect("matched Some");
                    // The study's angle at this count, and at its largest, where it ran them.
                    let at = |n: usize| {
                        x.points
                            .iter()
                            .find(|p| p.count == n)
                            .and_then(|p| Some((p.angle_deg?, p.angle_seed_se?)))
                    };
                    let largest = x.verdict.largest_all_piled;
                    let compare = match (at(count), largest.and_then(|n| Some((n, at(n)?)))) {
                        (Some((a, sa)), Some((n, (b, sb)))) if n > count => format!(
                            ": there {a:.1} ± {sa:.1}° at {count} particles, {b:.1} ± {sb:.1}° at \
                             {n}; its angles are finite-size values"
                        ),
                        _ => String::new(),
                    };
                    format!(
                        "the pile-size study (profile {study_profile}) did not converge up to its \
                         largest count{compare}"
                    )
                }
                Some(Some(c)) if count >= c => format!(
                    "at or above the converged count {c} (pile-size study, profile \
                     {study_profile})"
                ),
                Some(Some(c)) => format!(
                    "BELOW the converged count {c} (pile-size study, profile {study_profile}): \
                     its angles may move with pile size"
                ),
            };
            notes.push(format!(
                "{stage} (profile {lender}) {r}: {count} particles, {kind}; {verdict}"
            ));
        }
    }
    notes
}

/// The table `replicate all` / `run` prints (Markdown, one row per stage), and whether every
/// stage ran without failures or notes.
pub fn report_table(reports: &[StageReport]) -> (String, bool) {
    let mut t = String::from(
        "| stage | ran | reused | twins | failed | job seconds | note |\n|---|---|---|---|---|---|---|",
    );
    let mut ok = true;
    for r in reports {
        ok &= r.failed == 0 && r.note.is_empty();
        let note = if r.waits_for_only {
            "waits for a stage --only left incomplete".to_string()
        } else if r.left_out > 0 {
            format!(
                "{} jobs left out by --only; no summary yet {}",
                r.left_out, r.note
            )
        } else {
            r.note.clone()
        };
        t.push_str(&format!(
            "\n| {} | {} | {} | {} | {} | {:.0} | {} |",
            r.stage,
            r.ran,
            r.reused,
            r.twins,
            r.failed,
            r.seconds,
            note.trim_end()
        ));
    }
    (t, ok)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A stored study in which 45–75 µm cylinder piles have not converged (18.1 ± 0.9° at
    /// 2,500 particles, the default calibration's count, 20.6 ± 0.4° at 5,000) and 106–150 µm
    /// ones converged at 625: each calibration pile of the default profile against it.
    #[test]
    fn pile_size_notes_compare_each_calibration_pile_with_the_study() {
        use summary::{PileSizeConvergence, PileSizeSeries, SizePoint};
        let pipe =
            Pipeline::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("pipeline.yaml")).unwrap();
        let dir = tempfile::tempdir().unwrap();
        assert!(pile_size_notes(&pipe, dir.path(), "default").is_empty());
        let point = |count, angle, se| SizePoint {
            count,
            angle_deg: Some(angle),
            angle_seed_se: Some(se),
            seeds: 3,
            piles: 3,
        };
        let series = |range: &str, points: Vec<SizePoint>| PileSizeSeries {
            range: range.into(),
            method: "cylinder".into(),
            verdict: stages::converged_count(&points),
            points,
        };
        let study = PileSizeConvergence {
            rule: stages::PILE_SIZE_RULE.into(),
            surface_energy: 1e-4,
            series: vec![
                series(
                    "45-75",
                    vec![
                        point(1250, 16.3, 1.1),
                        point(2500, 18.1, 0.9),
                        point(5000, 20.6, 0.4),
                    ],
                ),
                series(
                    "106-150",
                    vec![point(625, 20.0, 0.5), point(1250, 20.2, 0.5)],
                ),
            ],
        };
        let s = Summary {
            stage: "pile_size_convergence".into(),
            kind: "pile_size_convergence".into(),
            profile: "paper".into(),
            rows: Vec::new(),
            extra: serde_json::to_value(&study).unwrap(),
            calibrated_gamma: None,
            particles: vec![625, 1250, 2500, 5000],
            seeds: vec![1, 2, 3],
            job_keys: Vec::new(),
            borrowed: BTreeMap::new(),
            hash: String::new(),
            engines: Vec::new(),
        };
        let store = Store::open_write(dir.path()).unwrap();
        let path = store.summary_path("paper", "pile_size_convergence");
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(&path, execute::summary_bytes(&s)).unwrap();
        drop(store);
        assert_eq!(
            pile_size_notes(&pipe, dir.path(), "default"),
            [
                "calibrate_gamma (profile default) 45-75: 2500 particles, cylinder; the pile-size \
                 study (profile paper) did not converge up to its largest count: there 18.1 ± \
                 0.9° at 2500 particles, 20.6 ± 0.4° at 5000; its angles are finite-size values",
                "calibrate_gamma (profile default) 75-106: 1500 particles, cylinder; not in the \
                 pile-size study",
                "calibrate_gamma (profile default) 106-150: 1000 particles, cylinder; at or above \
                 the converged count 625 (pile-size study, profile paper)",
            ]
        );
    }

    #[test]
    fn an_empty_store_has_no_summaries_and_says_what_to_run_for_gamma() {
        let pipe =
            Pipeline::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("pipeline.yaml")).unwrap();
        let dir = tempfile::tempdir().unwrap();
        assert!(summaries(&pipe, dir.path(), "ci").is_empty());
        let e = calibrated_gamma(&pipe, dir.path(), "ci")
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("no calibrated surface energy for profile ci in ")
                && e.contains("run `replicate run calibrate_gamma --profile ci` first"),
            "{e}"
        );
    }

    #[test]
    fn a_dry_run_on_an_empty_store_costs_every_job_and_what_follows_the_calibration_waits() {
        let pipe =
            Pipeline::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("pipeline.yaml")).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let opts = RunOptions {
            profile: "ci".into(),
            jobs: 2,
            force: false,
            dry_run: true,
            stages: vec!["rake_speed_gap".into()],
            results: dir.path().to_path_buf(),
            require_cached: false,
            executor: Executor::Local,
            only: vec![],
        };
        let est = dry_run(&pipe, &opts).unwrap();
        let of = |s: &str| est.jobs.iter().filter(|j| j.stage == s).collect::<Vec<_>>();
        let (cal, rake) = (of("calibrate_gamma"), of("rake_speed_gap"));
        assert_eq!(cal.len() + rake.len(), est.jobs.len(), "only the selection");
        assert_eq!(rake.len(), 4);
        assert!(!cal.is_empty());
        for j in &cal {
            assert!(!j.cached && j.waits_for.is_empty() && j.wave == 0, "{j:?}");
            assert!(j.steps.upper_bound && j.seconds > 0.0, "{j:?}");
        }
        for j in &rake {
            assert!(!j.cached && j.wave == 1, "{j:?}");
            assert_eq!(j.waits_for, vec!["calibrate_gamma".to_string()]);
            assert!(!j.steps.upper_bound && j.steps.steps > 0 && j.seconds > 0.0);
        }
        // Nothing stored: the rate is measured, once for both kinds.
        assert_eq!(est.rates.len(), 2);
        assert!(matches!(
            est.rates[0].1.source,
            cost::RateSource::Measured { .. }
        ));
        assert_eq!(est.rates[0].1, est.rates[1].1);
        // The two waves one after the other, each between its lower bounds and its sum.
        let wave = |w: usize| {
            est.jobs
                .iter()
                .filter(move |j| j.wave == w)
                .map(|j| j.seconds)
        };
        let (lo, hi): (f64, f64) = (0..2)
            .map(|w| {
                let sum: f64 = wave(w).sum();
                let max = wave(w).fold(0.0, f64::max);
                (max.max(sum / 2.0), sum)
            })
            .fold((0.0, 0.0), |(a, b), (c, d)| (a + c, b + d));
        assert!(
            est.seconds >= lo - 1e-9 && est.seconds <= hi + 1e-9,
            "{lo} {} {hi}",
            est.seconds
        );
        let text = est.render();
        assert!(
            text.contains("| rake_speed_gap | gap=0.00008 speed=0.04 seed=1 |"),
            "{text}"
        );
        let total = format!("total: {} jobs to run (0 cached)", est.jobs.len());
        assert!(text.contains(&total), "{text}");
        assert!(
            text.contains("measured") && text.contains("on 2 workers"),
            "{text}"
        );
    }

    #[test]
    fn the_report_table_fails_on_a_failed_job_or_a_note() {
        let ok = StageReport {
            stage: "a".into(),
            ran: 2,
            reused: 1,
            seconds: 12.4,
            ..Default::default()
        };
        let (t, pass) = report_table(std::slice::from_ref(&ok));
        assert!(pass);
        assert_eq!(
            t,
            "| stage | ran | reused | twins | failed | job seconds | note |\n|---|---|---|---|---|---|---|\n\
             | a | 2 | 1 | 0 | 0 | 12 |  |"
        );
        let noted = StageReport {
            note: "skipped".into(),
            ..ok.clone()
        };
        assert!(!report_table(&[ok.clone(), noted]).1);
        let failed = StageReport { failed: 1, ..ok };
        assert!(!report_table(&[failed]).1);
    }
}

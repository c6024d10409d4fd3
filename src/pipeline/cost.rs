//! What a run will cost, before it starts (`replicate all|run --dry-run`): each job's particles
//! and steps, its particle-steps, and the wall time they take at the engine's rate on this
//! machine, scheduled over the `--jobs` workers.
//!
//! - **Steps.** The time step is the engine's: `fraction` × the Rayleigh time of the smallest
//!   generated particle ([`time_step`], the rule of `Simulation::new`). A raking job runs exactly
//!   to [`RakeSpec::duration`] (settling plus the blade's travel), so its count is exact; a drop
//!   ends when its pile settles or its funnel arches, at the latest at `max_time` (or the end of
//!   its fill, if later), so its count is an upper bound. Neither depends on the surface energy γ (it enters only the contact law), so
//!   the jobs downstream of `calibrate_gamma` are costed before γ is known.
//! - **Rate.** Particle-steps per second per worker, for drops and for rakes apart (a pouring
//!   pile and a raked bed cost differently per step): the median over the stage's own stored
//!   jobs where it has some (its jobs are alike), else over the jobs already stored for
//!   the profile, in both cases those that ran with the same threads per job (`manifest.json` records the wall time
//!   and threads, `result.json` the particles and steps; the median, because a job run beside
//!   other work is slower and the store does not record the load); for a kind with no stored
//!   job, a short measurement on the benchmark's bed ([`measure_rate`]).
//! - **Typical.** A drop's bound is its `max_time`; most piles settle well before it. Where the
//!   store holds drops of the same pour method (and, where it has them, the same size
//!   distribution), the estimate also gives a *typical* time: each drop ending at the median
//!   simulated time of the stored drops nearest to it in particle count ([`typical_end`]).
//!   That is a reading of the past, not a bound: a larger pile, or a mechanism that slows
//!   the pour, ends later.
//! - **Schedule.** The local runner runs the stages in waves (a stage starts when the stages it
//!   needs are done), each wave's jobs longest first on `--jobs` workers: the estimate is the sum
//!   over waves of a longest-processing-time schedule ([`lpt_makespan`]).

use std::path::Path;
use std::time::{Duration, Instant};

use super::execute::Keyed;
use super::job::{JobResult, JobSpec};
use super::store::{Manifest, Store};
use crate::bench::BenchError;
use crate::dem::{self, EngineError, SimulationSpec, TimeStep};
use crate::scenario::{RakeSpec, SpecError};

/// Why a job cannot be costed, or the engine's rate not measured. The transparent variants are
/// the inner error unchanged.
#[derive(Debug, thiserror::Error)]
pub enum CostError {
    /// A particle of a material the specification does not define.
    #[error("particle material {0} undefined")]
    UndefinedMaterial(usize),
    /// No particles, so no automatic time step.
    #[error("no particles, so no Rayleigh time")]
    NoParticles,
    /// The job's specification cannot be simulated.
    #[error(transparent)]
    Spec(#[from] SpecError),
    /// Costing job `label` of `stage` failed.
    #[error("costing {stage} {label}: {error}")]
    Costing {
        stage: String,
        label: String,
        error: Box<CostError>,
    },
    /// The benchmark's bed for the rate measurement cannot be made.
    #[error(transparent)]
    Bench(#[from] BenchError),
    /// The engine fails during the rate measurement.
    #[error(transparent)]
    Engine(#[from] EngineError),
    /// A measuring thread panicked.
    #[error("measurement panicked")]
    Panicked,
    /// The rate measurement took no steps in its budget.
    #[error("the rate measurement took no steps")]
    NoSteps,
    #[error(transparent)]
    Pool(#[from] rayon::ThreadPoolBuildError),
}

type Result<T, E = CostError> = std::result::Result<T, E>;

/// A job's size in the engine's terms.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Steps {
    /// Spheres the engine moves.
    pub particles: usize,
    /// Time step [s].
    pub dt: f64,
    /// Steps to the end of the run.
    pub steps: u64,
    /// Whether `steps` is an upper bound (a drop may end earlier) rather than exact.
    pub upper_bound: bool,
}

impl Steps {
    /// Particles × steps.
    pub fn particle_steps(&self) -> f64 {
        self.particles as f64 * self.steps as f64
    }
}

/// The engine's time step for a specification [s]: `Auto { fraction }` × the Rayleigh time of
/// the smallest particle (with its own material), or the fixed step.
pub fn time_step(spec: &SimulationSpec) -> Result<f64> {
    match spec.time_step {
        TimeStep::Fixed(dt) => Ok(dt),
        TimeStep::Auto { fraction } => {
            let mut t_r = f64::INFINITY;
            for p in &spec.particles {
                let m = spec
                    .materials
                    .get(p.material)
                    .ok_or(CostError::UndefinedMaterial(p.material))?;
                t_r = t_r.min(dem::rayleigh_time(p.radius, m));
            }
            if !t_r.is_finite() {
                return Err(CostError::NoParticles);
            }
            Ok(fraction * t_r)
        }
    }
}

/// The steps a simulation at step `dt` takes from t = 0 to reach `t` [s]: the first n with
/// n·dt + dt/2 ≥ t, in the engine's own floating-point arithmetic (`Simulation::run_until`).
pub fn steps_to(t: f64, dt: f64) -> u64 {
    let reached = |n: u64| n as f64 * dt + 0.5 * dt >= t;
    let mut n = (t / dt - 0.5).ceil().max(0.0) as u64;
    while !reached(n) {
        n += 1;
    }
    while n > 0 && reached(n - 1) {
        n -= 1;
    }
    n
}

/// The particles and steps of a job (builds its simulation specification, which generates its
/// particles).
pub fn steps_of(spec: &JobSpec) -> Result<Steps> {
    let (sim, end, upper_bound) = match spec {
        JobSpec::Rake(r) => (r.simulation_spec(), RakeSpec::duration(r), false),
        // The fill runs to its end whatever max_time says.
        JobSpec::Drop(d) => (d.simulation_spec(), d.max_time.max(d.fill_time), true),
    };
    let sim = sim?;
    let dt = time_step(&sim)?;
    Ok(Steps {
        particles: sim.particles.len(),
        dt,
        steps: steps_to(end, dt),
        upper_bound,
    })
}

/// The two kinds of job, whose cost per particle-step differs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Kind {
    Drop,
    Rake,
}

impl Kind {
    pub fn of(spec: &JobSpec) -> Kind {
        match spec {
            JobSpec::Drop(_) => Kind::Drop,
            JobSpec::Rake(_) => Kind::Rake,
        }
    }
    fn plural(self) -> &'static str {
        match self {
            Kind::Drop => "drops",
            Kind::Rake => "rakes",
        }
    }
}

/// Where a rate comes from.
#[derive(Debug, Clone, PartialEq)]
pub enum RateSource {
    /// The median over this many stored jobs of the profile.
    Stored { jobs: usize },
    /// Measured now on the benchmark's bed for this long [s].
    Measured { seconds: f64 },
}

/// Particle-steps per second of one worker.
#[derive(Debug, Clone, PartialEq)]
pub struct Rate {
    pub per_second: f64,
    pub source: RateSource,
}

/// The median of the rates of the stored jobs of `kind` in a profile that ran with `threads`
/// threads (`None` if there are none).
pub fn stored_rate(
    store: &Store,
    stages: &[String],
    profile: &str,
    kind: Kind,
    threads: usize,
) -> Option<Rate> {
    let mut rates = Vec::new();
    for (m, r) in stored_jobs(store, stages, profile) {
        if m.threads != threads || !(m.seconds > 0.0) {
            continue;
        }
        let (k, particles, steps) = match r {
            JobResult::Drop(d) => (Kind::Drop, d.particles, d.steps),
            JobResult::Rake(x) => (Kind::Rake, x.particles, x.steps),
        };
        if k == kind && particles > 0 && steps > 0 {
            rates.push(particles as f64 * steps as f64 / m.seconds);
        }
    }
    let jobs = rates.len();
    median(rates).map(|per_second| Rate {
        per_second,
        source: RateSource::Stored { jobs },
    })
}

/// The jobs stored for `profile` in `stages` that have a readable result: manifest and result.
fn stored_jobs(store: &Store, stages: &[String], profile: &str) -> Vec<(Manifest, JobResult)> {
    let mut out = Vec::new();
    for s in stages {
        for m in store.manifests_of(profile, s) {
            // A twin is a copy of another job's run: counted once, there.
            if m.key.len() < 16 || m.twin_of.is_some() {
                continue;
            }
            let path = store.job_dir(profile, s, &m.key).join("result.json");
            if let Some(r) = std::fs::read(&path)
                .ok()
                .and_then(|b| serde_json::from_slice::<JobResult>(&b).ok())
            {
                out.push((m, r));
            }
        }
    }
    out
}

fn median(mut v: Vec<f64>) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    Some(if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    })
}

/// Particles of the measured bed.
const MEASURE_PARTICLES: usize = 300;
/// Simulated time the bed is poured for before the blade moves and the clock starts [s].
const MEASURE_POUR: f64 = 2.5e-3;
/// Steps timed, as the benchmark times them.
const MEASURE_STEPS: u64 = 2000;

/// Measures the engine's rate per worker in about `budget`: `workers` copies at once (as the
/// local executor runs its jobs), each with `threads` threads, of the benchmark's scene
/// ([`crate::bench::pushed_bed_spec`]: 45–75 µm Ti-6Al-4V, JKR + Mindlin, a blade pushing the
/// bed at 0.1 m/s). The benchmark settles its bed for 20–60 ms of simulated time, far longer
/// than a dry run may take, so here the lattice is poured onto the floor at 0.3 m/s for
/// 2.5 ms (when it has landed; at most 40 % of the budget), then the blade starts and
/// [`MEASURE_STEPS`] steps are timed (at most 60 % of the budget).
pub fn measure_rate(workers: usize, threads: usize, budget: Duration) -> Result<Rate> {
    let n = MEASURE_PARTICLES;
    let bed = crate::bench::poured_lattice(n, 1)?;
    let pour = budget.mul_f64(0.4);
    let timed = budget.mul_f64(0.6);
    let one = || -> Result<(f64, f64)> {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads.max(1))
            .build()?;
        pool.install(|| {
            let mut spec = crate::bench::pushed_bed_spec(n, bed.clone());
            for w in &mut spec.walls {
                w.move_from = MEASURE_POUR;
            }
            let mut sim = dem::Simulation::new(spec)?;
            let t0 = Instant::now();
            sim.run_while(|s| s.time() < MEASURE_POUR && t0.elapsed() < pour)?;
            let (t1, s1) = (Instant::now(), sim.steps());
            sim.run_while(|s| s.steps() < s1 + MEASURE_STEPS && t1.elapsed() < timed)?;
            let secs = t1.elapsed().as_secs_f64();
            Ok((n as f64 * (sim.steps() - s1) as f64, secs))
        })
    };
    let outcomes: Vec<Result<(f64, f64)>> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..workers.max(1)).map(|_| scope.spawn(one)).collect();
        handles
            .into_iter()
            .map(|h| h.join().unwrap_or(Err(CostError::Panicked)))
            .collect()
    });
    let mut rates = Vec::new();
    let mut longest = 0.0f64;
    for o in outcomes {
        let (ps, secs) = o?;
        rates.push(ps / secs);
        longest = longest.max(secs);
    }
    let per_second = rates.iter().sum::<f64>() / rates.len() as f64;
    if !(per_second > 0.0 && per_second.is_finite()) {
        return Err(CostError::NoSteps);
    }
    Ok(Rate {
        per_second,
        source: RateSource::Measured { seconds: longest },
    })
}

/// The makespan of a longest-processing-time schedule: jobs of the given durations, longest
/// first, each to the worker that is free first [s].
pub fn lpt_makespan(durations: &[f64], workers: usize) -> f64 {
    let mut d = durations.to_vec();
    d.sort_by(|a, b| b.total_cmp(a));
    let mut load = vec![0.0f64; workers.max(1)];
    for x in d {
        let w = (0..load.len())
            .min_by(|&a, &b| load[a].total_cmp(&load[b]))
            .expect("at least one worker");
        load[w] += x;
    }
    load.into_iter().fold(0.0, f64::max)
}

/// A job of a dry run: keyed as the run would key it, whether the store holds it, the stages
/// whose results it waits for, and the wave of the local runner it runs in.
#[derive(Debug, Clone)]
pub struct Planned {
    pub keyed: Keyed,
    /// Stored, or a twin (below): nothing to run.
    pub cached: bool,
    /// The stored or earlier planned job with the same simulation that this one is copied from
    /// (`stage label`), not run ([`super::key::simulation_key`]).
    pub twin_of: Option<String>,
    /// Upstream stages whose summaries are not known before they run: the job's γ, and so its
    /// key, are not known yet (its particles and steps are).
    pub waits_for: Vec<String>,
    /// 0 for the stages that need none, else one more than the latest stage they need.
    pub wave: usize,
}

/// One job of the estimate.
#[derive(Debug, Clone)]
pub struct JobCost {
    pub stage: String,
    pub label: String,
    pub kind: Kind,
    pub steps: Steps,
    pub cached: bool,
    /// Copied from this job (`stage label`) of the same simulation instead of run.
    pub twin_of: Option<String>,
    /// Upstream stages it waits for (its γ is not known before they run).
    pub waits_for: Vec<String>,
    /// Wave of the local runner.
    pub wave: usize,
    /// Estimated wall time [s] (0 when cached).
    pub seconds: f64,
    /// A drop to run: its typical wall time [s], if it ended when the stored drops like it
    /// did ([`typical_end`]); `None` for rakes, cached jobs, and drops with none like them.
    pub typical_seconds: Option<f64>,
}

/// Where a stored drop ended: its pour method, size distribution, particles and simulated
/// end time [s].
#[derive(Debug, Clone, PartialEq)]
pub struct DropEnd {
    pub method: &'static str,
    pub diameter: dem::DiameterDistribution,
    pub particles: usize,
    pub end: f64,
}

/// The drops stored for `profile` in `stages`, with where they ended.
pub fn stored_drop_ends(store: &Store, stages: &[String], profile: &str) -> Vec<DropEnd> {
    stored_jobs(store, stages, profile)
        .into_iter()
        .filter_map(|(m, r)| {
            let JobResult::Drop(r) = r else { return None };
            let JobSpec::Drop(d) = m
                .inputs
                .get("job")
                .and_then(|j| serde_json::from_value::<JobSpec>(j.clone()).ok())?
            else {
                return None;
            };
            (r.simulated_time > 0.0).then(|| DropEnd {
                method: super::job::method_name(&d.method),
                diameter: d.diameter.clone(),
                particles: r.particles,
                end: r.simulated_time,
            })
        })
        .collect()
}

/// The typical simulated end time [s] of a drop of `method`, `diameter` and `particles`: the
/// median end of the stored drops of the same method and size distribution nearest to it in
/// particle count (by |ln of the ratio|), else of those of the same method. `None` when none
/// has the method.
pub fn typical_end(
    ends: &[DropEnd],
    method: &str,
    diameter: &dem::DiameterDistribution,
    particles: usize,
) -> Option<f64> {
    let same_method: Vec<&DropEnd> = ends.iter().filter(|e| e.method == method).collect();
    let same_size: Vec<&DropEnd> = same_method
        .iter()
        .copied()
        .filter(|e| e.diameter == *diameter)
        .collect();
    let pool = if same_size.is_empty() {
        same_method
    } else {
        same_size
    };
    let distance = |e: &DropEnd| {
        (e.particles.max(1) as f64 / particles.max(1) as f64)
            .ln()
            .abs()
    };
    let nearest = pool.iter().map(|e| distance(e)).min_by(f64::total_cmp)?;
    median(
        pool.iter()
            .filter(|e| distance(e) <= nearest + 1e-12)
            .map(|e| e.end)
            .collect(),
    )
}

/// The cost of a run.
#[derive(Debug, Clone)]
pub struct Estimate {
    pub jobs: Vec<JobCost>,
    /// Workers running at once and threads per job.
    pub workers: usize,
    pub threads: usize,
    /// The rates used, by kind of job (only the kinds that have jobs to run in a stage without
    /// a rate of its own).
    pub rates: Vec<(Kind, Rate)>,
    /// The stages whose jobs to run are costed at the median of the stage's own stored jobs
    /// (same kind and threads): jobs of one stage are alike (bed, box, density), while the
    /// jobs of a profile are not (a 10,000-particle raking bed costs about three times what a
    /// single layer of coarse spheres does per particle-step).
    pub stage_rates: Vec<(String, Kind, Rate)>,
    /// Estimated wall time of the run [s] (sum over waves of the LPT makespan).
    pub seconds: f64,
    /// The same with every drop that has a typical time at that time (the others at their
    /// bound), and how many of the drops to run have one; `None` when none has.
    pub typical: Option<(f64, usize)>,
}

/// Seconds a rate measurement may take.
pub const MEASURE_BUDGET: Duration = Duration::from_millis(1500);

/// Costs the planned jobs of a dry run ([`super::dry_run`]) for `workers` workers, with the
/// rates of the jobs stored for `profile` under `results` (`stages`: where to look).
pub fn estimate(
    results: &Path,
    profile: &str,
    stages: &[String],
    workers: usize,
    planned: &[Planned],
) -> Result<Estimate> {
    let workers = workers.max(1);
    let threads = crate::parallel::threads_per_worker(workers);
    let store = Store::open_read(results);
    let ends = stored_drop_ends(&store, stages, profile);
    let mut jobs = Vec::with_capacity(planned.len());
    // Per job to run: the share of its bound's steps it typically takes.
    let mut shares: Vec<Option<f64>> = Vec::with_capacity(planned.len());
    for p in planned {
        let k = &p.keyed.job;
        let steps = steps_of(&k.spec).map_err(|e| CostError::Costing {
            stage: k.stage.clone(),
            label: k.label(),
            error: Box::new(e),
        })?;
        shares.push(match &k.spec {
            JobSpec::Drop(d) if !p.cached && steps.steps > 0 => typical_end(
                &ends,
                super::job::method_name(&d.method),
                &d.diameter,
                steps.particles,
            )
            .map(|end| (steps_to(end, steps.dt) as f64 / steps.steps as f64).min(1.0)),
            _ => None,
        });
        jobs.push(JobCost {
            stage: k.stage.clone(),
            label: k.label(),
            kind: Kind::of(&k.spec),
            steps,
            cached: p.cached,
            twin_of: p.twin_of.clone(),
            waits_for: p.waits_for.clone(),
            wave: p.wave,
            seconds: 0.0,
            typical_seconds: None,
        });
    }
    let mut stage_rates: Vec<(String, Kind, Rate)> = Vec::new();
    for j in jobs.iter().filter(|j| !j.cached) {
        if stage_rates
            .iter()
            .any(|(s, k, _)| *s == j.stage && *k == j.kind)
        {
            continue;
        }
        if let Some(r) = stored_rate(
            &store,
            std::slice::from_ref(&j.stage),
            profile,
            j.kind,
            threads,
        ) {
            stage_rates.push((j.stage.clone(), j.kind, r));
        }
    }
    let own = |j: &JobCost| {
        stage_rates
            .iter()
            .find(|(s, k, _)| *s == j.stage && *k == j.kind)
            .map(|(_, _, r)| r.clone())
    };
    let mut rates: Vec<(Kind, Rate)> = Vec::new();
    let mut measured: Option<Rate> = None;
    for kind in [Kind::Drop, Kind::Rake] {
        if !jobs
            .iter()
            .any(|j| j.kind == kind && !j.cached && own(j).is_none())
        {
            continue;
        }
        let rate = match stored_rate(&store, stages, profile, kind, threads) {
            Some(r) => r,
            None => match &measured {
                Some(r) => r.clone(),
                None => {
                    let r = measure_rate(workers, threads, MEASURE_BUDGET)?;
                    measured = Some(r.clone());
                    r
                }
            },
        };
        rates.push((kind, rate));
    }
    for (j, share) in jobs.iter_mut().zip(&shares).filter(|(j, _)| !j.cached) {
        let r = own(j).unwrap_or_else(|| {
            rates
                .iter()
                .find(|(k, _)| *k == j.kind)
                .expect("rate")
                .1
                .clone()
        });
        j.seconds = j.steps.particle_steps() / r.per_second;
        j.typical_seconds = share.map(|f| f * j.seconds);
    }
    let last_wave = jobs.iter().map(|j| j.wave).max().unwrap_or(0);
    let makespan = |time: &dyn Fn(&JobCost) -> f64| -> f64 {
        (0..=last_wave)
            .map(|w| {
                let d: Vec<f64> = jobs
                    .iter()
                    .filter(|j| j.wave == w && !j.cached)
                    .map(time)
                    .collect();
                lpt_makespan(&d, workers)
            })
            .sum()
    };
    let seconds = makespan(&|j| j.seconds);
    let typical_jobs = jobs.iter().filter(|j| j.typical_seconds.is_some()).count();
    let typical = (typical_jobs > 0).then(|| {
        (
            makespan(&|j| j.typical_seconds.unwrap_or(j.seconds)),
            typical_jobs,
        )
    });
    Ok(Estimate {
        jobs,
        workers,
        threads,
        rates,
        stage_rates,
        seconds,
        typical,
    })
}

/// A duration for people: seconds, minutes or hours.
pub fn human(seconds: f64) -> String {
    if seconds < 90.0 {
        format!("{seconds:.0} s")
    } else if seconds < 90.0 * 60.0 {
        format!("{:.1} min", seconds / 60.0)
    } else {
        format!("{:.1} h", seconds / 3600.0)
    }
}

impl Estimate {
    /// The table of jobs (Markdown), its legend and the total line.
    pub fn render(&self) -> String {
        let mut t = String::from(
            "| stage | job | particles | steps | particle-steps | est. time | note |\n\
             |---|---|---|---|---|---|---|",
        );
        let le = |j: &JobCost| if j.steps.upper_bound { "≤ " } else { "" };
        for j in &self.jobs {
            let mut notes = Vec::new();
            if j.steps.upper_bound {
                notes.push("drop: upper bound".to_string());
            }
            if !j.waits_for.is_empty() {
                notes.push(format!("waits for {}", j.waits_for.join(", ")));
            }
            if let Some(t) = &j.twin_of {
                notes.push(format!("the same simulation as {t}: copied"));
            }
            t.push_str(&format!(
                "\n| {} | {} | {} | {}{} | {} | {} | {} |",
                j.stage,
                j.label,
                j.particles_text(),
                le(j),
                j.steps.steps,
                if j.cached {
                    "0".to_string()
                } else {
                    format!("{}{:.2e}", le(j), j.steps.particle_steps())
                },
                if j.twin_of.is_some() {
                    "twin".to_string()
                } else if j.cached {
                    "cached".to_string()
                } else {
                    format!("{}{}", le(j), human(j.seconds))
                },
                notes.join("; ")
            ));
        }
        let todo: Vec<&JobCost> = self.jobs.iter().filter(|j| !j.cached).collect();
        let twins = self.jobs.iter().filter(|j| j.twin_of.is_some()).count();
        let cached = self.jobs.len() - todo.len() - twins;
        let cached = if twins > 0 {
            format!("{cached} cached, {twins} twins of another job")
        } else {
            format!("{cached} cached")
        };
        if todo.iter().any(|j| j.steps.upper_bound) {
            t.push_str(
                "\n\n≤: a drop ends when its pile has settled (or its funnel has arched), at the \
                 latest at max_time; its steps, and so the total, are upper bounds.",
            );
        }
        if todo.iter().any(|j| !j.waits_for.is_empty()) {
            t.push_str(
                "\nwaits for: the job's γ (and so its key) comes from a stage that has not run; \
                 its particles and steps do not depend on γ.",
            );
        }
        // A float sum starts at −0.0 (the identity of addition): + 0.0 prints nothing as 0.00e0.
        let ps: f64 = todo.iter().map(|j| j.steps.particle_steps()).sum::<f64>() + 0.0;
        // One rate for every kind when they are the same measurement.
        let shared = self.rates.len() > 1 && self.rates.iter().all(|(_, r)| *r == self.rates[0].1);
        let rates: Vec<String> = self
            .rates
            .iter()
            .take(if shared { 1 } else { self.rates.len() })
            .map(|(k, r)| {
                format!(
                    "{:.1} M{} ({})",
                    r.per_second / 1e6,
                    if shared {
                        String::new()
                    } else {
                        format!(" for {}", k.plural())
                    },
                    match r.source {
                        RateSource::Stored { jobs } => format!(
                            "median of {jobs} stored jobs of this profile, {} thread{} each",
                            self.threads,
                            if self.threads == 1 { "" } else { "s" }
                        ),
                        RateSource::Measured { seconds } => format!(
                            "measured {seconds:.1} s on this machine, {} worker{} at once",
                            self.workers,
                            if self.workers == 1 { "" } else { "s" }
                        ),
                    }
                )
            })
            .collect();
        let bound = todo.iter().any(|j| j.steps.upper_bound);
        t.push_str(&format!(
            "\n\ntotal: {} jobs to run ({cached}), {}{ps:.2e} particle-steps, about {}{} on {} worker{}",
            todo.len(),
            if bound { "≤ " } else { "" },
            human(self.seconds),
            if bound { " at most" } else { "" },
            self.workers,
            if self.workers == 1 { "" } else { "s" },
        ));
        if !rates.is_empty() {
            t.push_str(&format!(
                " at {} particle-steps/s per worker",
                rates.join(" and ")
            ));
        }
        if !self.stage_rates.is_empty() {
            let own: Vec<String> = self
                .stage_rates
                .iter()
                .map(|(s, k, r)| {
                    let jobs = match r.source {
                        RateSource::Stored { jobs } => jobs,
                        RateSource::Measured { .. } => 0,
                    };
                    format!(
                        "{s} {:.1} M for {} (median of its {jobs} stored job{})",
                        r.per_second / 1e6,
                        k.plural(),
                        if jobs == 1 { "" } else { "s" }
                    )
                })
                .collect();
            t.push_str(&format!(
                "\n{} costed at those: {}",
                if self.stage_rates.len() == 1 {
                    "a stage has stored jobs of its own; its jobs to run are"
                } else {
                    "stages have stored jobs of their own; their jobs to run are"
                },
                own.join(", ")
            ));
        }
        if let Some((typical, n)) = self.typical {
            let drops = todo.iter().filter(|j| j.kind == Kind::Drop).count();
            t.push_str(&format!(
                "\ntypical: about {}, with {} drop{} ending when the stored drops of the same \
                 pour method and size distribution nearest in particle count ended (their median \
                 simulated time){}; a reading of past runs, not a bound",
                human(typical),
                if n == drops {
                    format!("every one of the {n}")
                } else {
                    format!("{n} of the {drops}")
                },
                if drops == 1 { "" } else { "s" },
                if n == drops {
                    ""
                } else {
                    ", the others at their bound"
                },
            ));
        }
        t
    }
}

impl JobCost {
    fn particles_text(&self) -> String {
        self.steps.particles.to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::config::Pipeline;
    use crate::pipeline::plan;
    use crate::scenario::Experiment;
    use std::collections::BTreeMap;
    use std::path::Path;

    fn pipe() -> Pipeline {
        Pipeline::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("pipeline.yaml")).unwrap()
    }

    /// The jobs of a stage of the `ci` profile, its upstream summaries at γ = `gamma`.
    fn ci_jobs(p: &Pipeline, stage: &str, gamma: f64) -> Vec<crate::pipeline::job::Job> {
        let profile = p.profile("ci").unwrap();
        let mut up = BTreeMap::new();
        for n in p.file.stages[stage].needs() {
            let mut s = super::super::pending_summary(p, n, "ci");
            s.calibrated_gamma = Some(gamma);
            up.insert(n.clone(), s);
        }
        plan::expand(p, stage, profile, &up).unwrap().unwrap()
    }

    #[test]
    fn steps_to_is_the_engines_stopping_rule() {
        assert_eq!(steps_to(0.0, 1e-6), 0);
        assert_eq!(steps_to(1e-6, 1e-6), 1);
        assert_eq!(steps_to(10.4e-6, 1e-6), 10);
        assert_eq!(steps_to(10.6e-6, 1e-6), 11);
        // The stored default job rake_size_ranges 45-75: 0.45375 s at dt = 5.230372380284896e-7.
        assert_eq!(steps_to(0.45375, 5.230372380284896e-7), 867_529);
    }

    #[test]
    fn a_rake_jobs_steps_are_those_the_engine_takes() {
        let p = pipe();
        // The smallest raking job of the ci profile (d = 150 µm), its settling and travel
        // shortened so that it runs in a moment.
        let job = ci_jobs(&p, "monodisperse_sweep", 1e-4)
            .into_iter()
            .min_by_key(|j| match &j.spec {
                JobSpec::Rake(r) => r.count,
                JobSpec::Drop(_) => usize::MAX,
            })
            .unwrap();
        let JobSpec::Rake(mut r) = job.spec else {
            panic!("not a rake job")
        };
        r.settle_time = 0.01;
        let spec = JobSpec::Rake(r.clone());
        let est = steps_of(&spec).unwrap();
        assert!(!est.upper_bound);
        let sim = dem::Simulation::new(r.simulation_spec().unwrap()).unwrap();
        assert_eq!(est.dt, sim.dt());
        assert_eq!(est.particles, sim.len());
        let (res, sim) = r.run().unwrap();
        assert!(est.steps > 5000, "{} steps", est.steps);
        assert_eq!(est.steps, res.steps, "estimated vs run");
        assert_eq!(est.steps, sim.steps());
    }

    #[test]
    fn a_drop_jobs_steps_are_max_time_over_dt_and_bound_a_real_run() {
        let p = pipe();
        let jobs = ci_jobs(&p, "calibrate_gamma", 0.0);
        let JobSpec::Drop(d) = &jobs[0].spec else {
            panic!("not a drop job")
        };
        let est = steps_of(&jobs[0].spec).unwrap();
        assert!(est.upper_bound);
        let sim = dem::Simulation::new(d.simulation_spec().unwrap()).unwrap();
        assert_eq!(est.dt, sim.dt());
        assert_eq!(est.steps, (d.max_time / sim.dt()).round() as u64);
        // A short drop (the pile cannot settle in 3 ms) runs exactly to its max_time.
        let mut short = d.as_ref().clone();
        short.fill_time = 1e-3;
        short.max_time = 3e-3;
        let bound = steps_of(&JobSpec::Drop(Box::new(short.clone()))).unwrap();
        let (res, _) = short.run().unwrap();
        assert_eq!(bound.steps, res.steps);
    }

    #[test]
    fn particles_and_steps_do_not_depend_on_the_calibrated_gamma() {
        let p = pipe();
        for stage in ["rake_size_ranges", "rake_speed_gap", "monodisperse_sweep"] {
            let a = ci_jobs(&p, stage, 0.0);
            let b = ci_jobs(&p, stage, 1e-2);
            assert!(!a.is_empty());
            assert_eq!(a.len(), b.len());
            for (x, y) in a.iter().zip(&b) {
                assert_ne!(x.spec, y.spec, "{stage}: γ is not in the spec");
                assert_eq!(
                    steps_of(&x.spec).unwrap(),
                    steps_of(&y.spec).unwrap(),
                    "{stage} {}",
                    x.label()
                );
            }
        }
    }

    #[test]
    fn lpt_assigns_longest_first_to_the_freest_worker() {
        assert_eq!(lpt_makespan(&[], 2), 0.0);
        assert_eq!(lpt_makespan(&[3.0, 1.0, 2.0], 1), 6.0);
        assert_eq!(lpt_makespan(&[3.0, 1.0, 2.0], 8), 3.0);
        // 7 | 5, then 4 → B (9), 3 → A (10), 3 → B (12), 2 → A (12).
        assert_eq!(lpt_makespan(&[2.0, 3.0, 7.0, 3.0, 5.0, 4.0], 2), 12.0);
        // LPT is not optimal: {3, 3, 2, 2, 2} on 2 workers gives 7 (optimum 3+3 | 2+2+2 = 6).
        assert_eq!(lpt_makespan(&[2.0, 2.0, 3.0, 2.0, 3.0], 2), 7.0);
    }

    #[test]
    fn the_median_rate_ignores_a_slow_outlier() {
        assert_eq!(median(vec![]), None);
        assert_eq!(median(vec![4.0, 1.0, 5.0]), Some(4.0));
        assert_eq!(median(vec![4.0, 1.0, 5.0, 6.0]), Some(4.5));
    }

    /// Stores a drop job's manifest and result (no other outputs) under `root`.
    fn store_drop(
        root: &Path,
        key: &str,
        particles: usize,
        steps: u64,
        seconds: f64,
        threads: usize,
    ) {
        let dir = root.join("ci").join("calibrate_gamma").join(&key[..16]);
        std::fs::create_dir_all(&dir).unwrap();
        let result = JobResult::Drop(crate::scenario::DropResult {
            angle_deg: None,
            spread_deg: None,
            failure: None,
            particles,
            on_dish: 0,
            removed: 0,
            in_funnel: 0,
            on_funnel_wall: 0,
            dish_radius: 1e-3,
            simulated_time: 0.1,
            steps,
            time_step: 1e-6,
        });
        std::fs::write(
            dir.join("result.json"),
            serde_json::to_vec(&result).unwrap(),
        )
        .unwrap();
        let m = super::super::store::Manifest {
            key: key.to_string(),
            stage: "calibrate_gamma".into(),
            label: key.to_string(),
            inputs: serde_json::Value::Null,
            outputs: BTreeMap::new(),
            artifacts: BTreeMap::new(),
            seconds,
            threads,
            versions: BTreeMap::new(),
            twin_of: None,
        };
        std::fs::write(dir.join("manifest.json"), serde_json::to_vec(&m).unwrap()).unwrap();
    }

    #[test]
    fn the_stored_rate_is_the_median_of_the_jobs_at_the_same_threads() {
        let dir = tempfile::tempdir().unwrap();
        // 1000 × 1000 particle-steps in 1, 2 and 4 s at 1 thread: 1e6, 5e5, 2.5e5 per s.
        store_drop(dir.path(), &"a".repeat(64), 1000, 1000, 1.0, 1);
        store_drop(dir.path(), &"b".repeat(64), 1000, 1000, 2.0, 1);
        store_drop(dir.path(), &"c".repeat(64), 1000, 1000, 4.0, 1);
        // At 2 threads: not comparable, left out.
        store_drop(dir.path(), &"d".repeat(64), 1000, 1000, 0.01, 2);
        let store = Store::open_read(dir.path());
        let stages = vec![
            "calibrate_gamma".to_string(),
            "rake_size_ranges".to_string(),
        ];
        let r = stored_rate(&store, &stages, "ci", Kind::Drop, 1).unwrap();
        assert_eq!(r.per_second, 5e5);
        assert_eq!(r.source, RateSource::Stored { jobs: 3 });
        let r2 = stored_rate(&store, &stages, "ci", Kind::Drop, 2).unwrap();
        assert_eq!(r2.source, RateSource::Stored { jobs: 1 });
        assert_eq!(stored_rate(&store, &stages, "ci", Kind::Rake, 1), None);
        assert_eq!(stored_rate(&store, &stages, "default", Kind::Drop, 1), None);
    }

    #[test]
    fn a_typical_end_is_the_median_of_the_nearest_stored_drops_like_it() {
        use crate::dem::DiameterDistribution::{Fixed, UniformNumber};
        let fine = UniformNumber {
            min: 45e-6,
            max: 75e-6,
        };
        let coarse = UniformNumber {
            min: 106e-6,
            max: 150e-6,
        };
        let end = |method, diameter: &crate::dem::DiameterDistribution, particles, end| DropEnd {
            method,
            diameter: diameter.clone(),
            particles,
            end,
        };
        let ends = [
            end("funnel", &fine, 5000, 0.20),
            end("funnel", &fine, 5000, 0.26),
            end("funnel", &fine, 5000, 0.23),
            end("funnel", &fine, 2500, 0.16),
            end("funnel", &coarse, 5000, 0.34),
            end("cylinder", &fine, 5000, 0.19),
        ];
        // Same method, sizes and count: the median of the three 5,000-particle drops.
        assert_eq!(typical_end(&ends, "funnel", &fine, 5000), Some(0.23));
        // 3,000 particles is nearer 2,500 than 5,000 (|ln 5/6| < |ln 5/3|).
        assert_eq!(typical_end(&ends, "funnel", &fine, 3000), Some(0.16));
        // 10,000: the largest stored count.
        assert_eq!(typical_end(&ends, "funnel", &fine, 10000), Some(0.23));
        // The cylinder's own drop, never the funnel's.
        assert_eq!(typical_end(&ends, "cylinder", &fine, 5000), Some(0.19));
        // No stored drop of these sizes: the same method's nearest in count, the median of the
        // four funnel drops of 5,000 (0.20, 0.23, 0.26, 0.34).
        let mono = Fixed { value: 60e-6 };
        let t = typical_end(&ends, "funnel", &mono, 5000).unwrap();
        assert!((t - 0.245).abs() < 1e-12, "{t}");
        assert_eq!(typical_end(&ends[..5], "cylinder", &fine, 5000), None);
    }

    /// The first two `calibrate_gamma` jobs of the `ci` profile, planned to run in one wave.
    fn two_calibration_jobs(p: &Pipeline) -> Vec<Planned> {
        ci_jobs(p, "calibrate_gamma", 1e-4)
            .into_iter()
            .take(2)
            .map(|job| Planned {
                keyed: super::super::execute::Keyed {
                    key: "x".repeat(64),
                    job,
                    inputs: serde_json::Value::Null,
                },
                cached: false,
                twin_of: None,
                waits_for: Vec::new(),
                wave: 0,
            })
            .collect()
    }

    #[test]
    fn the_estimate_gives_a_typical_time_from_where_stored_drops_ended() {
        let p = pipe();
        let planned = two_calibration_jobs(&p);
        let dir = tempfile::tempdir().unwrap();
        // Without stored drops: no typical time.
        let none = estimate(dir.path(), "ci", &["calibrate_gamma".into()], 1, &planned).unwrap();
        assert_eq!(none.typical, None);
        assert!(!none.render().contains("typical"));
        // One stored drop of the first job's kind that ended at a quarter of its bound.
        let JobSpec::Drop(d) = &planned[0].keyed.job.spec else {
            panic!("calibrate_gamma runs drops")
        };
        let bound = steps_of(&planned[0].keyed.job.spec).unwrap();
        let end = 0.25 * d.max_time.max(d.fill_time);
        let job_dir = dir
            .path()
            .join("ci")
            .join("calibrate_gamma")
            .join("e".repeat(16));
        std::fs::create_dir_all(&job_dir).unwrap();
        let result = JobResult::Drop(crate::scenario::DropResult {
            angle_deg: None,
            spread_deg: None,
            failure: None,
            particles: bound.particles,
            on_dish: 0,
            removed: 0,
            in_funnel: 0,
            on_funnel_wall: 0,
            dish_radius: 1e-3,
            simulated_time: end,
            steps: steps_to(end, bound.dt),
            time_step: bound.dt,
        });
        std::fs::write(
            job_dir.join("result.json"),
            serde_json::to_vec(&result).unwrap(),
        )
        .unwrap();
        let m = super::super::store::Manifest {
            key: "e".repeat(64),
            stage: "calibrate_gamma".into(),
            label: "stored".into(),
            inputs: serde_json::json!({ "job": planned[0].keyed.job.spec }),
            outputs: BTreeMap::new(),
            artifacts: BTreeMap::new(),
            seconds: 10.0,
            threads: 1,
            versions: BTreeMap::new(),
            twin_of: None,
        };
        std::fs::write(
            job_dir.join("manifest.json"),
            serde_json::to_vec(&m).unwrap(),
        )
        .unwrap();
        let e = estimate(dir.path(), "ci", &["calibrate_gamma".into()], 1, &planned).unwrap();
        // Every drop of calibrate_gamma is poured the same way: both get a typical time, a
        // quarter of their bound's at the first job's size distribution (to a step's rounding).
        let (typical, n) = e.typical.unwrap();
        assert_eq!(n, 2);
        let t0 = e.jobs[0].typical_seconds.unwrap();
        assert!((t0 / e.jobs[0].seconds - 0.25).abs() < 1e-3, "{t0}");
        // One worker: the makespan is the sum.
        let sum: f64 = e.jobs.iter().map(|j| j.typical_seconds.unwrap()).sum();
        assert!((typical - sum).abs() < 1e-9 * sum);
        assert!(typical < e.seconds);
        assert!(
            e.render().contains("typical: about ")
                && e.render()
                    .contains("with every one of the 2 drops ending when"),
            "{}",
            e.render()
        );
    }

    /// A stage with stored jobs of its own costs its jobs at their median, and no rate for
    /// the kind is measured or taken from other stages.
    #[test]
    fn a_stage_with_stored_jobs_is_costed_at_its_own_rate() {
        let planned = two_calibration_jobs(&pipe());
        let dir = tempfile::tempdir().unwrap();
        // 1000 × 1000 particle-steps in 1 s: 1e6 per second, at the threads one worker runs.
        let threads = crate::parallel::threads_per_worker(1);
        store_drop(dir.path(), &"a".repeat(64), 1000, 1000, 1.0, threads);
        let e = estimate(dir.path(), "ci", &["calibrate_gamma".into()], 1, &planned).unwrap();
        assert!(e.rates.is_empty(), "{:?}", e.rates);
        assert_eq!(e.stage_rates.len(), 1);
        for j in &e.jobs {
            assert!((j.seconds - j.steps.particle_steps() / 1e6).abs() < 1e-9 * j.seconds);
        }
        let text = e.render();
        assert!(
            text.contains("calibrate_gamma 1.0 M for drops (median of its 1 stored job)"),
            "{text}"
        );
    }

    #[test]
    fn the_measured_rate_is_positive_and_said_to_be_measured() {
        let r = measure_rate(1, 1, Duration::from_millis(300)).unwrap();
        assert!(r.per_second > 1e4, "{r:?}");
        let RateSource::Measured { seconds } = r.source else {
            panic!("{r:?}")
        };
        // Timed for at most 60 % of the budget (fewer seconds when the measured steps are
        // done first, as on a fast idle machine); never a bound on the machine's speed.
        assert!(seconds > 0.0 && seconds < 2.0, "{seconds}");
    }
}

//! The pipeline's machinery: the cache key (one pinned golden key), `pipeline.yaml` validation
//! with file, line and key, the store's lock, atomic moves and hash verification.

use rakedem::pipeline::config::Pipeline;
use rakedem::pipeline::job::{Job, JobSpec, params_match};
use rakedem::pipeline::key::{self, job_key};
use rakedem::pipeline::plan;
use rakedem::pipeline::store::{self, Manifest, Store};
use std::collections::BTreeMap;
use std::path::Path;

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn pipeline() -> Pipeline {
    Pipeline::load(&root().join("pipeline.yaml")).expect("the repository's pipeline.yaml is valid")
}

fn first_job(profile: &str) -> Job {
    let p = pipeline();
    let prof = &p.file.profiles[profile];
    plan::expand(&p, "calibrate_gamma", prof, &BTreeMap::new())
        .unwrap()
        .unwrap()
        .remove(0)
}

/// A job written out in full, independent of the repository's pipeline.yaml.
fn golden_job() -> Job {
    use rakedem::dem::{ContactModel, DiameterDistribution, Material};
    use rakedem::scenario::{DropSpec, PourMethod};
    // Material::ti64's values are pinned by the golden key below.
    let ti = Material::ti64(1.0e-4);
    let spec = DropSpec {
        powder: ti.clone(),
        steel: Material {
            density: 7900.0,
            poisson_ratio: 0.3,
            ..ti
        },
        wall_contact: Default::default(),
        satellites: None,
        diameter: DiameterDistribution::UniformNumber {
            min: 45e-6,
            max: 75e-6,
        },
        count: 1000,
        method: PourMethod::Cylinder {
            radius_ratio: 0.5,
            lift_speed: 0.01,
        },
        dish_radius: None,
        fill_time: 0.05,
        max_time: 0.4,
        seed: 1,
        rayleigh_fraction: 0.2,
        contact: ContactModel::default(),
    };
    let mut params = BTreeMap::new();
    params.insert("range".to_string(), serde_json::json!("45-75"));
    params.insert("gamma".to_string(), serde_json::json!(1.0e-4));
    let mut reads = BTreeMap::new();
    reads.insert("upstream".to_string(), "00".repeat(32));
    Job {
        stage: "calibrate_gamma".into(),
        params,
        seed: 1,
        spec: JobSpec::Drop(Box::new(spec)),
        reads,
    }
}

#[test]
fn golden_cache_key() {
    // A fixed job and a fixed engine string: if this changes, what goes into the key changed
    // (the scheme, or the serialised form of a job): bump KEY_SCHEME and update GOLDEN.
    let k = job_key(
        &golden_job(),
        "calibrate_gamma",
        "ci",
        "engine-for-the-golden-test",
    );
    assert_eq!(key::KEY_SCHEME, 1);
    assert_eq!(
        k, GOLDEN,
        "the cache key scheme changed: bump KEY_SCHEME and update GOLDEN"
    );
}

const GOLDEN: &str = "4660ef282166ec4933ceb884f7eb69d2b0494d8ffb6ebd634b2987bd5d60fd40";

#[test]
fn the_key_follows_every_input() {
    let job = first_job("ci");
    let base = job_key(&job, "calibrate_gamma", "ci", "e");
    assert_eq!(
        base,
        job_key(&job.clone(), "calibrate_gamma", "ci", "e"),
        "deterministic"
    );
    assert_ne!(base, job_key(&job, "calibrate_gamma", "ci", "other engine"));
    assert_ne!(base, job_key(&job, "calibrate_gamma", "default", "e"));
    let mut j2 = job.clone();
    j2.seed += 1;
    assert_ne!(base, job_key(&j2, "calibrate_gamma", "ci", "e"));
    let mut j3 = job.clone();
    if let JobSpec::Drop(d) = &mut j3.spec {
        d.powder.friction += 1e-9;
    }
    assert_ne!(base, job_key(&j3, "calibrate_gamma", "ci", "e"));
    let mut j4 = job.clone();
    j4.reads.insert("calibrate_gamma".into(), "ab".repeat(32));
    assert_ne!(base, job_key(&j4, "calibrate_gamma", "ci", "e"));
    // What changed is named.
    let a = key::key_inputs(&job, "calibrate_gamma", "ci", "e");
    let b = key::key_inputs(&j3, "calibrate_gamma", "ci", "e");
    let d = key::diff(&a, &b);
    assert!(
        d.iter()
            .any(|x| x.contains("job.") && x.contains("friction")),
        "{d:?}"
    );
}

/// Loads pipeline.yaml with one text substitution; the error text.
fn broken(from: &str, to: &str) -> String {
    let text = std::fs::read_to_string(root().join("pipeline.yaml")).unwrap();
    assert!(text.contains(from), "fixture edit `{from}` does not apply");
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("broken-pipeline.yaml");
    std::fs::write(&p, text.replacen(from, to, 1)).unwrap();
    Pipeline::load(&p).map(|_| ()).unwrap_err().to_string()
}

#[test]
fn bad_pipeline_files_name_file_line_and_key() {
    let cases = [
        // (edit from, edit to, expected key, the text of the line the error must point at)
        (
            "  rake_size_ranges:\n    kind: rake_size_ranges\n    needs: [calibrate_gamma]",
            "  rake_size_ranges:\n    kind: rake_size_ranges\n    needs: [calibrate_gama]",
            "stages.rake_size_ranges.needs[0]",
            "needs: [calibrate_gama]",
        ),
        (
            "    gaps: [8.0e-5, 1.5e-4]",
            "    gaps: [8.0e-5, -1.5e-4]",
            "stages.rake_speed_gap.gaps[1]",
            "gaps: [8.0e-5, -1.5e-4]",
        ),
        (
            "    gap: 1.5e-4 ",
            "    gapp: 1.5e-4 ",
            "stages.rake_size_ranges",
            "gapp: 1.5e-4",
        ),
        (
            "  contact_angles:\n    kind: contact_angles\n    needs: [monodisperse_sweep]",
            "  contact_angles:\n    kind: contact_angles\n    needs: [gap_analysis]",
            "stages.contact_angles.diameter",
            "diameter: 80.0e-6",
        ),
        (
            "    diameters: [50.0e-6,",
            "    diameters: [1500.0e-6,",
            "stages.monodisperse_sweep.diameters[0]",
            "diameters: [1500.0e-6,",
        ),
        // Values that read but mean nothing physical.
        (
            "    count: 10000                                             # paper, for its 60 x 2 mm box",
            "    count: 0",
            "stages.rake_speed_gap.count: must be a positive particle count",
            "    count: 0",
        ),
        (
            "lift_speed: 0.01}",
            "lift_speed: -0.01}",
            "stages.calibrate_gamma.method.lift_speed: -0.01: the cylinder is lifted at a speed > 0",
            "lift_speed: -0.01}",
        ),
        (
            "radius_ratio: 0.5,",
            "radius_ratio: 5,",
            "stages.calibrate_gamma.method.radius_ratio: 5: the cylinder's radius over the dish's must lie in (0, 1)",
            "radius_ratio: 5,",
        ),
        (
            "    fallback_gamma: 1.0e-4",
            "    fallback_gamma: -1.0e-4",
            "stages.calibrate_gamma.fallback_gamma: must be >= 0",
            "fallback_gamma: -1.0e-4",
        ),
        (
            "\"45-75\": [25.6, 0.7]",
            "\"45-75\": [25.6, -0.7]",
            "an angle of repose in (0, 90)° and its standard deviation >= 0",
            "[25.6, -0.7]",
        ),
        (
            "    tolerance: ",
            "    tolerance: -",
            "stages.gap_analysis.tolerance: must be > 0",
            "    tolerance: -",
        ),
        // A syntax error is itself, at its line, not a missing field of its parent.
        (
            "    poisson_ratio: 0.34",
            "     poisson_ratio: 0.34",
            "not valid YAML",
            "     poisson_ratio: 0.34",
        ),
        // A type error says its key once.
        (
            "    density: 4430.0 ",
            "    density: heavy ",
            "materials.powder.density: invalid type: string \"heavy\", expected f64",
            "density: heavy",
        ),
    ];
    for (from, to, key, line_text) in cases.iter() {
        let e = broken(from, to);
        assert!(e.contains("broken-pipeline.yaml"), "{e}");
        assert!(e.contains(key), "expected key {key} in: {e}");
        // The reported line is the edited line.
        let text = std::fs::read_to_string(root().join("pipeline.yaml"))
            .unwrap()
            .replacen(from, to, 1);
        let want = text.lines().position(|l| l.contains(line_text)).unwrap() + 1;
        assert!(
            e.contains(&format!(":{want}:")),
            "expected line {want} in: {e}"
        );
    }
}

#[test]
fn a_cycle_is_an_error() {
    let e = broken(
        "  monodisperse_sweep:\n    kind: monodisperse_sweep\n    needs: [calibrate_gamma]",
        "  monodisperse_sweep:\n    kind: monodisperse_sweep\n    needs: [calibrate_gamma, gap_analysis]",
    );
    assert!(e.contains("cycle"), "{e}");
}

#[test]
fn a_second_writer_is_refused_with_a_clear_message() {
    let dir = tempfile::tempdir().unwrap();
    let _first = Store::open_write(dir.path()).unwrap();
    let e = Store::open_write(dir.path())
        .err()
        .expect("second writer refused")
        .to_string();
    assert!(e.contains("in use by another replicate process"), "{e}");
}

#[test]
fn half_written_and_corrupted_entries_are_never_used() {
    let dir = tempfile::tempdir().unwrap();
    let key = "ab".repeat(32);
    {
        let s = Store::open_write(dir.path()).unwrap();
        // A complete entry, moved into place.
        store_entry(&s, "p", "st", &key, b"{\"x\": 1}");
        assert_eq!(s.verify("p", "st", &key), Ok(true));
        // A killed run's leftovers: a temporary directory that was never moved in.
        let orphan = s.temp_dir(&"cd".repeat(32)).unwrap();
        std::fs::write(orphan.join("result.json"), b"half").unwrap();
        assert_eq!(s.verify("p", "st", &"cd".repeat(32)), Ok(false));
    }
    // The next writer removes the leftovers.
    let s = Store::open_write(dir.path()).unwrap();
    assert!(!dir.path().join(".tmp").exists());
    // Corrupt the stored output: it must be reported, not used.
    let f = s.job_dir("p", "st", &key).join("result.json");
    std::fs::write(&f, b"{\"x\": 2}").unwrap();
    let e = s.verify("p", "st", &key).unwrap_err();
    assert!(
        matches!(&e, store::StoreError::Changed { name, .. } if name == "result.json"),
        "{e}"
    );
    assert!(e.to_string().contains("no longer matches"), "{e}");
}

#[test]
fn profiles_scale_counts_with_platform_area_and_never_sizes() {
    let p = pipeline();
    let jobs = |prof: &str| {
        let mut u = BTreeMap::new();
        let cal = rakedem::pipeline::summary::Summary {
            stage: "calibrate_gamma".into(),
            kind: "calibrate_gamma".into(),
            profile: prof.into(),
            rows: vec![],
            extra: serde_json::Value::Null,
            calibrated_gamma: Some(1e-4),
            particles: vec![],
            seeds: vec![],
            job_keys: vec![],
            borrowed: BTreeMap::new(),
            hash: "h".into(),
            engines: Vec::new(),
        };
        u.insert("calibrate_gamma".to_string(), cal);
        plan::expand(&p, "rake_size_ranges", &p.file.profiles[prof], &u)
            .unwrap()
            .unwrap()
    };
    let paper = jobs("paper");
    let ci = jobs("ci");
    for (a, b) in paper.iter().zip(&ci) {
        let (JobSpec::Rake(a), JobSpec::Rake(b)) = (&a.spec, &b.spec) else {
            panic!()
        };
        assert_eq!(a.diameter, b.diameter);
        assert_eq!(
            (a.speed, a.gap, a.powder.surface_energy),
            (b.speed, b.gap, b.powder.surface_energy)
        );
        let area = (b.length * b.width) / (a.length * a.width);
        assert!((b.count as f64 - a.count as f64 * area).abs() <= 1.0);
    }
    // The paper profile is the paper's box and counts.
    let JobSpec::Rake(r) = &paper[0].spec else {
        panic!()
    };
    assert_eq!((r.length, r.width, r.count), (60e-3, 2e-3, 10000));
}

#[test]
fn stored_numbers_read_back_exactly() {
    // Summaries and results are read back from JSON and feed downstream cache keys (the
    // calibrated γ enters every raking job). serde_json parses floats exactly only with its
    // `float_roundtrip` feature; without it `replicate status` disagreed with `replicate run`
    // by one ulp and reported fresh jobs as stale. Every f64 must survive the round trip.
    use rand_chacha::rand_core::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    for _ in 0..100_000 {
        let x = f64::from_bits(rng.next_u64());
        if !x.is_finite() {
            continue;
        }
        let back: f64 = serde_json::from_str(&serde_json::to_string(&x).unwrap()).unwrap();
        assert_eq!(back.to_bits(), x.to_bits(), "{x:e}");
    }
    for x in [
        19.512480490703638f64,
        15.580632240779961,
        4.5735503147535477e-4,
    ] {
        let back: f64 = serde_json::from_str(&serde_json::to_string(&x).unwrap()).unwrap();
        assert_eq!(back.to_bits(), x.to_bits());
    }
}

/// A stand-in summary of `stage` (calibrated γ = 1e-4 for calibrate_gamma).
fn stand_in(stage: &str, profile: &str) -> rakedem::pipeline::summary::Summary {
    rakedem::pipeline::summary::Summary {
        stage: stage.into(),
        kind: stage.into(),
        profile: profile.into(),
        rows: vec![],
        extra: serde_json::Value::Null,
        calibrated_gamma: (stage == "calibrate_gamma").then_some(1e-4),
        particles: vec![],
        seeds: vec![],
        job_keys: vec![],
        borrowed: BTreeMap::new(),
        hash: format!("hash-of-{stage}"),
        engines: Vec::new(),
    }
}

/// Stand-ins for every stage timestep_convergence needs.
fn stand_ins_for_convergence() -> BTreeMap<String, rakedem::pipeline::summary::Summary> {
    [
        "calibrate_gamma",
        "rake_size_ranges",
        "rake_speed_gap",
        "monodisperse_sweep",
    ]
    .into_iter()
    .map(|s| (s.to_string(), stand_in(s, "default")))
    .collect()
}

#[test]
fn timestep_convergence_reruns_its_jobs_at_the_smaller_steps_in_default_only() {
    let p = pipeline();
    let u = stand_ins_for_convergence();
    let prof = &p.file.profiles["default"];
    let jobs = plan::expand(&p, "timestep_convergence", prof, &u)
        .unwrap()
        .unwrap();
    // 4 representative conditions × 3 seeds × 2 refinements.
    assert_eq!(jobs.len(), 4 * prof.seeds.len() * 2);
    // rake_size_ranges runs its coarse ranges at its own step (the convergence rule), the
    // others at the file's.
    let range = |r: &str| {
        [("range".to_string(), serde_json::json!(r))]
            .into_iter()
            .collect::<BTreeMap<_, _>>()
    };
    assert_eq!(p.step_of("rake_size_ranges", &range("106-150")), 0.1);
    assert_eq!(p.step_of("rake_size_ranges", &range("75-106")), 0.1);
    assert_eq!(
        p.step_of("rake_size_ranges", &range("45-75")),
        p.file.rayleigh_fraction
    );
    assert_eq!(
        p.step_of("rake_speed_gap", &BTreeMap::new()),
        p.file.rayleigh_fraction
    );
    for j in &jobs {
        let of = j.params["of"].as_str().unwrap();
        let fr = j.params["rayleigh_fraction"].as_f64().unwrap();
        let step = p.step_of(of, &j.params);
        assert!(fr == step / 2.0 || fr == step / 4.0, "{of}: {fr}");
        // The same job as the stage's own but for the step.
        let theirs = plan::expand(&p, of, prof, &u).unwrap().unwrap();
        let twin = theirs
            .iter()
            .find(|t| t.seed == j.seed && params_match(&j.params, &t.params))
            .expect("the job it repeats");
        let mut spec = j.spec.clone();
        let own = match (&mut spec, &twin.spec) {
            (JobSpec::Drop(d), JobSpec::Drop(t)) => {
                assert_eq!(d.rayleigh_fraction, fr);
                d.rayleigh_fraction = t.rayleigh_fraction;
                t.rayleigh_fraction
            }
            (JobSpec::Rake(d), JobSpec::Rake(t)) => {
                assert_eq!(d.rayleigh_fraction, fr);
                d.rayleigh_fraction = t.rayleigh_fraction;
                t.rayleigh_fraction
            }
            _ => panic!("kinds differ"),
        };
        assert_eq!(own, step);
        assert_eq!(
            serde_json::to_value(&spec).unwrap(),
            serde_json::to_value(&twin.spec).unwrap()
        );
        // It reads what the job it repeats reads (the calibration), not the other summaries.
        assert_eq!(j.reads, twin.reads);
    }
    // Not in ci.
    let ci = plan::expand(&p, "timestep_convergence", &p.file.profiles["ci"], &u)
        .unwrap()
        .unwrap();
    assert!(ci.is_empty());
}

#[test]
fn a_convergence_job_must_name_a_stage_it_needs_and_a_job_that_exists() {
    let e = broken(
        "    needs: [calibrate_gamma, rake_size_ranges, rake_speed_gap, monodisperse_sweep]\n    profiles: [default]",
        "    needs: [calibrate_gamma, rake_size_ranges, rake_speed_gap]\n    profiles: [default]",
    );
    assert!(
        e.contains("stages.timestep_convergence.jobs[3].stage") && e.contains("needs"),
        "{e}"
    );
    // A condition no job has: refused when the stage is planned, naming the entry.
    let text = std::fs::read_to_string(root().join("pipeline.yaml")).unwrap();
    let from = "{stage: monodisperse_sweep, params: {diameter: 100.0e-6}}";
    assert!(text.contains(from));
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("pipeline.yaml");
    std::fs::write(
        &path,
        text.replacen(
            from,
            "{stage: monodisperse_sweep, params: {diameter: 101.0e-6}}",
            1,
        ),
    )
    .unwrap();
    let p = Pipeline::load(&path).unwrap();
    let u = stand_ins_for_convergence();
    let e = plan::expand(&p, "timestep_convergence", &p.file.profiles["default"], &u)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("stages.timestep_convergence.jobs[3]") && e.contains("0.000101"),
        "{e}"
    );
}

#[test]
fn a_profile_that_borrows_a_stage_plans_on_the_lenders_summary_and_says_so() {
    use rakedem::pipeline::{self as pl, stages};
    let p = pipeline();
    let dir = tempfile::tempdir().unwrap();
    // Nothing to borrow yet: the error names the stage and the profile to run first.
    let e = pl::borrowed(&p, dir.path(), "paper")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("profiles.paper.borrow")
            && e.contains("run `replicate run calibrate_gamma --profile default` first"),
        "{e}"
    );
    let lines = pl::status(&p, "paper", dir.path()).unwrap();
    assert!(
        lines[0].starts_with("calibrate_gamma: taken from profile default, which has no summary"),
        "{lines:?}"
    );
    // The default profile's calibration in the store (γ = 0.3 mJ/m², not the stand-in 1e-4).
    let mut cal = stand_in("calibrate_gamma", "default");
    cal.calibrated_gamma = Some(3e-4);
    let bytes = serde_json::to_vec_pretty(&cal).unwrap();
    let store = Store::open_write(dir.path()).unwrap();
    store
        .write_summary("default", "calibrate_gamma", &bytes)
        .unwrap();
    drop(store);
    let b = pl::borrowed(&p, dir.path(), "paper").unwrap();
    assert_eq!(b.len(), 1);
    let lent = &b["calibrate_gamma"];
    assert_eq!(lent.profile, "default");
    assert_eq!(lent.hash, key::sha256_hex(&bytes));
    // The paper jobs read it: its hash in their keys' reads, its γ in their specs.
    let sums = pl::planning_summaries(&p, dir.path(), "paper").unwrap();
    let jobs = plan::expand(&p, "rake_size_ranges", &p.file.profiles["paper"], &sums)
        .unwrap()
        .unwrap();
    assert_eq!(jobs.len(), 3);
    for j in &jobs {
        assert_eq!(j.reads["calibrate_gamma"], lent.hash);
        match &j.spec {
            JobSpec::Rake(r) => assert_eq!(r.powder.surface_energy, 3e-4),
            _ => panic!("a raking job"),
        }
    }
    // The paper profile does not run the stage; status says where it comes from.
    let lines = pl::status(&p, "paper", dir.path()).unwrap();
    assert!(
        lines[0].starts_with(&format!(
            "calibrate_gamma: taken from profile default (summary {}",
            &lent.hash[..12]
        )),
        "{lines:?}"
    );
    assert!(
        !lines
            .iter()
            .any(|l| l.starts_with("calibrate_gamma: 12 jobs"))
    );
    // Summaries carry the borrowing down the DAG, for the figures' captions.
    let sweep = stages::summarise(&p, "monodisperse_sweep", "paper", &[], &sums);
    let want: BTreeMap<String, String> = [("calibrate_gamma".into(), "default".into())].into();
    assert_eq!(sweep.borrowed, want);
    let up: BTreeMap<String, rakedem::pipeline::summary::Summary> =
        [("monodisperse_sweep".into(), sweep)].into();
    let angles = stages::summarise(&p, "contact_angles", "paper", &[], &up);
    assert_eq!(angles.borrowed, want);
    // A profile that borrows nothing writes no `borrowed` key: its summaries, and so every
    // key that reads them, are unchanged by the feature.
    let own = stages::summarise(
        &p,
        "monodisperse_sweep",
        "default",
        &[],
        &stand_ins_for_convergence(),
    );
    assert!(own.borrowed.is_empty());
    assert!(
        !String::from_utf8(serde_json::to_vec(&own).unwrap())
            .unwrap()
            .contains("borrowed")
    );
}

#[test]
fn a_borrow_must_name_a_stage_and_another_profile_that_runs_it() {
    let e = broken(
        "borrow: {calibrate_gamma: default}",
        "borrow: {calibrate_gamma: paper}",
    );
    assert!(
        e.contains("profiles.paper.borrow.calibrate_gamma") && e.contains("itself"),
        "{e}"
    );
    let e = broken(
        "borrow: {calibrate_gamma: default}",
        "borrow: {calibrate_gamma: nowhere}",
    );
    assert!(e.contains("`nowhere` is not a profile"), "{e}");
    let e = broken(
        "borrow: {calibrate_gamma: default}",
        "borrow: {calibration: default}",
    );
    assert!(e.contains("`calibration` is not a stage"), "{e}");
}

/// Stores `result` as the output of `key` (a valid entry: `verify` says fresh).
fn store_entry(s: &Store, profile: &str, stage: &str, key: &str, result: &[u8]) {
    let tmp = s.temp_dir(key).unwrap();
    let h = store::write_hashed(&tmp, "result.json", result).unwrap();
    let m = Manifest {
        key: key.to_string(),
        stage: stage.into(),
        label: "l".into(),
        inputs: serde_json::json!({}),
        outputs: [("result.json".to_string(), h)].into_iter().collect(),
        artifacts: BTreeMap::new(),
        seconds: 0.0,
        threads: 1,
        versions: BTreeMap::new(),
        twin_of: None,
    };
    store::write_hashed(&tmp, "manifest.json", &serde_json::to_vec(&m).unwrap()).unwrap();
    s.commit(&tmp, profile, stage, key).unwrap();
}

/// A pile of `angle` degrees, as `result.json` holds it.
fn pile(angle: f64) -> Vec<u8> {
    use rakedem::pipeline::job::JobResult;
    use rakedem::scenario::DropResult;
    serde_json::to_vec(&JobResult::Drop(DropResult {
        angle_deg: Some(angle),
        spread_deg: Some(1.0),
        failure: None,
        particles: 700,
        on_dish: 690,
        removed: 10,
        in_funnel: 0,
        on_funnel_wall: 0,
        dish_radius: 2e-3,
        simulated_time: 0.2,
        steps: 1000,
        time_step: 2e-4,
    }))
    .unwrap()
}

#[test]
fn status_and_prune_know_a_complete_stage_by_its_summary() {
    use rakedem::pipeline::{self as pl, execute, stages};
    let p = pipeline();
    let dir = tempfile::tempdir().unwrap();
    let prof = &p.file.profiles["ci"];
    let s = Store::open_write(dir.path()).unwrap();
    // calibrate_gamma: every current job fresh (angles rising with γ), plus one job of an
    // older engine, which no current job uses.
    let cal = execute::keyed(
        &p,
        "ci",
        plan::expand(&p, "calibrate_gamma", prof, &BTreeMap::new())
            .unwrap()
            .unwrap(),
    );
    let mut results = Vec::new();
    for k in &cal {
        let g = k.job.params["gamma"].as_f64().unwrap();
        let bytes = pile(15.0 + 1e3 * g);
        store_entry(&s, "ci", "calibrate_gamma", &k.key, &bytes);
        results.push((
            k.job.clone(),
            k.key.clone(),
            serde_json::from_slice(&bytes).unwrap(),
        ));
    }
    let old = "0e".repeat(32);
    store_entry(&s, "ci", "calibrate_gamma", &old, &pile(30.0));
    // A stand-in summary first: not the one these jobs give.
    let stand = stand_in("calibrate_gamma", "ci");
    s.write_summary(
        "ci",
        "calibrate_gamma",
        &serde_json::to_vec_pretty(&stand).unwrap(),
    )
    .unwrap();
    drop(s);
    let line = |d: &Path| {
        pl::status(&p, "ci", d)
            .unwrap()
            .into_iter()
            .find(|l| l.starts_with("calibrate_gamma:"))
            .unwrap()
    };
    assert!(
        line(dir.path())
            .ends_with("summary stale (what it is made of is fresh: the next run rewrites it)"),
        "{}",
        line(dir.path())
    );
    assert!(
        pl::prune(&p, "ci", dir.path(), true).unwrap().is_empty(),
        "a stage whose summary is not its jobs' is not complete"
    );
    // The summary the runner writes from them: fresh, and the stage complete.
    let sum = stages::summarise(&p, "calibrate_gamma", "ci", &results, &BTreeMap::new());
    let s = Store::open_write(dir.path()).unwrap();
    s.write_summary("ci", "calibrate_gamma", &execute::summary_bytes(&sum))
        .unwrap();
    // rake_size_ranges incomplete: one of its jobs stored, and an old one beside it. Neither
    // is touched while the stage is still being made.
    let sums = pl::summaries(&p, dir.path(), "ci");
    let rake = execute::keyed(
        &p,
        "ci",
        plan::expand(&p, "rake_size_ranges", prof, &sums)
            .unwrap()
            .unwrap(),
    );
    store_entry(&s, "ci", "rake_size_ranges", &rake[0].key, b"{}");
    let old_rake = "1f".repeat(32);
    store_entry(&s, "ci", "rake_size_ranges", &old_rake, b"{}");
    drop(s);
    assert_eq!(
        line(dir.path()),
        format!(
            "calibrate_gamma: {n} jobs — {n} fresh, 0 stale, 0 missing; summary fresh",
            n = cal.len()
        )
    );
    let want = vec![dir.path().join("ci/calibrate_gamma").join(&old[..16])];
    assert_eq!(pl::prune(&p, "ci", dir.path(), true).unwrap(), want);
    assert!(want[0].exists(), "a dry run removes nothing");
    assert_eq!(pl::prune(&p, "ci", dir.path(), false).unwrap(), want);
    assert!(!want[0].exists());
    let s = Store::open_read(dir.path());
    for k in &cal {
        assert_eq!(s.verify("ci", "calibrate_gamma", &k.key), Ok(true));
    }
    assert_eq!(s.verify("ci", "rake_size_ranges", &rake[0].key), Ok(true));
    assert_eq!(s.verify("ci", "rake_size_ranges", &old_rake), Ok(true));
    assert!(pl::prune(&p, "ci", dir.path(), false).unwrap().is_empty());
}

#[test]
fn only_runs_the_named_jobs_and_writes_no_summary_until_the_stage_is_complete() {
    use rakedem::pipeline::{self as pl, Executor, RunOptions};
    let p = Pipeline::load(&root().join("tests/fixtures/pipeline/tiny.yaml")).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let opts = |only: &[&str]| RunOptions {
        profile: "ci".into(),
        jobs: 2,
        force: false,
        dry_run: false,
        stages: vec!["rake_speed_gap".into()],
        results: dir.path().to_path_buf(),
        require_cached: false,
        executor: Executor::Local,
        only: only.iter().map(|s| s.to_string()).collect(),
    };
    // The dry run costs only the named jobs.
    let mut dry = opts(&["speed=0.15"]);
    dry.dry_run = true;
    let est = pl::dry_run(&p, &dry).unwrap();
    assert_eq!(est.jobs.len(), 2);
    assert!(est.jobs.iter().all(|j| j.label.contains("speed=0.15")));
    // A text that matches beside one that does not is a warning, not an error; a text that
    // matches nothing is refused by the dry run as by the run (below).
    let mut dry2 = opts(&["speed=0.15", "speed=9.99"]);
    dry2.dry_run = true;
    assert_eq!(pl::dry_run(&p, &dry2).unwrap().jobs.len(), 2);
    dry2.only = vec!["speed=9.99".into()];
    let e = pl::dry_run(&p, &dry2).unwrap_err().to_string();
    assert!(e.starts_with("--only speed=9.99: no job"), "{e}");
    assert!(
        !e.contains("not planned"),
        "the dry run plans every stage: {e}"
    );
    let r = pl::run(&p, &opts(&["speed=0.15"])).unwrap();
    assert_eq!((r[0].ran, r[0].reused, r[0].left_out), (2, 0, 2));
    let (table, ok) = pl::report_table(&r);
    assert!(ok, "leaving jobs out is not a failure: {table}");
    assert!(
        table.contains("2 jobs left out by --only; no summary yet"),
        "{table}"
    );
    assert!(!dir.path().join("ci/rake_speed_gap/summary.json").exists());
    // The rest later: the first two are reused and the summary is written.
    let r = pl::run(&p, &opts(&[])).unwrap();
    assert_eq!((r[0].ran, r[0].reused, r[0].left_out), (2, 2, 0));
    assert!(dir.path().join("ci/rake_speed_gap/summary.json").exists());
    // Downstream of a stage left incomplete, the stages wait and are not planned; a text that
    // no planned job has is an error naming the texts, a label and the stages not planned.
    let full = pipeline();
    let empty = tempfile::tempdir().unwrap();
    let mut o = opts(&["no job has this label"]);
    o.stages = vec!["contact_angles".into()];
    o.results = empty.path().to_path_buf();
    let e = pl::run(&full, &o).unwrap_err().to_string();
    assert!(e.starts_with("--only no job has this label: no job"), "{e}");
    assert!(e.contains("a label looks like `"), "{e}");
    let unplanned = e.split("incomplete: ").nth(1).unwrap_or_default();
    for s in ["monodisperse_sweep", "contact_angles"] {
        assert!(unplanned.contains(s), "{s} waits: {e}");
    }
    assert!(!unplanned.contains("calibrate_gamma"), "{e}");
    assert!(
        !empty.path().join("ci/calibrate_gamma").exists(),
        "nothing ran"
    );
    // Waiting for a stage --only left incomplete is no failure in the report.
    let waits = pl::StageReport {
        stage: "contact_angles".into(),
        waits_for_only: true,
        ..Default::default()
    };
    let (table, ok) = pl::report_table(&[waits]);
    assert!(ok, "{table}");
    assert!(
        table.contains("waits for a stage --only left incomplete"),
        "{table}"
    );
}

/// pipeline.yaml with one text substitution, loaded (the edit must apply and the file load).
fn edited(from: &str, to: &str) -> (tempfile::TempDir, Pipeline) {
    let text = std::fs::read_to_string(root().join("pipeline.yaml")).unwrap();
    assert!(text.contains(from), "fixture edit `{from}` does not apply");
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("pipeline.yaml");
    std::fs::write(&path, text.replacen(from, to, 1)).unwrap();
    let p = Pipeline::load(&path).unwrap();
    (dir, p)
}

#[test]
fn pile_size_convergence_runs_every_range_method_count_and_seed_in_paper_only() {
    use rakedem::scenario::PourMethod;
    let p = pipeline();
    let none = BTreeMap::new();
    let prof = &p.file.profiles["paper"];
    let jobs = plan::expand(&p, "pile_size_convergence", prof, &none)
        .unwrap()
        .unwrap();
    let counts = [625, 1250, 2500, 5000];
    // Three seeds of its own: the paper profile's one seed would give no seed error.
    assert_eq!(prof.seeds.len(), 1);
    assert_eq!(jobs.len(), 2 * 2 * counts.len() * 3);
    let mut seeds: Vec<u64> = jobs.iter().map(|j| j.seed).collect();
    seeds.sort();
    seeds.dedup();
    assert_eq!(seeds, [1, 2, 3]);
    for j in &jobs {
        let JobSpec::Drop(d) = &j.spec else {
            panic!("a drop job")
        };
        let n = j.params["count"].as_u64().unwrap() as usize;
        assert_eq!(d.count, n);
        assert!(counts.contains(&n));
        assert!(
            d.dish_radius.is_none(),
            "the dish follows the powder volume"
        );
        assert_eq!(d.powder.surface_energy, 1.0e-4);
        assert_eq!(d.rayleigh_fraction, p.file.rayleigh_fraction);
        assert_eq!(d.max_time, prof.drop.max_time);
        let range = j.params["range"].as_str().unwrap();
        assert!(range == "45-75" || range == "106-150", "{range}");
        match (j.params["method"].as_str().unwrap(), d.method) {
            (
                "cylinder",
                PourMethod::Cylinder {
                    radius_ratio,
                    lift_speed,
                },
            ) => {
                assert_eq!((radius_ratio, lift_speed), (0.5, 0.01))
            }
            ("funnel", PourMethod::Funnel { drop_ratio, .. }) => assert_eq!(drop_ratio, 0.8333),
            (m, spec) => panic!("param {m} for {spec:?}"),
        }
        assert_eq!(j.params.len(), 3);
        assert!(j.reads.is_empty());
    }
    // Every (range, method, count, seed) once.
    let mut labels: Vec<String> = jobs.iter().map(Job::label).collect();
    labels.sort();
    labels.dedup();
    assert_eq!(labels.len(), jobs.len());
    for other in ["ci", "default"] {
        let js = plan::expand(&p, "pile_size_convergence", &p.file.profiles[other], &none)
            .unwrap()
            .unwrap();
        assert!(js.is_empty(), "{other}: {} jobs", js.len());
    }
    // In a profile that scales its drops (default: a quarter of the paper's counts) the counts
    // are still the study's own.
    let (_dir, q) = edited(
        "profiles: [paper]        # the long-running",
        "profiles: [default]      # the long-running",
    );
    let d = &q.file.profiles["default"];
    assert_eq!(d.drop.count_scale, 0.25);
    let js = plan::expand(&q, "pile_size_convergence", d, &none)
        .unwrap()
        .unwrap();
    assert_eq!(js.len(), 2 * 2 * counts.len() * 3);
    let mut got: Vec<usize> = js.iter().map(|j| j.spec.particles()).collect();
    got.sort();
    got.dedup();
    assert_eq!(got, counts);
}

#[test]
fn adding_pile_size_convergence_changes_no_other_stages_job_keys() {
    use rakedem::pipeline::execute;
    let text = std::fs::read_to_string(root().join("pipeline.yaml")).unwrap();
    let (a, b) = (
        text.find("  pile_size_convergence:\n").unwrap(),
        text.find("  gap_analysis:\n").unwrap(),
    );
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("pipeline.yaml");
    std::fs::write(&path, format!("{}{}", &text[..a], &text[b..])).unwrap();
    let without = Pipeline::load(&path).unwrap();
    assert!(!without.file.stages.contains_key("pile_size_convergence"));
    let with = pipeline();
    let mut compared = 0;
    for profile in ["ci", "default", "paper"] {
        let u: BTreeMap<String, _> = with
            .file
            .stages
            .keys()
            .map(|s| (s.clone(), stand_in(s, profile)))
            .collect();
        for stage in without.topological_order() {
            let keys = |p: &Pipeline| -> Vec<String> {
                let jobs = plan::expand(p, &stage, &p.file.profiles[profile], &u)
                    .unwrap()
                    .unwrap();
                execute::keyed(p, profile, jobs)
                    .into_iter()
                    .map(|k| k.key)
                    .collect()
            };
            let (old, new) = (keys(&without), keys(&with));
            assert_eq!(old, new, "{profile} {stage}");
            compared += old.len();
        }
    }
    assert!(compared > 100, "{compared} keys compared");
}

#[test]
fn pile_size_convergence_config_errors_name_the_key_and_line() {
    let cases = [
        (
            "counts: [625, 1250, 2500, 5000]",
            "counts: [625, 2500, 1250, 5000]",
            "stages.pile_size_convergence.counts[2]",
            "ascending",
        ),
        (
            "counts: [625, 1250, 2500, 5000]",
            "counts: [625]",
            "stages.pile_size_convergence.counts",
            "at least two",
        ),
        (
            "    ranges: [\"45-75\", \"106-150\"]\n    surface_energy: 1.0e-4",
            "    ranges: [\"45-75\", \"106-151\"]\n    surface_energy: 1.0e-4",
            "stages.pile_size_convergence.ranges[1]",
            "unknown size range `106-151`",
        ),
        (
            "profiles: [paper]        # the long-running",
            "profiles: [papers]       # the long-running",
            "stages.pile_size_convergence.profiles[0]",
            "unknown profile `papers`",
        ),
        (
            "      - {method: funnel, drop_ratio: 0.8333}                      # the paper's",
            "      - {method: cylinder, radius_ratio: 0.3}                     # the paper's",
            "stages.pile_size_convergence.methods[1]",
            "a second `cylinder` method",
        ),
        (
            "    surface_energy: 1.0e-4   # J/m^2, the paper's pick (calibrate_gamma's fallback)",
            "    surface_energy: -1.0e-4  # J/m^2, the paper's pick (calibrate_gamma's fallback)",
            "stages.pile_size_convergence.surface_energy",
            ">= 0",
        ),
    ];
    let text = std::fs::read_to_string(root().join("pipeline.yaml")).unwrap();
    for (from, to, key, why) in cases {
        let e = broken(from, to);
        assert!(
            e.contains(&format!("{key}: ")) && e.contains(why),
            "{key}: {e}"
        );
        let line = to.lines().next().unwrap();
        let want = text
            .replacen(from, to, 1)
            .lines()
            .position(|l| l.contains(line.trim()))
            .unwrap()
            + 1;
        assert!(
            e.contains(&format!(":{want}:")),
            "expected line {want}: {e}"
        );
    }
}

/// A drop job's result: a pile of `angle` degrees, or none (a failure), after `t` seconds.
fn drop_result(angle: Option<f64>, t: f64, steps: u64) -> rakedem::pipeline::job::JobResult {
    use rakedem::pipeline::job::JobResult;
    use rakedem::scenario::DropResult;
    JobResult::Drop(DropResult {
        angle_deg: angle,
        spread_deg: angle.map(|_| 1.0),
        failure: angle.is_none().then(|| "the funnel arched".to_string()),
        particles: 100,
        on_dish: if angle.is_some() { 100 } else { 0 },
        removed: 0,
        in_funnel: if angle.is_some() { 0 } else { 100 },
        on_funnel_wall: 0,
        dish_radius: 2e-3,
        simulated_time: t,
        steps,
        time_step: 1e-7,
    })
}

/// The pile-size study's jobs in the paper profile.
fn paper_pile_jobs(p: &Pipeline) -> Vec<Job> {
    plan::expand(
        p,
        "pile_size_convergence",
        &p.file.profiles["paper"],
        &BTreeMap::new(),
    )
    .unwrap()
    .unwrap()
}

#[test]
fn the_pile_size_summary_gives_each_series_its_converged_count_and_counts_failures() {
    use rakedem::pipeline::stages;
    // Run where there are three seeds, on results whose answer is known.
    let (_dir, p) = edited(
        "counts: [625, 1250, 2500, 5000]",
        "counts: [625, 1250, 2500, 5000, 10000]",
    );
    let jobs = paper_pile_jobs(&p);
    assert_eq!(jobs.len(), 60);
    let results: Vec<_> = jobs
        .into_iter()
        .map(|j| {
            let n = j.params["count"].as_f64().unwrap();
            let dev = j.seed as f64 - 2.0; // -1, 0, 1: seed std 1, its error 1/√3
            let angle = match j.params["method"].as_str().unwrap() {
                // 20 + 4·625/n: steps of 2, 1, 0.5, 0.25° against σ = √(2/3) = 0.816°.
                "cylinder" => Some(20.0 + 4.0 * 625.0 / n + dev),
                // No pile below 2,500 particles, seed 1 fails at 2,500; 12.0 then 12.3°.
                _ if n < 2500.0 || (n == 2500.0 && j.seed == 1) => None,
                _ if n == 2500.0 => Some(9.0 + dev),
                _ if n == 5000.0 => Some(12.0 + dev),
                _ => Some(12.3 + dev),
            };
            let r = drop_result(angle, 0.1 * j.seed as f64, 1000 * j.seed);
            (j, "k".to_string(), r)
        })
        .collect();
    let s = stages::summarise(
        &p,
        "pile_size_convergence",
        "paper",
        &results,
        &BTreeMap::new(),
    );
    assert_eq!(s.kind, "pile_size_convergence");
    let rows = s.pile_size_rows();
    assert_eq!(rows.len(), 20);
    let row = |range: &str, method: &str, count: usize| {
        rows.iter()
            .find(|r| {
                r.at.range.as_deref() == Some(range)
                    && r.size.method.as_deref() == Some(method)
                    && r.size.count == Some(count)
            })
            .unwrap()
    };
    let r = row("45-75", "cylinder", 1250);
    assert!((r.stats.angle_deg.unwrap() - 22.0).abs() < 1e-12);
    assert!((r.stats.angle_seed_se.unwrap() - 1.0 / 3f64.sqrt()).abs() < 1e-12);
    assert_eq!((r.stats.seeds, r.stats.piles), (3, 3));
    assert!((r.run.mean_simulated_time.unwrap() - 0.2).abs() < 1e-12);
    assert_eq!(r.run.mean_steps, Some(2000.0));
    // Failures are counted, not dropped; the time of a failed seed counts too.
    let r = row("106-150", "funnel", 625);
    assert_eq!(
        (r.stats.seeds, r.stats.piles, r.stats.failures.len()),
        (3, 0, 3)
    );
    assert_eq!(r.stats.angle_deg, None);
    assert!((r.run.mean_simulated_time.unwrap() - 0.2).abs() < 1e-12);
    let r = row("106-150", "funnel", 2500);
    assert_eq!((r.stats.piles, r.stats.failures.len()), (2, 1));
    let c = s.pile_size_convergence().unwrap();
    assert_eq!(c.surface_energy, 1.0e-4);
    assert!(c.rule.contains("every larger count"));
    assert!(
        c.series
            .iter()
            .all(|x| x.verdict.largest_all_piled == Some(10000))
    );
    let got: Vec<(&str, &str, Option<usize>, Option<usize>)> = c
        .series
        .iter()
        .map(|x| {
            (
                x.range.as_str(),
                x.method.as_str(),
                x.verdict.converged_count,
                x.verdict.first_all_piled,
            )
        })
        .collect();
    assert_eq!(
        got,
        [
            ("45-75", "cylinder", Some(2500), Some(625)),
            ("45-75", "funnel", Some(5000), Some(5000)),
            ("106-150", "cylinder", Some(2500), Some(625)),
            ("106-150", "funnel", Some(5000), Some(5000)),
        ]
    );
    for x in &c.series {
        assert_eq!(
            x.points.iter().map(|p| p.count).collect::<Vec<_>>(),
            [625, 1250, 2500, 5000, 10000]
        );
    }
    // One seed gives no seed error: the rule cannot decide, and says so.
    let (_dir, p) = edited(
        "seeds: [1, 2, 3]         # the paper",
        "seeds: [1]               # the paper",
    );
    let jobs = paper_pile_jobs(&p);
    let results: Vec<_> = jobs
        .into_iter()
        .map(|j| (j, "k".to_string(), drop_result(Some(20.0), 1.0, 10)))
        .collect();
    let s = stages::summarise(
        &p,
        "pile_size_convergence",
        "paper",
        &results,
        &BTreeMap::new(),
    );
    let c = s.pile_size_convergence().unwrap();
    assert_eq!(c.series.len(), 4);
    for x in &c.series {
        assert_eq!(x.verdict.converged_count, None);
        assert!(x.verdict.note.as_deref().unwrap().contains("cannot decide"));
    }
}

/// `replicate check` as a library call, on the committed `default` results: the table names
/// the profile, every band holds (CI's `replicate check --profile default` asserts the same
/// through the binary), and a bands file that is not there is an error naming it.
#[test]
fn check_profile_reads_the_committed_results_and_names_a_missing_bands_file() {
    use rakedem::pipeline;
    let p = pipeline();
    let results = root().join("results");
    let bands = root().join(pipeline::BANDS_FILE);
    let r = pipeline::check_profile(&p, &results, "default", &bands).unwrap();
    assert!(
        r.text.starts_with("check of profile default ("),
        "{}",
        r.text
    );
    assert!(r.failed.is_empty(), "failed: {:?}", r.failed);
    assert!(r.not_run.is_empty(), "not run: {:?}", r.not_run);
    let missing = root().join("no-such-bands.yaml");
    let e = pipeline::check_profile(&p, &results, "default", &missing)
        .unwrap_err()
        .to_string();
    assert!(
        e.starts_with("reading ") && e.contains("no-such-bands.yaml"),
        "{e}"
    );
}

/// A job in flight on this machine is known by its runner's temporary directory
/// (`<key>.<pid>.<nonce>`) whose process is alive; one left by a killed run (its process gone)
/// does not count, nor does another job's.
#[test]
fn a_job_in_flight_is_known_by_its_live_temporary_directory() {
    use rakedem::pipeline::store::Store;
    let tmp = tempfile::tempdir().unwrap();
    let key = "0123456789abcdef".repeat(4);
    let other = "fedcba9876543210".repeat(4);
    let dirs = tmp.path().join(".tmp");
    let me = std::process::id();
    // Linux's pid_max is at most 2^22: no process has this pid.
    for (k, pid) in [(&key, me), (&key, 4_000_000_000), (&other, 4_000_000_001)] {
        std::fs::create_dir_all(dirs.join(format!("{}.{pid}.7", &k[..16]))).unwrap();
    }
    let store = Store::open_read(tmp.path());
    assert_eq!(store.running_here(&key), [me]);
    assert!(store.running_here(&other).is_empty());
    assert!(store.checkpoint_progress(&key).is_none());
}

/// A profile part-way through (only the calibration's summary stored): Table 1's entries are
/// judged, every raking entry is "not run" (neither passed nor failed), and the report names
/// the stages that would compute them.
#[test]
fn check_profile_says_which_entries_are_not_run_yet() {
    use rakedem::pipeline;
    let p = pipeline();
    let tmp = tempfile::tempdir().unwrap();
    let stage = tmp.path().join("default").join("calibrate_gamma");
    std::fs::create_dir_all(&stage).unwrap();
    std::fs::copy(
        root().join("results/default/calibrate_gamma/summary.json"),
        stage.join("summary.json"),
    )
    .unwrap();
    let bands = root().join(pipeline::BANDS_FILE);
    let r = pipeline::check_profile(&p, tmp.path(), "default", &bands).unwrap();
    assert!(r.failed.is_empty(), "failed: {:?}\n{}", r.failed, r.text);
    for id in [
        "mass_accounted",
        "contact_angle_peak_near_60",
        "fig10_densest_and_sparsest",
    ] {
        assert!(r.not_run.iter().any(|x| x == id), "{id} in {:?}", r.not_run);
    }
    assert!(
        !r.not_run.iter().any(|x| x.starts_with("table1_")),
        "{:?}",
        r.not_run
    );
    assert_eq!(
        r.not_run_stages,
        [
            "contact_angles",
            "gap_analysis",
            "monodisperse_sweep",
            "rake_size_ranges",
            "rake_speed_gap"
        ]
    );
    assert!(r.text.contains("| NOT RUN |"), "{}", r.text);
}

/// The surface energy a discovery or concealment uses: the one given, else the profile's
/// calibration, whose absence is an error that says what to run.
#[test]
fn gamma_or_calibrated_prefers_the_given_value_and_names_a_missing_calibration() {
    use rakedem::pipeline;
    let p = pipeline();
    let empty = tempfile::tempdir().unwrap();
    assert_eq!(
        pipeline::gamma_or_calibrated(Some(3e-4), &p, empty.path(), "default").unwrap(),
        3e-4
    );
    let e = pipeline::gamma_or_calibrated(None, &p, empty.path(), "default")
        .unwrap_err()
        .to_string();
    assert!(e.contains("calibrate_gamma"), "{e}");
    // The committed calibration brackets no range, so downstream stages use the fallback; the
    // γ given to a discovery is the one its summary says the stages downstream use.
    let committed = pipeline::gamma_or_calibrated(None, &p, &root().join("results"), "default");
    let summary: serde_json::Value = serde_json::from_slice(
        &std::fs::read(root().join("results/default/calibrate_gamma/summary.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(
        Some(committed.unwrap()),
        summary["extra"]["used_downstream"].as_f64()
    );
}

/// The discovery context follows the stored pile-size study where there is one (the committed
/// `paper` study) and keeps the profile's pile sizes where there is none.
#[test]
fn the_discovery_context_follows_the_stored_pile_size_study() {
    use rakedem::discrepancy::model::Context;
    let p = pipeline();
    let empty = tempfile::tempdir().unwrap();
    let none = Context::new(&p, "default")
        .unwrap()
        .with_stored_pile_study(empty.path());
    assert_eq!(none.pile_study, None);
    assert!(none.min_pile.is_empty());
    let stored = Context::new(&p, "default")
        .unwrap()
        .with_stored_pile_study(&root().join("results"));
    assert_eq!(stored.pile_study.as_deref(), Some("paper"));
    assert!(!stored.min_pile.is_empty());
    let by_cylinder = stored.with_pile_method(Some(rakedem::discrepancy::PileMethod::Cylinder));
    assert!(matches!(
        by_cylinder.pile_method,
        Some(rakedem::scenario::PourMethod::Cylinder { .. })
    ));
    // No method given: each recording's own set-up decides.
    let as_recorded = Context::new(&p, "default").unwrap().with_pile_method(None);
    assert!(as_recorded.pile_method.is_none());
}

/// The tiny fixture pipeline with a second stage whose only job runs the same simulation as
/// one of `rake_speed_gap`'s (45–75 µm at 0.15 m/s over a 150 µm gap, γ pinned): a twin.
/// `extra`: more lines of that stage. The file is written, not loaded.
fn twin_stage_file(extra: &str) -> (tempfile::TempDir, std::path::PathBuf) {
    let text = std::fs::read_to_string(root().join("tests/fixtures/pipeline/tiny.yaml")).unwrap();
    let text = format!(
        "{text}
  rake_size_ranges:
    kind: rake_size_ranges
    surface_energy: 1.0e-4
    ranges: [\"45-75\", \"106-150\"]
    counts: {{\"45-75\": 6000, \"106-150\": 3000}}
    speed: 0.15
    gap: 1.5e-4
{extra}"
    );
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("pipeline.yaml");
    std::fs::write(&path, text).unwrap();
    (dir, path)
}

fn with_a_twin_stage(extra: &str) -> (tempfile::TempDir, Pipeline) {
    let (dir, path) = twin_stage_file(extra);
    let p = Pipeline::load(&path).unwrap();
    (dir, p)
}

#[test]
fn a_simulation_is_keyed_by_its_engine_and_spec_alone() {
    let a = golden_job();
    let inputs = |j: &Job, stage: &str, engine: &str| key::key_inputs(j, stage, "ci", engine);
    let sim = |v: &serde_json::Value| key::simulation_key(v).unwrap();
    // Another stage, other conditions, other reads: other cache keys, the same simulation.
    let mut b = a.clone();
    b.stage = "rake_size_ranges".into();
    b.params = [("range".to_string(), serde_json::json!("45-75"))]
        .into_iter()
        .collect();
    b.reads.insert("calibrate_gamma".into(), "ab".repeat(32));
    let (ia, ib) = (
        inputs(&a, "calibrate_gamma", "e1"),
        inputs(&b, "rake_size_ranges", "e1"),
    );
    assert_ne!(
        key::sha256_hex(key::canonical(&ia).as_bytes()),
        key::sha256_hex(key::canonical(&ib).as_bytes())
    );
    assert_eq!(sim(&ia), sim(&ib));
    // Another engine, seed or step: another simulation.
    assert_ne!(sim(&ia), sim(&inputs(&a, "calibrate_gamma", "e2")));
    let mut c = a.clone();
    c.spec.set_rayleigh_fraction(0.1);
    assert_ne!(sim(&ia), sim(&inputs(&c, "calibrate_gamma", "e1")));
    assert_eq!(key::simulation_key(&serde_json::json!({"job": 1})), None);
}

#[test]
fn a_stage_can_set_its_step_by_size_range_and_a_range_it_does_not_run_is_refused() {
    let (_d, p) = with_a_twin_stage("    rayleigh_fraction_by_range: {\"106-150\": 0.1}\n");
    let prof = &p.file.profiles["ci"];
    let jobs = plan::expand(&p, "rake_size_ranges", prof, &BTreeMap::new())
        .unwrap()
        .unwrap();
    let step = |r: &str| {
        jobs.iter()
            .find(|j| j.params["range"] == r)
            .unwrap()
            .spec
            .rayleigh_fraction()
    };
    assert_eq!((step("45-75"), step("106-150")), (0.2, 0.1));
    let range = |r: &str| {
        [("range".to_string(), serde_json::json!(r))]
            .into_iter()
            .collect::<BTreeMap<_, _>>()
    };
    assert_eq!(p.step_of("rake_size_ranges", &range("106-150")), 0.1);
    assert_eq!(p.step_of("rake_size_ranges", &range("45-75")), 0.2);
    for (extra, why) in [
        (
            "{\"75-106\": 0.1}",
            "is not one of the stage's ranges (45-75, 106-150)",
        ),
        ("{\"106-150\": 0.7}", "must lie in (0, 0.5]"),
    ] {
        let (_d, path) = twin_stage_file(&format!("    rayleigh_fraction_by_range: {extra}\n"));
        let e = Pipeline::load(&path).unwrap_err().to_string();
        assert!(
            e.contains("stages.rake_size_ranges.rayleigh_fraction_by_range."),
            "{e}"
        );
        assert!(e.contains(why), "{e}");
    }
}

#[test]
fn twins_run_once_and_are_copied_in_the_wave_and_from_the_store() {
    use rakedem::pipeline::{self as pl, Executor, RunOptions};
    let (_d, p) = with_a_twin_stage("");
    let dir = tempfile::tempdir().unwrap();
    let opts = |stages: &[&str]| RunOptions {
        profile: "ci".into(),
        jobs: 2,
        force: false,
        dry_run: false,
        stages: stages.iter().map(|s| s.to_string()).collect(),
        results: dir.path().to_path_buf(),
        require_cached: false,
        executor: Executor::Local,
        only: Vec::new(),
    };
    // The dry run already knows: one of the pair costs nothing.
    let mut dry = opts(&["rake_speed_gap", "rake_size_ranges"]);
    dry.dry_run = true;
    let est = pl::dry_run(&p, &dry).unwrap();
    let twins: Vec<_> = est.jobs.iter().filter(|j| j.twin_of.is_some()).collect();
    assert_eq!(twins.len(), 1, "{:?}", est.jobs);
    let pair = [
        "rake_size_ranges range=45-75 seed=1".to_string(),
        "rake_speed_gap gap=0.00015 speed=0.15 seed=1".to_string(),
    ];
    let me = format!("{} {}", twins[0].stage, twins[0].label);
    let other = twins[0].twin_of.clone().unwrap();
    assert!(twins[0].cached, "{:?}", twins[0]);
    assert!(
        pair.contains(&me) && pair.contains(&other) && me != other,
        "{:?}",
        twins[0]
    );
    assert!(
        est.render().contains("1 twins of another job"),
        "{}",
        est.render()
    );
    // One wave: five simulations run, the sixth job is copied from its twin.
    let r = pl::run(&p, &opts(&["rake_speed_gap", "rake_size_ranges"])).unwrap();
    let ran: usize = r.iter().map(|x| x.ran).sum();
    let twins: usize = r.iter().map(|x| x.twins).sum();
    assert_eq!((ran, twins), (5, 1), "{r:?}");
    let (table, ok) = pl::report_table(&r);
    assert!(ok, "{table}");
    let store = Store::open_read(dir.path());
    let keyed = |stage: &str| {
        let sums = pl::summaries(&p, dir.path(), "ci");
        rakedem::pipeline::execute::keyed(
            &p,
            "ci",
            plan::expand(&p, stage, &p.file.profiles["ci"], &sums)
                .unwrap()
                .unwrap(),
        )
    };
    let a = keyed("rake_size_ranges")
        .into_iter()
        .find(|k| k.job.params["range"] == "45-75")
        .unwrap();
    let b = keyed("rake_speed_gap")
        .into_iter()
        .find(|k| k.job.label() == "gap=0.00015 speed=0.15 seed=1")
        .unwrap();
    assert_ne!(a.key, b.key);
    // Which of the pair ran first is the runner's order; the other names it.
    let twin_of =
        |k: &rakedem::pipeline::Keyed| store.manifest("ci", &k.job.stage, &k.key).unwrap().twin_of;
    let (copy, original) = if twin_of(&a).is_some() {
        (a, b)
    } else {
        (b, a)
    };
    assert_eq!(store.verify("ci", &copy.job.stage, &copy.key), Ok(true));
    let m = store.manifest("ci", &copy.job.stage, &copy.key).unwrap();
    assert_eq!(
        m.twin_of,
        Some(format!("{}/{}", original.job.stage, original.key))
    );
    assert_eq!(m.seconds, 0.0, "a copy runs no simulation");
    assert_eq!(
        m.inputs, copy.inputs,
        "the copy is stored under its own inputs"
    );
    assert!(twin_of(&original).is_none());
    let bytes = |k: &rakedem::pipeline::Keyed| {
        std::fs::read(
            store
                .job_dir("ci", &k.job.stage, &k.key)
                .join("result.json"),
        )
        .unwrap()
    };
    assert_eq!(bytes(&copy), bytes(&original));
    // The figures' captions name the engine of the jobs behind each summary.
    let sums = pl::summaries(&p, dir.path(), "ci");
    assert_eq!(
        sums["rake_speed_gap"].engines,
        vec![key::ENGINE_FINGERPRINT[..12].to_string()]
    );
    // From the store: with the copy gone, a run of its stage alone copies it again, runs nothing
    // (and --require-cached accepts it), and the status says so before.
    let stage = copy.job.stage.clone();
    std::fs::remove_dir_all(store.job_dir("ci", &stage, &copy.key)).unwrap();
    let status = pl::status(&p, "ci", dir.path()).unwrap().join("\n");
    let says = format!(
        "the same simulation is stored as {} {}: the next run copies it",
        original.job.stage,
        original.job.label()
    );
    assert!(status.contains(&says), "{status}");
    let mut cached_only = opts(&[stage.as_str()]);
    cached_only.require_cached = true;
    let r = pl::run(&p, &cached_only).unwrap();
    let rep = r.iter().find(|x| x.stage == stage).unwrap();
    assert_eq!((rep.ran, rep.twins), (0, 1), "{rep:?}");
    assert_eq!(store.verify("ci", &stage, &copy.key), Ok(true));
    assert_eq!(bytes(&copy), bytes(&original));
    // A twin whose output has changed on disk is not copied: the job runs, and its own run
    // gives the original's bytes.
    std::fs::remove_dir_all(store.job_dir("ci", &stage, &copy.key)).unwrap();
    let original_bytes = bytes(&original);
    std::fs::write(
        store
            .job_dir("ci", &original.job.stage, &original.key)
            .join("result.json"),
        b"{}",
    )
    .unwrap();
    let r = pl::run(&p, &opts(&[stage.as_str()])).unwrap();
    let rep = r.iter().find(|x| x.stage == stage).unwrap();
    assert_eq!((rep.ran, rep.twins), (1, 0), "{rep:?}");
    assert_eq!(bytes(&copy), original_bytes);
    assert!(twin_of(&copy).is_none());
}

#[test]
fn the_fine_size_range_of_fig_9_is_the_same_simulation_as_a_fig_10_job() {
    // pipeline.yaml's claim beside `rayleigh_fraction_by_range`: at every profile, the 45–75 µm
    // job of rake_size_ranges is the (40 mm/s, 150 µm) job of rake_speed_gap, run once.
    let p = pipeline();
    for profile in ["ci", "default", "paper"] {
        let mut u = BTreeMap::new();
        u.insert(
            "calibrate_gamma".to_string(),
            stand_in("calibrate_gamma", profile),
        );
        let prof = &p.file.profiles[profile];
        let keyed = |stage: &str| {
            rakedem::pipeline::execute::keyed(
                &p,
                profile,
                plan::expand(&p, stage, prof, &u).unwrap().unwrap(),
            )
        };
        let sim = |k: &rakedem::pipeline::Keyed| key::simulation_key(&k.inputs).unwrap();
        let fig10 = keyed("rake_speed_gap");
        for k in keyed("rake_size_ranges") {
            let twins: Vec<String> = fig10
                .iter()
                .filter(|t| sim(t) == sim(&k))
                .map(|t| t.job.label())
                .collect();
            if k.job.params["range"] == "45-75" {
                assert_eq!(
                    twins,
                    vec![format!("gap=0.00015 speed=0.04 seed={}", k.job.seed)],
                    "{profile}"
                );
            } else {
                assert!(twins.is_empty(), "{profile}: {twins:?}");
            }
        }
    }
}

#[test]
fn a_calibration_fill_time_reaches_every_pile_and_must_end_before_max_time() {
    let from = "    method: {method: cylinder, radius_ratio: 0.5, lift_speed: 0.01}\n";
    let (_d, p) = edited(from, &format!("{from}    fill_time: 0.035\n"));
    let jobs = plan::expand(
        &p,
        "calibrate_gamma",
        &p.file.profiles["default"],
        &BTreeMap::new(),
    )
    .unwrap()
    .unwrap();
    assert!(!jobs.is_empty());
    for j in &jobs {
        match &j.spec {
            JobSpec::Drop(d) => assert_eq!(d.fill_time, 0.035),
            _ => panic!("a calibration job is a drop"),
        }
    }
    // Without it, the drop module's 0.05 s (and the committed keys).
    let q = pipeline();
    let base = plan::expand(
        &q,
        "calibrate_gamma",
        &q.file.profiles["default"],
        &BTreeMap::new(),
    )
    .unwrap()
    .unwrap();
    assert!(
        base.iter()
            .all(|j| matches!(&j.spec, JobSpec::Drop(d) if d.fill_time == 0.05))
    );
    // Past the shortest profile's max_time (ci: 0.3 s) it is refused, naming the key.
    let text = std::fs::read_to_string(root().join("pipeline.yaml")).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("pipeline.yaml");
    std::fs::write(
        &path,
        text.replacen(from, &format!("{from}    fill_time: 0.5\n"), 1),
    )
    .unwrap();
    let e = Pipeline::load(&path).unwrap_err().to_string();
    assert!(
        e.contains("stages.calibrate_gamma.fill_time") && e.contains("max_time"),
        "{e}"
    );
}

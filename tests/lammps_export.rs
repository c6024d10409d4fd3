//! `replicate export-lammps` and `replicate measure` on LAMMPS dumps.
//!
//! A small raking scenario (tests/fixtures/lammps/rake_small.yaml) is run by rakedem with eight
//! replicate seeds and, exported, by LAMMPS 29Sep2021 with two; LAMMPS' final dumps are measured
//! by `replicate measure bed` with the project's own definitions. The exported run is the same
//! model up to the documented wall workaround (DMT walls for JKR, src/lammps.rs), so it must look
//! like one more replicate: each LAMMPS run's area ratio and mean z/d must lie in the 99 %
//! prediction interval of a new rakedem replicate, mean ± t · s · √(1 + 1/n) with Student's t
//! for n − 1 degrees of freedom. (Until session 23 the rule was mean ± 3 s over four seeds,
//! which ignores how uncertain a mean and a spread of four are: drawing every value from one
//! normal distribution, two observables and two LAMMPS runs fail it in 24 % of builds by the
//! luck of the draw alone, and this rule in 3.8 % (10⁵ simulated builds). It failed so when
//! session 23's renumbering redrew the seeds: z/d 1.0089 ± 0.0075 against LAMMPS' 1.032, while
//! eight seeds of the old and new engines gave 1.0111 ± 0.0088 and 1.0104 ± 0.0072.) Needs `lmp` on the PATH (`.ci/run`
//! installs it and sets RAKEDEM_REQUIRE_LAMMPS=1, so in CI a missing `lmp` fails).

mod common;
use common::lmp_available;
use rakedem::scenario::Experiment;
use std::path::{Path, PathBuf};
use std::process::Command;

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

fn replicate(args: &[&std::ffi::OsStr]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_replicate"))
        .args(args)
        .output()
        .unwrap()
}

/// The fixture with another seed, written into `dir`.
fn scenario_with_seed(dir: &Path, seed: u64) -> PathBuf {
    let text =
        std::fs::read_to_string(Path::new(ROOT).join("tests/fixtures/lammps/rake_small.yaml"))
            .unwrap();
    let text = text.replace("\nseed: 1\n", &format!("\nseed: {seed}\n"));
    assert!(text.contains(&format!("\nseed: {seed}\n")));
    let p = dir.join(format!("rake_seed{seed}.yaml"));
    std::fs::write(&p, text).unwrap();
    p
}

/// rakedem's replicate seeds.
const SEEDS: u64 = 8;
/// Student's t at 0.995 (two-sided 99 %) for SEEDS − 1 = 7 degrees of freedom.
const T_995_7DOF: f64 = 3.4995;
// The quantile belongs to this seed count: another count needs its own.
const _: () = assert!(SEEDS == 8);

fn mean_std(v: &[f64]) -> (f64, f64) {
    let m = v.iter().sum::<f64>() / v.len() as f64;
    let s = (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() - 1) as f64).sqrt();
    (m, s)
}

#[test]
fn exported_raking_run_in_lammps_measures_like_a_rakedem_replicate() {
    if !lmp_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    // rakedem: eight seeds.
    let (mut area, mut zd) = (Vec::new(), Vec::new());
    for seed in 1..=SEEDS {
        let p = scenario_with_seed(dir.path(), seed);
        let text = std::fs::read_to_string(&p).unwrap();
        let rakedem::scenario::AnyScenario::Rake(spec) =
            rakedem::scenario::parse_any(&text).unwrap()
        else {
            panic!("not a rake scenario")
        };
        let (r, _) = spec.run().unwrap();
        area.push(r.area_ratio_mean);
        zd.push(r.mean_z_over_d.unwrap());
    }
    let (am, asd) = mean_std(&area);
    let (zm, zsd) = mean_std(&zd);
    eprintln!("rakedem: area ratio {am:.4} ± {asd:.4}, z/d {zm:.4} ± {zsd:.4} over {SEEDS} seeds");
    assert!(asd > 0.0 && zsd > 0.0, "replicate seeds must differ");
    // Half-widths of the 99 % prediction intervals.
    let widen = T_995_7DOF * (1.0 + 1.0 / SEEDS as f64).sqrt();
    let (a_tol, z_tol) = (widen * asd, widen * zsd);
    // LAMMPS: two seeds, exported, run, measured.
    for seed in 1..=2 {
        let p = scenario_with_seed(dir.path(), seed);
        let out = dir.path().join(format!("lammps{seed}"));
        let o = replicate(&[
            "export-lammps".as_ref(),
            p.as_os_str(),
            "--out".as_ref(),
            out.as_os_str(),
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let deck = std::fs::read_to_string(out.join("in.rakedem")).unwrap();
        for workaround in ["Q1", "Q2", "Q4", "Q5", "Q6"] {
            assert!(
                deck.contains(workaround),
                "the deck explains workaround {workaround}"
            );
        }
        let st = Command::new("lmp")
            .current_dir(&out)
            .args(["-in", "in.rakedem", "-log", "log.lammps", "-screen", "none"])
            .status()
            .unwrap();
        assert!(
            st.success(),
            "lmp failed; see {}",
            out.join("log.lammps").display()
        );
        let o = replicate(&[
            "measure".as_ref(),
            "bed".as_ref(),
            "--input".as_ref(),
            out.join("final.lammpstrj").as_os_str(),
            "--scenario".as_ref(),
            p.as_os_str(),
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let m: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        let (a, z) = (
            m["area_ratio_mean"].as_f64().unwrap(),
            m["mean_z_over_d"].as_f64().unwrap(),
        );
        eprintln!("LAMMPS seed {seed}: area ratio {a:.4}, z/d {z:.4}");
        assert!(
            (a - am).abs() <= a_tol,
            "LAMMPS area ratio {a} outside rakedem's 99 % prediction interval {am} ± {a_tol}"
        );
        assert!(
            (z - zm).abs() <= z_tol,
            "LAMMPS mean z/d {z} outside rakedem's 99 % prediction interval {zm} ± {z_tol}"
        );
    }
}

#[test]
fn export_refuses_what_lammps_cannot_run_and_names_it() {
    let dir = tempfile::tempdir().unwrap();
    let cases = [
        ("examples/rake.yaml", "rounded edge"),
        ("examples/drop.yaml", "kind: drop"),
    ];
    for (file, says) in cases {
        let o = replicate(&[
            "export-lammps".as_ref(),
            Path::new(ROOT).join(file).as_os_str(),
            "--out".as_ref(),
            dir.path().join("x").as_os_str(),
        ]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{file} was exported");
        assert!(err.contains(says), "{file}: `{err}` does not say `{says}`");
    }
    // Rolling resistance: a different stiffness law in LAMMPS' `rolling sds`.
    let text =
        std::fs::read_to_string(Path::new(ROOT).join("tests/fixtures/lammps/rake_small.yaml"))
            .unwrap()
            .replace("rolling_friction: 0.0", "rolling_friction: 0.1");
    let p = dir.path().join("rolling.yaml");
    std::fs::write(&p, text).unwrap();
    let o = replicate(&[
        "export-lammps".as_ref(),
        p.as_os_str(),
        "--out".as_ref(),
        dir.path().join("y").as_os_str(),
    ]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("rolling resistance"));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--lammps-rolling"));
    // Rigid clumps would run as loose spheres.
    let o = replicate(&[
        "export-lammps".as_ref(),
        Path::new(ROOT)
            .join("tests/fixtures/good/satellites.yaml")
            .as_os_str(),
        "--out".as_ref(),
        dir.path().join("z").as_os_str(),
    ]);
    assert!(!o.status.success(), "a clumped scenario was exported");
    assert!(String::from_utf8_lossy(&o.stderr).contains("rigid clumps"));
    assert!(
        !dir.path().join("x").exists()
            && !dir.path().join("y").exists()
            && !dir.path().join("z").exists(),
        "nothing written"
    );
    // Asked for, rolling resistance is exported in LAMMPS' own terms, for pairs and walls.
    let o = replicate(&[
        "export-lammps".as_ref(),
        p.as_os_str(),
        "--out".as_ref(),
        dir.path().join("y").as_os_str(),
        "--lammps-rolling".as_ref(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let deck = std::fs::read_to_string(dir.path().join("y/in.rakedem")).unwrap();
    let pair = deck
        .lines()
        .find(|l| l.starts_with("pair_coeff      1 1 "))
        .unwrap();
    let roll: Vec<&str> = pair
        .split(" rolling sds ")
        .nth(1)
        .unwrap()
        .split_whitespace()
        .collect();
    let (k, mu) = (
        roll[0].parse::<f64>().unwrap(),
        roll[2].parse::<f64>().unwrap(),
    );
    assert!(k > 0.0 && (mu - 0.1).abs() < 1e-15, "{pair}");
    assert!(
        deck.lines()
            .filter(|l| l.starts_with("fix             wall"))
            .all(|l| l.contains(" rolling sds ")),
        "every wall fix carries the rolling model"
    );
}

#[test]
fn measure_reads_a_lammps_dump_exactly_as_the_csv_snapshot() {
    // The same state written by rakedem as final.csv and as a LAMMPS dump must read back to the
    // same particles (rakedem writes both with round-trip float formatting).
    let dir = tempfile::tempdir().unwrap();
    let p = scenario_with_seed(dir.path(), 3);
    let out = dir.path().join("sim");
    let o = replicate(&[
        "sim".as_ref(),
        p.as_os_str(),
        "--out".as_ref(),
        out.as_os_str(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let csv = rakedem::output::read_particles(&out.join("final.csv")).unwrap();
    let dump = rakedem::output::read_particles(&out.join("dump.lammpstrj")).unwrap();
    assert_eq!(csv.len(), dump.len());
    for (a, b) in csv.iter().zip(&dump) {
        assert_eq!(a.position, b.position);
        assert_eq!(a.radius, b.radius);
        assert_eq!(a.velocity, b.velocity);
    }
    // And `measure bed` gives the same numbers from either file.
    let bed = |f: &Path| -> serde_json::Value {
        let o = replicate(&[
            "measure".as_ref(),
            "bed".as_ref(),
            "--input".as_ref(),
            f.as_os_str(),
            "--scenario".as_ref(),
            p.as_os_str(),
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        serde_json::from_slice(&o.stdout).unwrap()
    };
    assert_eq!(
        bed(&out.join("final.csv")),
        bed(&out.join("dump.lammpstrj"))
    );
}

#[test]
fn dump_errors_name_file_line_and_column() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("bad.lammpstrj");
    std::fs::write(
        &p,
        "ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n1\nITEM: BOX BOUNDS ff pp ff\n0 1\n0 1\n0 1\nITEM: ATOMS id type x y z radius\n1 1 0.5 0.5 oops 0.1\n",
    )
    .unwrap();
    let e = format!("{:#}", rakedem::output::read_particles(&p).unwrap_err());
    assert!(
        e.contains("bad.lammpstrj") && e.contains("line 10") && e.contains("`z`"),
        "{e}"
    );
    std::fs::write(
        &p,
        "ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n1\nITEM: ATOMS id x y z\n1 0 0 0\n",
    )
    .unwrap();
    let e = format!("{:#}", rakedem::output::read_particles(&p).unwrap_err());
    assert!(e.contains("radius"), "{e}");
}

/// `replicate conceal --engine lammps`: the truth runs are LAMMPS', measured like rakedem's,
/// cached by the deck's content, and said so in the recordings; a pile is refused.
#[test]
fn conceal_with_lammps_makes_raking_recordings_another_code_made() {
    if !lmp_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let design = dir.path().join("design.yaml");
    std::fs::write(
        &design,
        "observations:\n  - {id: a, observable: area_ratio, conditions: {range: [45.0e-6, 75.0e-6], \
         speed: 0.15, gap: 1.5e-4}}\n  - {id: z, observable: mean_z_over_d, conditions: {range: \
         [45.0e-6, 75.0e-6], speed: 0.15, gap: 1.5e-4}}\n",
    )
    .unwrap();
    let results = dir.path().join("results");
    let conceal = |out: &Path, design: &Path| {
        replicate(&[
            "conceal".as_ref(),
            "--mechanism".as_ref(),
            "rolling_resistance".as_ref(),
            "--strength".as_ref(),
            "0.2".as_ref(),
            "--seed".as_ref(),
            "11".as_ref(),
            "--gamma".as_ref(),
            "1e-4".as_ref(),
            "--engine".as_ref(),
            "lammps".as_ref(),
            "--design".as_ref(),
            design.as_os_str(),
            "--out".as_ref(),
            out.as_os_str(),
            "--pipeline".as_ref(),
            Path::new(ROOT)
                .join("tests/fixtures/pipeline/discovery.yaml")
                .as_os_str(),
            "--profile".as_ref(),
            "ci".as_ref(),
            "--results".as_ref(),
            results.as_os_str(),
            "--jobs".as_ref(),
            "1".as_ref(),
        ])
    };
    let o = conceal(&dir.path().join("one"), &design);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let runs: Vec<PathBuf> = std::fs::read_dir(results.join("ci/conceal-lammps"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert_eq!(runs.len(), 1, "one finished run, no scratch left: {runs:?}");
    let run = &runs[0];
    let deck = std::fs::read_to_string(run.join("in.rakedem")).unwrap();
    assert!(deck.contains(" rolling sds ") && deck.contains("APPROXIMATION (--sharp-blade)"));
    // The run's measures are those `replicate measure bed` gives on its dump.
    let stored: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("result.json")).unwrap()).unwrap();
    let area = stored["area_ratio_mean"].as_f64().unwrap();
    assert!(area > 0.0 && area < 1.0, "area ratio {area}");
    let rec = std::fs::read_to_string(dir.path().join("one/recordings.yaml")).unwrap();
    assert!(rec.contains("made by LAMMPS 29Sep2021"), "{rec}");
    let truth = std::fs::read_to_string(dir.path().join("one/truth.yaml")).unwrap();
    assert!(truth.contains("engine: lammps"), "{truth}");
    // Again: the stored run is used (LAMMPS does not run: its log is untouched), same bytes.
    let log = run.join("log.lammps");
    let before = std::fs::metadata(&log).unwrap().modified().unwrap();
    let o = conceal(&dir.path().join("two"), &design);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(std::fs::metadata(&log).unwrap().modified().unwrap(), before);
    assert_eq!(
        rec,
        std::fs::read_to_string(dir.path().join("two/recordings.yaml")).unwrap()
    );
    // A pile cannot be made by LAMMPS.
    let pile = dir.path().join("pile.yaml");
    std::fs::write(
        &pile,
        "observations:\n  - {id: p, observable: angle_of_repose, conditions: {range: [45.0e-6, \
         75.0e-6]}}\n",
    )
    .unwrap();
    let o = conceal(&dir.path().join("three"), &pile);
    assert!(!o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("raking recordings only"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
}

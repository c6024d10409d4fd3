//! Scenario files: good fixtures run, bad fixtures fail with an error naming the key (each bad
//! file states on its first line `# expect: <text the error must contain>`), and `replicate sim`
//! writes the documented outputs, identical for 1 and 2 threads.

use rakedem::dem::Simulation;
use rakedem::output::{self, SNAPSHOT_HEADER};
use rakedem::scenario;
use std::path::{Path, PathBuf};
use std::process::Command;

fn fixtures(kind: &str) -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(kind);
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    v.sort();
    v
}

/// Parses, validates and starts the scenario as `replicate sim` does (files it reads are relative
/// to it); the error text of the first stage that fails.
fn load(path: &Path) -> Result<Simulation, String> {
    let text = std::fs::read_to_string(path).unwrap();
    let file = scenario::parse(&text).map_err(|e| e.to_string())?;
    let sc = file.to_spec_for(path).map_err(|e| e.to_string())?;
    Simulation::new(sc.spec).map_err(|e| e.to_string())
}

#[test]
fn good_fixtures_run() {
    for path in fixtures("good") {
        let mut sim = load(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        sim.run_while(|s| s.steps() < 200).unwrap();
    }
}

#[test]
fn bad_fixtures_fail_naming_the_key() {
    let bad = fixtures("bad");
    assert!(bad.len() >= 10);
    for path in bad {
        let text = std::fs::read_to_string(&path).unwrap();
        let expect = text
            .lines()
            .next()
            .and_then(|l| l.strip_prefix("# expect: "))
            .expect("expect line");
        match load(&path) {
            Ok(_) => panic!("{} was accepted", path.display()),
            Err(e) => assert!(
                e.contains(expect),
                "{}: error `{e}` does not contain `{expect}`",
                path.display()
            ),
        }
    }
}

#[test]
fn cli_reports_file_and_key() {
    let bad = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/bad/negative_radius.yaml");
    let out = Command::new(env!("CARGO_BIN_EXE_replicate"))
        .args(["sim"])
        .arg(&bad)
        .args([
            "--out",
            tempfile::tempdir().unwrap().path().to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("negative_radius.yaml") && err.contains("particles[0].radius"),
        "{err}"
    );
}

#[test]
fn snapshot_numbers_read_back_as_the_same_f64() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/good/funnel_dish.yaml");
    let mut sim = load(&path).unwrap();
    sim.run_while(|s| s.steps() < 300).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("final.csv");
    output::write_snapshot(&sim, &file).unwrap();
    let text = std::fs::read_to_string(&file).unwrap();
    assert_eq!(text.lines().next().unwrap(), SNAPSHOT_HEADER);
    let rows = output::read_snapshot(&file).unwrap();
    assert_eq!(rows.len(), sim.alive().iter().filter(|a| **a).count());
    for r in rows {
        let i = r.id;
        assert_eq!(r.position, <[f64; 3]>::from(sim.positions()[i]));
        assert_eq!(r.velocity, <[f64; 3]>::from(sim.velocities()[i]));
        assert_eq!(
            r.angular_velocity,
            <[f64; 3]>::from(sim.angular_velocities()[i])
        );
        assert_eq!(r.radius, sim.radii()[i]);
    }
}

#[test]
fn replicate_sim_writes_identical_bytes_for_one_and_two_threads() {
    let example = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/settle.yaml");
    let run = |threads: &str| {
        let dir = tempfile::tempdir().unwrap();
        let st = Command::new(env!("CARGO_BIN_EXE_replicate"))
            .arg("sim")
            .arg(&example)
            .arg("--out")
            .arg(dir.path())
            .env("RAYON_NUM_THREADS", threads)
            .status()
            .unwrap();
        assert!(st.success());
        dir
    };
    let (a, b) = (run("1"), run("2"));
    for name in [
        "trajectory.csv",
        "final.csv",
        "dump.lammpstrj",
        "log.csv",
        "summary.json",
    ] {
        let x = std::fs::read(a.path().join(name)).unwrap();
        let y = std::fs::read(b.path().join(name)).unwrap();
        assert!(!x.is_empty(), "{name} is empty");
        assert!(x == y, "{name} differs between 1 and 2 threads");
    }
    let traj = std::fs::read_to_string(a.path().join("trajectory.csv")).unwrap();
    assert_eq!(traj.lines().next().unwrap(), SNAPSHOT_HEADER);
    let log = std::fs::read_to_string(a.path().join("log.csv")).unwrap();
    assert_eq!(log.lines().next().unwrap(), output::LOG_HEADER);
    let dump = std::fs::read_to_string(a.path().join("dump.lammpstrj")).unwrap();
    assert!(dump.starts_with("ITEM: TIMESTEP\n0\n"));
}

/// The outlet test's scenario files (`examples/outlet/`, README: paper-experiment) are the
/// paper-experiment discovery's μ_r = 0.15 funnel piles with the outlet at 16 largest
/// diameters: they parse, make an engine specification, and say so.
#[test]
fn the_outlet_test_files_are_funnel_piles_with_a_16_diameter_outlet() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/outlet");
    let mut n = 0;
    for e in std::fs::read_dir(dir).unwrap() {
        let path = e.unwrap().path();
        if path.extension().is_none_or(|x| x != "yaml") {
            continue;
        }
        let (_, parsed) = scenario::read_any(&path).unwrap();
        let scenario::AnyScenario::Drop(d) = parsed else {
            panic!("{}: not kind: drop", path.display());
        };
        assert_eq!(
            d.method,
            scenario::PourMethod::Funnel {
                drop_ratio: 50.0 / 60.0,
                outlet_diameters: 16.0
            },
            "{}",
            path.display()
        );
        assert_eq!((d.count, d.powder.rolling_friction), (5000, 0.15));
        d.simulation_spec().unwrap();
        n += 1;
    }
    assert_eq!(n, 3);
}

#[test]
fn a_kind_file_error_is_at_the_line_of_the_file_as_written() {
    // A `kind: rake` file is parsed without its `kind` line; the error still points into the
    // file the user wrote, once, and not into the rewritten text (line 1 column 8 there).
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("rake.yaml");
    std::fs::write(
        &path,
        "# a raking run\nkind: rake\n\ncount: 10\nspeed: fast\n",
    )
    .unwrap();
    let e = match scenario::read_any(&path) {
        Ok(_) => panic!("accepted"),
        Err(e) => e.to_string(),
    };
    assert!(e.contains("rake.yaml, line 5: speed: invalid type"), "{e}");
    assert!(!e.contains("at line"), "{e}");
}

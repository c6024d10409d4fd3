//! Particles from a snapshot (`particles: [{from: {file, material}}]`) and `initial_overlap`.
//!
//! A bed settled by rakedem (its `final.csv`, written by `output::run_to_dir`) and one settled by
//! LAMMPS 29Sep2021 (the last frame of a text dump) are restarted with `initial_overlap: keep`:
//! the particles start bit for bit where the snapshot left them, exactly the overlapping pairs
//! start as contacts, and the bed stays at rest ([`assert_stays_settled`] gives the bounds and
//! why). With the default (`refuse`) the same file is refused, naming `initial_overlap`. Dump
//! fixtures test the last frame, the id order, scaled positions and diameters; bad inputs must
//! name what to change. The LAMMPS test runs when `lmp` is on the PATH (RAKEDEM_REQUIRE_LAMMPS=1
//! makes a missing `lmp` a failure).

mod common;
use common::lmp_available;
use rakedem::dem::Simulation;
use rakedem::output::{self, OutputOptions, SnapshotRow};
use rakedem::scenario::{self, Scenario};
use std::path::{Path, PathBuf};
use std::process::Command;

const ROOT: &str = env!("CARGO_MANIFEST_DIR");
const G: f64 = 9.81;

fn fixture(name: &str) -> PathBuf {
    Path::new(ROOT).join("tests/fixtures").join(name)
}

/// Parses and validates a scenario file as `replicate sim` does (relative files from its
/// directory).
fn load(path: &Path) -> Result<Scenario, String> {
    let text = std::fs::read_to_string(path).unwrap();
    scenario::parse(&text)
        .map_err(|e| e.to_string())?
        .to_spec_for(path)
        .map_err(|e| e.to_string())
}

fn bits(v: [f64; 3]) -> [u64; 3] {
    v.map(f64::to_bits)
}

/// One particle's state, bit for bit: position, velocity, angular velocity, radius.
fn state_bits(
    p: &[f64; 3],
    v: &[f64; 3],
    w: &[f64; 3],
    r: f64,
) -> ([u64; 3], [u64; 3], [u64; 3], u64) {
    (bits(*p), bits(*v), bits(*w), r.to_bits())
}

fn row_bits(r: &SnapshotRow) -> ([u64; 3], [u64; 3], [u64; 3], u64) {
    state_bits(&r.position, &r.velocity, &r.angular_velocity, r.radius)
}

/// The scenario's particles equal the rows, in order, bit for bit.
fn assert_spec_is_snapshot(sc: &Scenario, rows: &[SnapshotRow], material: usize) {
    assert_eq!(sc.spec.particles.len(), rows.len());
    for (i, (p, r)) in sc.spec.particles.iter().zip(rows).enumerate() {
        let got = state_bits(
            &p.position.into(),
            &p.velocity.into(),
            &p.angular_velocity.into(),
            p.radius,
        );
        assert_eq!(
            got,
            row_bits(r),
            "particle {i} differs from the snapshot's id {}",
            r.id
        );
        assert_eq!(p.material, material);
    }
}

/// Minimum-image separation on the periodic x and y axes of a box `period` wide.
fn separation(a: &[f64; 3], b: &[f64; 3], period: [f64; 2]) -> f64 {
    let mut d2 = 0.0;
    for k in 0..3 {
        let mut d = a[k] - b[k];
        if k < 2 {
            d -= period[k] * (d / period[k]).round();
        }
        d2 += d * d;
    }
    d2.sqrt()
}

/// Every pair (i, j), i < j, with a positive overlap, by brute force; and the largest overlap [m].
fn overlapping_pairs(rows: &[SnapshotRow], period: [f64; 2]) -> (Vec<(usize, usize)>, f64) {
    let mut pairs = Vec::new();
    let mut max = 0.0f64;
    for i in 0..rows.len() {
        for j in i + 1..rows.len() {
            let delta = rows[i].radius + rows[j].radius
                - separation(&rows[i].position, &rows[j].position, period);
            if delta > 0.0 {
                pairs.push((i, j));
                max = max.max(delta);
            }
        }
    }
    (pairs, max)
}

/// The frames of a `trajectory.csv`, in time order.
fn frames(path: &Path) -> Vec<Vec<SnapshotRow>> {
    let mut out: Vec<Vec<SnapshotRow>> = Vec::new();
    for r in output::read_snapshot(path).unwrap() {
        match out.last_mut() {
            Some(f) if f[0].time == r.time => f.push(r),
            _ => out.push(vec![r]),
        }
    }
    out
}

/// A column of `log.csv`, one value per line.
fn log_column(path: &Path, name: &str) -> Vec<f64> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let c = lines
        .next()
        .unwrap()
        .split(',')
        .position(|h| h == name)
        .unwrap();
    lines
        .map(|l| l.split(',').nth(c).unwrap().parse().unwrap())
        .collect()
}

/// The restarted bed stays at rest, where the snapshot left it.
///
/// - No particle moves by 1 % of the smallest diameter: a particle leaving its pocket moves a
///   good fraction of a diameter, an exploding bed many. What the restart does move is bounded
///   by the springs: friction re-mobilises by stretching the tangential springs again (μF/k_t, a
///   few nm here), and a sphere resting on two contacts, which only friction and rolling
///   resistance keep from turning about the line through them, turns until those springs carry
///   it again, keeping both contacts (1.6e-7 m in the LAMMPS bed, 0.4 % of d_min).
/// - The median displacement stays below the snapshot's largest overlap: the bulk stays in place.
/// - No particle is faster than a free fall through that 1 % (sqrt(2 g 0.01 d_min), ~3 mm/s):
///   the creep releases no more energy than that.
/// - No particle sinks into the plane by 1 % of its radius: that Hertz overlap needs ~10³
///   particle weights on one contact, and the bed is ~7 layers deep.
/// - The number of pair contacts stays within 5 % of the start: the contact network persists.
///
/// The bounds tell a bed at rest from one that is not: the rakedem bed restarted with radii
/// 0.1 % larger (overlaps ~3 times the settled ones) moves particles by 2.4e-5 m at 1.8e-2 m/s
/// and loses half its contacts.
fn assert_stays_settled(
    start: &[SnapshotRow],
    frames: &[Vec<SnapshotRow>],
    log: &Path,
    delta_max: f64,
) {
    let period = [5.0e-4, 5.0e-4];
    let d_min = start
        .iter()
        .map(|r| 2.0 * r.radius)
        .fold(f64::INFINITY, f64::min);
    let (disp_max, v_max) = (0.01 * d_min, (2.0 * G * 0.01 * d_min).sqrt());
    let mut worst = (0.0f64, 0.0f64);
    for f in frames {
        assert_eq!(
            f.len(),
            start.len(),
            "particles were lost at t = {}",
            f[0].time
        );
        let mut disp: Vec<f64> = f
            .iter()
            .zip(start)
            .map(|(r, s)| separation(&r.position, &s.position, period))
            .collect();
        for (r, &d) in f.iter().zip(&disp) {
            let v = r.velocity.iter().map(|x| x * x).sum::<f64>().sqrt();
            assert!(
                d < disp_max,
                "t = {}: particle {} moved {d:.3e} m (bound {disp_max:.3e} m)",
                r.time,
                r.id
            );
            assert!(
                v < v_max,
                "t = {}: particle {} at {v:.3e} m/s (bound {v_max:.3e} m/s)",
                r.time,
                r.id
            );
            assert!(
                r.position[2] - r.radius > -0.01 * r.radius,
                "t = {}: particle {} sank into the plane to z = {:e} m",
                r.time,
                r.id,
                r.position[2]
            );
            worst.1 = worst.1.max(v);
        }
        disp.sort_by(f64::total_cmp);
        let median = disp[disp.len() / 2];
        assert!(
            median < delta_max,
            "t = {}: median displacement {median:.3e} m above the largest overlap {delta_max:.3e} m",
            f[0].time
        );
        worst.0 = worst.0.max(*disp.last().unwrap());
    }
    let contacts = log_column(log, "pair_contacts");
    for c in &contacts {
        assert!(
            (c - contacts[0]).abs() <= 0.05 * contacts[0],
            "pair contacts went from {} to {c}",
            contacts[0]
        );
    }
    eprintln!(
        "restart: largest displacement {:.3e} m (bound {disp_max:.3e}), largest speed {:.3e} m/s \
         (bound {v_max:.3e}), pair contacts {:?}",
        worst.0,
        worst.1,
        (contacts[0], contacts.last().unwrap())
    );
}

/// The engine's contacts at the start are exactly the overlapping pairs, and the plane's are
/// exactly the particles below z = r.
fn assert_contacts_are_the_overlaps(sc: &Scenario, rows: &[SnapshotRow]) -> f64 {
    let sim = Simulation::new(sc.spec.clone()).unwrap();
    let (pairs, delta_max) = overlapping_pairs(rows, [5.0e-4, 5.0e-4]);
    let mut got = sim.contact_pairs();
    got.sort();
    assert!(!pairs.is_empty());
    assert_eq!(
        got, pairs,
        "the start's contacts are not the overlapping pairs"
    );
    let below = rows.iter().filter(|r| r.position[2] < r.radius).count();
    assert_eq!(sim.contact_counts().1, below);
    delta_max
}

/// Copies the restart fixture beside the snapshot in `dir`, checks that its start is the
/// snapshot (material 1) with exactly the overlapping pairs as contacts, and runs it: the output
/// directory, the trajectory's frames and the largest start overlap.
fn restart_from(
    dir: &Path,
    fixture_name: &str,
    rows: &[SnapshotRow],
    count: usize,
) -> (PathBuf, Vec<Vec<SnapshotRow>>, f64) {
    let restart = dir.join("restart.yaml");
    std::fs::copy(fixture(fixture_name), &restart).unwrap();
    let sc = load(&restart).unwrap();
    assert!(sc.spec.allow_initial_overlap);
    assert_spec_is_snapshot(&sc, rows, 1);
    let delta_max = assert_contacts_are_the_overlaps(&sc, rows);
    let out = dir.join("restart");
    let opts = OutputOptions {
        trajectory: true,
        dump: false,
        progress: false,
    };
    let (summary, _) = output::run_to_dir(sc, &out, opts, None).unwrap();
    assert_eq!((summary.remaining, summary.lost), (count, 0));
    let fr = frames(&out.join("trajectory.csv"));
    (out, fr, delta_max)
}

#[test]
fn a_settled_final_csv_restarts_with_its_contacts_kept_and_is_refused_by_default() {
    let dir = tempfile::tempdir().unwrap();
    let quiet = OutputOptions {
        trajectory: false,
        dump: false,
        progress: false,
    };
    let settle = load(&fixture("snapshot/settle.yaml")).unwrap();
    output::run_to_dir(settle, &dir.path().join("settle"), quiet, None).unwrap();
    let csv = dir.path().join("settle/final.csv");
    let rows = output::read_snapshot(&csv).unwrap();
    assert_eq!(rows.len(), 400);
    let v_snap = rows
        .iter()
        .map(|r| r.velocity.iter().map(|x| x * x).sum::<f64>().sqrt())
        .fold(0.0, f64::max);
    assert!(v_snap < 1e-4, "the bed is not at rest: {v_snap} m/s");

    // keep: the restart file sits beside the settle directory and names `settle/final.csv`.
    // Materials are indexed in name order: steel 0, ti64 1.
    let (out, fr, delta_max) = restart_from(dir.path(), "snapshot/restart.yaml", &rows, 400);
    assert_eq!(fr.len(), 11);
    assert_eq!(fr[0].len(), rows.len());
    for (a, b) in fr[0].iter().zip(&rows) {
        assert_eq!((a.id, row_bits(a)), (b.id, row_bits(b)));
    }
    assert_stays_settled(&rows, &fr, &out.join("log.csv"), delta_max);

    // refuse (the default): the same file is an error that names the key and the file.
    let restart = dir.path().join("restart.yaml");
    let text = std::fs::read_to_string(&restart).unwrap();
    let refused = dir.path().join("restart_refused.yaml");
    std::fs::write(&refused, text.replace("initial_overlap: keep\n", "")).unwrap();
    let e = load(&refused).unwrap_err();
    for want in [
        "particles[0].from: particles ",
        " overlap at the start",
        &csv.display().to_string(),
        "set `initial_overlap: keep` to start overlapping pairs as contacts",
    ] {
        assert!(e.contains(want), "`{e}` does not contain `{want}`");
    }
    // It is the engine's check: the engine, asked to refuse, names the same pair.
    let head = &e[..e.find(" overlap at the start").unwrap()];
    let pair = &head[head.rfind("particles ").unwrap()..];
    let mut spec = load(&restart).unwrap().spec;
    spec.allow_initial_overlap = false;
    let engine = match Simulation::new(spec) {
        Ok(_) => panic!("the engine accepted the overlapping start"),
        Err(e) => e.to_string(),
    };
    assert!(
        engine.contains(&format!("{pair} overlap at the start")),
        "{engine} vs {e}"
    );
    // `replicate sim` from another directory: the file is found beside the scenario.
    let o = Command::new(env!("CARGO_BIN_EXE_replicate"))
        .current_dir("/")
        .arg("sim")
        .arg(&refused)
        .arg("--out")
        .arg(dir.path().join("cli"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    for want in [
        refused.display().to_string(),
        csv.display().to_string(),
        "`initial_overlap: keep`".into(),
    ] {
        assert!(err.contains(&want), "`{err}` does not contain `{want}`");
    }
}

/// The last `ITEM: ATOMS` section of a LAMMPS dump, parsed here independently of the reader:
/// rows sorted by id.
fn last_dump_frame(path: &Path) -> Vec<SnapshotRow> {
    let text = std::fs::read_to_string(path).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    let at = lines
        .iter()
        .rposition(|l| l.starts_with("ITEM: ATOMS"))
        .unwrap();
    let n: usize = lines[lines[..at]
        .iter()
        .rposition(|l| *l == "ITEM: NUMBER OF ATOMS")
        .unwrap()
        + 1]
    .parse()
    .unwrap();
    let cols: Vec<&str> = lines[at].split_whitespace().skip(2).collect();
    let c = |name: &str| cols.iter().position(|x| *x == name).unwrap();
    let mut rows: Vec<SnapshotRow> = lines[at + 1..at + 1 + n]
        .iter()
        .map(|l| {
            let f: Vec<&str> = l.split_whitespace().collect();
            let v = |name: &str| f[c(name)].parse::<f64>().unwrap();
            SnapshotRow {
                time: f64::NAN,
                id: f[c("id")].parse().unwrap(),
                position: [v("x"), v("y"), v("z")],
                velocity: [v("vx"), v("vy"), v("vz")],
                angular_velocity: [v("omegax"), v("omegay"), v("omegaz")],
                radius: v("radius"),
            }
        })
        .collect();
    rows.sort_by_key(|r| r.id);
    rows
}

/// `replicate bench --settled-by lammps` (issue #12 item 4): LAMMPS settles the benchmark's
/// poured lattice (tests/lammps/bench_settle_bed.in), and both engines start the pushed bed
/// from that dump, rakedem through the snapshot reader with the overlaps kept. The bed met the
/// settling rule (translational kinetic energy below 1e-15 J per particle, Ti-6Al-4V's 4430
/// kg/m³), every particle is in the box, and the two engines count the same contacts at the
/// start within 5 %:
/// rakedem counts after a 50-step warm-up in which a particle at the bed's speeds (mm/s) moves
/// by ~1e-10 m, against overlaps of ~1e-8 m, so only a contact at the edge can change.
#[test]
fn the_benchmark_starts_both_engines_from_a_bed_settled_by_lammps() {
    if !lmp_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_replicate"))
        .args([
            "bench",
            "--sizes",
            "300",
            "--threads",
            "1",
            "--steps",
            "200",
            "--lammps",
            "--settled-by",
            "lammps",
            "--dir",
        ])
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let bed = last_dump_frame(&dir.path().join("bed-300-lammps.lammpstrj"));
    assert_eq!(bed.len(), 300);
    let kinetic: f64 = bed
        .iter()
        .map(|r| {
            let m = 4430.0 * 4.0 / 3.0 * std::f64::consts::PI * r.radius.powi(3);
            0.5 * m * r.velocity.iter().map(|c| c * c).sum::<f64>()
        })
        .sum();
    assert!(kinetic < 1e-15 * 300.0, "not settled: {kinetic} J");
    for r in &bed {
        assert!(
            r.position[2] - r.radius > -0.01 * r.radius,
            "particle {} below the floor",
            r.id
        );
        assert!(
            r.position[0] > 0.0 && r.position[0] < 4.0e-4,
            "particle {} out of the box",
            r.id
        );
    }
    let ms: Vec<serde_json::Value> =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("results.json")).unwrap())
            .unwrap();
    assert_eq!(ms.len(), 2);
    let contacts = |engine: &str| {
        let m = ms.iter().find(|m| m["engine"] == engine).unwrap();
        assert_eq!(m["bed"], "bed-300-lammps.lammpstrj");
        assert_eq!(m["particles"], 300);
        m["contacts_per_particle"].as_f64().unwrap()
    };
    let (ours, theirs) = (contacts("rakedem"), contacts("lammps"));
    assert!(
        theirs > 1.0,
        "a settled cohesive bed has contacts: {theirs}"
    );
    assert!(
        (ours - theirs).abs() <= 0.05 * theirs,
        "contacts per particle: rakedem {ours}, LAMMPS {theirs}"
    );
}

#[test]
fn a_bed_settled_by_lammps_restarts_with_its_contacts_kept() {
    if !lmp_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    std::fs::copy(
        Path::new(ROOT).join("tests/lammps/settle_bed.in"),
        dir.path().join("settle_bed.in"),
    )
    .unwrap();
    let st = Command::new("lmp")
        .current_dir(dir.path())
        .args([
            "-in",
            "settle_bed.in",
            "-log",
            "log.lammps",
            "-screen",
            "none",
        ])
        .status()
        .unwrap();
    assert!(
        st.success(),
        "lmp failed; see {}",
        dir.path().join("log.lammps").display()
    );
    let dump = dir.path().join("bed.lammpstrj");
    let text = std::fs::read_to_string(&dump).unwrap();
    assert_eq!(
        text.matches("ITEM: TIMESTEP").count(),
        4,
        "frames at 0, 10, 20, 30 ms"
    );
    let rows = last_dump_frame(&dump);
    assert_eq!(rows.len(), 324);
    let d_min = rows
        .iter()
        .map(|r| 2.0 * r.radius)
        .fold(f64::INFINITY, f64::min);
    let v_snap = rows
        .iter()
        .map(|r| r.velocity.iter().map(|x| x * x).sum::<f64>().sqrt())
        .fold(0.0, f64::max);
    // At rest: below 1 % of the speed of a fall through one diameter.
    assert!(
        v_snap < 0.01 * (2.0 * G * d_min).sqrt(),
        "LAMMPS' bed is not at rest: {v_snap} m/s"
    );

    // Materials in name order: plate 0, ti64 1.
    let (out, fr, delta_max) = restart_from(dir.path(), "snapshot/lammps_restart.yaml", &rows, 324);
    for (a, b) in fr[0].iter().zip(&rows) {
        assert_eq!(row_bits(a), row_bits(b), "LAMMPS id {}", b.id);
    }
    assert_stays_settled(&rows, &fr, &out.join("log.csv"), delta_max);
}

#[test]
fn the_last_frame_of_a_dump_in_id_order_between_explicit_and_generated_particles() {
    let path = fixture("good/from_snapshot.yaml");
    let sc = load(&path).unwrap();
    let p = &sc.spec.particles;
    assert_eq!(p.len(), 1 + 4 + 20);
    assert!(!sc.spec.allow_initial_overlap, "refuse is the default");
    // 0: the explicit ti64 particle (materials in name order: steel 0, ti64 1).
    assert_eq!((p[0].material, p[0].radius), (1, 3.0e-5));
    assert_eq!(bits(p[0].position.into()), bits([4.0e-4, 4.0e-4, 3.0e-5]));
    // 1-4: the second frame's ids 1, 2, 3, 4 (written 3, 1, 4, 2), in steel; the file's 17-digit
    // numbers are written here in their shortest form (the same f64).
    type State = ([f64; 3], [f64; 3], [f64; 3], f64);
    let want: [State; 4] = [
        ([2.0e-04, 1.0e-04, 2.5e-05], [0.0; 3], [0.0; 3], 2.5e-05),
        (
            [1.0e-04, 9.9e-05, 3.0e-05],
            [0.0, 2.0e-04, -1.0e-04],
            [0.0, 0.0, -3.25],
            3.0e-05,
        ),
        (
            [1.0123456789012345e-04, 2.0e-04, 3.5000000000000004e-05],
            [1.25e-03, 0.0, -2.5e-04],
            [0.0, 41.5, 0.0],
            3.5e-05,
        ),
        (
            [2.1e-04, 2.1e-04, 3.2e-05],
            [-3.0e-03, 1.0e-03, 0.0],
            [-12.0, 3.0, 7.5],
            3.0e-05,
        ),
    ];
    for (k, (x, v, w, r)) in want.iter().enumerate() {
        let q = &p[1 + k];
        assert_eq!(q.material, 0);
        assert_eq!(
            state_bits(
                &q.position.into(),
                &q.velocity.into(),
                &q.angular_velocity.into(),
                q.radius
            ),
            state_bits(x, v, w, *r),
            "dump id {}",
            k + 1
        );
    }
    // 5-24: the generated block, as it is generated alone.
    let mut alone = scenario::parse(&std::fs::read_to_string(&path).unwrap()).unwrap();
    alone.particles.retain(|e| e.generate.is_some());
    let alone = alone.to_spec_for(&path).unwrap().spec.particles;
    assert_eq!(&p[5..], &alone[..]);
}

#[test]
fn scaled_positions_and_a_diameter_column() {
    let sc = load(&fixture("snapshot/scaled.yaml")).unwrap();
    let p = &sc.spec.particles;
    // The last frame's ids 5, 7, 9; positions lo + s·(hi − lo) with that frame's box.
    let (lx, lz) = (5.0e-4 - 0.0, 9.0e-4 - -1.0e-4);
    let at = |xs: f64, ys: f64, zs: f64| [0.0 + xs * lx, 0.0 + ys * lx, -1.0e-4 + zs * lz];
    let want = [
        (at(0.25, 0.5, 0.135), [0.0; 3], 0.5 * 7.0e-05),
        (at(0.75, 0.5, 0.13), [0.0, 0.0, -1.0e-03], 0.5 * 6.0e-05),
        (at(0.5, 0.8, 0.13), [2.0e-03, 0.0, 0.0], 0.5 * 5.0e-05),
    ];
    assert_eq!(p.len(), want.len());
    for (q, (x, v, r)) in p.iter().zip(want) {
        assert_eq!(
            state_bits(
                &q.position.into(),
                &q.velocity.into(),
                &q.angular_velocity.into(),
                q.radius
            ),
            state_bits(&x, &v, &[0.0; 3], r)
        );
    }
    let mut sim = Simulation::new(sc.spec).unwrap();
    sim.run_while(|s| s.steps() < 200).unwrap();
}

/// A scenario in `dir` with the given `particles:` entries and extra top-level lines.
fn scenario_with(dir: &Path, name: &str, particles: &str, extra: &str) -> PathBuf {
    let text = format!(
        "materials:
  ti64:  {{density: 4430.0, youngs_modulus: 1.0e7, poisson_ratio: 0.34, restitution: 0.5,
          friction: 0.5, rolling_friction: 0.0, surface_energy: 1.0e-4}}
  steel: {{density: 7900.0, youngs_modulus: 1.0e7, poisson_ratio: 0.30, restitution: 0.5,
          friction: 0.5, rolling_friction: 0.0, surface_energy: 1.0e-4}}
gravity: [0.0, 0.0, -9.81]
domain: {{min: [0.0, 0.0, 0.0], max: [5.0e-4, 5.0e-4, 1.0e-3], periodic: [true, true, false]}}
particles:
{particles}
walls:
  - {{plane: {{point: [0.0, 0.0, 0.0], normal: [0.0, 0.0, 1.0]}}, material: steel}}
time_step: auto
duration: 1.0e-3
output_interval: 1.0e-4
{extra}"
    );
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

/// A `final.csv`-style file in `dir` with the given rows.
fn csv(dir: &Path, name: &str, rows: &[&str]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(
        &p,
        format!("{}\n{}\n", output::SNAPSHOT_HEADER, rows.join("\n")),
    )
    .unwrap();
    p
}

#[test]
fn periodic_positions_are_wrapped_and_others_kept() {
    let dir = tempfile::tempdir().unwrap();
    csv(
        dir.path(),
        "bed.csv",
        &[
            "0e0,0,5.5e-4,-1.0e-4,3.0e-5,0,0,0,0,0,0,3.0e-5",
            "0e0,1,2.5e-4,2.5e-4,3.0e-5,0,0,0,0,0,0,3.0e-5",
        ],
    );
    let sc = load(&scenario_with(
        dir.path(),
        "s.yaml",
        "  - from: {file: bed.csv, material: ti64}",
        "",
    ))
    .unwrap();
    let p = &sc.spec.particles;
    // Unwrapped coordinates (LAMMPS `xu yu`) are put back into the periodic box.
    assert_eq!(p[0].position.x, (5.5e-4f64).rem_euclid(5.0e-4));
    assert_eq!(p[0].position.y, (-1.0e-4f64).rem_euclid(5.0e-4));
    assert_eq!(bits(p[1].position.into()), bits([2.5e-4, 2.5e-4, 3.0e-5]));
}

#[test]
fn bad_snapshot_inputs_name_what_to_change() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::create_dir(d.join("beds")).unwrap();
    let good = "0e0,0,1.0e-4,1.0e-4,3.0e-5,0,0,0,0,0,0,3.0e-5";
    let far = "0e0,1,3.0e-4,1.0e-4,3.0e-5,0,0,0,0,0,0,3.0e-5";
    let bad_number = csv(
        &d.join("beds"),
        "bad_number.csv",
        &[good, "0e0,1,3.0e-4,1.0e-4,3.0e-5,0,0.0.1,0,0,0,0,3.0e-5"],
    );
    csv(d, "ok.csv", &[good, far]);
    csv(
        d,
        "dup.csv",
        &[good, far, "0e0,1,3.0e-4,3.0e-4,3.0e-5,0,0,0,0,0,0,3.0e-5"],
    );
    csv(
        d,
        "outside.csv",
        &["0e0,0,1.0e-4,1.0e-4,2.0e-3,0,0,0,0,0,0,3.0e-5"],
    );
    csv(
        d,
        "zero_radius.csv",
        &["0e0,0,1.0e-4,1.0e-4,3.0e-5,0,0,0,0,0,0,0"],
    );
    csv(
        d,
        "nan.csv",
        &["0e0,0,NaN,1.0e-4,3.0e-5,0,0,0,0,0,0,3.0e-5"],
    );
    std::fs::write(
        d.join("empty.csv"),
        format!("{}\n", output::SNAPSHOT_HEADER),
    )
    .unwrap();
    // Two spheres of diameter 60 um touching, written with the diameter in the radius column.
    csv(
        d,
        "diameters.csv",
        &[
            "0e0,0,1.0e-4,1.0e-4,6.0e-5,0,0,0,0,0,0,6.0e-5",
            "0e0,1,1.6e-4,1.0e-4,6.0e-5,0,0,0,0,0,0,6.0e-5",
        ],
    );
    let from = |f: &str, m: &str| format!("  - from: {{file: {f}, material: {m}}}");
    let generate =
        "    generate: {material: ti64, count: 2, diameter: {distribution: fixed, value: 6.0e-5},
      region: {min: [0.0, 0.0, 2.0e-4], max: [5.0e-4, 5.0e-4, 4.0e-4]}, seed: 1}";
    let cases: Vec<(&str, String, &str, Vec<String>)> = vec![
        (
            "missing.yaml",
            from("beds/none.csv", "ti64"),
            "",
            vec![
                "particles[0].from.file: reading ".into(),
                d.join("beds/none.csv").display().to_string(),
                format!("(`beds/none.csv` is relative to the scenario file's directory, {})", d.display()),
            ],
        ),
        (
            "bad_number.yaml",
            from("beds/bad_number.csv", "ti64"),
            "",
            vec![
                "particles[0].from.file: ".into(),
                format!("{}: line 3: column `vy`: `0.0.1` is not a number", bad_number.display()),
            ],
        ),
        (
            "unknown_material.yaml",
            from("ok.csv", "ti46"),
            "",
            vec!["particles[0].from.material: unknown material `ti46`; defined: steel, ti64".into()],
        ),
        (
            "from_and_generate.yaml",
            format!("{}\n{generate}", from("ok.csv", "ti64")),
            "",
            vec![
                "particles[0]: has `generate` and `from`; an entry is exactly one of: an explicit \
                 particle (material, radius, position, velocity, angular_velocity), `generate` or \
                 `from`"
                    .into(),
            ],
        ),
        (
            "explicit_and_from.yaml",
            format!("{}\n    radius: 3.0e-5", from("ok.csv", "ti64")),
            "",
            vec!["particles[0]: has explicit particle fields and `from`".into()],
        ),
        (
            "second_entry.yaml",
            format!(
                "  - {{material: ti64, radius: 3.0e-5, position: [4.0e-4, 4.0e-4, 3.0e-5]}}\n{}",
                from("dup.csv", "ti64")
            ),
            "",
            vec![
                format!("particles[1].from.file: {}: id 1: appears more than once", d.join("dup.csv").display()),
                "use `final.csv`".into(),
            ],
        ),
        (
            "outside.yaml",
            from("outside.csv", "ti64"),
            "",
            vec![
                "particles[0].from.file: ".into(),
                "id 0: z = 2e-3 m lies outside the domain [0e0, 1e-3] m: widen `domain`".into(),
            ],
        ),
        (
            "zero_radius.yaml",
            from("zero_radius.csv", "ti64"),
            "",
            vec!["id 0: radius 0 m must be positive".into()],
        ),
        ("nan.yaml", from("nan.csv", "ti64"), "", vec!["id 0: position x = NaN is not finite".into()]),
        (
            "empty.yaml",
            from("empty.csv", "ti64"),
            "",
            vec![format!("{} holds no particles", d.join("empty.csv").display())],
        ),
        (
            "diameters_keep.yaml",
            from("diameters.csv", "ti64"),
            "initial_overlap: keep\n",
            vec![
                "particles[0].from: particles 0 and 1 start overlapping by 1.000 of the smaller radius".into(),
                "beyond `max_overlap_fraction` (0.2)".into(),
                "whether its size column is a radius or a diameter".into(),
            ],
        ),
        (
            "diameters_refuse.yaml",
            from("diameters.csv", "ti64"),
            "",
            vec![
                "particles 0 and 1 overlap at the start".into(),
                "so `initial_overlap: keep` cannot start it either".into(),
            ],
        ),
        (
            "bad_mode.yaml",
            from("ok.csv", "ti64"),
            "initial_overlap: maybe\n",
            vec!["initial_overlap: unknown variant `maybe`, expected `refuse` or `keep`".into()],
        ),
    ];
    for (name, particles, extra, wants) in cases {
        let path = scenario_with(d, name, &particles, extra);
        let e = match load(&path) {
            Ok(_) => panic!("{name} was accepted"),
            Err(e) => e,
        };
        for want in wants {
            assert!(e.contains(&want), "{name}: `{e}` does not contain `{want}`");
        }
    }
    // The good file of the same set loads (the cases fail for their own reason).
    load(&scenario_with(d, "ok.yaml", &from("ok.csv", "ti64"), "")).unwrap();
}

//! Discovery on concealed data at `ci` scale (tests/fixtures/pipeline/discovery.yaml, raking
//! observables of tests/fixtures/discovery/design_rake.yaml): `replicate conceal` plants each
//! available catalog mechanism once, and nothing once, in a truth model run with other seeds
//! and another time step plus measurement noise; `replicate discover`, which never reads
//! truth.yaml, must name the planted mechanism and say "nothing_missing" for the null.
//!
//! What this test does not assert, because it does not hold yet (DISCOVERY.md has the scoring
//! run): that the fitted strength's interval covers the truth (27 % coverage in the scoring
//! run: without angle-of-repose recordings the surface energy and the mechanism trade off, and
//! the fitted strengths are biased), and that `fines` is identified (a fines tail moves these
//! raking observables too little at this scale: 0 of 4 in the scoring run). `fines` is
//! therefore not among the cases here; rolling resistance at 0.2 and wall roughness at 0.7 were
//! named for both scoring seeds, and nulls were never called `found` (0 of 6). `clumps` is
//! neither planted nor a candidate here (the scoring run has it in both roles): at this
//! design's 106–150 µm / 150 µm gap condition a host with a satellite is longer than the gap,
//! its design runs there jam under the rigid blade, and its 18 design runs (the satellites
//! halve the time step) more than double the test's time: 272 s with it in a clean-clone CI
//! run, 123 s without it on the same machine.
//!
//! All four discoveries share their simulations (same conditions, seeds and design points), so
//! the store runs them once.

use std::path::Path;
use std::process::Command;

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

/// The candidates tried here: the catalog without `clumps` (see the module doc).
const CANDIDATES: &str = "rolling_resistance,wall_friction,fines";

fn replicate(args: &[&str], results: &Path) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_replicate"))
        .args(args)
        .args([
            "--pipeline",
            &format!("{ROOT}/tests/fixtures/pipeline/discovery.yaml"),
            "--profile",
            "ci",
            "--results",
        ])
        .arg(results)
        .output()
        .unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        out.status.success(),
        "replicate {}:\n{text}",
        args.join(" ")
    );
    text
}

#[test]
fn discover_names_each_concealed_mechanism_and_nothing_for_the_null() {
    let dir = tempfile::tempdir().unwrap();
    let results = dir.path().join("results");
    let design = format!("{ROOT}/tests/fixtures/discovery/design_rake.yaml");
    let with_profile = format!("{ROOT}/tests/fixtures/discovery/design_profile.yaml");
    // (case, mechanism, strength, seed, verdict, design). The profile case records the same runs
    // as the first plus the bed's height profile (a curve): nothing new is simulated.
    let cases = [
        (
            "rolling_resistance",
            "rolling_resistance",
            "0.2",
            "1",
            "found",
            &design,
        ),
        (
            "wall_friction",
            "wall_friction",
            "0.7",
            "2",
            "found",
            &design,
        ),
        ("none", "none", "0", "4", "nothing_missing", &design),
        (
            "profile",
            "rolling_resistance",
            "0.2",
            "1",
            "found",
            &with_profile,
        ),
    ];
    for (name, mechanism, strength, seed, verdict, design) in cases {
        let case = dir.path().join(name);
        let c = case.to_str().unwrap();
        replicate(
            &[
                "conceal",
                "--mechanism",
                mechanism,
                "--strength",
                strength,
                "--seed",
                seed,
                "--out",
                c,
                "--gamma",
                "1e-4",
                "--design",
                design,
            ],
            &results,
        );
        // The recordings say nothing about the mechanism.
        let rec = std::fs::read_to_string(case.join("recordings.yaml")).unwrap();
        for name in ["rolling", "wall_friction", "fines", "truth model"] {
            assert!(!rec.contains(name), "recordings.yaml mentions `{name}`");
        }
        // Discovery works on a copy without the truth beside it.
        let blind = dir.path().join(format!("blind-{name}"));
        std::fs::create_dir_all(&blind).unwrap();
        std::fs::copy(case.join("recordings.yaml"), blind.join("recordings.yaml")).unwrap();
        let report_dir = blind.join("report");
        replicate(
            &[
                "discover",
                blind.join("recordings.yaml").to_str().unwrap(),
                "--out",
                report_dir.to_str().unwrap(),
                "--gamma",
                "1e-4",
                "--candidates",
                CANDIDATES,
            ],
            &results,
        );
        let report: serde_json::Value =
            serde_json::from_slice(&std::fs::read(report_dir.join("report.json")).unwrap())
                .unwrap();
        assert_eq!(report["verdict"], verdict, "{mechanism}: {report:#}");
        if verdict == "found" {
            assert_eq!(report["mechanism"], mechanism, "{mechanism}: {report:#}");
            assert!(report["parameters"]["surface_energy"]["value"].is_number());
        }
        // The ranked table: every candidate with its misfit before and after, held-out error
        // and criterion; the fit never makes a nested candidate worse than γ alone.
        let cands = report["candidates"].as_array().unwrap();
        assert_eq!(cands.len(), 3);
        for c in cands {
            for k in [
                "name",
                "misfit_before",
                "misfit_after",
                "heldout_error",
                "criterion",
            ] {
                assert!(!c[k].is_null(), "candidate without `{k}`: {c}");
            }
            assert!(c["delta_chi2"].as_f64().unwrap() >= -1e-9, "{c}");
        }
        assert!(report_dir.join("report.md").exists() && report_dir.join("fit.svg").exists());
        if name == "profile" {
            // The curve is recorded point by point, located as a whole curve and fitted point
            // by point: 9 scalars + 5 profile points.
            assert!(
                rec.contains("height_profile") && rec.contains("curve"),
                "{rec}"
            );
            assert_eq!(report["observations"], 14, "{report:#}");
            let pattern = report["pattern"].to_string();
            assert!(pattern.contains("rake-45-75-profile"), "{pattern}");
        }
    }
    // Same seed, same bytes: a second conceal (its runs now come from the store) and a second
    // discover write identical files.
    let again = dir.path().join("again");
    replicate(
        &[
            "conceal",
            "--mechanism",
            "rolling_resistance",
            "--strength",
            "0.2",
            "--seed",
            "1",
            "--out",
            again.to_str().unwrap(),
            "--gamma",
            "1e-4",
            "--design",
            &design,
        ],
        &results,
    );
    let a = std::fs::read(again.join("recordings.yaml")).unwrap();
    let b = std::fs::read(dir.path().join("rolling_resistance/recordings.yaml")).unwrap();
    assert!(a == b, "conceal is not reproducible");
    let r2 = again.join("report");
    replicate(
        &[
            "discover",
            dir.path()
                .join("blind-rolling_resistance/recordings.yaml")
                .to_str()
                .unwrap(),
            "--out",
            r2.to_str().unwrap(),
            "--gamma",
            "1e-4",
            "--candidates",
            CANDIDATES,
        ],
        &results,
    );
    assert!(
        std::fs::read(r2.join("report.json")).unwrap()
            == std::fs::read(
                dir.path()
                    .join("blind-rolling_resistance/report/report.json"),
            )
            .unwrap(),
        "discover is not reproducible"
    );
}

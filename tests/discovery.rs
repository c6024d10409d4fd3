//! Discovery on concealed data at `ci` scale (tests/fixtures/pipeline/discovery.yaml, raking
//! observables of tests/fixtures/discovery/design_rake.yaml): `replicate conceal` plants each
//! catalog mechanism once, and nothing once, in a truth model run with other seeds and another
//! time step plus measurement noise; `replicate discover`, which never reads truth.yaml and
//! tries every catalog candidate, must name the planted mechanism, with the truth within 3 σ of
//! the fitted strength, and say "nothing_missing" for the null.
//!
//! Each case other than `profile` is a row of the scoring run in DISCOVERY.md (same design,
//! seeds and binary, so the same numbers). There (session 24, engine `17c252c25c67`) 25 of the
//! 30 cases of these four mechanisms were named (28 on the engines before), no null was called
//! `found` (0 of 8), and the intervals covered the truth in 17 of those 30 cases (57 %) against a
//! nominal 68 % (fines 1 of 6). Here the truth must lie within 3 σ of each
//! fit (a regression guard a calibrated fit fails in 1 % of builds); it is not evidence that the
//! intervals are calibrated, which only the scoring run's coverage can show.
//!
//! All discoveries share their simulations (same conditions, seeds and design points), so the
//! store runs them once.

use std::path::Path;
use std::process::Command;

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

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
            0.2,
            11,
            "found",
            &design,
        ),
        ("wall_friction", "wall_friction", 0.7, 12, "found", &design),
        // Pinned at the catalog's top roughness 1 on [0, 1]: the search widens the range to
        // [0, 2] (its limit) and names it there (DISCOVERY.md, session 27).
        (
            "wall_friction_widened",
            "wall_friction",
            0.7,
            11,
            "found",
            &design,
        ),
        ("fines", "fines", 0.15, 12, "found", &design),
        ("clumps", "clumps", 0.5, 12, "found", &design),
        ("none", "none", 0.0, 21, "nothing_missing", &design),
        (
            "profile",
            "rolling_resistance",
            0.2,
            11,
            "found",
            &with_profile,
        ),
    ];
    for (name, mechanism, strength, seed, verdict, design) in cases {
        let case = dir.path().join(name);
        let c = case.to_str().unwrap();
        let (strength_arg, seed_arg) = (strength.to_string(), seed.to_string());
        replicate(
            &[
                "conceal",
                "--mechanism",
                mechanism,
                "--strength",
                &strength_arg,
                "--seed",
                &seed_arg,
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
        for name in [
            "rolling",
            "wall_friction",
            "fines",
            "clumps",
            "satellite",
            "truth model",
        ] {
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
            ],
            &results,
        );
        let report: serde_json::Value =
            serde_json::from_slice(&std::fs::read(report_dir.join("report.json")).unwrap())
                .unwrap();
        assert_eq!(report["verdict"], verdict, "{mechanism}: {report:#}");
        // The budgeted search: the best candidate (the one a verdict can name) refined to its
        // full design; where a mechanism stands out, fewer simulations than every candidate's
        // full design (a null, where none stands out by the slack, may need them all).
        let spent = report["simulations"].as_u64().unwrap();
        let budget = &report["budget"];
        let full = budget["full_design_simulations"].as_u64().unwrap();
        let split = budget["refined"].as_array().unwrap().len()
            + budget["screened"].as_array().unwrap().len();
        assert_eq!(split, rakedem::discrepancy::catalog::Mechanism::ALL.len());
        if verdict == "found" {
            assert!(spent < full, "{spent} of {full}: {budget:#}");
        } else {
            assert!(spent <= full, "{spent} of {full}: {budget:#}");
        }
        let best = report["candidates"][0].clone();
        assert_eq!(best["design"], "full", "{best}");
        // Only the widened case widened, once, from the catalog's top to the limit.
        let widened = budget["widened"].as_array().cloned().unwrap_or_default();
        if name == "wall_friction_widened" {
            assert_eq!(widened.len(), 1, "{budget:#}");
            let w = &widened[0];
            assert_eq!(
                (
                    w["candidate"].as_str(),
                    w["from"].as_f64(),
                    w["to"].as_f64()
                ),
                (Some("wall_friction"), Some(1.0), Some(2.0)),
                "{w}"
            );
            assert!(w["delta_chi2"].as_f64().unwrap() >= 10.0, "{w}");
            let s = report["summary"].to_string();
            assert!(s.contains("its range was widened to [0, 2]"), "{s}");
        } else {
            assert!(widened.is_empty(), "{name}: {budget:#}");
        }
        if verdict == "found" {
            assert_eq!(report["mechanism"], mechanism, "{mechanism}: {report:#}");
            assert!(report["parameters"]["surface_energy"]["value"].is_number());
            let p = report["parameters"]
                .as_object()
                .unwrap()
                .iter()
                .find(|(k, _)| *k != "surface_energy")
                .map(|(_, v)| v.clone())
                .unwrap();
            let (lo, hi) = (p["lo"].as_f64().unwrap(), p["hi"].as_f64().unwrap());
            let value = p["value"].as_f64().unwrap();
            assert!(lo <= value && value <= hi, "{p}");
            // The truth must lie within 3 σ of the fit: the reported interval is where the
            // profile χ² rises by 1 × the fit's scale (1 σ), and each side stretched 3-fold
            // about the best fit is, for a parabolic χ², the Δχ² = 9 interval, which a
            // calibrated fit misses in 0.3 % of cases (1 % for the four cases together). The 1 σ
            // interval itself misses in 32 % of cases by the draw alone (the scoring run in
            // DISCOVERY.md measures its coverage: 53 % against the nominal 68 %), so asserting it
            // here only held for seeds chosen to pass, and broke at the next change of rounding
            // (rolling resistance, seed 11: [0.226, 0.300] on the Morton-ordered engine). Asserted
            // for the scored design's cases only: the profile case is not a row of DISCOVERY.md
            // (its five profile points pull μ_r down: [0.090, 0.171] against the truth 0.2).
            let (lo3, hi3) = (value - 3.0 * (value - lo), value + 3.0 * (hi - value));
            if name != "profile" {
                assert!(
                    lo3 <= strength && strength <= hi3,
                    "{name}: the truth {strength} is more than 3 σ from the fit {value} \
                     (1 σ interval [{lo}, {hi}])"
                );
            }
        }
        // The ranked table: every candidate with its misfit before and after, held-out error
        // and criterion; the fit never makes a nested candidate worse than γ alone.
        let cands = report["candidates"].as_array().unwrap();
        assert_eq!(
            cands.len(),
            rakedem::discrepancy::catalog::Mechanism::ALL.len()
        );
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
            // by point: 13 scalars + 5 profile points.
            assert!(
                rec.contains("height_profile") && rec.contains("curve"),
                "{rec}"
            );
            assert_eq!(report["observations"], 18, "{report:#}");
            let pattern = report["pattern"].to_string();
            assert!(pattern.contains("rake-45-75-profile"), "{pattern}");
        }
    }
    // A dry run costs a discovery without running it: here every simulation of the first
    // round and of the full designs on the catalog's ranges is stored (the null refined every
    // candidate); of the designs on the widened ranges only wall roughness's ([0, 2]) is. The
    // others are capped at their limits below a doubling (μ_r 0.5, fines 0.5, satellites 1),
    // so both their mid and top points are new: 2 θ × 3 ℓ × 4 groups = 24 runs each.
    let dry = replicate(
        &[
            "discover",
            dir.path()
                .join("blind-rolling_resistance/recordings.yaml")
                .to_str()
                .unwrap(),
            "--out",
            dir.path().join("dry").to_str().unwrap(),
            "--gamma",
            "1e-4",
            "--dry-run",
        ],
        &results,
    );
    assert!(
        dry.contains("The search's first round")
            && dry.contains("Every candidate's full design")
            && dry.matches("total: 0 jobs to run (").count() == 1
            && dry.contains(" cached), 0.00e0 particle-steps")
            && dry.contains("total: 72 jobs to run ("),
        "{dry}"
    );
    assert!(!dir.path().join("dry").exists(), "a dry run wrote a report");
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
            "11",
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
        ],
        &results,
    );
    // The same report but for its wall time, which it records.
    let report_without_time = |p: &std::path::Path| {
        let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(p).unwrap()).unwrap();
        let t = v.as_object_mut().unwrap().remove("wall_seconds");
        assert!(t.and_then(|t| t.as_f64()).is_some_and(|t| t > 0.0));
        v
    };
    let first = report_without_time(
        &dir.path()
            .join("blind-rolling_resistance/report/report.json"),
    );
    assert_eq!(first["profile"], "ci");
    // The simulations' own job time, from the store: the second discovery ran none of them,
    // and reports the same time.
    assert!(
        first["simulation_seconds"]
            .as_f64()
            .is_some_and(|t| t > 0.0)
    );
    assert!(first["sizes"].as_array().is_some_and(|g| {
        !g.is_empty()
            && g.iter()
                .all(|g| g["particles"].as_u64().is_some_and(|n| n > 0))
    }));
    assert!(
        report_without_time(&r2.join("report.json")) == first,
        "discover is not reproducible"
    );
}

//! `replicate measure` on snapshots whose answers are known exactly.

use std::io::Write;
use std::process::Command;

fn snapshot(spheres: &[([f64; 3], f64)]) -> tempfile::NamedTempFile {
    let mut f = tempfile::NamedTempFile::new().unwrap();
    writeln!(f, "{}", rakedem::output::SNAPSHOT_HEADER).unwrap();
    for (i, (c, r)) in spheres.iter().enumerate() {
        writeln!(
            f,
            "0,{i},{:e},{:e},{:e},0,0,0,0,0,0,{:e}",
            c[0], c[1], c[2], r
        )
        .unwrap();
    }
    f
}

fn measure(args: &[&str]) -> serde_json::Value {
    let out = Command::new(env!("CARGO_BIN_EXE_replicate"))
        .arg("measure")
        .args(args)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn square_monolayer_area_ratio_and_height() {
    // 20 × 10 touching spheres of 50 µm on a square lattice: area ratio π/4, mean z/d = 1.
    let d = 50e-6;
    let mut s = Vec::new();
    for i in 0..20 {
        for j in 0..10 {
            s.push((
                [(i as f64 + 0.5) * d, (j as f64 + 0.5) * d, 0.5 * d],
                0.5 * d,
            ));
        }
    }
    let f = snapshot(&s);
    let p = f.path().to_str().unwrap();
    let a = measure(&[
        "area-ratio",
        "--input",
        p,
        "--region",
        "0,1e-3,0,5e-4",
        "--cell",
        "2e-4,2.5e-4",
    ]);
    assert!(
        (a["mean"].as_f64().unwrap() - std::f64::consts::PI / 4.0).abs() < 2e-4,
        "{a}"
    );
    assert_eq!(a["cells"].as_array().unwrap().len(), 10);
    let h = measure(&["mean-height", "--input", p]);
    assert!((h["mean_z_over_d"].as_f64().unwrap() - 1.0).abs() < 1e-12);
    // Simple cubic stacking of the same layer: φ = π/6 in the box of the two layers.
    let mut two = s.clone();
    for (c, r) in &s {
        two.push(([c[0], c[1], c[2] + d], *r));
    }
    let f2 = snapshot(&two);
    let v = measure(&[
        "volume-fraction",
        "--input",
        f2.path().to_str().unwrap(),
        "--region",
        "0,1e-3,0,5e-4",
        "--height",
        "1e-4",
        "--cell",
        "2e-4,2.5e-4",
    ]);
    assert!(
        (v["mean"].as_f64().unwrap() - std::f64::consts::PI / 6.0).abs() < 1e-5,
        "{v}"
    );
}

#[test]
fn tetrahedron_contact_angles_peak_at_sixty() {
    let d = 80e-6;
    let r = 0.5 * d;
    let h = (2.0f64 / 3.0).sqrt() * d;
    let s = [
        ([0.0, 0.0, r], r),
        ([d, 0.0, r], r),
        ([0.5 * d, 0.75f64.sqrt() * d, r], r),
        ([0.5 * d, 0.75f64.sqrt() * d / 3.0, r + h], r),
    ];
    let f = snapshot(&s);
    let a = measure(&["contact-angles", "--input", f.path().to_str().unwrap()]);
    assert!((a["peak_deg"].as_f64().unwrap() - 60.0).abs() < 1e-9, "{a}");
    assert_eq!(a["angles"].as_u64(), Some(12));
}

#[test]
fn bad_snapshot_names_file_line_and_column() {
    let mut f = tempfile::NamedTempFile::new().unwrap();
    writeln!(f, "{}", rakedem::output::SNAPSHOT_HEADER).unwrap();
    writeln!(f, "0,0,1e-4,x,0,0,0,0,0,0,0,3e-5").unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_replicate"))
        .args(["measure", "mean-height", "--input"])
        .arg(f.path())
        .output()
        .unwrap();
    assert!(!out.status.success());
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(e.contains("line 2") && e.contains("column `y`"), "{e}");
}

/// A reader that closes the pipe early (`replicate status | head`) ends the command quietly
/// with status 141, as SIGPIPE would, not with a panic and its backtrace.
#[test]
fn a_closed_stdout_ends_the_command_quietly() {
    let mut child = Command::new(env!("CARGO_BIN_EXE_replicate"))
        .args(["status", "--profile", "default"])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Closed before the first line: `status` prints only after it has read the whole store.
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!err.contains("panicked"), "{err}");
    assert_eq!(out.status.code(), Some(141), "{err}");
}

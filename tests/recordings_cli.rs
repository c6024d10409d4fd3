//! `replicate recordings FILE`: the shipped recordings files are valid; a bad one is refused with
//! a message naming the file, the observation and the key.

use std::process::Command;

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

fn recordings(file: &str) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_replicate"))
        .arg("recordings")
        .arg(format!("{ROOT}/{file}"))
        .output()
        .unwrap()
}

#[test]
fn shipped_recordings_are_valid_and_listed() {
    for (file, n) in [
        ("examples/recordings/paper-experiment.yaml", 3),
        ("examples/recordings/paper-table1.yaml", 11),
    ] {
        let o = recordings(file);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let out = String::from_utf8_lossy(&o.stdout);
        assert!(out.contains(&format!("{n} observations, valid")), "{out}");
        assert_eq!(
            out.lines()
                .filter(|l| l.contains("| angle_of_repose |"))
                .count(),
            n
        );
    }
}

#[test]
fn a_bad_recordings_file_names_file_observation_and_key() {
    let o = recordings("tests/fixtures/recordings/bad/box_on_repose.yaml");
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("box_on_repose.yaml") && err.contains("`r1`") && err.contains("setup.box"),
        "{err}"
    );
}

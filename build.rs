//! Computes the engine fingerprint: SHA-256 over the source of everything that determines a
//! job's output (the engine, the scenarios, the measurements). A change there changes every
//! cache key; a change elsewhere (figures, command line, docs) does not.
use sha2::{Digest, Sha256};
use std::path::Path;

fn collect(dir: &Path, out: &mut Vec<std::path::PathBuf>) {
    let mut entries: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            collect(&p, out);
        } else if p.extension().is_some_and(|e| e == "rs") {
            out.push(p);
        }
    }
}

fn main() {
    let mut files = Vec::new();
    for d in ["src/dem", "src/scenario", "src/analysis"] {
        println!("cargo:rerun-if-changed={d}");
        collect(Path::new(d), &mut files);
    }
    let mut h = Sha256::new();
    for f in &files {
        h.update(f.to_string_lossy().replace('\\', "/").as_bytes());
        h.update([0]);
        h.update(std::fs::read(f).unwrap());
        h.update([0]);
    }
    let hex: String = h.finalize().iter().map(|b| format!("{b:02x}")).collect();
    println!("cargo:rustc-env=RAKEDEM_ENGINE_FINGERPRINT={hex}");
}

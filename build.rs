//! Computes the engine fingerprint: SHA-256 over the source of everything that determines a
//! job's output (the engine, the scenarios, the measurements). A change there changes every
//! cache key; a change elsewhere (figures, command line, docs) does not.
//!
//! What is hashed is each file's path and its code lines: lines that are only a comment (`//`,
//! `///`, `//!`) and blank lines are left out, and trailing blanks are trimmed, so that
//! documenting the engine does not make every stored result stale. Everything else counts,
//! comments after code included (conservatively: the hash may change when the results cannot,
//! never the other way round). No source here holds a multi-line string literal whose lines
//! begin with `//` (the one construct this would misread).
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

/// The lines of `src` that carry code, trimmed at the end, joined by newlines.
fn code_lines(src: &str) -> String {
    let mut out = String::with_capacity(src.len());
    for line in src.lines() {
        let line = line.trim_end();
        let t = line.trim_start();
        if t.is_empty() || t.starts_with("//") {
            continue;
        }
        out.push_str(line);
        out.push('\n');
    }
    out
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
        h.update(code_lines(&std::fs::read_to_string(f).unwrap()).as_bytes());
        h.update([0]);
    }
    let hex: String = h.finalize().iter().map(|b| format!("{b:02x}")).collect();
    println!("cargo:rustc-env=RAKEDEM_ENGINE_FINGERPRINT={hex}");
}

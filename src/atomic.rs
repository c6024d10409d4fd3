//! Atomic file writes: the one helper every writer of the project uses. The bytes go to a
//! temporary name beside the target, are flushed and fsynced, the file is renamed into place and
//! the directory fsynced, so that after a crash or a kill the target holds either its old
//! content or the complete new one, never a part.

use std::fs::{self, File};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// Why an atomic write failed: the step, the path it failed at and the I/O error. Each message
/// includes the I/O error's text, so no variant gives it as its `source` (a printed chain would
/// repeat it); this is the convention of every error type of the crate's command modules.
#[derive(Debug, thiserror::Error)]
pub enum AtomicError {
    /// The temporary file could not be created.
    #[error("creating {}: {error}", .path.display())]
    Create {
        path: PathBuf,
        error: std::io::Error,
    },
    /// The caller's bytes could not be written to the temporary file.
    #[error("writing {}: {error}", .path.display())]
    Write {
        path: PathBuf,
        error: std::io::Error,
    },
    /// Flushing or fsyncing the temporary file.
    #[error(transparent)]
    Sync(std::io::Error),
    /// The rename of the temporary file onto `path`.
    #[error("moving {} into place: {error}", .path.display())]
    Move {
        path: PathBuf,
        error: std::io::Error,
    },
    /// The fsync of the target's directory.
    #[error("syncing the directory {}: {error}", .dir.display())]
    SyncDir { dir: PathBuf, error: std::io::Error },
}

/// Writes `path` atomically with the bytes `f` produces.
pub fn write(
    path: &Path,
    f: impl FnOnce(&mut BufWriter<File>) -> std::io::Result<()>,
) -> Result<(), AtomicError> {
    // Unique per process and call, so concurrent writers of one file (a runner and its Slurm
    // tasks) never share a temporary.
    static CALLS: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let call = CALLS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(format!(".{}.{call}.partial", std::process::id()));
    let tmp = path.with_file_name(name);
    {
        let mut w = BufWriter::new(File::create(&tmp).map_err(|error| AtomicError::Create {
            path: tmp.clone(),
            error,
        })?);
        f(&mut w).map_err(|error| AtomicError::Write {
            path: tmp.clone(),
            error,
        })?;
        w.flush().map_err(AtomicError::Sync)?;
        w.get_ref().sync_all().map_err(AtomicError::Sync)?;
    }
    fs::rename(&tmp, path).map_err(|error| AtomicError::Move {
        path: path.to_path_buf(),
        error,
    })?;
    sync_parent(path)
}

/// Fsyncs the directory that holds `path`, so that a rename into it (of a file or of a whole
/// directory) survives a crash.
pub fn sync_parent(path: &Path) -> Result<(), AtomicError> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    File::open(dir)
        .and_then(|d| d.sync_all())
        .map_err(|error| AtomicError::SyncDir {
            dir: dir.to_path_buf(),
            error,
        })
}

//! Reading a snapshot: the particles of a `final.csv`-style CSV or of the last frame of a LAMMPS
//! text dump, as [`SnapshotRow`]s. It lies below both the measurements (`analysis`) and the
//! scenarios (`scenario`, whose `from` blocks read snapshots) and uses no other module of the
//! crate; the writers, which need a simulation, are in `output`.

use std::fs;
use std::path::{Path, PathBuf};

/// Why a snapshot cannot be read: the file, and the line and column at fault. Lines are
/// 1-based.
#[derive(Debug, thiserror::Error)]
pub enum SnapshotError {
    /// The file cannot be read.
    #[error("reading {}: {error}", .path.display())]
    Read {
        path: PathBuf,
        error: std::io::Error,
    },
    /// A CSV whose first line is not [`SNAPSHOT_HEADER`] (`found`: the line, trimmed).
    #[error("{}: line 1: header must be `{SNAPSHOT_HEADER}`, found `{found}`", .path.display())]
    Header { path: PathBuf, found: String },
    /// A row (CSV, or an atom of a LAMMPS dump) with fewer or more fields than columns.
    #[error("{}: line {line}: {found} fields, expected {expected}", .path.display())]
    FieldCount {
        path: PathBuf,
        line: usize,
        found: usize,
        expected: usize,
    },
    /// A field that is not a number (`text`: the field as written).
    #[error("{}: line {line}: column `{column}`: `{text}` is not a number", .path.display())]
    NotANumber {
        path: PathBuf,
        line: usize,
        column: String,
        text: String,
    },
    /// A file read as a LAMMPS dump without a frame.
    #[error("{}: no `ITEM: TIMESTEP` line: not a LAMMPS text dump", .path.display())]
    NotADump { path: PathBuf },
    /// `ITEM: NUMBER OF ATOMS` not followed by a count.
    #[error("{}: line {line}: expected the number of atoms", .path.display())]
    AtomCount { path: PathBuf, line: usize },
    /// `ITEM: BOX BOUNDS` not followed by three `lo hi` lines.
    #[error("{}: line {line}: expected `lo hi` box bounds", .path.display())]
    BoxBounds { path: PathBuf, line: usize },
    /// `ITEM: ATOMS` without an `id` column.
    #[error("{}: line {line}: no `id` column", .path.display())]
    NoId { path: PathBuf, line: usize },
    /// `ITEM: ATOMS` without positions.
    #[error("{}: line {line}: no position columns (x y z, xu yu zu or xs ys zs)", .path.display())]
    NoPosition { path: PathBuf, line: usize },
    /// `ITEM: ATOMS` without radii or diameters.
    #[error("{}: line {line}: no `radius` or `diameter` column", .path.display())]
    NoRadius { path: PathBuf, line: usize },
    /// `ITEM: ATOMS` before the count of atoms.
    #[error("{}: line {line}: `ITEM: ATOMS` before `ITEM: NUMBER OF ATOMS`", .path.display())]
    AtomsBeforeCount { path: PathBuf, line: usize },
    /// A dump that ends after `read` of its `count` atoms.
    #[error("{}: line {line}: file ends after {read} of {count} atoms", .path.display())]
    Truncated {
        path: PathBuf,
        line: usize,
        read: usize,
        count: usize,
    },
    /// The last frame of a dump (starting at `line`) has no atoms.
    #[error("{}: the last frame (line {line}) has no `ITEM: ATOMS` section", .path.display())]
    NoAtoms { path: PathBuf, line: usize },
}

type Result<T, E = SnapshotError> = std::result::Result<T, E>;

fn read_text(path: &Path) -> Result<String> {
    fs::read_to_string(path).map_err(|error| SnapshotError::Read {
        path: path.to_path_buf(),
        error,
    })
}

/// The exact header of `trajectory.csv` and `final.csv`.
pub const SNAPSHOT_HEADER: &str = "time,id,x,y,z,vx,vy,vz,wx,wy,wz,radius";

/// One particle of a snapshot (`final.csv` columns). SI units.
#[derive(Debug, Clone, PartialEq)]
pub struct SnapshotRow {
    pub time: f64,
    pub id: usize,
    pub position: [f64; 3],
    pub velocity: [f64; 3],
    pub angular_velocity: [f64; 3],
    pub radius: f64,
}

/// Reads a snapshot with exactly the columns of `final.csv`. Written by hand rather than through
/// a dataframe library: twelve numeric columns, and errors must name the file, line and column.
pub fn read_snapshot(path: &Path) -> Result<Vec<SnapshotRow>> {
    let text = read_text(path)?;
    let mut lines = text.lines();
    let header = lines.next().unwrap_or("");
    if header.trim() != SNAPSHOT_HEADER {
        return Err(SnapshotError::Header {
            path: path.to_path_buf(),
            found: header.trim().to_string(),
        });
    }
    let names: Vec<&str> = SNAPSHOT_HEADER.split(',').collect();
    let mut rows = Vec::new();
    for (k, line) in lines.enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let f: Vec<&str> = line.split(',').collect();
        if f.len() != names.len() {
            return Err(SnapshotError::FieldCount {
                path: path.to_path_buf(),
                line: k + 2,
                found: f.len(),
                expected: names.len(),
            });
        }
        let mut v = [0.0f64; 12];
        for c in 0..12 {
            v[c] = f[c].trim().parse().map_err(|_| SnapshotError::NotANumber {
                path: path.to_path_buf(),
                line: k + 2,
                column: names[c].to_string(),
                text: f[c].to_string(),
            })?;
        }
        rows.push(SnapshotRow {
            time: v[0],
            id: v[1] as usize,
            position: [v[2], v[3], v[4]],
            velocity: [v[5], v[6], v[7]],
            angular_velocity: [v[8], v[9], v[10]],
            radius: v[11],
        });
    }
    Ok(rows)
}

/// Reads the particles of a snapshot: a `final.csv`-style CSV file, or a LAMMPS text dump
/// (the last frame), told apart by the first line.
pub fn read_particles(path: &Path) -> Result<Vec<SnapshotRow>> {
    let head = read_text(path)?
        .lines()
        .find(|l| !l.trim().is_empty())
        .unwrap_or("")
        .to_string();
    if head.trim_start().starts_with("ITEM:") {
        read_lammps_dump(path)
    } else {
        read_snapshot(path)
    }
}

/// Reads the last frame of a LAMMPS text dump (`dump custom` / `write_dump custom`). Needs the
/// columns `id`, positions (`x y z`, unwrapped `xu yu zu`, or scaled `xs ys zs`, which are
/// converted with the frame's box) and `radius` or `diameter`; velocities and angular velocities
/// (`vx vy vz omegax omegay omegaz`) are read when present, zero otherwise. `time` is NaN: a
/// dump holds the step, not the time. Written by hand: the format is a few `ITEM:` headers, and
/// no maintained crate reads it.
pub fn read_lammps_dump(path: &Path) -> Result<Vec<SnapshotRow>> {
    let text = read_text(path)?;
    let lines: Vec<&str> = text.lines().collect();
    let starts: Vec<usize> = lines
        .iter()
        .enumerate()
        .filter(|(_, l)| l.trim() == "ITEM: TIMESTEP")
        .map(|(i, _)| i)
        .collect();
    let Some(&start) = starts.last() else {
        return Err(SnapshotError::NotADump {
            path: path.to_path_buf(),
        });
    };
    // The file, for the errors (whose lines are 1-based: `i + 1` for the line at index `i`).
    let file = || path.to_path_buf();
    let mut i = start + 2;
    let mut n: Option<usize> = None;
    let mut bounds = [[0.0f64; 2]; 3];
    while i < lines.len() {
        let l = lines[i].trim();
        if l == "ITEM: NUMBER OF ATOMS" {
            n = Some(
                lines
                    .get(i + 1)
                    .and_then(|t| t.trim().parse().ok())
                    .ok_or_else(|| SnapshotError::AtomCount {
                        path: file(),
                        line: i + 2,
                    })?,
            );
            i += 2;
        } else if l.starts_with("ITEM: BOX BOUNDS") {
            for (k, b) in bounds.iter_mut().enumerate() {
                let f: Vec<f64> = lines
                    .get(i + 1 + k)
                    .map(|t| {
                        t.split_whitespace()
                            .filter_map(|x| x.parse().ok())
                            .collect()
                    })
                    .unwrap_or_default();
                if f.len() < 2 {
                    return Err(SnapshotError::BoxBounds {
                        path: file(),
                        line: i + 2 + k,
                    });
                }
                *b = [f[0], f[1]];
            }
            i += 4;
        } else if let Some(cols) = l.strip_prefix("ITEM: ATOMS") {
            let cols: Vec<&str> = cols.split_whitespace().collect();
            let col = |names: &[&str]| {
                names
                    .iter()
                    .find_map(|nm| cols.iter().position(|c| c == nm))
            };
            let id = col(&["id"]).ok_or_else(|| SnapshotError::NoId {
                path: file(),
                line: i + 1,
            })?;
            let opt3 = |a: &str, b: &str, c: &str| match (col(&[a]), col(&[b]), col(&[c])) {
                (Some(a), Some(b), Some(c)) => Some([a, b, c]),
                _ => None,
            };
            let (pos, scaled) = if let Some(p) = opt3("x", "y", "z") {
                (p, false)
            } else if let Some(p) = opt3("xu", "yu", "zu") {
                (p, false)
            } else if let Some(p) = opt3("xs", "ys", "zs") {
                (p, true)
            } else {
                return Err(SnapshotError::NoPosition {
                    path: file(),
                    line: i + 1,
                });
            };
            let (rad, is_diam) = match (col(&["radius"]), col(&["diameter"])) {
                (Some(r), _) => (r, false),
                (None, Some(d)) => (d, true),
                _ => {
                    return Err(SnapshotError::NoRadius {
                        path: file(),
                        line: i + 1,
                    });
                }
            };
            let vel = opt3("vx", "vy", "vz");
            let om = opt3("omegax", "omegay", "omegaz");
            let n = n.ok_or_else(|| SnapshotError::AtomsBeforeCount {
                path: file(),
                line: i + 1,
            })?;
            let mut rows = Vec::with_capacity(n);
            for k in 0..n {
                let li = i + 1 + k;
                let f: Vec<&str> = lines
                    .get(li)
                    .ok_or_else(|| SnapshotError::Truncated {
                        path: file(),
                        line: li + 1,
                        read: k,
                        count: n,
                    })?
                    .split_whitespace()
                    .collect();
                if f.len() < cols.len() {
                    return Err(SnapshotError::FieldCount {
                        path: file(),
                        line: li + 1,
                        found: f.len(),
                        expected: cols.len(),
                    });
                }
                let num = |c: usize| -> Result<f64> {
                    f[c].parse::<f64>().map_err(|_| SnapshotError::NotANumber {
                        path: file(),
                        line: li + 1,
                        column: cols[c].to_string(),
                        text: f[c].to_string(),
                    })
                };
                let mut p = [num(pos[0])?, num(pos[1])?, num(pos[2])?];
                if scaled {
                    for a in 0..3 {
                        p[a] = bounds[a][0] + p[a] * (bounds[a][1] - bounds[a][0]);
                    }
                }
                let three = |c: Option<[usize; 3]>| -> Result<[f64; 3]> {
                    Ok(match c {
                        Some([a, b, c]) => [num(a)?, num(b)?, num(c)?],
                        None => [0.0; 3],
                    })
                };
                let r = num(rad)?;
                rows.push(SnapshotRow {
                    time: f64::NAN,
                    id: num(id)? as usize,
                    position: p,
                    velocity: three(vel)?,
                    angular_velocity: three(om)?,
                    radius: if is_diam { 0.5 * r } else { r },
                });
            }
            rows.sort_by_key(|r| r.id);
            return Ok(rows);
        } else {
            i += 1;
        }
    }
    Err(SnapshotError::NoAtoms {
        path: path.to_path_buf(),
        line: start + 1,
    })
}

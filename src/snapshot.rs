//! Reading a snapshot: the particles of a `final.csv`-style CSV or of the last frame of a LAMMPS
//! text dump, as [`SnapshotRow`]s. It lies below both the measurements (`analysis`) and the
//! scenarios (`scenario`, whose `from` blocks read snapshots) and uses no other module of the
//! crate; the writers, which need a simulation, are in `output`.

use std::fs;
use std::path::Path;

use anyhow::{Context, Result};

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
    let text = fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut lines = text.lines();
    let header = lines.next().unwrap_or("");
    if header.trim() != SNAPSHOT_HEADER {
        anyhow::bail!(
            "{}: line 1: header must be `{SNAPSHOT_HEADER}`, found `{}`",
            path.display(),
            header.trim()
        );
    }
    let names: Vec<&str> = SNAPSHOT_HEADER.split(',').collect();
    let mut rows = Vec::new();
    for (k, line) in lines.enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let f: Vec<&str> = line.split(',').collect();
        if f.len() != names.len() {
            anyhow::bail!(
                "{}: line {}: {} fields, expected {}",
                path.display(),
                k + 2,
                f.len(),
                names.len()
            );
        }
        let mut v = [0.0f64; 12];
        for c in 0..12 {
            v[c] = f[c].trim().parse().map_err(|_| {
                anyhow::anyhow!(
                    "{}: line {}: column `{}`: `{}` is not a number",
                    path.display(),
                    k + 2,
                    names[c],
                    f[c]
                )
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
    let head = fs::read_to_string(path)
        .with_context(|| format!("reading {}", path.display()))?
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
    let text = fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let lines: Vec<&str> = text.lines().collect();
    let starts: Vec<usize> = lines
        .iter()
        .enumerate()
        .filter(|(_, l)| l.trim() == "ITEM: TIMESTEP")
        .map(|(i, _)| i)
        .collect();
    let Some(&start) = starts.last() else {
        anyhow::bail!(
            "{}: no `ITEM: TIMESTEP` line: not a LAMMPS text dump",
            path.display()
        );
    };
    let err =
        |i: usize, what: String| anyhow::anyhow!("{}: line {}: {what}", path.display(), i + 1);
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
                    .ok_or_else(|| err(i + 1, "expected the number of atoms".into()))?,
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
                    return Err(err(i + 1 + k, "expected `lo hi` box bounds".into()));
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
            let id = col(&["id"]).ok_or_else(|| err(i, "no `id` column".into()))?;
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
                return Err(err(
                    i,
                    "no position columns (x y z, xu yu zu or xs ys zs)".into(),
                ));
            };
            let (rad, is_diam) = match (col(&["radius"]), col(&["diameter"])) {
                (Some(r), _) => (r, false),
                (None, Some(d)) => (d, true),
                _ => return Err(err(i, "no `radius` or `diameter` column".into())),
            };
            let vel = opt3("vx", "vy", "vz");
            let om = opt3("omegax", "omegay", "omegaz");
            let n =
                n.ok_or_else(|| err(i, "`ITEM: ATOMS` before `ITEM: NUMBER OF ATOMS`".into()))?;
            let mut rows = Vec::with_capacity(n);
            for k in 0..n {
                let li = i + 1 + k;
                let f: Vec<&str> = lines
                    .get(li)
                    .ok_or_else(|| err(li, format!("file ends after {k} of {n} atoms")))?
                    .split_whitespace()
                    .collect();
                if f.len() < cols.len() {
                    return Err(err(
                        li,
                        format!("{} fields, expected {}", f.len(), cols.len()),
                    ));
                }
                let num = |c: usize| -> Result<f64> {
                    f[c].parse::<f64>().map_err(|_| {
                        err(
                            li,
                            format!("column `{}`: `{}` is not a number", cols[c], f[c]),
                        )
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
    anyhow::bail!(
        "{}: the last frame (line {}) has no `ITEM: ATOMS` section",
        path.display(),
        start + 1
    )
}

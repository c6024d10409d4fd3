//! Neighbour search: a uniform cell grid (counting sort, so the order is deterministic) and
//! half Verlet lists in compressed rows, with contact history carried across rebuilds.
//!
//! A pair (i, j), i < j, is listed when `r < R_i + R_j + skin`; the list is rebuilt once any
//! particle has moved more than skin/2 (or a wall more than skin/2) since the last build, which
//! guarantees that no contact can form between rebuilds with a pair missing from the list.
//! Established JKR contacts survive to a small negative overlap; the skin is kept larger than that
//! range, so an established contact is always listed. History lives beside the pair entry and is
//! moved to the new list by matching (i, j) in the old row (rows are sorted by j): contacts are
//! never lost at rebuilds or at a periodic wrap, because the pair's identity is its indices.

use super::V3;

/// Periodic-aware geometry helper shared by the neighbour search and the force loop.
#[derive(Debug, Clone, Copy)]
pub struct Periodicity {
    /// Box length per axis [m].
    pub length: [f64; 3],
    /// Whether each axis is periodic.
    pub periodic: [bool; 3],
}

impl Periodicity {
    /// Minimum-image separation a − b.
    #[inline(always)]
    pub fn delta(&self, a: &V3, b: &V3) -> V3 {
        let mut d = a - b;
        for k in 0..3 {
            if self.periodic[k] {
                let l = self.length[k];
                if d[k] > 0.5 * l {
                    d[k] -= l;
                } else if d[k] < -0.5 * l {
                    d[k] += l;
                }
            }
        }
        d
    }
}

/// A uniform grid of cells over the domain with particle indices sorted by cell.
#[derive(Debug, Default)]
pub struct CellGrid {
    origin: [f64; 3],
    inv_size: [f64; 3],
    dims: [usize; 3],
    /// `start[c]..start[c+1]` indexes `items` for cell c.
    start: Vec<u32>,
    items: Vec<u32>,
    /// Per axis, per cell coordinate, the neighbouring coordinates (deduplicated, wrapped).
    around: [Vec<Vec<usize>>; 3],
}

impl CellGrid {
    /// Builds the grid for the particles with `alive[i]`, cells no smaller than `min_size` [m].
    pub fn build(
        origin: V3,
        length: [f64; 3],
        periodic: [bool; 3],
        min_size: f64,
        pos: &[V3],
        alive: &[bool],
    ) -> Self {
        let n_alive = alive.iter().filter(|a| **a).count().max(1);
        // On a non-periodic axis the grid spans the live particles (half a cell of margin each
        // side), not the whole domain: powder fills a small part of a raking box, and a grid over
        // the box, capped below, would have cells several cutoffs wide. Every pair within the
        // cutoff is still visited, and the rows are sorted afterwards, so the lists do not
        // depend on the grid.
        let (mut origin, mut length) = (origin, length);
        for k in 0..3 {
            if periodic[k] {
                continue;
            }
            let (lo, hi) = pos
                .iter()
                .zip(alive)
                .filter(|(_, a)| **a)
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), (p, _)| {
                    (lo.min(p[k]), hi.max(p[k]))
                });
            if lo <= hi {
                origin[k] = lo - 0.5 * min_size;
                length[k] = hi - lo + min_size;
            }
        }
        let mut size = min_size;
        let mut dims = [1usize; 3];
        // Keep the grid to a few cells per particle however large and empty the domain is.
        loop {
            for k in 0..3 {
                dims[k] = ((length[k] / size).floor() as usize).max(1);
            }
            if dims.iter().product::<usize>() <= 8 * n_alive + 4096 {
                break;
            }
            size *= 1.25;
        }
        let inv_size = [0, 1, 2].map(|k| dims[k] as f64 / length[k]);
        let around = [0, 1, 2].map(|k| {
            (0..dims[k])
                .map(|c| {
                    let mut v = Vec::with_capacity(3);
                    for off in [-1isize, 0, 1] {
                        let x = c as isize + off;
                        let x = if periodic[k] {
                            x.rem_euclid(dims[k] as isize)
                        } else if x < 0 || x >= dims[k] as isize {
                            continue;
                        } else {
                            x
                        } as usize;
                        if !v.contains(&x) {
                            v.push(x);
                        }
                    }
                    v
                })
                .collect::<Vec<_>>()
        });
        let mut grid = CellGrid {
            origin: [origin.x, origin.y, origin.z],
            inv_size,
            dims,
            start: vec![0; dims.iter().product::<usize>() + 1],
            items: Vec::new(),
            around,
        };
        let cells: Vec<u32> = pos
            .iter()
            .zip(alive)
            .map(|(p, a)| if *a { grid.cell_of(p) as u32 } else { u32::MAX })
            .collect();
        for &c in &cells {
            if c != u32::MAX {
                grid.start[c as usize + 1] += 1;
            }
        }
        for c in 0..grid.start.len() - 1 {
            grid.start[c + 1] += grid.start[c];
        }
        let mut fill = grid.start.clone();
        grid.items = vec![0; *grid.start.last().unwrap() as usize];
        for (i, &c) in cells.iter().enumerate() {
            if c != u32::MAX {
                grid.items[fill[c as usize] as usize] = i as u32;
                fill[c as usize] += 1;
            }
        }
        grid
    }

    fn coord(&self, p: &V3) -> [usize; 3] {
        [0, 1, 2].map(|k| {
            let x = ((p[k] - self.origin[k]) * self.inv_size[k]).floor();
            (x.max(0.0) as usize).min(self.dims[k] - 1)
        })
    }

    fn cell_of(&self, p: &V3) -> usize {
        let c = self.coord(p);
        (c[2] * self.dims[1] + c[1]) * self.dims[0] + c[0]
    }

    /// Calls `f(j)` for every particle in the cells around `p` (including its own cell).
    #[inline]
    pub fn for_each_near(&self, p: &V3, mut f: impl FnMut(usize)) {
        let c = self.coord(p);
        for &z in &self.around[2][c[2]] {
            for &y in &self.around[1][c[1]] {
                for &x in &self.around[0][c[0]] {
                    let cell = (z * self.dims[1] + y) * self.dims[0] + x;
                    let (s, e) = (self.start[cell] as usize, self.start[cell + 1] as usize);
                    for &j in &self.items[s..e] {
                        f(j as usize);
                    }
                }
            }
        }
    }
}

/// Half neighbour list in compressed rows: row i holds the partners j > i, sorted.
#[derive(Debug, Default, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Csr {
    /// `start[i]..start[i+1]` indexes the entries of row i.
    pub start: Vec<u32>,
    /// Partner index of each entry.
    pub partner: Vec<u32>,
}

impl Csr {
    /// Range of the entries of row i.
    #[inline]
    pub fn row(&self, i: usize) -> std::ops::Range<usize> {
        self.start[i] as usize..self.start[i + 1] as usize
    }

    /// Entry index of partner j in row i, if listed (rows are sorted).
    #[inline]
    pub fn find(&self, i: usize, j: u32) -> Option<usize> {
        let r = self.row(i);
        self.partner[r.clone()]
            .binary_search(&j)
            .ok()
            .map(|k| r.start + k)
    }

    /// Assembles rows from per-row partner lists given in row order.
    pub fn from_rows(n: usize, rows: impl Iterator<Item = Vec<u32>>) -> Self {
        let mut start = Vec::with_capacity(n + 1);
        let mut partner = Vec::new();
        start.push(0);
        for r in rows {
            partner.extend_from_slice(&r);
            start.push(partner.len() as u32);
        }
        Csr { start, partner }
    }

    /// The transposed index: for each particle j, the entries (in increasing entry order) whose
    /// partner is j. Used to gather the reaction forces in a fixed order.
    pub fn transpose(&self, n: usize) -> Csr {
        let mut start = vec![0u32; n + 1];
        for &j in &self.partner {
            start[j as usize + 1] += 1;
        }
        for k in 0..n {
            start[k + 1] += start[k];
        }
        let mut fill = start.clone();
        let mut partner = vec![0u32; self.partner.len()];
        for (e, &j) in self.partner.iter().enumerate() {
            partner[fill[j as usize] as usize] = e as u32;
            fill[j as usize] += 1;
        }
        Csr { start, partner }
    }
}

/// Splits a slice into consecutive pieces at the given cumulative bounds (`bounds[0] == 0`).
/// An empty slice gives empty pieces (storage that is switched off, e.g. rolling history).
pub fn split_by<'a, T>(mut s: &'a mut [T], bounds: &[usize]) -> Vec<&'a mut [T]> {
    let mut out = Vec::with_capacity(bounds.len().saturating_sub(1));
    if s.is_empty() {
        for _ in 1..bounds.len() {
            out.push(<&mut [T]>::default());
        }
        return out;
    }
    for w in bounds.windows(2) {
        let (head, tail) = std::mem::take(&mut s).split_at_mut(w[1] - w[0]);
        out.push(head);
        s = tail;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn minimum_image_wraps_periodic_axes_only() {
        let p = Periodicity {
            length: [1.0, 2.0, 3.0],
            periodic: [false, true, false],
        };
        let d = p.delta(&V3::new(0.9, 1.9, 2.9), &V3::new(0.1, 0.1, 0.1));
        assert!((d - V3::new(0.8, -0.2, 2.8)).norm() < 1e-12);
    }

    #[test]
    fn grid_finds_every_pair_within_cutoff() {
        // Brute force against the grid on a small periodic cloud.
        let mut pts = Vec::new();
        let mut s = 12345u64;
        let mut rnd = || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        for _ in 0..400 {
            pts.push(V3::new(rnd(), rnd() * 0.5, rnd()));
        }
        let alive = vec![true; pts.len()];
        let per = Periodicity {
            length: [1.0, 0.5, 1.0],
            periodic: [true, true, false],
        };
        let cut = 0.11;
        let grid = CellGrid::build(V3::zeros(), per.length, per.periodic, cut, &pts, &alive);
        for i in 0..pts.len() {
            let mut near = Vec::new();
            grid.for_each_near(&pts[i], |j| {
                if j > i && per.delta(&pts[i], &pts[j]).norm() < cut {
                    near.push(j)
                }
            });
            near.sort();
            let brute: Vec<usize> = (i + 1..pts.len())
                .filter(|&j| per.delta(&pts[i], &pts[j]).norm() < cut)
                .collect();
            assert_eq!(near, brute, "particle {i}");
        }
    }

    #[test]
    fn transpose_lists_entries_by_partner() {
        let csr = Csr::from_rows(4, vec![vec![1, 3], vec![3], vec![3], vec![]].into_iter());
        let t = csr.transpose(4);
        assert_eq!(&t.partner[t.row(3)], &[1, 2, 3]);
        assert_eq!(&t.partner[t.row(1)], &[0]);
        assert_eq!(csr.find(0, 3), Some(1));
        assert_eq!(csr.find(1, 2), None);
    }
}

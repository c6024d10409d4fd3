//! The neighbour rebuild: the renumbering of the storage when it is due ([`super::order`]), the
//! cell grid, the half pair list and the wall list, with every contact's history carried over to
//! the new lists (see [`super::super::neighbor`]).

use rayon::prelude::*;

use super::super::V3;
use super::super::contact::History;
use super::super::neighbor::{CellGrid, Csr};
use super::order::spatial_order;
use super::{BLOCK, Contacts, NO_BODY, Reaction, Simulation};

impl Simulation {
    /// Renumbers the storage when it is due, rebuilds the cell grid, the pair and wall lists,
    /// and moves the contact history over.
    pub(super) fn rebuild(&mut self) {
        let from = self
            .sort_due()
            .then(|| spatial_order(&self.pos, &self.alive, 2.0 * self.max_radius + self.skin));
        self.rebuild_in(from);
    }

    /// The rebuild, with the storage first renumbered by `from` when given (`from[s]`: the
    /// present slot of the particle that goes to slot s).
    pub(super) fn rebuild_in(&mut self, from: Option<Vec<u32>>) {
        let n = self.pos.len();
        let cutoff = 2.0 * self.max_radius + self.skin;
        if let Some(from) = &from {
            self.apply_order(from);
        }
        let from = from.as_deref();
        let d = &self.domain;
        let grid = CellGrid::build(
            d.min,
            self.per.length,
            d.periodic,
            cutoff,
            &self.pos,
            &self.alive,
        );
        let old = std::mem::take(&mut self.contacts);
        let rolling = self.rolling;
        let (pos, radius, alive, per, skin, body_of) = (
            &self.pos,
            &self.radius,
            &self.alive,
            self.per,
            self.skin,
            &self.body_of,
        );
        let shifts: Vec<V3> = (0..self.walls.len()).map(|w| self.wall_shift(w)).collect();
        let walls = &self.walls;

        let have_old = old.pairs.start.len() == n + 1;
        let (old_pairs, old_walls) = (
            OldList {
                list: &old.pairs,
                hist: &old.pair_hist,
                roll: &old.pair_roll,
            },
            OldList {
                list: &old.walls,
                hist: &old.wall_hist,
                roll: &old.wall_roll,
            },
        );
        let blocks: Vec<(Rows, Rows)> = (0..n.div_ceil(BLOCK))
            .into_par_iter()
            .map(|b| {
                let (mut pairs, mut wall_rows) = (Rows::default(), Rows::default());
                for i in b * BLOCK..((b + 1) * BLOCK).min(n) {
                    let (p0, w0) = (pairs.partner.len(), wall_rows.partner.len());
                    if alive[i] {
                        grid.for_each_near(&pos[i], |j| {
                            if j > i && (body_of[i] == NO_BODY || body_of[i] != body_of[j]) {
                                let cut = radius[i] + radius[j] + skin;
                                if per.delta(&pos[i], &pos[j]).norm_squared() < cut * cut {
                                    pairs.partner.push(j as u32);
                                }
                            }
                        });
                        pairs.partner[p0..].sort_unstable();
                        for (w, wall) in walls.iter().enumerate() {
                            let (dist, _) = wall.shape.distance(&pos[i], &shifts[w]);
                            if dist < radius[i] + skin {
                                wall_rows.partner.push(w as u32);
                            }
                        }
                    }
                    let old = have_old.then_some((&old_pairs, &old_walls));
                    pairs.close_row(i, p0, old.map(|o| o.0), rolling, from, true);
                    wall_rows.close_row(i, w0, old.map(|o| o.1), rolling, from, false);
                }
                (pairs, wall_rows)
            })
            .collect();
        drop(old);
        let mut c = Contacts::default();
        let total: usize = blocks.iter().map(|b| b.0.partner.len()).sum();
        let wtotal: usize = blocks.iter().map(|b| b.1.partner.len()).sum();
        c.pairs.start.reserve(n + 1);
        c.walls.start.reserve(n + 1);
        c.pairs.start.push(0);
        c.walls.start.push(0);
        c.pairs.partner.reserve(total);
        c.pair_hist.reserve(total);
        c.walls.partner.reserve(wtotal);
        c.wall_hist.reserve(wtotal);
        for (pairs, wall_rows) in blocks {
            pairs.append_to(&mut c.pairs, &mut c.pair_hist, &mut c.pair_roll);
            wall_rows.append_to(&mut c.walls, &mut c.wall_hist, &mut c.wall_roll);
        }
        c.reverse = c.pairs.transpose(n);
        c.reaction = vec![Reaction::default(); c.pairs.partner.len()];
        self.contacts = c;
        self.ref_pos.clone_from(&self.pos);
        self.ref_wall_shift = shifts;
        self.rebuilds += 1;
    }
}

/// The lists of the step before a rebuild, one of pairs or of walls, with their history.
struct OldList<'a> {
    list: &'a Csr,
    hist: &'a [History],
    roll: &'a [[f64; 3]],
}

/// One block's share of a new list (pairs or walls): flat partners, per-row lengths, and the
/// history each entry carries over from the list before the rebuild (zero for a new entry).
#[derive(Default)]
struct Rows {
    partner: Vec<u32>,
    len: Vec<u32>,
    hist: Vec<History>,
    roll: Vec<[f64; 3]>,
}

impl Rows {
    /// Ends row `i`, whose partners start at `p0`: each entry takes the history its pair had in
    /// `old` (when there is one), and the row's length is recorded. After a renumbering, `from`
    /// gives each slot's old one, and a pair (`of_pairs`) whose ends it swapped is found in its
    /// other end's old row, with ξ_t reversed (see [`super::order`]).
    fn close_row(
        &mut self,
        i: usize,
        p0: usize,
        old: Option<&OldList>,
        rolling: bool,
        from: Option<&[u32]>,
        of_pairs: bool,
    ) {
        let old_slot = |s: usize| from.map_or(s as u32, |f| f[s]);
        let oi = old_slot(i);
        for k in p0..self.partner.len() {
            let p = self.partner[k];
            // The old row and partner of the entry, and whether its ends were swapped.
            let (row, partner, swapped) = if of_pairs {
                let oj = old_slot(p as usize);
                if oi < oj {
                    (oi, oj, false)
                } else {
                    (oj, oi, true)
                }
            } else {
                (oi, p, false)
            };
            let e = old.and_then(|o| o.list.find(row as usize, partner).map(|e| (o, e)));
            let mut h = e.map(|(o, e)| o.hist[e]).unwrap_or_default();
            if swapped {
                h.xi_t = h.xi_t.map(|x| -x);
            }
            self.hist.push(h);
            if rolling {
                self.roll
                    .push(e.map(|(o, e)| o.roll[e]).unwrap_or_default());
            }
        }
        self.len.push((self.partner.len() - p0) as u32);
    }

    /// Appends the block's rows to the whole list.
    fn append_to(self, list: &mut Csr, hist: &mut Vec<History>, roll: &mut Vec<[f64; 3]>) {
        for l in self.len {
            let last = *list.start.last().unwrap();
            list.start.push(last + l);
        }
        list.partner.extend(self.partner);
        hist.extend(self.hist);
        roll.extend(self.roll);
    }
}

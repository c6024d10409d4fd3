//! The neighbour rebuild: the cell grid, the half pair list and the wall list, with every
//! contact's history carried over to the new lists (see [`super::super::neighbor`]).

use rayon::prelude::*;

use super::super::V3;
use super::super::contact::History;
use super::super::neighbor::CellGrid;
use super::{BLOCK, Contacts, NO_BODY, Reaction, Simulation};

impl Simulation {
    /// Rebuilds the cell grid, the pair and wall lists, and moves the contact history over.
    pub(super) fn rebuild(&mut self) {
        let n = self.pos.len();
        let d = &self.domain;
        let grid = CellGrid::build(
            d.min,
            self.per.length,
            d.periodic,
            2.0 * self.max_radius + self.skin,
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

        /// One block's share of the new lists: flat partners and per-row lengths.
        #[derive(Default)]
        struct Block {
            partner: Vec<u32>,
            len: Vec<u32>,
            hist: Vec<History>,
            roll: Vec<[f64; 3]>,
            wpartner: Vec<u32>,
            wlen: Vec<u32>,
            whist: Vec<History>,
            wroll: Vec<[f64; 3]>,
        }
        let have_old = old.pairs.start.len() == n + 1;
        let blocks: Vec<Block> = (0..n.div_ceil(BLOCK))
            .into_par_iter()
            .map(|b| {
                let mut blk = Block::default();
                for i in b * BLOCK..((b + 1) * BLOCK).min(n) {
                    let (p0, w0) = (blk.partner.len(), blk.wpartner.len());
                    if alive[i] {
                        grid.for_each_near(&pos[i], |j| {
                            if j > i && (body_of[i] == NO_BODY || body_of[i] != body_of[j]) {
                                let cut = radius[i] + radius[j] + skin;
                                if per.delta(&pos[i], &pos[j]).norm_squared() < cut * cut {
                                    blk.partner.push(j as u32);
                                }
                            }
                        });
                        blk.partner[p0..].sort_unstable();
                        for (w, wall) in walls.iter().enumerate() {
                            let (dist, _) = wall.shape.distance(&pos[i], &shifts[w]);
                            if dist < radius[i] + skin {
                                blk.wpartner.push(w as u32);
                            }
                        }
                    }
                    for k in p0..blk.partner.len() {
                        let e = if have_old {
                            old.pairs.find(i, blk.partner[k])
                        } else {
                            None
                        };
                        blk.hist
                            .push(e.map(|e| old.pair_hist[e]).unwrap_or_default());
                        if rolling {
                            blk.roll
                                .push(e.map(|e| old.pair_roll[e]).unwrap_or_default());
                        }
                    }
                    for k in w0..blk.wpartner.len() {
                        let e = if have_old {
                            old.walls.find(i, blk.wpartner[k])
                        } else {
                            None
                        };
                        blk.whist
                            .push(e.map(|e| old.wall_hist[e]).unwrap_or_default());
                        if rolling {
                            blk.wroll
                                .push(e.map(|e| old.wall_roll[e]).unwrap_or_default());
                        }
                    }
                    blk.len.push((blk.partner.len() - p0) as u32);
                    blk.wlen.push((blk.wpartner.len() - w0) as u32);
                }
                blk
            })
            .collect();
        drop(old);
        let mut c = Contacts::default();
        let total: usize = blocks.iter().map(|b| b.partner.len()).sum();
        let wtotal: usize = blocks.iter().map(|b| b.wpartner.len()).sum();
        c.pairs.start.reserve(n + 1);
        c.walls.start.reserve(n + 1);
        c.pairs.start.push(0);
        c.walls.start.push(0);
        c.pairs.partner.reserve(total);
        c.pair_hist.reserve(total);
        c.walls.partner.reserve(wtotal);
        c.wall_hist.reserve(wtotal);
        for b in blocks {
            for l in b.len {
                let last = *c.pairs.start.last().unwrap();
                c.pairs.start.push(last + l);
            }
            for l in b.wlen {
                let last = *c.walls.start.last().unwrap();
                c.walls.start.push(last + l);
            }
            c.pairs.partner.extend(b.partner);
            c.walls.partner.extend(b.wpartner);
            c.pair_hist.extend(b.hist);
            c.pair_roll.extend(b.roll);
            c.wall_hist.extend(b.whist);
            c.wall_roll.extend(b.wroll);
        }
        c.reverse = c.pairs.transpose(n);
        c.reaction = vec![Reaction::default(); c.pairs.partner.len()];
        self.contacts = c;
        self.ref_pos.clone_from(&self.pos);
        self.ref_wall_shift = shifts;
        self.rebuilds += 1;
    }
}

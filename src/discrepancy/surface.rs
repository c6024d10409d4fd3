//! The fit maths of discovery: response surfaces over a design in (θ, ℓ = ln γ/γ₀), χ², its grid
//! minimum and profile intervals, the held-out error, the parametric-bootstrap threshold on
//! Δχ² and the surrogate bootstrap of the surfaces' own error. Pure functions of the design
//! values and the recordings; `discover` runs the simulations and calls these (its module doc
//! has the formulas and why).

use std::collections::BTreeMap;

use super::catalog::Mechanism;
use super::recordings::Observable;

/// Why a response surface cannot be fitted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SurfaceError {
    /// Fewer design runs of `family` (`None`: γ only) gave `observable` for group `group` than
    /// the surface has coefficients.
    #[error(
        "{}: too few design runs gave {} for group {group} (e.g. no pile formed)",
        .family.map(|m| m.name()).unwrap_or("gamma only"),
        .observable.name()
    )]
    TooFewRuns {
        family: Option<Mechanism>,
        observable: Observable,
        group: usize,
    },
}

type Result<T, E = SurfaceError> = std::result::Result<T, E>;

/// What a fit compares: (group, observable, point) — point 0 for a scalar, the index on the
/// recorded x for a curve.
pub type Key = (usize, Observable, usize);

/// Half-width of the design box in ℓ = ln(γ/γ₀): γ from ½ to 2 × the calibrated value.
pub const ELL: f64 = std::f64::consts::LN_2;

/// Points per axis of the grid that `minimise` and `intervals` search.
const GRID: usize = 61;

/// Response surfaces of every observation (and every observable of every group) over the
/// design box of one model family.
#[derive(Debug, Clone)]
pub struct Surface {
    /// Per key: coefficients of [1, θ, ℓ, θ², ℓ², θℓ] (γ-only: θ terms zero).
    pub coef: BTreeMap<Key, [f64; 6]>,
    /// The family's θ range; `None` for γ only.
    pub theta: Option<(f64, f64)>,
}

impl Surface {
    pub fn eval(&self, key: &Key, theta: f64, ell: f64) -> f64 {
        let c = &self.coef[key];
        c[0] + c[1] * theta
            + c[2] * ell
            + c[3] * theta * theta
            + c[4] * ell * ell
            + c[5] * theta * ell
    }
}

/// The quadratic basis [1, θ, ℓ, θ², ℓ², θℓ].
pub fn basis(theta: f64, ell: f64) -> [f64; 6] {
    [1.0, theta, ell, theta * theta, ell * ell, theta * ell]
}

/// Least squares on the basis columns `used` (nalgebra's SVD; rank-deficient designs get the
/// minimum-norm solution); the other coefficients are 0.
pub fn lstsq(rows: &[[f64; 6]], y: &[f64], used: &[usize]) -> [f64; 6] {
    let a = nalgebra::DMatrix::from_fn(rows.len(), used.len(), |i, j| rows[i][used[j]]);
    let b = nalgebra::DVector::from_column_slice(y);
    let x = a
        .svd(true, true)
        .solve(&b, 1e-12)
        .unwrap_or_else(|_| nalgebra::DVector::zeros(used.len()));
    let mut c = [0.0; 6];
    for (i, &u) in used.iter().enumerate() {
        c[u] = x[i];
    }
    c
}

/// What the fit needs about each recorded observation.
#[derive(Debug, Clone)]
pub struct Obs {
    pub id: String,
    pub key: Key,
    pub recorded: f64,
    pub sigma: f64,
    /// γ is a setting of its group: ℓ does not act.
    pub gamma_set: bool,
}

/// χ² of the recordings against surface `s` at (θ, ℓ), leaving out group `skip`.
pub fn chi2(obs: &[Obs], s: &Surface, theta: f64, ell: f64, skip: Option<usize>) -> f64 {
    obs.iter()
        .filter(|o| Some(o.key.0) != skip)
        .map(|o| {
            let l = if o.gamma_set { 0.0 } else { ell };
            ((o.recorded - s.eval(&o.key, theta, l)) / o.sigma).powi(2)
        })
        .sum()
}

/// The calibration's knowledge of γ: ln(γ/γ₀) is N(0, σ²) with σ = `sigma_ln` (piles pin γ, so
/// raking data that need another γ are a mismatch). A fit where γ is free adds (ℓ/σ)² to its
/// χ², as one more measurement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Prior {
    pub sigma_ln: f64,
}

impl Prior {
    /// The prior's term (ℓ/σ)².
    pub fn term(self, ell: f64) -> f64 {
        (ell / self.sigma_ln).powi(2)
    }
}

/// The prior that acts on a fit of `obs`: `prior` where some observation leaves γ free (a γ
/// that is every group's setting is not fitted, so no prior acts on it).
pub fn acting(obs: &[Obs], prior: Option<Prior>) -> Option<Prior> {
    prior.filter(|_| obs.iter().any(|o| !o.gamma_set))
}

/// What a fit minimises: `chi2` plus the prior's term where it acts (`acting`); `chi2` itself
/// without a prior.
pub fn objective(
    obs: &[Obs],
    s: &Surface,
    theta: f64,
    ell: f64,
    skip: Option<usize>,
    prior: Option<Prior>,
) -> f64 {
    penalised(obs, s, theta, ell, skip, acting(obs, prior))
}

/// `chi2` plus the term of a prior already known to act.
fn penalised(
    obs: &[Obs],
    s: &Surface,
    theta: f64,
    ell: f64,
    skip: Option<usize>,
    acting: Option<Prior>,
) -> f64 {
    let c = chi2(obs, s, theta, ell, skip);
    match acting {
        Some(p) => c + p.term(ell),
        None => c,
    }
}

/// The `i`th of `GRID` points from `a` to `b`.
fn grid(a: f64, b: f64, i: usize) -> f64 {
    a + (b - a) * i as f64 / (GRID - 1) as f64
}

/// The `j`th ℓ of the grid over [−ln 2, ln 2].
fn grid_ell(j: usize) -> f64 {
    -ELL + 2.0 * ELL * j as f64 / (GRID - 1) as f64
}

/// The grid minimum of χ² (with the prior's term, `objective`) over the design box: (χ², θ, ℓ).
/// Leaving out group `skip` leaves the prior acting as on the whole of `obs` (it is the
/// calibration's, not the group's).
pub fn minimise(
    obs: &[Obs],
    s: &Surface,
    skip: Option<usize>,
    prior: Option<Prior>,
) -> (f64, f64, f64) {
    let prior = acting(obs, prior);
    let thetas: Vec<f64> = match s.theta {
        Some((a, b)) => (0..GRID).map(|i| grid(a, b, i)).collect(),
        None => vec![0.0],
    };
    let mut best = (f64::INFINITY, 0.0, 0.0);
    for &t in &thetas {
        for j in 0..GRID {
            let ell = grid_ell(j);
            let c = penalised(obs, s, t, ell, skip, prior);
            if c < best.0 {
                best = (c, t, ell);
            }
        }
    }
    best
}

/// The end of the θ range explored that the fitted `theta` is pinned at: the grid minimum is
/// the end point itself, so χ² still falls towards the end and the minimum may lie beyond it
/// (a minimum one point inside has χ² rising at the end: an interior answer on the grid). The
/// upper end `p.max` always, the lower end only where it is not `off` (a fit at off is the
/// mechanism switched off, an interior answer). `None` for γ only, or for a θ inside.
pub fn theta_edge(s: &Surface, theta: f64, off: f64) -> Option<f64> {
    let (a, b) = s.theta?;
    let step = 0.5 * (b - a) / (GRID - 1) as f64;
    if b - theta <= step {
        Some(b)
    } else if a != off && theta - a <= step {
        Some(a)
    } else {
        None
    }
}

/// The end of the ℓ box [−ln 2, ln 2] that the fitted `ell` is pinned at (the end grid point,
/// as for [`theta_edge`]).
pub fn ell_edge(ell: f64) -> Option<f64> {
    let step = 0.5 * 2.0 * ELL / (GRID - 1) as f64;
    if ELL - ell <= step {
        Some(ELL)
    } else if ell + ELL <= step {
        Some(-ELL)
    } else {
        None
    }
}

/// The least χ² a screened candidate could reach once refined, if each observable responds to
/// the mechanism monotonically across the explored range and by at most `allowance` × what
/// its screen measured, at every γ in the box (the screen sees neither the response's curve
/// nor how it changes with γ; the allowance stands in for both). Per observation, the values
/// the refined surface could then take form an envelope: at each ℓ of the grid (ℓ = 0 where γ
/// is a setting), from the γ-only value `null` to it plus `allowance` × the screen's effect
/// at either end of its θ box. The bound adds each observation's squared distance to its
/// envelope in units of its σ (which already holds the design runs' own error), each at its
/// own best ℓ, so it is below the χ² of any refined surface inside the envelope.
pub fn reach_chi2(obs: &[Obs], null: &Surface, screen: &Surface, allowance: f64) -> f64 {
    let Some((lo, hi)) = screen.theta else {
        return chi2(obs, null, 0.0, 0.0, None);
    };
    obs.iter()
        .map(|o| {
            let ells: Vec<f64> = if o.gamma_set {
                vec![0.0]
            } else {
                (0..GRID).map(grid_ell).collect()
            };
            ells.into_iter()
                .map(|l| {
                    let g = null.eval(&o.key, 0.0, l);
                    let ends = [lo, hi].map(|t| g + allowance * (screen.eval(&o.key, t, l) - g));
                    let (a, b) = (g.min(ends[0]).min(ends[1]), g.max(ends[0]).max(ends[1]));
                    let d = if o.recorded < a {
                        a - o.recorded
                    } else if o.recorded > b {
                        o.recorded - b
                    } else {
                        0.0
                    };
                    (d / o.sigma).powi(2)
                })
                .fold(f64::INFINITY, f64::min)
        })
        .sum()
}

/// An interval (lo, hi).
pub type Interval = (f64, f64);

/// Profile intervals of θ and ℓ where χ² (with the prior's term) ≤ min + scale, on the grid.
pub fn intervals(
    obs: &[Obs],
    s: &Surface,
    min: f64,
    scale: f64,
    prior: Option<Prior>,
) -> (Interval, Interval) {
    let prior = acting(obs, prior);
    let (a, b) = s.theta.unwrap_or((0.0, 0.0));
    let mut th = (f64::INFINITY, f64::NEG_INFINITY);
    let mut el = (f64::INFINITY, f64::NEG_INFINITY);
    for i in 0..GRID {
        let t = if s.theta.is_some() {
            grid(a, b, i)
        } else {
            0.0
        };
        for j in 0..GRID {
            let ell = grid_ell(j);
            if penalised(obs, s, t, ell, None, prior) <= min + scale {
                th = (th.0.min(t), th.1.max(t));
                el = (el.0.min(ell), el.1.max(ell));
            }
        }
    }
    (th, el)
}

/// Held-out error: the RMS standardised residual of each of `groups` groups predicted by a fit
/// without it (with the prior, where one is given).
pub fn heldout_rms(obs: &[Obs], s: &Surface, groups: usize, prior: Option<Prior>) -> f64 {
    let mut z2 = 0.0;
    let mut nz = 0usize;
    for gi in 0..groups {
        let (_, tt, ll) = minimise(obs, s, Some(gi), prior);
        for ob in obs.iter().filter(|ob| ob.key.0 == gi) {
            let l2 = if ob.gamma_set { 0.0 } else { ll };
            z2 += ((ob.recorded - s.eval(&ob.key, tt, l2)) / ob.sigma).powi(2);
            nz += 1;
        }
    }
    (z2 / nz.max(1) as f64).sqrt()
}

/// The q-quantile of `v` (the sorted value at index round(q (n − 1))).
pub fn percentile(mut v: Vec<f64>, q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[(q * (v.len() - 1) as f64).round() as usize]
}

/// The threshold on the largest Δχ² over `candidates`: its 99th percentile (at least 1) in
/// `draws` data sets drawn from the γ-only fit `null` with the recordings' σ (a parametric
/// bootstrap on the N(0, 1) stream `seed`, which includes the look-elsewhere effect of trying
/// every candidate). Every fit in it carries the prior, where one is given.
pub fn threshold(
    obs: &[Obs],
    null: &Surface,
    candidates: &[&Surface],
    draws: usize,
    seed: u64,
    prior: Option<Prior>,
) -> f64 {
    let (_, _, l0) = minimise(obs, null, None, prior);
    let mut gauss = super::noise::normal_stream(seed);
    let mut maxima = Vec::new();
    for _ in 0..draws {
        let fake: Vec<Obs> = obs
            .iter()
            .map(|ob| Obs {
                id: ob.id.clone(),
                key: ob.key,
                recorded: null.eval(&ob.key, 0.0, if ob.gamma_set { 0.0 } else { l0 })
                    + ob.sigma * gauss(),
                sigma: ob.sigma,
                gamma_set: ob.gamma_set,
            })
            .collect();
        let c0 = minimise(&fake, null, None, prior).0;
        let best = candidates
            .iter()
            .map(|s| c0 - minimise(&fake, s, None, prior).0)
            .fold(0.0, f64::max);
        maxima.push(best);
    }
    percentile(maxima, 0.99).max(1.0)
}

/// Widens the profile interval [lo, hi] about `v` by the 16th–84th percentile spread of the
/// surrogate optima `samples` (half-widths added in quadrature), clipped to `bounds`.
pub fn widen(v: f64, (lo, hi): Interval, samples: Vec<f64>, bounds: Interval) -> Interval {
    let (p16, p84) = (percentile(samples.clone(), 0.16), percentile(samples, 0.84));
    let wl = ((v - lo).powi(2) + (v - p16).max(0.0).powi(2)).sqrt();
    let wh = ((hi - v).powi(2) + (p84 - v).max(0.0).powi(2)).sqrt();
    ((v - wl).max(bounds.0), (v + wh).min(bounds.1))
}

/// The replicate spread of the baseline at one key.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Spread {
    pub mean: f64,
    /// Sample standard deviation over the replicate seeds.
    pub sd: f64,
    /// Seed 1's value (the design runs' common random numbers).
    pub seed1: f64,
}

/// One design point: a family (`None` = γ only) at θ and ℓ.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DesignPoint {
    pub family: Option<Mechanism>,
    pub theta: f64,
    pub ell: f64,
}

impl DesignPoint {
    /// Whether the point has its family's mechanism on (θ ≠ off).
    pub fn is_on(&self) -> bool {
        self.family
            .is_some_and(|m| self.theta != m.entry().parameters[0].off)
    }
}

/// A design: its points, the baseline spread at every key, and what each design run measured.
pub struct Design<'a> {
    pub points: &'a [DesignPoint],
    pub spread: &'a BTreeMap<Key, Spread>,
    /// The design runs' values, point by point and group by group within a point (point `pi`
    /// on group `g` at `pi × groups + g`).
    pub values: &'a [BTreeMap<(Observable, usize), f64>],
    pub groups: usize,
}

/// Per observable: the RMS residual of a family's design points about its surface in units of
/// their assumed error, at least 1 (only where the residual has degrees of freedom).
pub type Scatter = BTreeMap<Observable, f64>;

/// The basis terms (indices into `basis`) a family's design points determine. γ only: [1, ℓ,
/// ℓ²]. A candidate, on top of γ only: θ with one θ on, θ and θ² with two, and θℓ where a
/// point with the mechanism on lies off ℓ = 0 — the full 3 × 3 design gives [θ, θ², θℓ], its
/// screen (θ = max at ℓ = 0 only) a surface linear in θ.
pub fn basis_terms<'a>(
    family: Option<Mechanism>,
    points: impl Iterator<Item = &'a DesignPoint>,
) -> Vec<usize> {
    if family.is_none() {
        return vec![0, 2, 4];
    }
    let on: Vec<&DesignPoint> = points.filter(|p| p.is_on()).collect();
    let mut thetas: Vec<f64> = on.iter().map(|p| p.theta).collect();
    thetas.sort_by(f64::total_cmp);
    thetas.dedup();
    let mut used = vec![1];
    if thetas.len() >= 2 {
        used.push(3);
    }
    if on.iter().any(|p| p.ell != 0.0) {
        used.push(5);
    }
    used
}

/// A surrogate-bootstrap draw: the N(0, 1) stream and the family's design scatter.
pub struct Jitter<'a> {
    pub normal: &'a mut dyn FnMut() -> f64,
    pub scatter: &'a Scatter,
}

impl Design<'_> {
    fn value(&self, pi: usize, key: &Key) -> Option<f64> {
        self.values[pi * self.groups + key.0]
            .get(&(key.1, key.2))
            .copied()
    }

    /// The response surfaces of `family` and its design scatter. γ only (`null` = None): [1, ℓ,
    /// ℓ²] through its points. A candidate: the γ-only surface `null` plus [θ, θ², θℓ] fitted
    /// to what its points add, so that the families are nested (θ = off is exactly the γ-only
    /// model, and Δχ² ≥ 0). With `jitter`, a surrogate-bootstrap replicate: every design value
    /// moved by its error.
    pub fn fit_surface(
        &self,
        family: Option<Mechanism>,
        null: Option<&Surface>,
        jitter: Option<Jitter>,
    ) -> Result<(Surface, Scatter)> {
        let mut jitter = jitter;
        let idx: Vec<usize> = self
            .points
            .iter()
            .enumerate()
            .filter(|(_, p)| p.family == family)
            .map(|(i, _)| i)
            .collect();
        let mut coef = BTreeMap::new();
        // Per observable: Σ (residual / assumed error)² and the residual degrees of freedom of
        // the candidate's points with the mechanism on (a θ = off point adds nothing to the θ
        // terms).
        let mut scatter: BTreeMap<Observable, (f64, usize)> = BTreeMap::new();
        let crn = family.is_none_or(|m| m.keeps_particles());
        let used = basis_terms(family, idx.iter().map(|&i| &self.points[i]));
        for (&key, sp) in self.spread {
            let mut rows = Vec::new();
            let mut ys = Vec::new();
            let mut errs = Vec::new();
            let mut ons = Vec::new();
            // One draw per observation for a candidate that keeps the particles: its points
            // share seed 1, so their errors against the baseline's seed-1 runs are one
            // realisation's, common to all of them (independent draws would let the
            // surface average out an error it cannot).
            let common = match (&mut jitter, family) {
                (Some(j), Some(_)) if crn => (j.normal)(),
                _ => 0.0,
            };
            for &pi in &idx {
                let p = self.points[pi];
                if let Some(v) = self.value(pi, &key) {
                    rows.push(basis(p.theta, p.ell));
                    // Common random numbers: where the family draws the same particles for a
                    // seed, shift onto the replicate mean at the baseline; the point's error is
                    // then the difference of two realisations, √2·s. A family that draws other
                    // particles (a fines tail resamples every diameter) is one independent
                    // realisation per point (seeds 101, …), error s, and is not shifted: the
                    // baseline's seed-1 offset would only add its own error to every point.
                    // With `jitter`, a surrogate bootstrap replicate: the point's error drawn
                    // as that, times the family's measured scatter factor, times N(0, 1) —
                    // the common draw where the points share their particles, and none at
                    // θ = off, which is the γ-only run itself.
                    let (shift, err) = if crn {
                        (sp.mean - sp.seed1, std::f64::consts::SQRT_2 * sp.sd)
                    } else {
                        (0.0, sp.sd)
                    };
                    let on = p.is_on();
                    let e = match &mut jitter {
                        None => 0.0,
                        Some(_) if family.is_some() && !on => 0.0,
                        Some(j) if family.is_some() && crn => {
                            err * j.scatter.get(&key.1).copied().unwrap_or(1.0) * common
                        }
                        Some(j) => {
                            err * j.scatter.get(&key.1).copied().unwrap_or(1.0) * (j.normal)()
                        }
                    };
                    let y = v + shift + e;
                    ys.push(match null {
                        Some(n) => y - n.eval(&key, 0.0, p.ell),
                        None => y,
                    });
                    errs.push(err);
                    ons.push(on);
                }
            }
            let used = &used;
            if rows.len() < used.len() {
                return Err(SurfaceError::TooFewRuns {
                    family,
                    observable: key.1,
                    group: key.0,
                });
            }
            let mut c = lstsq(&rows, &ys, used);
            if null.is_some() {
                let on: Vec<usize> = (0..rows.len()).filter(|&i| ons[i]).collect();
                if on.len() > used.len() {
                    let e = scatter.entry(key.1).or_insert((0.0, 0));
                    for &i in &on {
                        let fit: f64 = used.iter().map(|&u| rows[i][u] * c[u]).sum();
                        if errs[i] > 0.0 {
                            e.0 += ((ys[i] - fit) / errs[i]).powi(2);
                        }
                    }
                    e.1 += on.len() - used.len();
                }
            }
            if let Some(n) = null {
                for (ci, ni) in c.iter_mut().zip(&n.coef[&key]) {
                    *ci += ni;
                }
            }
            coef.insert(key, c);
        }
        // The scatter factor: the design points' RMS standardised residual about the surface,
        // never below 1 (the assumed error is a floor: it holds when the mechanism leaves the
        // run-to-run spread as the baseline's).
        let factor = scatter
            .into_iter()
            .filter(|(_, (_, dof))| *dof > 0)
            .map(|(o, (ss, dof))| (o, (ss / dof as f64).sqrt().max(1.0)))
            .collect();
        // The θ box: the catalog's lower end up to the highest θ the family's points reach
        // (the catalog's top, or the top of a range the search cut where a screen failed),
        // so that no fit reaches into a part of the range that was not run.
        let top = idx
            .iter()
            .map(|&i| self.points[i].theta)
            .fold(f64::NEG_INFINITY, f64::max);
        Ok((
            Surface {
                coef,
                theta: family.map(|m| {
                    let p = &m.entry().parameters[0];
                    let hi = if top.is_finite() && top > p.off {
                        top
                    } else {
                        p.max
                    };
                    (p.off.min(p.min), hi)
                }),
            },
            factor,
        ))
    }

    /// The surrogate bootstrap: `draws` refits of every surface (γ only, then each of
    /// `candidates` with its design scatter) with the design values moved by their error
    /// (`fit_surface`), each re-minimised on the recordings `obs` with the `prior`. Returns the
    /// optima (θ, ℓ) per family, γ only first; where the prior acts (`acting`), one more at the
    /// end: γ only re-minimised without it (γ moving freely in its box).
    pub fn surrogate_optima(
        &self,
        obs: &[Obs],
        candidates: &[(Mechanism, &Scatter)],
        draws: usize,
        seed: u64,
        prior: Option<Prior>,
    ) -> Result<Vec<Vec<(f64, f64)>>> {
        let mut normal = super::noise::normal_stream(seed);
        let free = acting(obs, prior).is_some();
        let mut optima: Vec<Vec<(f64, f64)>> =
            vec![Vec::new(); candidates.len() + 1 + usize::from(free)];
        let none = BTreeMap::new();
        for _ in 0..draws {
            let jitter = Jitter {
                normal: &mut normal,
                scatter: &none,
            };
            let (null_b, _) = self.fit_surface(None, None, Some(jitter))?;
            let (_, _, l) = minimise(obs, &null_b, None, prior);
            optima[0].push((0.0, l));
            if free {
                let (_, _, l) = minimise(obs, &null_b, None, None);
                optima[candidates.len() + 1].push((0.0, l));
            }
            for (ci, &(m, scatter)) in candidates.iter().enumerate() {
                let jitter = Jitter {
                    normal: &mut normal,
                    scatter,
                };
                let (s_b, _) = self.fit_surface(Some(m), Some(&null_b), Some(jitter))?;
                let (_, t, l) = minimise(obs, &s_b, None, prior);
                optima[ci + 1].push((t, l));
            }
        }
        Ok(optima)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const K: Key = (0, Observable::AreaRatio, 0);

    fn obs(key: Key, recorded: f64, sigma: f64, gamma_set: bool) -> Obs {
        Obs {
            id: format!("{key:?}"),
            key,
            recorded,
            sigma,
            gamma_set,
        }
    }

    fn surface(coef: [(Key, [f64; 6]); 1], theta: Option<(f64, f64)>) -> Surface {
        Surface {
            coef: coef.into_iter().collect(),
            theta,
        }
    }

    /// The grid steps of θ over (a, b) and of ℓ.
    fn steps(a: f64, b: f64) -> (f64, f64) {
        ((b - a) / (GRID - 1) as f64, 2.0 * ELL / (GRID - 1) as f64)
    }

    #[test]
    fn least_squares_recovers_an_exact_quadratic_surface() {
        let truth = [0.3, -1.2, 0.5, 2.0, -0.7, 0.25];
        let mut rows = Vec::new();
        let mut y = Vec::new();
        for t in [0.0, 0.15, 0.3] {
            for l in [-ELL, 0.0, ELL] {
                let b = basis(t, l);
                y.push(b.iter().zip(&truth).map(|(x, c)| x * c).sum());
                rows.push(b);
            }
        }
        let c = lstsq(&rows, &y, &[0, 1, 2, 3, 4, 5]);
        for (a, b) in c.iter().zip(&truth) {
            assert!((a - b).abs() < 1e-9, "{c:?}");
        }
        // Only the γ terms: the θ columns stay zero.
        let c = lstsq(&rows[..3], &y[..3], &[0, 2, 4]);
        assert_eq!((c[1], c[3], c[5]), (0.0, 0.0, 0.0));
    }

    #[test]
    fn a_quadratic_surface_with_a_known_minimum_is_recovered_and_minimised() {
        // y(θ, ℓ) = 2 + 3(θ − 0.15)² + 5(ℓ − 0.2)² − (θ − 0.15)(ℓ − 0.2): positive definite
        // (4·3·5 > 1), minimum 2 at θ = 0.15, ℓ = 0.2. Fitted through its 3 × 3 design, then
        // recorded as one observation at 2 with σ = 1: χ² = (y − 2)², 0 at the minimum. θ = 0.15 is a grid point of (0, 0.3); ℓ = 0.2 is not, so the grid
        // minimum lies within half an ℓ step of it.
        let f = |t: f64, l: f64| {
            let (dt, dl) = (t - 0.15, l - 0.2);
            2.0 + 3.0 * dt * dt + 5.0 * dl * dl - dt * dl
        };
        let mut rows = Vec::new();
        let mut y = Vec::new();
        for t in [0.0, 0.15, 0.3] {
            for l in [-ELL, 0.0, ELL] {
                rows.push(basis(t, l));
                y.push(f(t, l));
            }
        }
        let c = lstsq(&rows, &y, &[0, 1, 2, 3, 4, 5]);
        let s = surface([(K, c)], Some((0.0, 0.3)));
        for (t, l) in [(0.07, -0.3), (0.15, 0.2), (0.29, 0.6)] {
            assert!((s.eval(&K, t, l) - f(t, l)).abs() < 1e-10);
        }
        let o = [obs(K, 2.0, 1.0, false)];
        let (_, dl) = steps(0.0, 0.3);
        let (chi, t, l) = minimise(&o, &s, None, None);
        assert!((t - 0.15).abs() < 1e-12, "θ = {t}");
        assert!((l - 0.2).abs() <= 0.5 * dl + 1e-12, "ℓ = {l}");
        // The grid minimum's χ² is the surface's rise there squared, (y − 2)², with y within
        // the fit's rounding (1e-10, above) of f: at most (5 (dl/2)² + 1e-10)².
        assert_eq!(chi, (s.eval(&K, t, l) - 2.0).powi(2));
        assert!(chi <= (5.0 * (0.5 * dl).powi(2) + 1e-10).powi(2));
    }

    #[test]
    fn chi2_of_exact_data_is_zero() {
        // Recordings made from the surface itself at (θ, ℓ) = (0.4, 0), a grid point: χ² = 0
        // there, and a shift of θ by δ on a surface linear in θ with slope 1 and σ = 0.5 costs
        // (δ / 0.5)² per observation.
        let s = surface([(K, [1.0, 1.0, 0.5, 0.0, 0.0, 0.0])], Some((0.0, 1.0)));
        let keys: Vec<Key> = (0..3).map(|g| (g, Observable::AreaRatio, 0)).collect();
        let coef = keys
            .iter()
            .map(|k| (*k, [1.0, 1.0, 0.5, 0.0, 0.0, 0.0]))
            .collect();
        let s3 = Surface { coef, ..s.clone() };
        let o: Vec<Obs> = keys
            .iter()
            .map(|&k| obs(k, s3.eval(&k, 0.4, 0.0), 0.5, false))
            .collect();
        assert_eq!(chi2(&o, &s3, 0.4, 0.0, None), 0.0);
        let shifted = chi2(&o, &s3, 0.5, 0.0, None);
        assert!(
            (shifted - 3.0 * (0.1f64 / 0.5).powi(2)).abs() < 1e-12,
            "{shifted}"
        );
        // Leaving a group out drops its term.
        assert!((chi2(&o, &s3, 0.5, 0.0, Some(1)) - 2.0 * 0.04).abs() < 1e-12);
        // Where γ is a setting, ℓ does not act.
        let set = [obs(K, s.eval(&K, 0.4, 0.0), 0.5, true)];
        assert_eq!(chi2(&set, &s, 0.4, 0.6, None), 0.0);
        // Exact data also predict each held-out group exactly: the others' grid minimum is the
        // truth (on θ + ℓ/2 = 0.4, θ a multiple of 1/60 and ℓ of ln 2/30, only ℓ = 0 lies; the
        // grid's ℓ = 0 is 0 to rounding).
        assert!(heldout_rms(&o, &s3, 3, None) < 1e-12);
    }

    #[test]
    fn the_grid_minimum_and_interval_of_a_known_chi2() {
        // One observation y = θ recorded at 0.1 with σ = 0.0101: minimum at θ = 0.1, and
        // χ² ≤ 1 for |θ − 0.1| ≤ 0.0101, i.e. the grid points 0.09 … 0.11 (step 0.005).
        let s = surface([(K, [0.0, 1.0, 0.0, 0.0, 0.0, 0.0])], Some((0.0, 0.3)));
        let o = [obs(K, 0.1, 0.0101, true)];
        let (c, t, _) = minimise(&o, &s, None, None);
        assert!(c < 1e-20 && (t - 0.1).abs() < 1e-12);
        let ((lo, hi), _) = intervals(&o, &s, c, 1.0, None);
        assert!(
            (lo - 0.09).abs() < 1e-9 && (hi - 0.11).abs() < 1e-9,
            "{lo} {hi}"
        );
    }

    #[test]
    fn intervals_of_a_parabola_at_delta_chi2_one_are_one_sigma() {
        // y = ℓ recorded at 0 with σ: χ² = (ℓ/σ)², which rises by 1 at ℓ = ±σ. With σ a whole
        // number of grid steps (10 steps of ln 2/30) the interval's ends are grid points, ±σ
        // to rounding; a scale of 4 (Δχ² = 4) gives ±2σ.
        let (_, dl) = steps(0.0, 1.0);
        let sigma = 10.0 * dl * (1.0 + 1e-9);
        let s = surface([(K, [0.0, 0.0, 1.0, 0.0, 0.0, 0.0])], None);
        let o = [obs(K, 0.0, sigma, false)];
        let (c, _, l) = minimise(&o, &s, None, None);
        assert!(c < 1e-20 && l.abs() < 1e-12, "{c} {l}");
        let ((tlo, thi), (lo, hi)) = intervals(&o, &s, c, 1.0, None);
        assert_eq!((tlo, thi), (0.0, 0.0), "γ only: θ stays 0");
        assert!((lo + sigma).abs() < 1e-6 * sigma && (hi - sigma).abs() < 1e-6 * sigma);
        let (_, (lo, hi)) = intervals(&o, &s, c, 4.0, None);
        assert!((lo + 2.0 * sigma).abs() < 1e-6 * sigma && (hi - 2.0 * sigma).abs() < 1e-6 * sigma);
        // In θ on (−1, 1), with ℓ free and inactive (γ a setting): ±σ exactly on the grid.
        let (dt, _) = steps(-1.0, 1.0);
        let sigma = 6.0 * dt * (1.0 + 1e-9);
        let s = surface([(K, [0.0, 1.0, 0.0, 0.0, 0.0, 0.0])], Some((-1.0, 1.0)));
        let o = [obs(K, 0.0, sigma, true)];
        let ((lo, hi), _) = intervals(&o, &s, 0.0, 1.0, None);
        assert!((lo + sigma).abs() < 1e-6 * sigma && (hi - sigma).abs() < 1e-6 * sigma);
    }

    #[test]
    fn the_edge_of_the_range_is_its_end_grid_point() {
        // θ on [0, 0.3] with off = 0: the top grid point is the upper end, its neighbour is
        // inside; the lower end is off, so never an edge.
        let s = surface([(K, [0.0; 6])], Some((0.0, 0.3)));
        assert_eq!(theta_edge(&s, grid(0.0, 0.3, GRID - 1), 0.0), Some(0.3));
        assert_eq!(theta_edge(&s, grid(0.0, 0.3, GRID - 2), 0.0), None);
        assert_eq!(theta_edge(&s, grid(0.0, 0.3, GRID - 3), 0.0), None);
        assert_eq!(theta_edge(&s, 0.0, 0.0), None);
        assert_eq!(theta_edge(&s, grid(0.0, 0.3, 1), 0.0), None);
        // A range whose lower end is not off: that end is an edge too.
        let s = surface([(K, [0.0; 6])], Some((-1.0, 1.0)));
        assert_eq!(theta_edge(&s, -1.0, 0.0), Some(-1.0));
        assert_eq!(theta_edge(&s, grid(-1.0, 1.0, 1), 0.0), None);
        assert_eq!(theta_edge(&s, grid(-1.0, 1.0, 2), 0.0), None);
        // γ only has no θ.
        assert_eq!(theta_edge(&surface([(K, [0.0; 6])], None), 0.3, 0.0), None);
        // ℓ on [−ln 2, ln 2].
        for (j, edge) in [
            (0, Some(-ELL)),
            (1, None),
            (2, None),
            (GRID / 2, None),
            (GRID - 3, None),
            (GRID - 2, None),
            (GRID - 1, Some(ELL)),
        ] {
            assert_eq!(ell_edge(grid_ell(j)), edge, "grid point {j}");
        }
    }

    #[test]
    fn the_prior_pulls_the_fit_towards_the_calibration() {
        // y = ℓ recorded at 0.5 with σ = 0.05, prior σ of ln γ = 0.1: the objective
        // ((0.5 − ℓ)/0.05)² + (ℓ/0.1)² has its minimum 20 at ℓ = 0.4, and its curvature
        // 1/0.05² + 1/0.1² = 500 gives a ±1/√500 interval at Δχ² = 1.
        let s = surface([(K, [0.0, 0.0, 1.0, 0.0, 0.0, 0.0])], None);
        let o = [obs(K, 0.5, 0.05, false)];
        let prior = Some(Prior { sigma_ln: 0.1 });
        let (_, dl) = steps(0.0, 1.0);
        let (c, _, l) = minimise(&o, &s, None, prior);
        assert!((l - 0.4).abs() <= 0.5 * dl + 1e-12, "ℓ = {l}");
        assert_eq!(c, objective(&o, &s, 0.0, l, None, prior));
        assert!(
            (c - 20.0).abs() <= 500.0 * (0.5 * dl).powi(2) + 1e-9,
            "χ² = {c}"
        );
        let (_, (lo, hi)) = intervals(&o, &s, c, 1.0, prior);
        let half = 1.0 / 500f64.sqrt();
        assert!((lo - (l - half)).abs() <= dl && (hi - (l + half)).abs() <= dl);
        // Without the prior, the recordings alone: ℓ = 0.5, and the objective is χ² itself.
        let (c0, _, l0) = minimise(&o, &s, None, None);
        assert!(
            (l0 - 0.5).abs() <= 0.5 * dl + 1e-12 && c0 < 1.0,
            "{c0} {l0}"
        );
        for l in [-0.3, 0.0, 0.41] {
            let (a, b) = (
                objective(&o, &s, 0.0, l, None, None),
                chi2(&o, &s, 0.0, l, None),
            );
            assert_eq!(a.to_bits(), b.to_bits());
        }
        // Where γ is every group's setting, no prior acts.
        let set = [obs(K, 0.5, 0.05, true)];
        assert_eq!(acting(&set, prior), None);
        assert_eq!(
            minimise(&set, &s, None, prior),
            minimise(&set, &s, None, None)
        );
    }

    #[test]
    fn percentile_and_widening_on_a_constructed_distribution() {
        // 0, 1, …, 100 shuffled: the q-quantile is round(100 q).
        let v: Vec<f64> = (0..=100).map(|i| ((i * 37) % 101) as f64).collect();
        assert_eq!(percentile(v.clone(), 0.16), 16.0);
        assert_eq!(percentile(v.clone(), 0.84), 84.0);
        assert_eq!(percentile(v, 0.99), 99.0);
        // Optima spread ±0.34 about v = 0.5 (16th and 84th percentiles), a profile interval
        // [0.4, 0.7]: half-widths √(0.1² + 0.34²) and √(0.2² + 0.34²).
        let samples: Vec<f64> = (0..=100).map(|i| 0.5 + 0.01 * (i as f64 - 50.0)).collect();
        let (lo, hi) = widen(0.5, (0.4, 0.7), samples.clone(), (-10.0, 10.0));
        assert!(
            (lo - (0.5 - (0.01f64 + 0.34 * 0.34).sqrt())).abs() < 1e-12,
            "{lo}"
        );
        assert!(
            (hi - (0.5 + (0.04f64 + 0.34 * 0.34).sqrt())).abs() < 1e-12,
            "{hi}"
        );
        // Clipped to the design box.
        assert_eq!(widen(0.5, (0.4, 0.7), samples, (0.3, 0.8)), (0.3, 0.8));
        // Optima all at v add nothing; optima all beyond the interval's side only widen it.
        assert_eq!(widen(0.5, (0.4, 0.7), vec![0.5; 9], (0.0, 1.0)), (0.4, 0.7));
        let (lo, hi) = widen(0.5, (0.4, 0.7), vec![0.6; 9], (0.0, 1.0));
        assert!(lo == 0.4 && (hi - 0.5 - (0.04f64 + 0.01).sqrt()).abs() < 1e-12);
    }

    #[test]
    fn the_bootstrap_threshold_is_the_99th_percentile_of_a_known_distribution() {
        // One observation with σ = 1 and γ a setting; the γ-only surface predicts 0, so each
        // bootstrap data set is one N(0, 1) draw g and its γ-only χ² is g². The one candidate
        // is y = θ on θ ∈ [−5, 5]: its grid minimum lies within half a θ step (1/12) of g
        // when |g| ≤ 5, so Δχ² ∈ [g² − 1/144, g²]. The threshold is the 99th percentile of
        // Δχ² (at least 1): within 1/144 below that of g² on the same stream.
        let null = surface([(K, [0.0; 6])], None);
        let cand = surface([(K, [0.0, 1.0, 0.0, 0.0, 0.0, 0.0])], Some((-5.0, 5.0)));
        let o = [obs(K, 0.3, 1.0, true)];
        let (draws, seed) = (400, 7);
        let mut gauss = crate::discrepancy::noise::normal_stream(seed);
        let g2: Vec<f64> = (0..draws).map(|_| gauss().powi(2)).collect();
        assert!(g2.iter().all(|x| *x < 25.0));
        let q = percentile(g2, 0.99).max(1.0);
        let t = threshold(&o, &null, &[&cand], draws, seed, None);
        assert!(t <= q + 1e-12 && t >= q - 1.0 / 144.0 - 1e-12, "{t} vs {q}");
        // No candidate (or one that cannot improve on γ only): the floor of 1.
        assert_eq!(threshold(&o, &null, &[], draws, seed, None), 1.0);
        assert_eq!(threshold(&o, &null, &[&null], draws, seed, None), 1.0);
    }

    /// A design's owned parts, for `Design` to borrow.
    struct Exact {
        points: Vec<DesignPoint>,
        values: Vec<BTreeMap<(Observable, usize), f64>>,
        spread: BTreeMap<Key, Spread>,
    }

    impl Exact {
        fn design(&self) -> Design<'_> {
            Design {
                points: &self.points,
                spread: &self.spread,
                values: &self.values,
                groups: 1,
            }
        }
    }

    /// The exact design values of a known surface on one group: γ only's three points give
    /// `null_f(ℓ)`, the candidate's at `thetas` × the three ℓ give `cand_f(θ, ℓ)`; the
    /// baseline's replicates agree exactly (sd 0, mean = seed 1), so nothing is shifted.
    fn exact_design(
        m: Mechanism,
        thetas: [f64; 3],
        null_f: impl Fn(f64) -> f64,
        cand_f: impl Fn(f64, f64) -> f64,
    ) -> Exact {
        let mut points = Vec::new();
        for l in [-ELL, 0.0, ELL] {
            points.push(DesignPoint {
                family: None,
                theta: 0.0,
                ell: l,
            });
        }
        for t in thetas {
            for l in [-ELL, 0.0, ELL] {
                points.push(DesignPoint {
                    family: Some(m),
                    theta: t,
                    ell: l,
                });
            }
        }
        let values = points
            .iter()
            .map(|pt| {
                let y = match pt.family {
                    None => null_f(pt.ell),
                    Some(_) => cand_f(pt.theta, pt.ell),
                };
                [((K.1, K.2), y)].into_iter().collect()
            })
            .collect();
        let spread = [(
            K,
            Spread {
                mean: 1.0,
                sd: 0.0,
                seed1: 1.0,
            },
        )]
        .into_iter()
        .collect();
        Exact {
            points,
            values,
            spread,
        }
    }

    #[test]
    fn nested_surfaces_through_an_exact_design() {
        // Design values of a known surface on one group: γ only y = 1 + 2ℓ + ℓ², the candidate
        // adds 0.5θ − θ² + 0.3θℓ. The baseline replicates agree exactly (sd 0, mean = seed 1),
        // so nothing is shifted: the fitted surfaces are the truth. The candidate's 6 points
        // with the mechanism on leave 3 degrees of freedom over its 3 θ terms, with zero
        // error, so its scatter factor is the floor, 1.
        let m = Mechanism::RollingResistance;
        let p = m.entry().parameters[0].clone();
        let null_f = |l: f64| 1.0 + 2.0 * l + l * l;
        let cand_f = |t: f64, l: f64| null_f(l) + 0.5 * t - t * t + 0.3 * t * l;
        let exact = exact_design(m, [p.off, 0.5 * (p.off + p.max), p.max], null_f, cand_f);
        let design = exact.design();
        let (null, _) = design.fit_surface(None, None, None).unwrap();
        let (cand, scatter) = design.fit_surface(Some(m), Some(&null), None).unwrap();
        assert_eq!(null.theta, None);
        assert_eq!(cand.theta, Some((p.off.min(p.min), p.max)));
        for (t, l) in [(0.0, 0.0), (0.1, -0.5), (p.max, ELL)] {
            assert!((null.eval(&K, t, l) - null_f(l)).abs() < 1e-9);
            assert!((cand.eval(&K, t, l) - cand_f(t, l)).abs() < 1e-9);
        }
        assert_eq!(scatter.get(&K.1), Some(&1.0));
        // With sd = 0 the surrogate bootstrap moves nothing: every optimum is the fit's own.
        let o = [obs(K, cand_f(0.1, 0.2), 0.05, false)];
        let optima = design
            .surrogate_optima(&o, &[(m, &scatter)], 3, 1, None)
            .unwrap();
        let (_, t, l) = minimise(&o, &cand, None, None);
        assert!(optima[1].iter().all(|&x| x == (t, l)));
    }
    #[test]
    fn a_cut_range_bounds_the_surface_and_pins_a_fit_at_its_new_top() {
        // The full design of a range the search cut to [0, 0.15] (its screen at 0.3 failed):
        // the candidate adds 2θ to γ only, exactly. Recordings made at θ = 0.25, beyond the
        // cut, are fitted at the cut top and flagged there, not extrapolated into (0.15, 0.3].
        let m = Mechanism::RollingResistance;
        let null_f = |l: f64| 1.0 + 2.0 * l + l * l;
        let cand_f = |t: f64, l: f64| null_f(l) + 2.0 * t;
        let exact = exact_design(m, [0.0, 0.075, 0.15], null_f, cand_f);
        let design = exact.design();
        let (null, _) = design.fit_surface(None, None, None).unwrap();
        let (cand, _) = design.fit_surface(Some(m), Some(&null), None).unwrap();
        assert_eq!(cand.theta, Some((0.0, 0.15)));
        // γ held at the calibration (a setting), so only θ moves.
        let o = [obs(K, cand_f(0.25, 0.0), 0.01, true)];
        let (c, t, _) = minimise(&o, &cand, None, None);
        assert!((t - 0.15).abs() < 1e-12, "{t}");
        assert_eq!(theta_edge(&cand, t, 0.0), Some(0.15));
        // What is left is the 2 × 0.1 the cut range cannot reach, in units of σ, squared.
        assert!((c - (0.2f64 / 0.01).powi(2)).abs() < 1e-6 * c, "{c}");
    }
    #[test]
    fn the_reach_of_a_screen_is_the_envelope_its_effect_allows() {
        // γ only: y = 10 + ℓ; the screen adds 2θ on θ ∈ [0, 0.5] (effect 1 at the top).
        let null = surface([(K, [10.0, 0.0, 1.0, 0.0, 0.0, 0.0])], None);
        let screen = surface([(K, [10.0, 2.0, 1.0, 0.0, 0.0, 0.0])], Some((0.0, 0.5)));
        // γ a setting (ℓ = 0): the envelope with allowance 2 is [10, 12].
        let at = |r: f64| reach_chi2(&[obs(K, r, 0.5, true)], &null, &screen, 2.0);
        assert_eq!(at(11.5), 0.0);
        assert!((at(13.0) - 4.0).abs() < 1e-12); // 1 above the envelope, σ = 0.5
        assert!((at(9.0) - 4.0).abs() < 1e-12); // 1 below it
        // γ free: ℓ up to ln 2 lifts the envelope's top to 12 + ln 2.
        let free = reach_chi2(&[obs(K, 13.0, 0.5, false)], &null, &screen, 2.0);
        assert!((free - ((1.0 - ELL) / 0.5).powi(2)).abs() < 1e-9, "{free}");
        // The bound is never above the χ² of a surface inside the envelope, here the screen's
        // own minimum, nor above γ only's.
        let o = [obs(K, 13.0, 0.5, false), obs(K, 9.5, 0.5, true)];
        let (c, _, _) = minimise(&o, &screen, None, None);
        let (c0, _, _) = minimise(&o, &null, None, None);
        let r = reach_chi2(&o, &null, &screen, 2.0);
        assert!(r <= c + 1e-12 && r <= c0 + 1e-12, "{r} {c} {c0}");
    }
}

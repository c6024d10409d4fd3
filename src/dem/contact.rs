//! The contact law: a fixed sequence of sub-models, as in LAMMPS `pair granular`.
//!
//! Geometry is computed once by the caller ([`ContactGeometry`], [`ContactKinematics`]); then
//! [`evaluate`] runs **normal → damping → critical force → tangential → rolling** on it, with the
//! per-contact history passed as `&mut`. Walls use the same law with the wall as partner
//! (infinite radius, so `R* = R_i` and `m* = m_i`, and the wall's surface velocity).
//!
//! Sign conventions: `n` is the unit vector from partner j to particle i, `δ = R_i + R_j − r` the
//! overlap (positive in compression), forces are those acting on i (j gets the opposite).
//!
//! 1. **Normal, JKR** (Johnson, Kendall & Roberts 1971; the paper's Eq. (1); LAMMPS `jkr`):
//!    `F_ne = 4E*a³/(3R*) − 4·sqrt(πγE*)·a^{3/2}`, with the contact radius a the largest root of
//!    `δ = a²/R* − 2·sqrt(πγa/E*)`. A contact forms at δ = 0 and, once formed, survives in tension
//!    down to `δ_c = −(3π²γ²R*/(16E*²))^{1/3}`, the overlap at which `F_ne` reaches the pull-off
//!    force `−3πγR*`. With γ = 0 this is Hertz: `a = sqrt(R*δ)`, `F_ne = (4/3)E*·a·δ`.
//! 2. **Damping**: `F_nd = −α·sqrt(m*·k_n)·v_n` with `k_n = (4/3)E*·a` (Tsuji et al. 1992, the form of
//!    LAMMPS `damping tsuji`); α comes from the restitution coefficient, exactly
//!    ([`DampingModel::Restitution`], see `restitution`) or by Tsuji's polynomial as LAMMPS does
//!    ([`DampingModel::TsujiPolynomial`]).
//! 3. **Critical force** (Thornton 1991; LAMMPS): `F_crit = |F_ne + 2·F_pulloff|`, `F_pulloff = 3πγR*`.
//! 4. **Tangential, Mindlin** (LAMMPS `tangential mindlin NULL`): `k_t = 8G*a`; the history ξ is the
//!    tangential displacement, rotated into the current tangent plane (magnitude kept), advanced by
//!    `v_t·dt`; `F_t = −k_t·ξ − η_t·v_t` with `η_t = x_t·η_n`; when `|F_t| > μ_s·F_crit` the force is
//!    capped and ξ reset so that the spring alone carries the cap.
//! 5. **Rolling, spring–dashpot–slider** (Luding 2008; LAMMPS `rolling sds`): rolling velocity
//!    `v_r = R*·(ω_i − ω_j) × n`, history ξ_r as for sliding, `F_r = −k_r·ξ_r − η_r·v_r` capped at
//!    `μ_r·F_crit`, torque `R*·(n × F_r)` on i and its opposite on j. Off when μ_r = 0.

use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

use super::material::PairParams;
use super::{V3, v3};

/// How the damping coefficient α is obtained from the restitution coefficient.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DampingModel {
    /// α inverted exactly from e for a Hertz contact (default).
    #[default]
    Restitution,
    /// α from Tsuji's polynomial in e, as LAMMPS `damping coeff_restitution` computes it.
    TsujiPolynomial,
}

/// Tangential (sliding) sub-model; in YAML `{model: mindlin, damping_ratio: 1.0}`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "model", rename_all = "snake_case", deny_unknown_fields)]
pub enum TangentialModel {
    /// No tangential force (frictionless spheres).
    None,
    /// Mindlin stiffness `k_t = 8G*a` with history and a Coulomb cap.
    Mindlin {
        /// Tangential damping as a multiple of the normal damping coefficient η_n [-].
        #[serde(default = "one")]
        damping_ratio: f64,
    },
}

impl Default for TangentialModel {
    fn default() -> Self {
        TangentialModel::Mindlin { damping_ratio: 1.0 }
    }
}

fn one() -> f64 {
    1.0
}

/// Rolling-resistance sub-model; in YAML `{model: sds, stiffness_ratio: 1.0, damping_ratio: 1.0}`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "model", rename_all = "snake_case", deny_unknown_fields)]
pub enum RollingModel {
    /// No rolling resistance.
    None,
    /// Spring–dashpot–slider; active for contacts whose μ_r > 0.
    Sds {
        /// Rolling spring stiffness as a multiple of the current `k_t` [-].
        #[serde(default = "one")]
        stiffness_ratio: f64,
        /// Rolling damping as a multiple of the tangential damping coefficient η_t [-].
        #[serde(default = "one")]
        damping_ratio: f64,
    },
}

impl Default for RollingModel {
    fn default() -> Self {
        RollingModel::Sds {
            stiffness_ratio: 1.0,
            damping_ratio: 1.0,
        }
    }
}

/// The contact law: one choice per sub-model. The normal model is always JKR (γ = 0 is Hertz).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ContactModel {
    /// Normal damping from restitution.
    #[serde(default)]
    pub damping: DampingModel,
    /// Tangential sub-model.
    #[serde(default)]
    pub tangential: TangentialModel,
    /// Rolling sub-model (inactive for μ_r = 0).
    #[serde(default)]
    pub rolling: RollingModel,
}

impl ContactModel {
    /// Whether any contact can carry rolling history (decides whether it is stored at all).
    pub fn has_rolling(&self) -> bool {
        !matches!(self.rolling, RollingModel::None)
    }
}

/// Geometry of one contact, computed once per step.
#[derive(Debug, Clone, Copy)]
pub struct ContactGeometry {
    /// Unit normal from partner j to particle i [-].
    pub normal: V3,
    /// Overlap δ = R_i + R_j − r [m] (positive in compression).
    pub delta: f64,
    /// Effective radius R* [m], Eq. (3).
    pub r_eff: f64,
    /// Effective mass m* = m_i m_j/(m_i + m_j) [kg].
    pub m_eff: f64,
}

/// Relative motion at one contact.
#[derive(Debug, Clone, Copy)]
pub struct ContactKinematics {
    /// Relative velocity of the centres v_i − v_j [m/s] (for a wall: v_i − wall surface velocity).
    pub v_rel: V3,
    /// R_i·ω_i + R_j·ω_j [m/s] (for a wall: R_i·ω_i).
    pub w_sum: V3,
    /// ω_i − ω_j [rad/s] (for a wall: ω_i).
    pub w_rel: V3,
}

/// Per-contact history. SI units.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct History {
    /// Square root of the contact radius at the last step, sqrt(a) [m^{1/2}]; 0 when there is no
    /// contact. A positive value means the contact is established (JKR contacts then survive in
    /// tension), and it is the warm start of the next step's JKR solve (which works in sqrt(a)).
    pub sqrt_a: f64,
    /// Tangential displacement ξ_t [m].
    pub xi_t: [f64; 3],
}

impl History {
    /// Whether the contact is established.
    #[inline]
    pub fn touching(&self) -> bool {
        self.sqrt_a > 0.0
    }
}

/// What one contact exerts on particle i.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactForce {
    /// Total force on i [N].
    pub force: V3,
    /// n × F_t [N]; the torque on a body from it is `−(lever arm)·(n × F_t)`.
    pub n_cross_ft: V3,
    /// Rolling-resistance torque on i [N·m] (j gets its opposite).
    pub torque_roll: V3,
}

/// Whether a contact exists at overlap δ given whether it existed before (JKR hysteresis).
#[inline]
pub fn in_contact(delta: f64, touch: bool, p: &PairParams, r_eff: f64) -> bool {
    if delta > 0.0 {
        return true;
    }
    touch && p.gamma > 0.0 && delta > pulloff_overlap(p, r_eff)
}

/// The (negative) overlap at which an established JKR contact breaks [m]:
/// `δ_c = −(3π²γ²R*/(16E*²))^{1/3}`.
#[inline]
pub fn pulloff_overlap(p: &PairParams, r_eff: f64) -> f64 {
    -p.pulloff_coeff * r_eff.cbrt()
}

/// JKR contact radius a [m] for overlap δ: the largest root of `δ = a²/R* − 2·sqrt(πγa/E*)`.
///
/// Written by hand (no crate solves it): with `s = sqrt(a)` it is the quartic
/// `s⁴ − c·s − R*δ = 0`, `c = 2R*·sqrt(πγ/E*)`, convex for s > 0. Newton's method started above
/// the root decreases monotonically onto it; started below it (on the stable branch, where the
/// slope is positive) its first step lands above, after which it decreases monotonically. So it
/// converges from any `guess` on the stable branch (the last step's radius: one or two
/// iterations) or, without one, from an upper bound. It stops once a step changes s by less than
/// 1e-7 relative: by quadratic convergence the result is then within ~1e-13 of the root.
/// Valid for δ above the pull-off overlap, where that root is the stable branch.
#[inline]
pub fn jkr_contact_radius(delta: f64, r_eff: f64, gamma: f64, e_eff: f64) -> f64 {
    jkr_sqrt_radius_from(delta, r_eff, 2.0 * (PI * gamma / e_eff).sqrt(), 0.0).powi(2)
}

/// sqrt(a) [m^{1/2}] of [`jkr_contact_radius`], with `jkr_c = 2·sqrt(πγ/E*)` given and a warm
/// start `guess` = sqrt(a) of a nearby state (0 for none).
#[inline]
pub fn jkr_sqrt_radius_from(delta: f64, r_eff: f64, jkr_c: f64, guess: f64) -> f64 {
    let c = r_eff * jkr_c;
    let rd = r_eff * delta;
    let newton = |s: f64| {
        let s3 = s * s * s;
        s - (s3 * s - c * s - rd) / (4.0 * s3 - c)
    };
    let mut s;
    // A guess must lie on the stable branch (4s³ > c) to be used.
    let g = guess;
    if g > 0.0 && 4.0 * g * g * g > 1.0001 * c {
        // From below the root the first step overshoots above it; from above it descends.
        s = g;
    } else {
        // Upper bound: if s³ ≥ 2c and s⁴ ≥ 2R*δ then s⁴ ≥ c·s + R*δ.
        s = (2.0 * c).cbrt().max((2.0 * rd.max(0.0)).sqrt().sqrt());
    }
    // Quadratic convergence: once a step moves s by less than 1e-7·s, the new iterate is within
    // ~1e-14·s of the root.
    for _ in 0..60 {
        let next = newton(s);
        let step = s - next;
        s = next;
        if step.abs() < 1e-7 * s {
            break;
        }
    }
    s
}

/// Normal elastic force F_ne [N] (positive = repulsive) and contact radius a [m] at overlap δ.
#[inline]
pub fn normal_elastic(delta: f64, r_eff: f64, p: &PairParams) -> (f64, f64) {
    let (f, a, _) = normal_elastic_from(delta, r_eff, p, 0.0);
    (f, a)
}

/// [`normal_elastic`] with a warm start sqrt(a) [m^{1/2}] for the JKR solve (0 for none);
/// returns (F_ne, a, sqrt(a)).
#[inline]
pub fn normal_elastic_from(delta: f64, r_eff: f64, p: &PairParams, guess: f64) -> (f64, f64, f64) {
    if p.gamma > 0.0 {
        let s = jkr_sqrt_radius_from(delta, r_eff, p.jkr_c, guess);
        let a = s * s;
        let a32 = a * s;
        let f = p.k43 * a32 * a32 / r_eff - p.jkr_cohesion * a32;
        (f, a, s)
    } else {
        let a = (r_eff * delta).sqrt();
        (p.k43 * a * delta, a, a.sqrt())
    }
}

/// Projects a history vector into the plane normal to `n`, keeping its magnitude.
#[inline]
fn rotate_into_plane(xi: &mut V3, n: &V3) {
    let along = xi.dot(n);
    if along != 0.0 {
        let mag2 = xi.norm_squared();
        let proj = *xi - n * along;
        let pmag2 = proj.norm_squared();
        *xi = if pmag2 > 0.0 {
            proj * (mag2 / pmag2).sqrt()
        } else {
            V3::zeros()
        };
    }
}

/// The spring–dashpot–slider shared by sliding and rolling: the history ξ (kept as an array) is
/// rotated into the current tangent plane (an established contact only), advanced by `v·dt`, and
/// the force `F = −k·ξ − η·v` is capped at `cap` with ξ reset so that the spring alone carries
/// the cap. Returns F.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn slider(
    hist: &mut [f64; 3],
    n: &V3,
    v: V3,
    k: f64,
    eta: f64,
    cap: f64,
    was_touching: bool,
    dt: f64,
) -> V3 {
    let mut xi = v3(*hist);
    if was_touching {
        rotate_into_plane(&mut xi, n);
    }
    xi += v * dt;
    let mut f = -(xi * k) - v * eta;
    let f_mag2 = f.norm_squared();
    if f_mag2 > cap * cap {
        f *= cap / f_mag2.sqrt();
        xi = if k > 0.0 {
            -(f + v * eta) / k
        } else {
            V3::zeros()
        };
    }
    *hist = xi.into();
    f
}

/// Evaluates the contact law for one established contact (see the module doc for each step).
/// Always inlined: it runs once per contact per step, and its two callers (pairs, walls) profit
/// from keeping their geometry in registers.
///
/// `hist` must hold the contact's state from the previous step; it is brought up to date on
/// return (its contact radius is updated). `roll` is the rolling history, `None` when rolling history is not stored.
#[inline(always)]
pub fn evaluate(
    model: &ContactModel,
    p: &PairParams,
    g: &ContactGeometry,
    k: &ContactKinematics,
    hist: &mut History,
    roll: Option<&mut [f64; 3]>,
    dt: f64,
) -> ContactForce {
    let n = g.normal;
    let was_touching = hist.touching();

    // 1. normal elastic
    let (f_ne, a, sqrt_a) = normal_elastic_from(g.delta, g.r_eff, p, hist.sqrt_a);
    // A contact that exists has a > 0 (JKR: a ≥ a at pull-off; Hertz: δ > 0 here).
    hist.sqrt_a = sqrt_a.max(f64::MIN_POSITIVE);
    // 2. damping
    let k_n = p.k43 * a;
    let eta_n = p.alpha * (g.m_eff * k_n).sqrt();
    let v_n = k.v_rel.dot(&n);
    let f_n = f_ne - eta_n * v_n;
    // 3. critical force
    let f_crit = (f_ne + p.pulloff2 * g.r_eff).abs();

    let mut force = n * f_n;
    let mut n_cross_ft = V3::zeros();
    let mut torque_roll = V3::zeros();

    // 4. tangential
    if let TangentialModel::Mindlin { damping_ratio } = model.tangential {
        let v_t = k.v_rel - n * v_n - k.w_sum.cross(&n);
        let k_t = p.kt8 * a;
        let eta_t = damping_ratio * eta_n;
        let f_t = slider(
            &mut hist.xi_t,
            &n,
            v_t,
            k_t,
            eta_t,
            p.mu_s * f_crit,
            was_touching,
            dt,
        );
        force += f_t;
        n_cross_ft = n.cross(&f_t);

        // 5. rolling
        if let (
            RollingModel::Sds {
                stiffness_ratio,
                damping_ratio,
            },
            Some(roll),
        ) = (model.rolling, roll)
            && p.mu_r > 0.0
        {
            let v_r = k.w_rel.cross(&n) * g.r_eff;
            let k_r = stiffness_ratio * k_t;
            let eta_r = damping_ratio * eta_t;
            let f_r = slider(roll, &n, v_r, k_r, eta_r, p.mu_r * f_crit, was_touching, dt);
            torque_roll = n.cross(&f_r) * g.r_eff;
        }
    }

    ContactForce {
        force,
        n_cross_ft,
        torque_roll,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params(gamma: f64) -> PairParams {
        PairParams::from_values(5.6e6, 1.1e6, 0.0, 0.5, 0.0, gamma)
    }

    #[test]
    fn jkr_radius_solves_the_overlap_relation() {
        let p = params(1e-3);
        let r = 2.0e-5;
        let dc = pulloff_overlap(&p, r);
        for frac in [-0.999, -0.5, 0.0, 0.5, 2.0, 50.0, 1e4] {
            let delta = if frac < 0.0 {
                -frac * dc
            } else {
                frac * dc.abs()
            };
            let a = jkr_contact_radius(delta, r, p.gamma, p.e_eff);
            let back = a * a / r - 2.0 * (PI * p.gamma * a / p.e_eff).sqrt();
            assert!(
                (back - delta).abs() < 1e-9 * dc.abs().max(delta.abs()),
                "δ = {delta}: {back}"
            );
        }
    }

    #[test]
    fn warm_started_jkr_radius_agrees_with_the_cold_solve() {
        let p = params(1e-4);
        let r = 2.5e-5;
        let dc = pulloff_overlap(&p, r);
        for (d0, d1) in [
            (1e-8, 1.2e-8),
            (1e-8, 0.8e-8),
            (1e-9, 0.9 * dc),
            (0.5 * dc, 2e-7),
        ] {
            let guess = jkr_contact_radius(d0, r, p.gamma, p.e_eff).sqrt();
            let cold = jkr_contact_radius(d1, r, p.gamma, p.e_eff);
            let warm = jkr_sqrt_radius_from(d1, r, p.jkr_c, guess).powi(2);
            assert!(
                (warm - cold).abs() < 1e-12 * cold,
                "{d0} -> {d1}: {warm} vs {cold}"
            );
        }
    }

    #[test]
    fn jkr_force_at_pulloff_overlap_is_the_pulloff_force() {
        // At δ_c the JKR force is −3πγR* (that is how δ_c is defined).
        let p = params(1e-4);
        let r = 3.0e-5;
        let (f, _) = normal_elastic(pulloff_overlap(&p, r), r, &p);
        let expect = -3.0 * PI * p.gamma * r;
        assert!((f - expect).abs() < 1e-6 * expect.abs(), "{f} vs {expect}");
    }

    #[test]
    fn hertz_limit_of_jkr() {
        let p0 = params(0.0);
        let p = params(1e-12);
        let (f0, _) = normal_elastic(1e-7, 2e-5, &p0);
        let (f, _) = normal_elastic(1e-7, 2e-5, &p);
        assert!((f - f0).abs() < 1e-3 * f0);
    }
}

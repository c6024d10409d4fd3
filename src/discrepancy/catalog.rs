//! The catalog of candidate physics: mechanisms the default model leaves out, each with a
//! physical description, its parameters and their ranges, the observables it should move, and
//! how it changes a raking or angle-of-repose job. `replicate discover` fits them; `replicate
//! conceal` plants them in a truth model.
//!
//! Each parameter has a range a fit explores first and a *limit*, the largest value the model
//! allows (each entry gives its reason): where a fit is pinned at the top of the range, the
//! search widens it up to the limit (`discover::widen_pinned`).
//!
//! | name | physics | parameter(s) | engine support | verified by |
//! | --- | --- | --- | --- | --- |
//! | `rolling_resistance` | non-spherical particles and surface asperities resist rolling (the usual DEM stand-in for shape) | μ_r ∈ [0, 0.3] (limit 0.5) of powder–powder and powder–wall contacts | SDS rolling sub-model (`dem::contact`) | tests/physics_tangential.rs: a rolling sphere decelerates at (5/7)μ_r g |
//! | `wall_friction` | blade and platform roughness of a few µm: more sliding and rolling resistance at the walls only | roughness r ∈ [0, 1] (limit 2): powder–steel μ_w = μ + 0.3r, μ_rw = 0.1r | per-pair overrides (`dem::PairOverride`) | tests/physics_catalog.rs: 5/7 rule and rolling deceleration with the wall's own coefficients |
//! | `fines` | a tail of particles below the sieve's lower bound (satellites broken off, sieving efficiency) | number fraction f ∈ [0, 0.3] (limit 0.5) below the sieve | truncated log-normal (`DiameterDistribution::Lognormal`) | tests/physics_catalog.rs: sampled fraction below the sieve equals f within binomial error |
//! | `modulus` | the paper's own suspect, "elastic deformation of particles": the model's powder has a reduced E = 10 MPa (Ti-6Al-4V: about 110 GPa). With JKR (γ the surface energy, work of adhesion 2γ) the zero-load contact radius a₀ = (9πγR*²/E*)^{1/3} ∝ E*^{-1/3}, the pull-off overlap δ_c = (3π²γ²R*/(16E*²))^{1/3} ∝ E*^{-2/3}, the pull-off force 3πγR* does not depend on E, and the Rayleigh time ∝ E^{-1/2} | θ = log₂ of the factor on the powder's E, θ ∈ [0, 2] (× 1 to × 4; limit 2); steel's own E unchanged | the powder's `Material::youngs_modulus`; the step follows (`time_step: auto` is a fraction of the particles' Rayleigh time) | tests/physics_catalog.rs: E × 2^θ on the powder alone, step × 2^{-θ/2}; JKR zero-load radius × 4^{-1/3} and pull-off force unchanged (contact law); engine settles at the zero-load overlap of the mixed E* (sphere on steel, sphere pair) |
//! | `clumps` | satellites: a fraction of the particles carry a smaller sphere half sunk into their surface, as one rigid clump (non-spherical particles) | satellite fraction f ∈ [0, 0.6] (limit 1), satellite radius 0.3 × host | rigid clumps (`dem::clump`), `dem::Satellites` | tests/physics_clumps.rs: restitution and 5/7 rule of a dumbbell, torque-free precession Ω = \|L\|/I₁, lever-rule loads at rest, generation, determinism |
//!
//! The modulus factor is fitted as its base-2 logarithm θ, the powder's E × 2^θ, for two
//! reasons: discovery's response surfaces are polynomials in θ with no constant term, so the
//! mechanism must be off at θ = 0 (`surface`: θ = off is exactly the γ-only model); and the JKR
//! sizes are power laws of E*, which a quadratic in θ through the design's θ = 0, 1, 2 follows
//! to within 0.07 % of a₀ (0.4 % of δ_c) over the range, against 2 % (5 %) for a quadratic in
//! the factor through 1, 2.5, 4. The range is θ ∈ [0, 2], E × 1 to × 4: a stiffer particle is
//! the direction toward the real material (a softer one would only move further from it), and
//! beyond × 4 the Rayleigh step, ∝ E^{-1/2}, shrinks by more than 2 × and the cost of every run
//! grows with it. The time step follows the modulus by itself: a job's step is `time_step:
//! auto`, a fraction of the smallest Rayleigh time πR·√(ρ/G)/(0.1631ν + 0.8766) over the
//! particles, computed from their material when the engine is built
//! (`dem::simulation::rayleigh_time`). Steel's own modulus is left as it is, so a powder–steel
//! contact stiffens only by the powder's share of Eq. (2) (E* × 1.59 at × 4 with the 10 MPa
//! steel of pipeline.yaml; × 4 between particles); the blade's mount, whose preload is a Hertz
//! force at a fixed powder–steel overlap, stiffens with that E*.
//!
//! The fines tail keeps the sieve's upper bound and the geometric centre √(ab) as median, and
//! reaches down to a/2; its log-standard deviation σ is solved so that the number fraction below
//! a is f (bisection on the truncated log-normal CDF). f is limited to what such a tail can hold:
//! as σ → ∞ the fraction tends to ln 2 / ln(2b/a) (0.58 for 45–75 µm), far above the range.

use serde::{Deserialize, Serialize};

use super::recordings::Observable;
use crate::dem::{DiameterDistribution, Material, PairOverride, Satellites};
use crate::scenario::{DropSpec, RakeSpec};

/// Sliding friction added at the walls by full roughness (r = 1) [-].
pub const WALL_MU_SPAN: f64 = 0.3;
/// Rolling friction at the walls at full roughness [-].
pub const WALL_MU_R_SPAN: f64 = 0.1;
/// Satellite radius over host radius in the `clumps` mechanism [-]. Fixed rather than fitted:
/// the raking and pile observables cannot separate a few large satellites from many small
/// ones. The paper's Fig. 1 shows satellites up to about half their host's size, but at 0.5
/// most clumped runs of 106–150 µm jammed under the blade at the 150 µm gap.
pub const SATELLITE_RATIO: f64 = 0.3;

/// Why a mechanism cannot be named or applied: an unknown name, parameter values it does not
/// take, or a diameter distribution a size tail cannot be put on.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CatalogError {
    /// A name that is not in the catalog.
    #[error("`{name}` is not in the catalog; names: {}", Mechanism::ALL.map(|m| m.name()).join(", "))]
    UnknownName { name: String },
    /// A catalog mechanism the engine cannot simulate.
    #[error("`{name}` is in the catalog but the engine cannot simulate it yet: {description}")]
    Unavailable {
        name: &'static str,
        description: &'static str,
    },
    /// The wrong number of parameter values (`parameters`: their names, comma-separated).
    #[error("`{name}` takes {expected} parameter(s) ({parameters}), got {got}")]
    ParameterCount {
        name: &'static str,
        expected: usize,
        parameters: String,
        got: usize,
    },
    /// A parameter value outside what the model allows (its range up to its limit).
    #[error(
        "`{name}`: {parameter} = {value} is outside [{min}, {limit}], the values the model allows"
    )]
    OutOfRange {
        name: &'static str,
        parameter: &'static str,
        value: f64,
        min: f64,
        limit: f64,
    },
    /// A size tail (`fines` or `oversize`) on a distribution that is not a sieve range.
    #[error(
        "a {tail} tail is defined for a sieve range (uniform_number or uniform_volume), not \
         {distribution:?}"
    )]
    NotSieveRange {
        tail: &'static str,
        distribution: DiameterDistribution,
    },
    /// A tail fraction beyond `limit`, 0.95 × what the tail can hold on the range [a, b] [m].
    #[error(
        "{tail} fraction {fraction} must lie in (0, {limit:.3}) for the range [{a:e}, {b:e}] m"
    )]
    TailFraction {
        tail: &'static str,
        fraction: f64,
        limit: f64,
        a: f64,
        b: f64,
    },
}

/// A catalog mechanism.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, PartialOrd, Ord)]
#[serde(rename_all = "snake_case")]
pub enum Mechanism {
    RollingResistance,
    WallFriction,
    Fines,
    Clumps,
    Modulus,
}

/// The settings a mechanism changes, borrowed from a raking or an angle-of-repose job (both
/// name them alike).
struct Settings<'a> {
    powder: &'a mut Material,
    steel: &'a mut Material,
    wall: &'a mut PairOverride,
    diameter: &'a mut DiameterDistribution,
    satellites: &'a mut Option<Satellites>,
}

/// The [`Settings`] of a `RakeSpec` or a `DropSpec`.
macro_rules! settings {
    ($spec:expr) => {
        Settings {
            powder: &mut $spec.powder,
            steel: &mut $spec.steel,
            wall: &mut $spec.wall_contact,
            diameter: &mut $spec.diameter,
            satellites: &mut $spec.satellites,
        }
    };
}

/// One fitted parameter of a mechanism.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Parameter {
    pub name: &'static str,
    pub unit: &'static str,
    /// The range a fit explores first.
    pub min: f64,
    pub max: f64,
    /// The value that switches the mechanism off (the default model).
    pub off: f64,
    /// The largest value the model allows: where a fit is pinned at `max`, discovery widens
    /// the range explored up to here (`discover::widen_pinned`), and no further. Each entry
    /// gives its reason.
    pub limit: f64,
}

/// A catalog entry.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Entry {
    pub mechanism: Mechanism,
    pub name: &'static str,
    pub description: &'static str,
    pub parameters: Vec<Parameter>,
    /// Observables the mechanism should move.
    pub moves: Vec<Observable>,
    /// Whether the engine can simulate it.
    pub available: bool,
}

impl Mechanism {
    pub const ALL: [Mechanism; 5] = [
        Mechanism::RollingResistance,
        Mechanism::WallFriction,
        Mechanism::Fines,
        Mechanism::Clumps,
        Mechanism::Modulus,
    ];

    /// The catalog name (`rolling_resistance`, …).
    pub fn name(self) -> &'static str {
        match self {
            Mechanism::RollingResistance => "rolling_resistance",
            Mechanism::WallFriction => "wall_friction",
            Mechanism::Fines => "fines",
            Mechanism::Clumps => "clumps",
            Mechanism::Modulus => "modulus",
        }
    }

    /// Looks a mechanism up by catalog name; the error lists the names.
    pub fn from_name(s: &str) -> Result<Mechanism, CatalogError> {
        Mechanism::ALL
            .iter()
            .copied()
            .find(|m| m.name() == s)
            .ok_or_else(|| CatalogError::UnknownName { name: s.into() })
    }

    /// Whether a seed draws the same particles with the mechanism on as without it, so that
    /// design runs share their random numbers with the baseline's (common random numbers):
    /// contact laws, a stiffer powder and walls change no particle, satellites have their own
    /// random stream and leave the hosts as they were, but a fines tail resamples every
    /// diameter (a truncated log-normal by rejection, not the sieve range's inverse CDF).
    pub fn keeps_particles(self) -> bool {
        !matches!(self, Mechanism::Fines)
    }

    /// Its catalog entry.
    pub fn entry(self) -> Entry {
        use Observable::*;
        let p = |name, unit, min, max, off, limit| Parameter {
            name,
            unit,
            min,
            max,
            off,
            limit,
        };
        match self {
            Mechanism::RollingResistance => Entry {
                mechanism: self,
                name: self.name(),
                description: "Rolling resistance of every contact (spring-dashpot-slider, cap μ_r·F_crit·R*): \
                              the usual DEM stand-in for non-spherical particles and surface asperities. \
                              Steepens piles and hinders spreading.",
                // Limit 0.5, the powder's sliding friction: a rolling cap above the sliding one
                // would make a contact harder to roll than to slide, which no shape correction
                // means.
                parameters: vec![p("mu_r", "-", 0.0, 0.3, 0.0, 0.5)],
                moves: vec![
                    AngleOfRepose,
                    AreaRatio,
                    AreaRatioSpread,
                    MeanZOverD,
                    VolumeFraction,
                ],
                available: true,
            },
            Mechanism::WallFriction => Entry {
                mechanism: self,
                name: self.name(),
                description: "Rough blade and platform (asperities of a few µm): higher sliding friction \
                              and a rolling resistance in powder–steel contacts only. Moves what the walls \
                              touch: the bed left on the platform, the powder on the dish's floor.",
                // Limit 2: powder-steel sliding friction 0.5 + 0.6 = 1.1 and rolling 0.2, about
                // the highest friction coefficient of dry, clean metal on metal; rougher is no
                // longer asperities of a few µm.
                parameters: vec![p("roughness", "-", 0.0, 1.0, 0.0, 2.0)],
                moves: vec![
                    AreaRatio,
                    AreaRatioSpread,
                    MeanZOverD,
                    VolumeFraction,
                    AngleOfRepose,
                ],
                available: true,
            },
            Mechanism::Fines => Entry {
                mechanism: self,
                name: self.name(),
                description: "A fines tail below the sieve's lower bound (down to half of it): small \
                              particles are relatively more cohesive (pull-off ∝ R, weight ∝ R³), fill \
                              gaps and change coverage.",
                // Limit 0.5: below what a tail down to half the sieve's lower bound can hold
                // for every sieve range of the paper (0.95 × 0.58 for 45-75 µm, module doc).
                parameters: vec![p("fines_fraction", "-", 0.0, 0.3, 0.0, 0.5)],
                moves: vec![
                    AngleOfRepose,
                    AreaRatio,
                    MeanZOverD,
                    VolumeFraction,
                    LayerMeanDiameter,
                ],
                available: true,
            },
            Mechanism::Clumps => Entry {
                mechanism: self,
                name: self.name(),
                description: "Satellites (non-spherical particles): a fraction of the particles carry a \
                              sphere of 0.3 × their radius, centred on their surface, moving with them as \
                              one rigid clump. Clumps interlock and resist rolling; they steepen piles and \
                              change how the bed packs.",
                // Limit 1: every particle carries a satellite.
                parameters: vec![p("satellite_fraction", "-", 0.0, 0.6, 0.0, 1.0)],
                moves: vec![AngleOfRepose, AreaRatio, MeanZOverD, VolumeFraction],
                available: true,
            },
            Mechanism::Modulus => Entry {
                mechanism: self,
                name: self.name(),
                description: "Stiffer particles, the paper's \"elastic deformation of particles\": the \
                              powder's Young's modulus × 2^θ (θ ∈ [0, 2]: × 1 to × 4 of the reduced \
                              10 MPa, toward the real material's 110 GPa), the powder–steel pair through \
                              the powder's share of E*; steel's own modulus unchanged. JKR contacts \
                              shrink (a₀ ∝ E*^(-1/3), pull-off overlap ∝ E*^(-2/3)) at the same \
                              pull-off force 3πγR*: less work breaks a contact. The time step (a \
                              fraction of the Rayleigh time, ∝ E^(-1/2)) follows: × 4 costs 2 × the steps.",
                // Limit 2, the range itself: beyond × 4 every run's step shrinks by more than
                // 2 × (module doc), so a fit pinned there is reported, not widened.
                parameters: vec![p("log2_modulus_factor", "-", 0.0, 2.0, 0.0, 2.0)],
                // What cohesion decides: the work that breaks a contact, F_c·δ_c ∝ E*^(-2/3), so
                // the pile's angle (the paper's suspect) and the clusters that leave gaps in the
                // spread layer (area ratio) and loosen the bed (volume fraction, also shallower
                // overlaps). The particles' sizes and how high they sit (overlaps well below 1 %
                // of a diameter) are not what it changes.
                moves: vec![AngleOfRepose, AreaRatio, VolumeFraction],
                available: true,
            },
        }
    }

    fn check(self, values: &[f64]) -> Result<(), CatalogError> {
        let e = self.entry();
        if !e.available {
            return Err(CatalogError::Unavailable {
                name: e.name,
                description: e.description,
            });
        }
        if values.len() != e.parameters.len() {
            return Err(CatalogError::ParameterCount {
                name: e.name,
                expected: e.parameters.len(),
                parameters: e
                    .parameters
                    .iter()
                    .map(|p| p.name)
                    .collect::<Vec<_>>()
                    .join(", "),
                got: values.len(),
            });
        }
        for (p, &v) in e.parameters.iter().zip(values) {
            if !(v.is_finite() && v >= p.min.min(p.off) && v <= p.limit) {
                return Err(CatalogError::OutOfRange {
                    name: e.name,
                    parameter: p.name,
                    value: v,
                    min: p.min,
                    limit: p.limit,
                });
            }
        }
        Ok(())
    }

    /// Applies the mechanism with parameter values `values` to a raking job.
    pub fn apply_rake(self, values: &[f64], spec: &mut RakeSpec) -> Result<(), CatalogError> {
        self.apply(values, settings!(spec))
    }

    /// Applies the mechanism with parameter values `values` to an angle-of-repose job.
    pub fn apply_drop(self, values: &[f64], spec: &mut DropSpec) -> Result<(), CatalogError> {
        self.apply(values, settings!(spec))
    }

    /// Applies the mechanism to the settings it changes, common to both experiments.
    fn apply(self, values: &[f64], settings: Settings) -> Result<(), CatalogError> {
        let Settings {
            powder,
            steel,
            wall,
            diameter,
            satellites,
        } = settings;
        self.check(values)?;
        match self {
            Mechanism::RollingResistance => {
                powder.rolling_friction = values[0];
                steel.rolling_friction = values[0];
            }
            Mechanism::WallFriction => {
                // Roughness r ∈ [0, 1]: sliding μ_w = μ_mixed + 0.3 r, rolling μ_rw = 0.1 r.
                let mixed = (powder.friction * steel.friction).sqrt();
                wall.friction = Some(mixed + WALL_MU_SPAN * values[0]);
                wall.rolling_friction = Some(WALL_MU_R_SPAN * values[0]);
            }
            Mechanism::Fines => *diameter = with_fines(diameter, values[0])?,
            // f = 0 is the default model itself (no clumps), not clumps with none attached.
            Mechanism::Clumps => {
                *satellites = (values[0] > 0.0).then_some(Satellites {
                    fraction: values[0],
                    ratio: SATELLITE_RATIO,
                })
            }
            // θ = log₂ of the factor (module doc); 2^θ is exact for the design's θ = 0, 1, 2.
            Mechanism::Modulus => powder.youngs_modulus *= values[0].exp2(),
        }
        Ok(())
    }
}

/// Standard normal CDF.
fn phi(x: f64) -> f64 {
    0.5 * libm::erfc(-x / std::f64::consts::SQRT_2)
}

/// Number fraction below `a` of a log-normal (median `m`, log-sd `sigma`) truncated to [lo, hi].
pub fn fraction_below(a: f64, m: f64, sigma: f64, lo: f64, hi: f64) -> f64 {
    let c = |x: f64| phi((x / m).ln() / sigma);
    (c(a) - c(lo)) / (c(hi) - c(lo))
}

/// The sieve bounds (a, b) of a sieve-range distribution, for a `tail` (`fines`, `oversize`).
fn sieve_bounds(d: &DiameterDistribution, tail: &'static str) -> Result<(f64, f64), CatalogError> {
    match *d {
        DiameterDistribution::UniformNumber { min, max }
        | DiameterDistribution::UniformVolume { min, max } => Ok((min, max)),
        ref other => Err(CatalogError::NotSieveRange {
            tail,
            distribution: other.clone(),
        }),
    }
}

/// The sieve range of `d` with a fines tail holding number fraction `f` below its lower bound
/// (see the module doc). `f = 0` returns the range unchanged.
pub fn with_fines(d: &DiameterDistribution, f: f64) -> Result<DiameterDistribution, CatalogError> {
    with_tail(d, f, false)
}

/// Upper end of an oversize tail over the sieve's upper bound b [-]: 1.4 b keeps the largest
/// 75–106 µm particle (148 µm) below the 150 µm blade gap.
pub const OVERSIZE_SPAN: f64 = 1.4;

/// The sieve range of `d` with an *oversize* tail holding number fraction `f` above its upper
/// bound b, up to 1.4 b (torn sieve, agglomerates): the mirror of [`with_fines`], median √(ab),
/// lower bound a. Not a catalog mechanism: `replicate conceal --mechanism oversize` plants it
/// as an effect outside the catalog (the fines tail can only shrink the particles).
pub fn with_oversize(
    d: &DiameterDistribution,
    f: f64,
) -> Result<DiameterDistribution, CatalogError> {
    with_tail(d, f, true)
}

/// A log-normal of median √(ab) truncated so that number fraction `f` lies beyond one sieve
/// bound: below a, down to a/2 (fines), or above b, up to 1.4 b (`above`, oversize).
fn with_tail(
    d: &DiameterDistribution,
    f: f64,
    above: bool,
) -> Result<DiameterDistribution, CatalogError> {
    let name = if above { "oversize" } else { "fines" };
    let (a, b) = sieve_bounds(d, name)?;
    if f == 0.0 {
        return Ok(d.clone());
    }
    let m = (a * b).sqrt();
    // The fraction such a tail can hold, reached as σ → ∞.
    let (lo, hi, limit) = if above {
        let hi = OVERSIZE_SPAN * b;
        (a, hi, OVERSIZE_SPAN.ln() / (hi / a).ln())
    } else {
        (0.5 * a, b, 2f64.ln() / (2.0 * b / a).ln())
    };
    if !(f > 0.0 && f < 0.95 * limit) {
        return Err(CatalogError::TailFraction {
            tail: name,
            fraction: f,
            limit: 0.95 * limit,
            a,
            b,
        });
    }
    // The tail's fraction rises monotonically with σ: bisection.
    let frac = |s: f64| {
        if above {
            1.0 - fraction_below(b, m, s, lo, hi)
        } else {
            fraction_below(a, m, s, lo, hi)
        }
    };
    let (mut s0, mut s1) = (1e-3, 50.0);
    for _ in 0..200 {
        let s = 0.5 * (s0 + s1);
        if frac(s) < f {
            s0 = s;
        } else {
            s1 = s;
        }
    }
    Ok(DiameterDistribution::Lognormal {
        median: m,
        sigma: 0.5 * (s0 + s1),
        min: lo,
        max: hi,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_unknown_names_list_the_catalog() {
        for m in Mechanism::ALL {
            assert_eq!(Mechanism::from_name(m.name()), Ok(m));
        }
        let e = Mechanism::from_name("magic").unwrap_err().to_string();
        assert!(
            e.contains("rolling_resistance") && e.contains("clumps"),
            "{e}"
        );
    }

    /// The fines tail holds f below 45 µm, down to 22.5 µm; the oversize tail holds f above
    /// 75 µm, up to 105 µm; f = 0 is the sieve range itself; a fraction beyond what the tail
    /// can hold as σ → ∞ is refused (fines ln 2 / ln(150/45) = 0.576, oversize ln 1.4 /
    /// ln(105/45) = 0.397).
    #[test]
    fn the_tails_hold_the_asked_fraction() {
        let d = DiameterDistribution::UniformNumber {
            min: 45e-6,
            max: 75e-6,
        };
        type Tail = fn(&DiameterDistribution, f64) -> Result<DiameterDistribution, CatalogError>;
        let cases: [(Tail, [f64; 2], f64, bool); 2] = [
            (with_fines, [22.5e-6, 75e-6], 0.7, false),
            (with_oversize, [45e-6, 105e-6], 0.39, true),
        ];
        for (tail, bounds, too_much, above) in cases {
            for f in [0.02, 0.1, 0.3] {
                let DiameterDistribution::Lognormal {
                    median,
                    sigma,
                    min,
                    max,
                } = tail(&d, f).unwrap()
                else {
                    panic!()
                };
                let got = if above {
                    1.0 - fraction_below(75e-6, median, sigma, min, max)
                } else {
                    fraction_below(45e-6, median, sigma, min, max)
                };
                assert!((got - f).abs() < 1e-9, "{got} vs {f}");
                assert!((min - bounds[0]).abs() < 1e-18 && (max - bounds[1]).abs() < 1e-18);
            }
            assert_eq!(tail(&d, 0.0).unwrap(), d);
            let e = tail(&d, too_much).unwrap_err().to_string();
            assert!(e.contains("must lie in"), "{e}");
        }
    }

    #[test]
    fn normal_cdf_matches_tabulated_values() {
        // Abramowitz & Stegun Table 26.1: Φ(1) = 0.8413447461, Φ(-2) = 0.0227501319.
        assert!((phi(1.0) - 0.8413447461).abs() < 1e-9);
        assert!((phi(-2.0) - 0.0227501319).abs() < 1e-9);
    }

    /// `replicate conceal --mechanism modulus --strength 2` plants E × 4, the top of the range.
    #[test]
    fn modulus_takes_a_log2_factor_in_range() {
        let m = Mechanism::from_name("modulus").unwrap();
        assert!(m.check(&[2.0]).is_ok() && m.check(&[0.0]).is_ok());
        let e = m.check(&[2.5]).unwrap_err().to_string();
        assert!(
            e.contains("log2_modulus_factor = 2.5 is outside [0, 2]"),
            "{e}"
        );
        assert!(m.check(&[-0.5]).is_err());
        assert!(m.keeps_particles());
    }

    #[test]
    fn clumps_take_one_fraction_in_range() {
        assert!(Mechanism::Clumps.check(&[0.3]).is_ok());
        let e = Mechanism::Clumps
            .check(&[0.1, 0.3])
            .unwrap_err()
            .to_string();
        assert!(e.contains("takes 1 parameter"), "{e}");
        // Above the range explored first, up to the limit a widened search may reach.
        assert!(Mechanism::Clumps.check(&[0.9]).is_ok());
        let e = Mechanism::Clumps.check(&[1.2]).unwrap_err().to_string();
        assert!(e.contains("outside [0, 1]"), "{e}");
    }

    /// Every parameter's limit lies at or above its range, and the values between are
    /// accepted (a widened search runs them): at least the limit itself for every mechanism.
    #[test]
    fn every_limit_holds_the_range_and_is_accepted() {
        for m in Mechanism::ALL {
            let p = &m.entry().parameters[0];
            assert!(p.limit >= p.max && p.max > p.min.min(p.off), "{}", m.name());
            assert!(m.check(&[p.limit]).is_ok(), "{}", m.name());
            assert!(m.check(&[p.limit * 1.01 + 1e-9]).is_err(), "{}", m.name());
        }
    }
}

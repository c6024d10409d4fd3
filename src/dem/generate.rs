//! Polydisperse particle generation with seeded, platform-independent random numbers
//! (ChaCha8 via rand_chacha), so a block of particles is the same on every machine.

use rand_chacha::ChaCha8Rng;
use rand_core::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

use super::V3;

/// Why particles cannot be generated: a bad distribution or satellite parameter, or a region
/// that cannot hold the particles.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GenerateError {
    /// The smallest diameter [m] is not positive and finite (or the largest is not finite).
    #[error("min diameter {min} m must be positive and finite")]
    MinDiameter { min: f64 },
    /// The largest diameter [m] is below the smallest.
    #[error("max diameter {max} m is below min diameter {min} m")]
    MaxBelowMin { max: f64, min: f64 },
    /// A log-normal's median [m] or log-standard deviation is not positive.
    #[error("median {median} and sigma {sigma} must be positive")]
    Lognormal { median: f64, sigma: f64 },
    /// A satellite fraction outside [0, 1].
    #[error("satellites.fraction = {0} must lie in [0, 1]")]
    SatelliteFraction(f64),
    /// A satellite radius ratio outside (0, 1].
    #[error("satellites.ratio = {0} must lie in (0, 1]")]
    SatelliteRatio(f64),
    /// A region [m] smaller than one particle's reach `dmax` [m] along some axis.
    #[error("region {size:?} m is smaller than one particle ({dmax} m)")]
    RegionTooSmall { size: V3, dmax: f64 },
    /// A region with fewer lattice sites (of spacing `spacing` [m]) than particles.
    #[error("region holds {sites} lattice sites of {spacing:.3e} m, fewer than {count} particles")]
    TooFewSites {
        sites: usize,
        spacing: f64,
        count: usize,
    },
    /// Random sequential addition found no free place for particle `particle` (1-based).
    #[error(
        "could not place particle {particle} of {count} without overlap: enlarge the region \
         or use placement: lattice"
    )]
    NoFreePlace { particle: usize, count: usize },
}

/// Distribution of particle diameters [m].
///
/// For a sieved size range the default is `uniform_number`: diameters uniform in [min, max] by
/// number. `uniform_volume` draws them so that each diameter interval holds the same *volume*
/// (mass) of powder, the flat mass-frequency curve sieve analyses often report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "distribution", rename_all = "snake_case", deny_unknown_fields)]
pub enum DiameterDistribution {
    /// Every particle has diameter `value` [m].
    Fixed { value: f64 },
    /// Uniform by number in [min, max] [m].
    UniformNumber { min: f64, max: f64 },
    /// Uniform by volume in [min, max] [m]: number density ∝ d⁻³.
    UniformVolume { min: f64, max: f64 },
    /// Log-normal by number with median `median` [m] and log-standard deviation `sigma`,
    /// truncated to [min, max] (a fines tail is a log-normal reaching below the sieve).
    Lognormal {
        median: f64,
        sigma: f64,
        min: f64,
        max: f64,
    },
}

/// A uniform f64 in [0, 1) from 53 random bits.
pub fn unit(rng: &mut ChaCha8Rng) -> f64 {
    (rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// A standard normal deviate (Box–Muller; written here to keep the stream platform-independent).
fn normal(rng: &mut ChaCha8Rng) -> f64 {
    let u1 = 1.0 - unit(rng);
    let u2 = unit(rng);
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

impl DiameterDistribution {
    /// The smallest and the largest diameter the distribution can produce [m].
    pub fn diameter_bounds(&self) -> (f64, f64) {
        match *self {
            Self::Fixed { value } => (value, value),
            Self::UniformNumber { min, max }
            | Self::UniformVolume { min, max }
            | Self::Lognormal { min, max, .. } => (min, max),
        }
    }

    /// The largest diameter the distribution can produce [m].
    pub fn max_diameter(&self) -> f64 {
        self.diameter_bounds().1
    }

    /// The smallest diameter the distribution can produce [m].
    pub fn min_diameter(&self) -> f64 {
        self.diameter_bounds().0
    }

    /// Checks the parameters; the error names the bad one.
    pub fn validate(&self) -> Result<(), GenerateError> {
        let (lo, hi) = self.diameter_bounds();
        if !(lo > 0.0 && lo.is_finite() && hi.is_finite()) {
            return Err(GenerateError::MinDiameter { min: lo });
        }
        if hi < lo {
            return Err(GenerateError::MaxBelowMin { max: hi, min: lo });
        }
        if let Self::Lognormal { median, sigma, .. } = *self
            && !(median > 0.0 && sigma > 0.0)
        {
            return Err(GenerateError::Lognormal { median, sigma });
        }
        Ok(())
    }

    /// Draws one diameter [m].
    pub fn sample(&self, rng: &mut ChaCha8Rng) -> f64 {
        match *self {
            Self::Fixed { value } => value,
            Self::UniformNumber { min, max } => min + (max - min) * unit(rng),
            Self::UniformVolume { min, max } => {
                // Inverse CDF of p(d) ∝ d⁻³ on [min, max].
                let u = unit(rng);
                let (a, b) = (min.powi(-2), max.powi(-2));
                (a - u * (a - b)).powf(-0.5)
            }
            Self::Lognormal {
                median,
                sigma,
                min,
                max,
            } => loop {
                let d = median * (sigma * normal(rng)).exp();
                if (min..=max).contains(&d) {
                    break d;
                }
            },
        }
    }
}

/// How generated particles are placed in their region.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Placement {
    /// A simple cubic lattice with spacing max diameter × 1.02, filled in x, then y, then z,
    /// each particle jittered within its site: dense and never overlapping.
    #[default]
    Lattice,
    /// Random sequential addition (uniform positions, overlaps rejected).
    Random,
}

/// Satellites: a fraction of the particles carry one smaller sphere, half sunk into their
/// surface (its centre on the host's surface, in a uniformly random direction); host and
/// satellite form a rigid clump ([`super::clump`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Satellites {
    /// Number fraction of particles that carry a satellite, in [0, 1].
    pub fraction: f64,
    /// Satellite radius over its host's radius, in (0, 1].
    pub ratio: f64,
}

impl Satellites {
    /// The clump's reach from the host's centre, in host radii: 1 + ratio.
    pub fn extent(&self) -> f64 {
        1.0 + self.ratio
    }

    pub fn validate(&self) -> Result<(), GenerateError> {
        if !(0.0..=1.0).contains(&self.fraction) {
            return Err(GenerateError::SatelliteFraction(self.fraction));
        }
        if !(self.ratio > 0.0 && self.ratio <= 1.0) {
            return Err(GenerateError::SatelliteRatio(self.ratio));
        }
        Ok(())
    }
}

/// The reach of a generated particle over its radius: 1, or 1 + ratio with satellites.
pub fn extent(satellites: Option<&Satellites>) -> f64 {
    satellites.map_or(1.0, Satellites::extent)
}

/// Generates `count` spheres with diameters from `dist` inside the box [`lo`, `hi`] [m],
/// returning (centre, radius) pairs. Deterministic in `seed`.
pub fn generate_block(
    count: usize,
    dist: &DiameterDistribution,
    lo: V3,
    hi: V3,
    placement: Placement,
    seed: u64,
) -> Result<Vec<(V3, f64)>, GenerateError> {
    Ok(generate_clumped_block(count, dist, lo, hi, placement, seed, None)?.0)
}

/// Spheres as (centre, radius), and clumps as lists of sphere indices.
pub type ClumpedBlock = (Vec<(V3, f64)>, Vec<Vec<usize>>);

/// As [`generate_block`], with satellites: returns the spheres (the `count` hosts first, in the
/// same order and, for the same extent, the same places as without satellites; then the
/// satellites) and the clumps as [host, satellite] index pairs. Sites are spaced for the
/// clump's reach, so clumps never overlap each other. Whether a host carries a satellite and
/// where are drawn from their own random stream, so the hosts do not depend on `fraction`.
pub fn generate_clumped_block(
    count: usize,
    dist: &DiameterDistribution,
    lo: V3,
    hi: V3,
    placement: Placement,
    seed: u64,
    satellites: Option<&Satellites>,
) -> Result<ClumpedBlock, GenerateError> {
    if let Some(s) = satellites {
        s.validate()?;
    }
    let ext = extent(satellites);
    let mut spheres = place(count, dist, lo, hi, placement, seed, ext)?;
    let mut clumps = Vec::new();
    if let Some(s) = satellites {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5a7e_111e_c1a5_5e11);
        for host in 0..count {
            let carry = unit(&mut rng) < s.fraction;
            // Uniform direction: cos θ uniform in [−1, 1], φ uniform.
            let (cz, phi) = (
                2.0 * unit(&mut rng) - 1.0,
                2.0 * std::f64::consts::PI * unit(&mut rng),
            );
            if carry {
                let sz = (1.0 - cz * cz).max(0.0).sqrt();
                let dir = V3::new(sz * phi.cos(), sz * phi.sin(), cz);
                let (c, r) = spheres[host];
                clumps.push(vec![host, spheres.len()]);
                spheres.push((c + dir * r, s.ratio * r));
            }
        }
    }
    Ok((spheres, clumps))
}

/// Places `count` particles whose reach is `ext` × their radius.
fn place(
    count: usize,
    dist: &DiameterDistribution,
    lo: V3,
    hi: V3,
    placement: Placement,
    seed: u64,
    ext: f64,
) -> Result<Vec<(V3, f64)>, GenerateError> {
    dist.validate()?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let diameters: Vec<f64> = (0..count).map(|_| dist.sample(&mut rng)).collect();
    let dmax = dist.max_diameter() * ext;
    let size = hi - lo;
    if size.iter().any(|s| *s < dmax) {
        return Err(GenerateError::RegionTooSmall { size, dmax });
    }
    match placement {
        Placement::Lattice => {
            let a = dmax * 1.02;
            let n = [0, 1, 2].map(|k| (size[k] / a).floor() as usize);
            let sites = n[0] * n[1] * n[2];
            if sites < count {
                return Err(GenerateError::TooFewSites {
                    sites,
                    spacing: a,
                    count,
                });
            }
            Ok(diameters
                .iter()
                .enumerate()
                .map(|(k, &d)| {
                    let (ix, iy, iz) = (k % n[0], (k / n[0]) % n[1], k / (n[0] * n[1]));
                    let slack = 0.5 * (a - d * ext);
                    let jitter = V3::new(
                        (2.0 * unit(&mut rng) - 1.0) * slack,
                        (2.0 * unit(&mut rng) - 1.0) * slack,
                        (2.0 * unit(&mut rng) - 1.0) * slack,
                    );
                    let c = lo + V3::new(ix as f64 + 0.5, iy as f64 + 0.5, iz as f64 + 0.5) * a;
                    (c + jitter, 0.5 * d)
                })
                .collect())
        }
        Placement::Random => {
            // A hash grid of cell size dmax keeps overlap checks local.
            let dims = [0, 1, 2].map(|k| ((size[k] / dmax).floor() as usize).max(1));
            let mut cells: Vec<Vec<usize>> = vec![Vec::new(); dims[0] * dims[1] * dims[2]];
            let cell = |p: &V3| {
                let c = [0, 1, 2].map(|k| {
                    (((p[k] - lo[k]) / size[k] * dims[k] as f64) as usize).min(dims[k] - 1)
                });
                (c, (c[2] * dims[1] + c[1]) * dims[0] + c[0])
            };
            let mut out: Vec<(V3, f64)> = Vec::with_capacity(count);
            for &d0 in &diameters {
                let (r0, d) = (0.5 * d0, d0 * ext);
                let r = 0.5 * d;
                let mut placed = false;
                for _ in 0..10_000 {
                    let p = V3::new(
                        lo.x + r + (size.x - d) * unit(&mut rng),
                        lo.y + r + (size.y - d) * unit(&mut rng),
                        lo.z + r + (size.z - d) * unit(&mut rng),
                    );
                    let (c, _) = cell(&p);
                    let mut free = true;
                    'scan: for z in c[2].saturating_sub(1)..=(c[2] + 1).min(dims[2] - 1) {
                        for y in c[1].saturating_sub(1)..=(c[1] + 1).min(dims[1] - 1) {
                            for x in c[0].saturating_sub(1)..=(c[0] + 1).min(dims[0] - 1) {
                                for &o in &cells[(z * dims[1] + y) * dims[0] + x] {
                                    let (q, ro) = out[o];
                                    let ro = ro * ext;
                                    if (p - q).norm_squared() < (r + ro) * (r + ro) {
                                        free = false;
                                        break 'scan;
                                    }
                                }
                            }
                        }
                    }
                    if free {
                        cells[cell(&p).1].push(out.len());
                        out.push((p, r0));
                        placed = true;
                        break;
                    }
                }
                if !placed {
                    return Err(GenerateError::NoFreePlace {
                        particle: out.len() + 1,
                        count,
                    });
                }
            }
            Ok(out)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn uniform_number_mean_is_the_midpoint() {
        let d = DiameterDistribution::UniformNumber {
            min: 45e-6,
            max: 75e-6,
        };
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let n = 100_000;
        let mean = (0..n).map(|_| d.sample(&mut rng)).sum::<f64>() / n as f64;
        // σ of the mean = 30e-6/√12/√n ≈ 2.7e-8; allow 5σ.
        assert!((mean - 60e-6).abs() < 1.4e-7, "{mean}");
    }

    #[test]
    fn uniform_volume_puts_equal_volume_in_each_half() {
        let (lo, hi) = (45e-6, 75e-6);
        let d = DiameterDistribution::UniformVolume { min: lo, max: hi };
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mid = 0.5 * (lo + hi);
        let (mut a, mut b) = (0.0, 0.0);
        for _ in 0..200_000 {
            let x: f64 = d.sample(&mut rng);
            if x < mid {
                a += x.powi(3)
            } else {
                b += x.powi(3)
            }
        }
        // Volume-weighted density is uniform: equal halves within 2 %.
        assert!((a / b - 1.0).abs() < 0.02, "{}", a / b);
    }

    #[test]
    fn placements_never_overlap_and_stay_inside() {
        let d = DiameterDistribution::UniformNumber {
            min: 45e-6,
            max: 75e-6,
        };
        for placement in [Placement::Lattice, Placement::Random] {
            let lo = V3::zeros();
            let hi = V3::new(1e-3, 1e-3, 1e-3);
            let ps = generate_block(500, &d, lo, hi, placement, 9).unwrap();
            for (k, (p, r)) in ps.iter().enumerate() {
                for q in 0..3 {
                    assert!(p[q] - r >= lo[q] - 1e-12 && p[q] + r <= hi[q] + 1e-12);
                }
                for (p2, r2) in &ps[..k] {
                    assert!((p - p2).norm() >= r + r2);
                }
            }
        }
    }
}

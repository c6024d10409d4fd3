//! Materials and the rules that combine two materials into the parameters of one contact.
//!
//! Mixing rules (all stated so that a pair of identical materials gives back that material):
//! - effective Young's modulus, the paper's Eq. (2): `E* = ((1-ν_i²)/E_i + (1-ν_j²)/E_j)⁻¹` [Pa];
//! - effective shear modulus for Mindlin's tangential stiffness (Mindlin 1949; as LAMMPS
//!   `pair granular` mixes it): `G* = ((2-ν_i)/G_i + (2-ν_j)/G_j)⁻¹` with `G = E/(2(1+ν))` [Pa];
//! - restitution, sliding friction, rolling friction and surface energy: geometric mean
//!   `sqrt(p_i·p_j)`, the rule LAMMPS `pair granular` applies to mixed coefficients
//!   (`mix_geom`). Any of them can be overridden for a named pair of materials, which is how a
//!   wall of a rougher or smoother finish is described.

use serde::{Deserialize, Serialize};

/// A material property that is not physically possible: the property (`poisson_ratio`), its
/// value and the range it must lie in.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{key} = {value}: {why}")]
pub struct MaterialError {
    /// The property's key in a material (`density`, `youngs_modulus`, …).
    pub key: &'static str,
    pub value: f64,
    /// What it must be (`must lie in [0, 0.5)`).
    pub why: &'static str,
}

/// Bulk and surface properties of one material. SI units.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Material {
    /// Density ρ [kg/m³].
    pub density: f64,
    /// Young's modulus E [Pa] (DEM practice reduces it for a usable time step).
    pub youngs_modulus: f64,
    /// Poisson's ratio ν [-], in [0, 0.5).
    pub poisson_ratio: f64,
    /// Coefficient of normal restitution e [-], in (0, 1] (1 = no damping).
    pub restitution: f64,
    /// Coefficient of sliding friction μ_s [-].
    pub friction: f64,
    /// Coefficient of rolling friction μ_r [-] (0 switches rolling resistance off).
    #[serde(default)]
    pub rolling_friction: f64,
    /// Surface energy γ [J/m²] of the JKR model, as in LAMMPS `jkr` (0 = Hertz).
    #[serde(default)]
    pub surface_energy: f64,
}

impl Material {
    /// The project's Ti-6Al-4V powder (`pipeline.yaml`'s `powder`) at surface energy γ [J/m²]:
    /// ρ = 4430 kg/m³, the modulus reduced to 10 MPa (the paper's step implies it), ν = 0.34,
    /// e = 0.5, μ = 0.5, no rolling friction.
    pub fn ti64(surface_energy: f64) -> Material {
        Material {
            density: 4430.0,
            youngs_modulus: 1.0e7,
            poisson_ratio: 0.34,
            restitution: 0.5,
            friction: 0.5,
            rolling_friction: 0.0,
            surface_energy,
        }
    }

    /// Shear modulus G = E/(2(1+ν)) [Pa].
    pub fn shear_modulus(&self) -> f64 {
        self.youngs_modulus / (2.0 * (1.0 + self.poisson_ratio))
    }

    /// Checks that every property is physically possible; the error names the property.
    pub fn validate(&self) -> Result<(), MaterialError> {
        let checks: [(&str, f64, bool, &str); 7] = [
            (
                "density",
                self.density,
                self.density > 0.0,
                "must be > 0 kg/m³",
            ),
            (
                "youngs_modulus",
                self.youngs_modulus,
                self.youngs_modulus > 0.0,
                "must be > 0 Pa",
            ),
            (
                "poisson_ratio",
                self.poisson_ratio,
                (0.0..0.5).contains(&self.poisson_ratio),
                "must lie in [0, 0.5)",
            ),
            (
                "restitution",
                self.restitution,
                self.restitution > 0.0 && self.restitution <= 1.0,
                "must lie in (0, 1]",
            ),
            (
                "friction",
                self.friction,
                self.friction >= 0.0,
                "must be >= 0",
            ),
            (
                "rolling_friction",
                self.rolling_friction,
                self.rolling_friction >= 0.0,
                "must be >= 0",
            ),
            (
                "surface_energy",
                self.surface_energy,
                self.surface_energy >= 0.0,
                "must be >= 0 J/m²",
            ),
        ];
        for (key, value, ok, why) in checks {
            if !ok || !value.is_finite() {
                return Err(MaterialError { key, value, why });
            }
        }
        Ok(())
    }
}

/// Optional per-pair overrides of the mixed coefficients (e.g. a rough blade).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PairOverride {
    /// Coefficient of restitution e [-].
    pub restitution: Option<f64>,
    /// Sliding friction μ_s [-].
    pub friction: Option<f64>,
    /// Rolling friction μ_r [-].
    pub rolling_friction: Option<f64>,
    /// Surface energy γ [J/m²].
    pub surface_energy: Option<f64>,
}

/// Everything the contact law needs about the two materials of one contact. SI units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PairParams {
    /// Effective Young's modulus E* [Pa], Eq. (2).
    pub e_eff: f64,
    /// Effective shear modulus G* [Pa].
    pub g_eff: f64,
    /// Coefficient of restitution e [-] the damping reproduces.
    pub restitution: f64,
    /// Dimensionless damping coefficient α: F_d = −α·sqrt(m*·k_n)·v_n (see `contact`).
    pub alpha: f64,
    /// Sliding friction μ_s [-].
    pub mu_s: f64,
    /// Rolling friction μ_r [-].
    pub mu_r: f64,
    /// Surface energy γ [J/m²].
    pub gamma: f64,
    /// Derived once per material pair, for the force loop: (4/3)·E* [Pa].
    pub k43: f64,
    /// 4·sqrt(πγE*) [N/m^{3/2}] (JKR cohesive term).
    pub jkr_cohesion: f64,
    /// 2·sqrt(πγ/E*) [m^{1/2}] (JKR overlap relation).
    pub jkr_c: f64,
    /// 8·G* [Pa] (Mindlin stiffness per unit contact radius).
    pub kt8: f64,
    /// 6πγ [N/m]: twice the pull-off force per unit R*.
    pub pulloff2: f64,
    /// (3π²γ²/(16E*²))^{1/3} [m^{2/3}]: δ_c = −this·R*^{1/3}.
    pub pulloff_coeff: f64,
}

fn geometric_mean(a: f64, b: f64) -> f64 {
    (a * b).sqrt()
}

impl PairParams {
    /// Mixes two materials (see the module doc) and applies an optional override.
    /// `alpha_of` turns a restitution coefficient into the damping coefficient α.
    pub fn mix(
        a: &Material,
        b: &Material,
        over: Option<&PairOverride>,
        mut alpha_of: impl FnMut(f64) -> f64,
    ) -> Self {
        let e_eff = 1.0
            / ((1.0 - a.poisson_ratio.powi(2)) / a.youngs_modulus
                + (1.0 - b.poisson_ratio.powi(2)) / b.youngs_modulus);
        let g_eff = 1.0
            / ((2.0 - a.poisson_ratio) / a.shear_modulus()
                + (2.0 - b.poisson_ratio) / b.shear_modulus());
        let o = over.cloned().unwrap_or_default();
        let restitution = o
            .restitution
            .unwrap_or_else(|| geometric_mean(a.restitution, b.restitution));
        let mut p = PairParams::from_values(
            e_eff,
            g_eff,
            alpha_of(restitution),
            o.friction
                .unwrap_or_else(|| geometric_mean(a.friction, b.friction)),
            o.rolling_friction
                .unwrap_or_else(|| geometric_mean(a.rolling_friction, b.rolling_friction)),
            o.surface_energy
                .unwrap_or_else(|| geometric_mean(a.surface_energy, b.surface_energy)),
        );
        p.restitution = restitution;
        p
    }

    /// Builds the parameters from the six basic values (derived constants filled in;
    /// `restitution` is left NaN: only α matters to the force law).
    pub fn from_values(
        e_eff: f64,
        g_eff: f64,
        alpha: f64,
        mu_s: f64,
        mu_r: f64,
        gamma: f64,
    ) -> Self {
        let pi = std::f64::consts::PI;
        PairParams {
            e_eff,
            g_eff,
            restitution: f64::NAN,
            alpha,
            mu_s,
            mu_r,
            gamma,
            k43: 4.0 / 3.0 * e_eff,
            jkr_cohesion: 4.0 * (pi * gamma * e_eff).sqrt(),
            jkr_c: 2.0 * (pi * gamma / e_eff).sqrt(),
            kt8: 8.0 * g_eff,
            pulloff2: 6.0 * pi * gamma,
            pulloff_coeff: (3.0 * pi * pi * gamma * gamma / (16.0 * e_eff * e_eff)).cbrt(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ti() -> Material {
        Material::ti64(1.0e-4)
    }

    #[test]
    fn identical_materials_mix_to_half_plane_strain_modulus() {
        // Eq. (2) with i = j: E* = E / (2 (1 - ν²)).
        let m = ti();
        let p = PairParams::mix(&m, &m, None, |e| e);
        let expect = m.youngs_modulus / (2.0 * (1.0 - 0.34f64.powi(2)));
        assert!((p.e_eff - expect).abs() < 1e-9 * expect);
        let g = m.shear_modulus();
        assert!((p.g_eff - g / (2.0 * (2.0 - 0.34))).abs() < 1e-9 * g);
        assert_eq!(p.gamma, 1.0e-4);
        assert_eq!(p.restitution, 0.5);
    }

    #[test]
    fn validation_names_the_property() {
        let mut m = ti();
        m.poisson_ratio = 0.6;
        assert_eq!(m.validate().unwrap_err().key, "poisson_ratio");
        let mut m = ti();
        m.density = -1.0;
        let e = m.validate().unwrap_err();
        assert_eq!(e.key, "density");
        assert!(
            e.to_string().starts_with("density = -1: must be > 0"),
            "{e}"
        );
    }
}

//! Rigid clumps: groups of overlapping spheres that move as one rigid body (satellites on a
//! powder particle, or any non-spherical shape built from spheres).
//!
//! Contacts are found and evaluated per member sphere exactly as for free spheres; members of
//! the same clump never interact. The members' forces and torques are summed onto the body,
//! which is integrated as a rigid body:
//! - translation by velocity Verlet, as free spheres;
//! - rotation by the angular momentum L (space frame), kicked by the torque in the same half
//!   steps, with the orientation advanced by the exact rotation of a midpoint angular velocity
//!   ω = R I⁻¹ Rᵀ L (R at the half step), which is second order in the step.
//!
//! Mass and inertia are sums over the member spheres (the mass of overlapping volume is counted
//! once per sphere, as in LIGGGHTS' multisphere and LAMMPS `fix rigid` with overlapping
//! spheres), so the kinetic energy and momenta summed over the members equal the body's.
//! Contacts see the body's mass as their effective mass, as LAMMPS' granular pair styles do
//! for rigid bodies (`mass_rigid`).
//!
//! Written here rather than taken from a crate: no maintained Rust crate integrates rigid
//! bodies inside another engine's force loop (rapier owns its own contacts and time step).

use nalgebra::{Matrix3, Rotation3, SymmetricEigen, UnitQuaternion};

use super::V3;

/// One rigid body.
#[derive(Debug, Clone)]
pub(crate) struct Body {
    /// Member slots (the engine's storage order, `simulation::order`), in the order the spec lists
    /// the members: member k is at `offsets[k]`.
    pub members: Vec<u32>,
    /// Member centres in the body's principal frame, relative to the centre of mass [m].
    pub offsets: Vec<V3>,
    pub mass: f64,
    /// Principal moments of inertia [kg m²].
    pub inertia: V3,
    /// Centre of mass [m] (wrapped into the box on periodic axes).
    pub x: V3,
    pub v: V3,
    /// Orientation: body frame → space frame.
    pub q: UnitQuaternion<f64>,
    /// Angular momentum about the centre of mass, space frame [kg m²/s].
    pub l: V3,
    /// Total force and torque (about the centre of mass) of the last evaluation.
    pub force: V3,
    pub torque: V3,
    pub alive: bool,
}

impl Body {
    /// Builds a body from its members' masses, radii and positions (already unwrapped so that
    /// they are contiguous), velocities and angular velocities. The body's motion is the rigid
    /// motion with the members' total momentum and angular momentum.
    pub fn new(
        members: Vec<u32>,
        mass: &[f64],
        radius: &[f64],
        pos: &[V3],
        vel: &[V3],
        omega: &[V3],
    ) -> Body {
        let m_tot: f64 = mass.iter().sum();
        let x = pos
            .iter()
            .zip(mass)
            .fold(V3::zeros(), |a, (p, m)| a + p * *m)
            / m_tot;
        let v = vel
            .iter()
            .zip(mass)
            .fold(V3::zeros(), |a, (p, m)| a + p * *m)
            / m_tot;
        let mut tensor = Matrix3::zeros();
        let mut l = V3::zeros();
        for k in 0..mass.len() {
            let r = pos[k] - x;
            let own = 0.4 * mass[k] * radius[k] * radius[k];
            tensor += Matrix3::identity() * (own + mass[k] * r.norm_squared())
                - r * r.transpose() * mass[k];
            l += r.cross(&(vel[k] - v)) * mass[k] + omega[k] * own;
        }
        let eig = SymmetricEigen::new(tensor);
        let mut axes = eig.eigenvectors;
        if axes.determinant() < 0.0 {
            axes.set_column(2, &(-axes.column(2)));
        }
        let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(axes));
        let offsets = pos
            .iter()
            .map(|p| q.inverse_transform_vector(&(p - x)))
            .collect();
        Body {
            members,
            offsets,
            mass: m_tot,
            inertia: eig.eigenvalues,
            x,
            v,
            q,
            l,
            force: V3::zeros(),
            torque: V3::zeros(),
            alive: true,
        }
    }

    /// Angular velocity (space frame) for angular momentum `l` at orientation `q`.
    pub fn omega_at(&self, q: &UnitQuaternion<f64>) -> V3 {
        let lb = q.inverse_transform_vector(&self.l);
        q.transform_vector(&lb.component_div(&self.inertia))
    }

    /// Current angular velocity.
    pub fn omega(&self) -> V3 {
        self.omega_at(&self.q)
    }

    /// Advances the orientation by one step `dt` with the current L (midpoint rule).
    pub fn rotate(&mut self, dt: f64) {
        let w0 = self.omega();
        let q_half = UnitQuaternion::from_scaled_axis(w0 * (0.5 * dt)) * self.q;
        let w1 = self.omega_at(&q_half);
        let q = UnitQuaternion::from_scaled_axis(w1 * dt) * self.q;
        self.q = UnitQuaternion::new_normalize(q.into_inner());
    }

    /// Member k's centre relative to the centre of mass, space frame.
    pub fn arm(&self, k: usize) -> V3 {
        self.q.transform_vector(&self.offsets[k])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_dumbbell_has_the_textbook_inertia_and_frame() {
        // Two spheres (m, R) at ±a on x: I_axis = 2·(2/5)mR², I_perp = 2·(2/5)mR² + 2ma².
        let (m, r, a) = (2.0, 0.5, 1.5);
        let b = Body::new(
            vec![0, 1],
            &[m, m],
            &[r, r],
            &[V3::new(-a, 0.0, 0.0), V3::new(a, 0.0, 0.0)],
            &[V3::zeros(); 2],
            &[V3::zeros(); 2],
        );
        let mut i: Vec<f64> = b.inertia.iter().copied().collect();
        i.sort_by(f64::total_cmp);
        let axis = 0.8 * m * r * r;
        assert!((i[0] - axis).abs() < 1e-12 && (i[1] - axis - 2.0 * m * a * a).abs() < 1e-12);
        assert!((i[2] - i[1]).abs() < 1e-12);
        for k in 0..2 {
            let p = b.x + b.arm(k);
            assert!((p - V3::new(if k == 0 { -a } else { a }, 0.0, 0.0)).norm() < 1e-12);
        }
    }

    #[test]
    fn member_spins_and_velocities_become_the_rigid_motion() {
        // A dumbbell whose members move as a rigid rotation about z: ω = ω0 ẑ recovered.
        let (m, r, a, w) = (1.0, 0.2, 1.0, 3.0);
        let pos = [V3::new(-a, 0.0, 0.0), V3::new(a, 0.0, 0.0)];
        let vel = [V3::new(0.0, -w * a, 0.0), V3::new(0.0, w * a, 0.0)];
        let om = [V3::new(0.0, 0.0, w); 2];
        let b = Body::new(vec![0, 1], &[m, m], &[r, r], &pos, &vel, &om);
        assert!((b.omega() - V3::new(0.0, 0.0, w)).norm() < 1e-12);
        assert!(b.v.norm() < 1e-15);
    }
}

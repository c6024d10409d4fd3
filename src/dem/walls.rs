//! Rigid walls: infinite planes, the raking blade, surfaces of revolution (conical funnel,
//! lifted cylinder, finite dish). Each wall reports, for a sphere centre, the distance to its
//! surface and the unit normal from the surface to the centre; the contact law then treats it as
//! a partner of infinite radius moving with the wall's surface velocity.

use super::V3;

/// Shape of a wall, in its position at t = 0. Lengths in metres.
#[derive(Debug, Clone, PartialEq)]
pub enum WallShape {
    /// Half-space boundary through `point` with outward unit `normal` (particles on that side).
    Plane { point: V3, normal: V3 },
    /// The spreader blade: a plate spanning y, occupying `x ∈ [front − thickness, front]` and
    /// `z ∈ [base + gap, base + gap + height]` in the xz profile, its corners rounded with
    /// `edge_radius` (≤ thickness/2; thickness/2 gives a fully rounded lower edge).
    Blade {
        front: f64,
        base: f64,
        gap: f64,
        thickness: f64,
        height: f64,
        edge_radius: f64,
    },
    /// Thin shell of revolution about the vertical axis through (`axis_x`, `axis_y`), generated
    /// by the segment from (ρ₀, z₀) to (ρ₁, z₁) in the (radial distance, height) half-plane:
    /// a cone (funnel) for ρ₀ ≠ ρ₁, a cylinder for ρ₀ = ρ₁, a flat disk (dish) for ρ₀ = 0, z₀ = z₁.
    /// Both faces and the rims (segment ends) are contact surfaces.
    Revolved {
        axis_x: f64,
        axis_y: f64,
        rho0: f64,
        z0: f64,
        rho1: f64,
        z1: f64,
    },
}

/// Distance from `p` to the closest point of segment ab in 2D, and the unit direction from it to p.
fn segment_distance_2d(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> (f64, [f64; 2]) {
    let ab = [b[0] - a[0], b[1] - a[1]];
    let ap = [p[0] - a[0], p[1] - a[1]];
    let len2 = ab[0] * ab[0] + ab[1] * ab[1];
    let t = if len2 > 0.0 {
        ((ap[0] * ab[0] + ap[1] * ab[1]) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let d = [p[0] - (a[0] + t * ab[0]), p[1] - (a[1] + t * ab[1])];
    let dist = (d[0] * d[0] + d[1] * d[1]).sqrt();
    if dist > 0.0 {
        (dist, [d[0] / dist, d[1] / dist])
    } else {
        // On the segment: take the segment's normal (rotated direction).
        let l = len2.sqrt().max(f64::MIN_POSITIVE);
        (0.0, [-ab[1] / l, ab[0] / l])
    }
}

impl WallShape {
    /// Signed distance [m] from the sphere centre `p` to the surface (negative once the centre is
    /// behind a plane or inside the blade) and the unit normal pointing from the surface to `p`.
    /// `shift` is the wall's displacement from its t = 0 position.
    pub fn distance(&self, p: &V3, shift: &V3) -> (f64, V3) {
        let q = p - shift;
        match self {
            WallShape::Plane { point, normal } => ((q - point).dot(normal), *normal),
            WallShape::Blade {
                front,
                base,
                gap,
                thickness,
                height,
                edge_radius,
            } => {
                let r = *edge_radius;
                let (x0, x1) = (front - thickness + r, front - r);
                let (z0, z1) = (base + gap + r, base + gap + height - r);
                // max/min rather than clamp: x0 may exceed x1 by round-off for r = thickness/2.
                let cx = q.x.max(x0).min(x1.max(x0));
                let cz = q.z.max(z0).min(z1.max(z0));
                let (dx, dz) = (q.x - cx, q.z - cz);
                let d = (dx * dx + dz * dz).sqrt();
                if d > 0.0 {
                    (d - r, V3::new(dx / d, 0.0, dz / d))
                } else {
                    // Centre inside the core rectangle: leave through the nearest face.
                    let faces = [
                        (q.x - x0, V3::new(-1.0, 0.0, 0.0)),
                        (x1 - q.x, V3::new(1.0, 0.0, 0.0)),
                        (q.z - z0, V3::new(0.0, 0.0, -1.0)),
                        (z1 - q.z, V3::new(0.0, 0.0, 1.0)),
                    ];
                    let (depth, n) =
                        faces
                            .into_iter()
                            .fold((f64::INFINITY, V3::zeros()), |acc, f| {
                                if f.0 < acc.0 { f } else { acc }
                            });
                    (-depth - r, n)
                }
            }
            WallShape::Revolved {
                axis_x,
                axis_y,
                rho0,
                z0,
                rho1,
                z1,
            } => {
                let (rx, ry) = (q.x - axis_x, q.y - axis_y);
                let rho = (rx * rx + ry * ry).sqrt();
                let (d, dir) = segment_distance_2d([rho, q.z], [*rho0, *z0], [*rho1, *z1]);
                let (ex, ey) = if rho > 0.0 {
                    (rx / rho, ry / rho)
                } else {
                    (1.0, 0.0)
                };
                (d, V3::new(dir[0] * ex, dir[0] * ey, dir[1]))
            }
        }
    }
}

/// A wall: its shape, material, motion and the time window in which it acts.
#[derive(Debug, Clone, PartialEq)]
pub struct Wall {
    /// Geometry at t = 0.
    pub shape: WallShape,
    /// Index into the simulation's material table.
    pub material: usize,
    /// Translational velocity [m/s] once moving (blade speed, lift speed of a cylinder).
    pub velocity: V3,
    /// Time [s] at which the wall starts to move.
    pub move_from: f64,
    /// Time [s] from which the wall exerts forces.
    pub active_from: f64,
    /// Time [s] until which the wall exerts forces (a funnel's plug is removed then).
    pub active_until: f64,
    /// A compliant vertical mount (the blade of a recoater); `None` is a rigid wall that follows
    /// its prescribed motion whatever the load.
    pub mount: Option<Mount>,
}

/// A spring-loaded vertical mount, as a recoater blade has: the wall sits on a stop at its
/// prescribed position, held down by `preload`; when the powder pushes it up with more than the
/// preload it lifts against the spring `stiffness` (and a dashpot of `damping_ratio` × critical),
/// and it drops back onto the stop once the load is gone. A powder column wedged between the
/// blade and the platform therefore lifts the blade instead of being compressed without limit:
/// a jam is a physical event ([`JamEvent`]), not a numerical blow-up. SI units.
///
/// The mount's dynamics are integrated with velocity Verlet alongside the particles; its upward
/// load is the sum, in particle order, of the wall-contact forces (so it is the same for any
/// thread count).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mount {
    /// Downward force holding the wall on its stop [N].
    pub preload: f64,
    /// Spring stiffness once lifted [N/m].
    pub stiffness: f64,
    /// Moving mass [kg].
    pub mass: f64,
    /// Damping as a fraction of the critical damping 2·sqrt(k·m) of the spring [-].
    pub damping_ratio: f64,
}

/// A mount that is not physical: the parameter and its value.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MountError {
    /// `preload`, `stiffness` or `mass` is not positive and finite.
    #[error("mount {key} = {value} must be positive")]
    NotPositive { key: &'static str, value: f64 },
    /// The damping ratio is negative or not finite.
    #[error("mount damping_ratio = {0} must be >= 0")]
    Damping(f64),
}

impl Mount {
    /// Checks that the mount is physical.
    pub fn validate(&self) -> Result<(), MountError> {
        for (k, v) in [
            ("preload", self.preload),
            ("stiffness", self.stiffness),
            ("mass", self.mass),
        ] {
            if !(v > 0.0 && v.is_finite()) {
                return Err(MountError::NotPositive { key: k, value: v });
            }
        }
        if !(self.damping_ratio >= 0.0 && self.damping_ratio.is_finite()) {
            return Err(MountError::Damping(self.damping_ratio));
        }
        Ok(())
    }

    /// Acceleration [m/s²] of the mount at lift `z` [m] and lift speed `v` [m/s] under the
    /// upward powder load `load` [N]; on the stop (z = 0) a net downward force is carried by the
    /// stop.
    pub fn acceleration(&self, load: f64, z: f64, v: f64) -> f64 {
        let c = self.damping_ratio * 2.0 * (self.stiffness * self.mass).sqrt();
        let f = load - self.preload - self.stiffness * z - c * v;
        if z <= 0.0 && f <= 0.0 {
            0.0
        } else {
            f / self.mass
        }
    }
}

/// The state of a wall's mount [m, m/s, m/s²]: lift above the stop, its rate and acceleration.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MountState {
    pub lift: f64,
    pub lift_velocity: f64,
    pub acceleration: f64,
}

/// A jam: an interval during which the powder lifted a mounted wall off its stop. SI units.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct JamEvent {
    /// Index of the wall that lifted.
    pub wall: usize,
    /// Time the wall left its stop, and the time it came back (`None`: still lifted at the end).
    pub start: f64,
    pub end: Option<f64>,
    /// Displacement of the wall from its t = 0 position at the start (x, y, z) [m].
    pub position: [f64; 3],
    /// Largest lift [m].
    pub max_lift: f64,
    /// Largest upward powder load [N].
    pub max_load: f64,
    /// Most particles touching the wall at one time during the event.
    pub max_particles: usize,
    /// Largest overlap of a particle with the wall over its radius [-].
    pub max_overlap_ratio: f64,
}

impl Wall {
    /// A fixed wall, always active.
    pub fn fixed(shape: WallShape, material: usize) -> Self {
        Wall {
            shape,
            material,
            velocity: V3::zeros(),
            move_from: 0.0,
            active_from: 0.0,
            active_until: f64::INFINITY,
            mount: None,
        }
    }

    /// Displacement [m] from the position at t = 0.
    pub fn shift(&self, t: f64) -> V3 {
        self.velocity * (t - self.move_from).max(0.0)
    }

    /// Surface velocity [m/s] at time t.
    pub fn surface_velocity(&self, t: f64) -> V3 {
        if t >= self.move_from {
            self.velocity
        } else {
            V3::zeros()
        }
    }

    /// Whether the wall exerts forces at time t.
    pub fn active(&self, t: f64) -> bool {
        t >= self.active_from && t < self.active_until
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blade_lower_edge_sits_at_the_gap() {
        let b = WallShape::Blade {
            front: 1e-3,
            base: 0.0,
            gap: 1.5e-4,
            thickness: 2e-4,
            height: 2e-3,
            edge_radius: 1e-4,
        };
        // A point straight under the rounded edge's lowest point, at z = 0.
        let (d, n) = b.distance(&V3::new(0.9e-3, 0.0, 0.0), &V3::zeros());
        assert!((d - 1.5e-4).abs() < 1e-15);
        assert!((n - V3::new(0.0, 0.0, -1.0)).norm() < 1e-12);
        // In front of the front face.
        let (d, n) = b.distance(&V3::new(1.05e-3, 0.5, 1e-3), &V3::new(0.0, 0.0, 0.0));
        assert!((d - 0.05e-3).abs() < 1e-15);
        assert!((n - V3::new(1.0, 0.0, 0.0)).norm() < 1e-12);
        // The blade moved 1 mm: the same point is now behind its front face, inside.
        let (d, _) = b.distance(&V3::new(1.05e-3, 0.0, 1e-3), &V3::new(1e-4, 0.0, 0.0));
        assert!((d - (-0.05e-3)).abs() < 1e-15);
    }

    #[test]
    fn cone_distance_is_perpendicular_to_its_slant() {
        // Cone from (ρ, z) = (1, 0) to (2, 1): slant at 45°.
        let c = WallShape::Revolved {
            axis_x: 0.0,
            axis_y: 0.0,
            rho0: 1.0,
            z0: 0.0,
            rho1: 2.0,
            z1: 1.0,
        };
        let (d, n) = c.distance(&V3::new(0.0, 1.0, 0.5), &V3::zeros());
        // Point (ρ = 1, z = 0.5); slant line ρ − z = 1: distance |1 − 0.5 − 1|/√2.
        assert!((d - 0.5 / 2f64.sqrt()).abs() < 1e-12);
        assert!((n - V3::new(0.0, -1.0, 1.0) / 2f64.sqrt()).norm() < 1e-12);
    }

    #[test]
    fn disk_rim_and_face() {
        let disk = WallShape::Revolved {
            axis_x: 0.0,
            axis_y: 0.0,
            rho0: 0.0,
            z0: 0.0,
            rho1: 1.0,
            z1: 0.0,
        };
        let (d, n) = disk.distance(&V3::new(0.3, 0.0, 0.2), &V3::zeros());
        assert!((d - 0.2).abs() < 1e-12 && (n - V3::z()).norm() < 1e-12);
        let (d, _) = disk.distance(&V3::new(0.0, 1.3, -0.4), &V3::zeros());
        assert!((d - 0.5).abs() < 1e-12);
    }
}

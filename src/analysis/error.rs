//! Why a measurement cannot be made: the errors of [`super::bed`], [`super::repose`] and
//! [`super::measure_bed`] ([`MeasureError`]), and of a snapshot measured as `replicate measure`
//! prints it ([`SnapshotMeasureError`]). The messages are those of the stored results (`failure`
//! of an angle-of-repose job), so they do not change.

/// A measurement that cannot be made, with what to change.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MeasureError {
    /// A region or cell side that is not positive (axis 0 = x, 1 = y).
    #[error("region and cell sizes must be positive (axis {axis})")]
    NotPositive { axis: usize },
    /// A region that is not a whole number of cells along `axis` (`x` or `y`) [m].
    #[error(
        "the region's {axis} extent {extent:.6e} m is not a whole number of {cell:.6e} m cells"
    )]
    NotWholeCells {
        axis: &'static str,
        extent: f64,
        cell: f64,
    },
    /// The area ratio's scan-line spacing is not positive.
    #[error("resolution must be positive")]
    Resolution,
    /// The volume fraction's layer height is not positive.
    #[error("height must be positive")]
    Height,
    /// An angle of repose of no particles.
    #[error("no particles")]
    NoParticles,
    /// A pile whose base radius [m] is less than 4 particle diameters.
    #[error("pile base radius {base:.3e} m is less than 4 particle diameters")]
    SmallPile { base: f64 },
    /// A sector of the pile with fewer than 3 surface points to fit.
    #[error("sector {sector} has fewer than 3 surface points in the fit range")]
    SparseSector { sector: usize },
}

/// A snapshot that cannot be measured ([`super::measure`], [`super::measure::measure_spheres`]):
/// each variant is its inner error unchanged.
#[derive(Debug, thiserror::Error)]
pub enum SnapshotMeasureError {
    /// The snapshot file cannot be read.
    #[error(transparent)]
    Snapshot(#[from] crate::snapshot::SnapshotError),
    /// The measurement cannot be made.
    #[error(transparent)]
    Measure(#[from] MeasureError),
    /// The measurement does not convert to JSON.
    #[error(transparent)]
    Json(#[from] serde_json::Error),
}

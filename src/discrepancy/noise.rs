//! The one source of normal deviates in discovery: measurement noise in `conceal`, the
//! bootstraps in `surface`. Uses no other file of `discrepancy`.

/// A seeded stream of standard normal deviates (Box–Muller on ChaCha8, so the same on every
/// machine): measurement noise in `conceal`, the bootstraps in `surface`. Written here because
/// rand_distr's normal sampler is a different algorithm (ziggurat) whose stream we would have to
/// pin on a second crate's version.
pub fn normal_stream(seed: u64) -> impl FnMut() -> f64 {
    use rand_core::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    move || {
        let u1 = 1.0 - (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
        let u2 = (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

//! The fuse of eq. 10: the next `steps_per_token` states at future token `t` are a weighted
//! average of token `t`'s short-term prediction and the overlapping parts of the long-term
//! predictions made at tokens `0..=t`. Weights grow as `(index + 1)^tau`: later predictions know
//! more. The printed equation leaves the short-term weight unnormalised; here all weights are
//! normalised to sum to one.

/// The weights at future token `t`: `weights[0]` for the short-term prediction, then one per
/// long-term prediction of tokens `0..=t`. `tau = 0` averages them evenly; a larger `tau` leans
/// on the most recent tokens.
pub fn fuse_weights(t: usize, tau: f64) -> Vec<f64> {
    let raw = |index: usize| ((index + 1) as f64).powf(tau);
    let mut weights = Vec::with_capacity(t + 2);
    weights.push(raw(t));
    weights.extend((0..=t).map(raw));
    let total: f64 = weights.iter().sum();
    weights.iter_mut().for_each(|w| *w /= total);
    weights
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weights_are_normalised_and_favour_recent_tokens() {
        for t in 0..16 {
            for tau in [0.0, 0.5, 1.0] {
                let w = fuse_weights(t, tau);
                assert_eq!(w.len(), t + 2);
                assert!((w.iter().sum::<f64>() - 1.0).abs() < 1e-12);
                assert!(w[1..].windows(2).all(|p| p[0] <= p[1] + 1e-15));
            }
        }
        assert_eq!(fuse_weights(0, 0.5), vec![0.5, 0.5]);
        let even = fuse_weights(2, 0.0);
        assert!(even.iter().all(|&w| (w - 0.25).abs() < 1e-12));
        let w = fuse_weights(3, 1.0);
        assert!((w[0] - 4.0 / 14.0).abs() < 1e-12 && (w[1] - 1.0 / 14.0).abs() < 1e-12);
    }
}

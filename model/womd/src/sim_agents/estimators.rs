//! Log-likelihoods of logged values under the distribution of the simulated ones.

use super::config::{FeatureConfig, Histogram};
use super::trajectories::FUTURE_STEPS;

/// A feature over the future steps of each evaluated object.
pub(super) type Series = Vec<[f64; FUTURE_STEPS]>;

impl Histogram {
    /// The bin edges as the official op makes them: a float32 `linspace`.
    fn edges(&self) -> Vec<f64> {
        let (min, max) = (self.min, self.max);
        let step = (max - min) / self.bins as f32;
        (0..=self.bins)
            .map(|i| {
                if i == self.bins {
                    f64::from(max)
                } else {
                    f64::from(min + step * i as f32)
                }
            })
            .collect()
    }

    /// The bin of `value` after clipping it into range; the last bin takes the upper edge.
    /// NaN, which the op's sorted search places after every edge, lands in the last bin.
    fn bin(&self, edges: &[f64], value: f64) -> usize {
        if value.is_nan() {
            return self.bins - 1;
        }
        let value = value.clamp(f64::from(self.min), f64::from(self.max));
        let at_or_below = edges.iter().take_while(|&&edge| edge <= value).count();
        at_or_below.saturating_sub(1).min(self.bins - 1)
    }

    /// The log-probability of each of `logged` under the smoothed histogram of `simulated`.
    pub(super) fn log_likelihoods(
        &self,
        logged: &[f64],
        simulated: impl Iterator<Item = f64>,
    ) -> Vec<f64> {
        let edges = self.edges();
        let mut counts = vec![self.pseudocount; self.bins];
        for value in simulated {
            counts[self.bin(&edges, value)] += 1.0;
        }
        let total: f64 = counts.iter().sum();
        logged
            .iter()
            .map(|&value| (counts[self.bin(&edges, value)] / total).ln())
            .collect()
    }
}

/// The log-likelihood of every logged value of a time series: `logged[object][step]` under
/// the distribution of `simulated[rollout][object][..]`, pooled over steps when the feature's
/// steps are independent.
pub(super) fn timeseries(
    feature: &FeatureConfig,
    logged: &Series,
    simulated: &[&Series],
) -> Series {
    let histogram = feature.estimator.histogram();
    logged
        .iter()
        .enumerate()
        .map(|(object, log)| {
            let mut out = [0.0; FUTURE_STEPS];
            if feature.independent_timesteps {
                let pooled = simulated.iter().flat_map(|rollout| rollout[object]);
                out.copy_from_slice(&histogram.log_likelihoods(log, pooled));
            } else {
                for (step, value) in out.iter_mut().enumerate() {
                    let samples = simulated.iter().map(|rollout| rollout[object][step]);
                    *value = histogram.log_likelihoods(&[log[step]], samples)[0];
                }
            }
            out
        })
        .collect()
}

/// The log-likelihood of each object's logged indication under the frequency of the
/// simulated ones (`simulated[rollout][object]`).
pub(super) fn indication(
    feature: &FeatureConfig,
    logged: &[bool],
    simulated: &[Vec<bool>],
) -> Vec<f64> {
    let histogram = feature.estimator.histogram();
    let as_value = |b: bool| if b { 1.0 } else { 0.0 };
    logged
        .iter()
        .enumerate()
        .map(|(object, &log)| {
            let samples = simulated.iter().map(|rollout| as_value(rollout[object]));
            histogram.log_likelihoods(&[as_value(log)], samples)[0]
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    const SPEED: Histogram = Histogram {
        min: 0.0,
        max: 25.0,
        bins: 10,
        pseudocount: 0.1,
    };

    #[test]
    fn values_are_clipped_into_the_end_bins() {
        let edges = SPEED.edges();
        assert_eq!(edges.len(), 11);
        assert_eq!(SPEED.bin(&edges, -3.0), 0);
        assert_eq!(SPEED.bin(&edges, 0.0), 0);
        assert_eq!(SPEED.bin(&edges, 2.5), 1);
        assert_eq!(SPEED.bin(&edges, 25.0), 9);
        assert_eq!(SPEED.bin(&edges, 1e9), 9);
        assert_eq!(SPEED.bin(&edges, f64::NAN), 9);
    }

    #[test]
    fn likelihoods_follow_the_smoothed_counts() {
        let got = SPEED.log_likelihoods(&[1.0, 24.0], [1.0, 1.5, 2.0, 24.9].into_iter());
        let total = 4.0 + 10.0 * 0.1;
        assert!((got[0] - (3.1_f64 / total).ln()).abs() < 1e-12);
        assert!((got[1] - (1.1_f64 / total).ln()).abs() < 1e-12);
    }
}

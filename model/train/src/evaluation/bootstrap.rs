//! Confidence intervals by the bootstrap over scenes: the scored scenarios are drawn again with
//! replacement, many times, and a statistic of each resample's report (mAP at 8 s, say) spreads
//! as it would over other validation sets like this one. The 2.5th and 97.5th percentiles make
//! a 95% interval. Differences between two submissions are taken on the same resamples
//! (paired), so what both share (a hard scene) cancels: a difference whose interval holds 0 is
//! not a finding.

use amp_support::seeded::Uniform;
use amp_womd::metrics::{MetricsConfig, MetricsReport, ScenarioScores};
use serde::Serialize;

/// A 95% percentile interval.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Interval {
    /// The 2.5th percentile.
    pub low: f64,
    /// The 97.5th percentile.
    pub high: f64,
}

impl Interval {
    /// The interval of `values` (NaN, a statistic without a value, skipped); `None` without
    /// any value.
    pub fn of(values: impl IntoIterator<Item = f64>) -> Option<Self> {
        let mut sorted: Vec<f64> = values.into_iter().filter(|v| !v.is_nan()).collect();
        if sorted.is_empty() {
            return None;
        }
        sorted.sort_by(f64::total_cmp);
        let at = |q: f64| sorted[(q * (sorted.len() - 1) as f64).round() as usize];
        Some(Self {
            low: at(0.025),
            high: at(0.975),
        })
    }
}

/// A number taken of a report.
pub type Statistic = fn(&MetricsReport) -> Option<f64>;

/// `draws` resamples of `n` scenario indices, drawn with replacement from `seed`.
pub fn resamples(n: usize, draws: usize, seed: u64) -> Vec<Vec<usize>> {
    let mut random = Uniform::new(seed);
    (0..draws)
        .map(|_| (0..n).map(|_| random.index(n)).collect())
        .collect()
}

/// `statistics` of `scores` on every resample: `[resample][statistic]`, NaN where a
/// statistic has no value.
pub fn resampled(
    scores: &ScenarioScores,
    config: &MetricsConfig,
    resamples: &[Vec<usize>],
    statistics: &[Statistic],
) -> Vec<Vec<f64>> {
    resamples
        .iter()
        .map(|indices| {
            let report = scores.report(config, indices);
            statistics
                .iter()
                .map(|s| s(&report).unwrap_or(f64::NAN))
                .collect()
        })
        .collect()
}

/// The interval of statistic `s` from [`resampled`] values.
pub fn interval_of(values: &[Vec<f64>], s: usize) -> Option<Interval> {
    Interval::of(values.iter().map(|v| v[s]))
}

/// The interval of the paired difference `a - b` of statistic `s`, from [`resampled`] values
/// of two submissions on the same resamples.
pub fn difference_of(a: &[Vec<f64>], b: &[Vec<f64>], s: usize) -> Option<Interval> {
    Interval::of(a.iter().zip(b).map(|(x, y)| x[s] - y[s]))
}

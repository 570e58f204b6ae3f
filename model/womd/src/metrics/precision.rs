//! Mean average precision over trajectory-type buckets, as the official op computes it.
//!
//! Every scored trajectory of an object is one detection with its confidence; the most
//! confident trajectory within the miss thresholds is the one true positive an object can give,
//! every other trajectory is a false positive. Each bucket's precision-recall curve is
//! integrated after making precision monotone, and buckets with samples are averaged.

use super::ground_truth::TrajectoryType;

/// One scored trajectory.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Sample {
    pub(super) confidence: f32,
    pub(super) true_positive: bool,
}

/// The samples of one bucket and the number of objects that could have matched.
#[derive(Debug, Clone, Default, PartialEq)]
pub(super) struct Bucket {
    pub(super) samples: Vec<Sample>,
    pub(super) objects: usize,
}

/// The buckets of one breakdown.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct PrecisionStats(pub(super) [Bucket; TrajectoryType::COUNT]);

impl Default for PrecisionStats {
    fn default() -> Self {
        Self(std::array::from_fn(|_| Bucket::default()))
    }
}

impl PrecisionStats {
    /// Adds `other`'s samples and objects, bucket by bucket.
    pub(super) fn merge(&mut self, other: &PrecisionStats) {
        for (bucket, more) in self.0.iter_mut().zip(&other.0) {
            bucket.samples.extend_from_slice(&more.samples);
            bucket.objects += more.objects;
        }
    }

    /// The mean over buckets that hold samples of their average precision; 0 without any.
    pub(super) fn mean_average_precision(&self) -> f64 {
        let scored: Vec<f64> = self
            .0
            .iter()
            .filter(|b| !b.samples.is_empty())
            .map(average_precision)
            .collect();
        if scored.is_empty() {
            0.0
        } else {
            scored.iter().sum::<f64>() / scored.len() as f64
        }
    }
}

fn average_precision(bucket: &Bucket) -> f64 {
    let mut samples = bucket.samples.clone();
    // Most confident first; at equal confidence false positives first (the pessimistic order).
    samples.sort_by(|a, b| {
        b.confidence
            .total_cmp(&a.confidence)
            .then(a.true_positive.cmp(&b.true_positive))
    });
    let mut positives = 0u32;
    let curve: Vec<(f32, f32)> = samples
        .iter()
        .enumerate()
        .map(|(i, s)| {
            positives += u32::from(s.true_positive);
            let p = positives as f32;
            (p / (i + 1) as f32, p / bucket.objects as f32)
        })
        .collect();
    let Some(&last) = curve.last() else {
        return 0.0;
    };
    let mut highest = last;
    let mut area = 0.0f64;
    for &(precision, recall) in curve.iter().rev() {
        if precision > highest.0 {
            area += f64::from(highest.0) * f64::from(highest.1 - recall);
            highest = (precision, recall);
        }
    }
    area + f64::from(highest.1) * f64::from(highest.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bucket(samples: &[(f32, bool)], objects: usize) -> Bucket {
        Bucket {
            samples: samples
                .iter()
                .map(|&(confidence, true_positive)| Sample {
                    confidence,
                    true_positive,
                })
                .collect(),
            objects,
        }
    }

    #[test]
    fn average_precision_integrates_the_monotone_curve() {
        // Perfect ranking: every object's positive comes first.
        assert!(
            (average_precision(&bucket(&[(0.9, true), (0.8, true), (0.1, false)], 2)) - 1.0).abs()
                < 1e-7
        );
        // One positive ranked second of two: precision 1/2 at recall 1.
        assert!((average_precision(&bucket(&[(0.9, false), (0.8, true)], 1)) - 0.5).abs() < 1e-7);
        // A missed object halves the recall reached.
        assert!((average_precision(&bucket(&[(0.9, true), (0.5, false)], 2)) - 0.5).abs() < 1e-7);
        // Ties put the false positive first.
        assert!((average_precision(&bucket(&[(0.5, true), (0.5, false)], 1)) - 0.5).abs() < 1e-7);
    }

    #[test]
    fn the_mean_skips_empty_buckets() {
        let mut stats = PrecisionStats::default();
        assert_eq!(stats.mean_average_precision(), 0.0);
        stats.0[1] = bucket(&[(0.9, true)], 1);
        stats.0[3] = bucket(&[(0.9, false)], 1);
        assert!((stats.mean_average_precision() - 0.5).abs() < 1e-12);
    }
}

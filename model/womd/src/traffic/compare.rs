//! Two sources' traffic side by side: for each continuous feature the medians, the 90th
//! percentiles and the Kolmogorov-Smirnov distance between the two distributions; for each
//! event its rate in both; for each map feature kind its share of all features. Largest
//! mismatches first.

use serde::Serialize;

use super::TrafficStats;

/// One continuous feature of one agent type in both sources.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FeatureRow {
    /// Agent type.
    pub agent_type: String,
    /// Feature.
    pub feature: String,
    /// Samples in the data and in the reference.
    pub samples: [usize; 2],
    /// Medians.
    pub median: [f64; 2],
    /// 10th percentiles.
    pub p10: [f64; 2],
    /// 90th percentiles.
    pub p90: [f64; 2],
    /// Largest difference between the two empirical distribution functions, 0 to 1.
    pub ks: f64,
}

/// A rate or share in both sources.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RateRow {
    /// What is counted.
    pub name: String,
    /// In the data and in the reference.
    pub rate: [f64; 2],
}

/// The comparison of a data source with a reference.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Comparison {
    /// Scenarios in the data and in the reference.
    pub scenarios: [usize; 2],
    /// Continuous features measured in either source, largest KS distance first (those
    /// measured in one source only last).
    pub features: Vec<FeatureRow>,
    /// Per-track event rates, largest absolute difference first.
    pub events: Vec<RateRow>,
    /// Map feature kinds' shares, and the share of scenarios with traffic-light states,
    /// largest absolute difference first.
    pub map: Vec<RateRow>,
}

fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

/// Kolmogorov-Smirnov distance of two sorted samples.
fn ks(a: &[f64], b: &[f64]) -> f64 {
    if a.is_empty() || b.is_empty() {
        return f64::NAN;
    }
    let (mut i, mut j, mut largest) = (0, 0, 0.0_f64);
    while i < a.len() && j < b.len() {
        let v = a[i].min(b[j]);
        while i < a.len() && a[i] <= v {
            i += 1;
        }
        while j < b.len() && b[j] <= v {
            j += 1;
        }
        largest = largest.max((i as f64 / a.len() as f64 - j as f64 / b.len() as f64).abs());
    }
    largest
}

fn by_difference(rows: &mut [RateRow]) {
    rows.sort_by(|x, y| {
        let d = |r: &RateRow| (r.rate[0] - r.rate[1]).abs();
        d(y).total_cmp(&d(x))
    });
}

/// Compares `data` with `reference`.
pub fn compare(data: &TrafficStats, reference: &TrafficStats) -> Comparison {
    let sources = [data, reference];
    let mut features = Vec::new();
    for (agent_type, _) in super::TYPES {
        for feature in super::FEATURES {
            let sorted = sources.map(|s| {
                let mut v = s
                    .values
                    .get(&(agent_type, feature))
                    .cloned()
                    .unwrap_or_default();
                v.sort_by(f64::total_cmp);
                v
            });
            if sorted.iter().all(Vec::is_empty) {
                continue;
            }
            features.push(FeatureRow {
                agent_type: agent_type.to_owned(),
                feature: feature.to_owned(),
                samples: [sorted[0].len(), sorted[1].len()],
                median: [0, 1].map(|k| quantile(&sorted[k], 0.5)),
                p10: [0, 1].map(|k| quantile(&sorted[k], 0.1)),
                p90: [0, 1].map(|k| quantile(&sorted[k], 0.9)),
                ks: ks(&sorted[0], &sorted[1]),
            });
        }
    }
    // Rows measured in one source only (KS undefined) go last.
    let key = |r: &FeatureRow| if r.ks.is_nan() { -1.0 } else { r.ks };
    features.sort_by(|x, y| key(y).total_cmp(&key(x)));
    let mut events: Vec<RateRow> = super::TYPES
        .iter()
        .flat_map(|(agent_type, _)| {
            super::EVENTS.iter().map(move |event| RateRow {
                name: format!("{agent_type} {event}"),
                rate: sources.map(|s| {
                    let (hits, total) = s
                        .events
                        .get(&(*agent_type, *event))
                        .copied()
                        .unwrap_or_default();
                    hits as f64 / total as f64
                }),
            })
        })
        .collect();
    by_difference(&mut events);
    let kinds: std::collections::BTreeSet<&str> = sources
        .iter()
        .flat_map(|s| s.map_features.keys().copied())
        .collect();
    let mut map: Vec<RateRow> = kinds
        .into_iter()
        .map(|kind| RateRow {
            name: format!("{kind} share of map features"),
            rate: sources.map(|s| {
                let total: usize = s.map_features.values().sum();
                s.map_features.get(kind).copied().unwrap_or(0) as f64 / total.max(1) as f64
            }),
        })
        .collect();
    map.push(RateRow {
        name: "scenarios with traffic-light states".to_owned(),
        rate: sources.map(|s| s.signalled_scenarios as f64 / s.scenarios.max(1) as f64),
    });
    by_difference(&mut map);
    Comparison {
        scenarios: sources.map(|s| s.scenarios),
        features,
        events,
        map,
    }
}

impl Comparison {
    /// The three tables as text.
    pub fn table(&self) -> String {
        let mut out = format!(
            "data: {} scenarios, reference: {} scenarios\n\n{:<11} {:<26} {:>8} {:>8} {:>19} {:>19} {:>6}\n",
            self.scenarios[0],
            self.scenarios[1],
            "type",
            "feature",
            "n data",
            "n ref",
            "median data / ref",
            "p90 data / ref",
            "KS"
        );
        for r in &self.features {
            out.push_str(&format!(
                "{:<11} {:<26} {:>8} {:>8} {:>9.3} {:>9.3} {:>9.3} {:>9.3} {:>6.3}\n",
                r.agent_type,
                r.feature,
                r.samples[0],
                r.samples[1],
                r.median[0],
                r.median[1],
                r.p90[0],
                r.p90[1],
                r.ks
            ));
        }
        for (title, rows) in [("per-track event", &self.events), ("map", &self.map)] {
            out.push_str(&format!("\n{title:<48} {:>8} {:>8}\n", "data", "ref"));
            for r in rows {
                out.push_str(&format!(
                    "{:<48} {:>8.3} {:>8.3}\n",
                    r.name, r.rate[0], r.rate[1]
                ));
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ks_distance_of_samples() {
        assert_eq!(ks(&[1.0, 2.0, 3.0], &[1.0, 2.0, 3.0]), 0.0);
        assert_eq!(ks(&[1.0, 2.0], &[3.0, 4.0]), 1.0);
        assert!((ks(&[1.0, 2.0, 3.0, 4.0], &[3.0, 4.0, 5.0, 6.0]) - 0.5).abs() < 1e-12);
        assert!(ks(&[], &[1.0]).is_nan());
    }
}

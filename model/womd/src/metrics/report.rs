//! The metrics of a scored submission, in the JSON shape of the official outputs under
//! `../shared/data/womd/metrics/*/expected.json`.

use std::collections::{BTreeMap, HashMap};

use serde::{Deserialize, Serialize};

use super::{MetricsConfig, object::Stats};

/// The object types the official op reports, with their `Track.ObjectType` numbers.
pub const REPORTED_TYPES: [(&str, i32); 3] = [
    ("TYPE_VEHICLE", 1),
    ("TYPE_PEDESTRIAN", 2),
    ("TYPE_CYCLIST", 3),
];

/// The five numbers of one breakdown (object type at one horizon); all `-1` when the
/// submission holds no object of that type.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Breakdown {
    /// Mean over objects of the smallest average displacement of a trajectory, metres.
    #[serde(rename = "minADE")]
    pub min_ade: f32,
    /// Mean over objects of the smallest displacement at the horizon, metres.
    #[serde(rename = "minFDE")]
    pub min_fde: f32,
    /// Fraction of objects with no trajectory inside the miss thresholds.
    #[serde(rename = "MissRate")]
    pub miss_rate: f32,
    /// Fraction of objects whose most likely trajectory overlaps another object's box.
    #[serde(rename = "OverlapRate")]
    pub overlap_rate: f32,
    /// Mean average precision over trajectory-type buckets.
    #[serde(rename = "mAP")]
    pub map: f32,
}

impl Breakdown {
    /// The value the official op writes for a breakdown without objects.
    pub const ABSENT: Self = Self {
        min_ade: -1.0,
        min_fde: -1.0,
        miss_rate: -1.0,
        overlap_rate: -1.0,
        map: -1.0,
    };

    fn of(stats: &Stats) -> Self {
        Self {
            min_ade: stats.min_ade.value() as f32,
            min_fde: stats.min_fde.value() as f32,
            miss_rate: stats.miss_rate.value() as f32,
            overlap_rate: stats.overlap_rate.value() as f32,
            map: stats.precision.mean_average_precision() as f32,
        }
    }
}

/// A scored submission.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MetricsReport {
    /// What computed the numbers.
    pub source: String,
    /// The configuration in protobuf text form.
    pub config: String,
    /// Scenarios scored.
    pub num_scenarios: usize,
    /// Their ids, in submission order.
    pub scenario_ids: Vec<String>,
    /// Breakdowns by name: `TYPE_VEHICLE_15` is vehicles at measurement step 15 (8 s).
    pub metrics: BTreeMap<String, Breakdown>,
}

impl MetricsReport {
    pub(super) fn new(
        config: &MetricsConfig,
        scenario_ids: Vec<String>,
        stats: &HashMap<(i32, usize), Stats>,
    ) -> Self {
        let mut metrics = BTreeMap::new();
        for (name, object_type) in REPORTED_TYPES {
            for step in &config.step_configurations {
                let breakdown = stats
                    .get(&(object_type, step.measurement_step))
                    .map_or(Breakdown::ABSENT, Breakdown::of);
                metrics.insert(breakdown_name(name, step.measurement_step), breakdown);
            }
        }
        Self {
            source: format!("amp-model {} metrics", env!("CARGO_PKG_VERSION")),
            config: config.text(),
            num_scenarios: scenario_ids.len(),
            scenario_ids,
            metrics,
        }
    }

    /// The mean of one metric over the reported types at one measurement step, skipping
    /// absent breakdowns; `None` if all are absent.
    pub fn mean_over_types(&self, step: usize, metric: fn(&Breakdown) -> f32) -> Option<f64> {
        let values: Vec<f64> = REPORTED_TYPES
            .iter()
            .filter_map(|(name, _)| self.metrics.get(&breakdown_name(name, step)))
            .filter(|b| **b != Breakdown::ABSENT)
            .map(|b| f64::from(metric(b)))
            .collect();
        (!values.is_empty()).then(|| values.iter().sum::<f64>() / values.len() as f64)
    }
}

/// Formats one or more reports side by side: a row per breakdown, a column group per report.
pub fn comparison_table(columns: &[(&str, &MetricsReport)]) -> String {
    use std::fmt::Write as _;
    let mut out = format!("{:<20}", "breakdown");
    for (label, _) in columns {
        let _ = write!(out, " | {label:^39}");
    }
    out.push_str(&format!("\n{:<20}", ""));
    for _ in columns {
        let _ = write!(
            out,
            " | {:>7} {:>7} {:>7} {:>7} {:>7}",
            "minADE", "minFDE", "MR", "OR", "mAP"
        );
    }
    out.push('\n');
    let Some((_, first)) = columns.first() else {
        return out;
    };
    let mut names: Vec<&String> = first.metrics.keys().collect();
    names.sort_by_key(|name| official_order(name));
    for name in names {
        let _ = write!(out, "{name:<20}");
        for (_, report) in columns {
            let b = report
                .metrics
                .get(name)
                .copied()
                .unwrap_or(Breakdown::ABSENT);
            let _ = write!(
                out,
                " | {:>7.3} {:>7.3} {:>7.3} {:>7.3} {:>7.3}",
                b.min_ade, b.min_fde, b.miss_rate, b.overlap_rate, b.map
            );
        }
        out.push('\n');
    }
    out
}

/// Vehicles, pedestrians, cyclists; each at increasing horizons.
fn official_order(name: &str) -> (usize, usize) {
    let (kind, step) = name.rsplit_once('_').unwrap_or((name, ""));
    let kind = REPORTED_TYPES
        .iter()
        .position(|(n, _)| *n == kind)
        .unwrap_or(REPORTED_TYPES.len());
    (kind, step.parse().unwrap_or(usize::MAX))
}

/// `TYPE_VEHICLE` at step 5 is `TYPE_VEHICLE_5`.
pub fn breakdown_name(object_type: &str, measurement_step: usize) -> String {
    format!("{object_type}_{measurement_step}")
}

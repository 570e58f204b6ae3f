//! Sim-agents metrics in the JSON shape of the official `SimAgentMetrics` and
//! `SimAgentsBucketedMetrics` protos, as `../shared/data/womd/sim_agents/expected.json` holds
//! them.

use serde::{Deserialize, Serialize};

use super::config::SimAgentsConfig;

/// The metrics of one scenario, or their mean over scenarios (then without an id).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)] // the official field names say what each is
pub struct SimAgentMetrics {
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub scenario_id: String,
    /// The realism meta metric: the likelihoods' weighted sum.
    pub metametric: f32,
    /// Mean over rollouts and evaluated agents of the average displacement from the log.
    pub average_displacement_error: f32,
    /// The smallest over rollouts of the mean over agents of the average displacement.
    pub min_average_displacement_error: f32,
    pub linear_speed_likelihood: f32,
    pub linear_acceleration_likelihood: f32,
    pub angular_speed_likelihood: f32,
    pub angular_acceleration_likelihood: f32,
    pub distance_to_nearest_object_likelihood: f32,
    pub collision_indication_likelihood: f32,
    pub time_to_collision_likelihood: f32,
    pub distance_to_road_edge_likelihood: f32,
    pub offroad_indication_likelihood: f32,
    pub traffic_light_violation_likelihood: f32,
    /// Fraction of (rollout, evaluated agent) pairs that collide.
    pub simulated_collision_rate: f32,
    /// Fraction that leave the road.
    pub simulated_offroad_rate: f32,
    /// Fraction that run a red light.
    pub simulated_traffic_light_violation_rate: f32,
}

impl SimAgentMetrics {
    /// Every number by its official field name.
    pub fn fields(&self) -> [(&'static str, f32); 16] {
        [
            ("metametric", self.metametric),
            (
                "average_displacement_error",
                self.average_displacement_error,
            ),
            (
                "min_average_displacement_error",
                self.min_average_displacement_error,
            ),
            ("linear_speed_likelihood", self.linear_speed_likelihood),
            (
                "linear_acceleration_likelihood",
                self.linear_acceleration_likelihood,
            ),
            ("angular_speed_likelihood", self.angular_speed_likelihood),
            (
                "angular_acceleration_likelihood",
                self.angular_acceleration_likelihood,
            ),
            (
                "distance_to_nearest_object_likelihood",
                self.distance_to_nearest_object_likelihood,
            ),
            (
                "collision_indication_likelihood",
                self.collision_indication_likelihood,
            ),
            (
                "time_to_collision_likelihood",
                self.time_to_collision_likelihood,
            ),
            (
                "distance_to_road_edge_likelihood",
                self.distance_to_road_edge_likelihood,
            ),
            (
                "offroad_indication_likelihood",
                self.offroad_indication_likelihood,
            ),
            (
                "traffic_light_violation_likelihood",
                self.traffic_light_violation_likelihood,
            ),
            ("simulated_collision_rate", self.simulated_collision_rate),
            ("simulated_offroad_rate", self.simulated_offroad_rate),
            (
                "simulated_traffic_light_violation_rate",
                self.simulated_traffic_light_violation_rate,
            ),
        ]
    }

    /// The likelihood of a feature by its configuration name (`linear_speed`, ...).
    fn likelihood(&self, feature: &str) -> f32 {
        let name = format!("{feature}_likelihood");
        self.fields()
            .into_iter()
            .find_map(|(field, value)| (field == name).then_some(value))
            .unwrap_or(f32::NAN)
    }

    /// The metrics from their values in [`Self::fields`] order.
    pub(super) fn from_values(scenario_id: String, v: [f32; 16]) -> Self {
        Self {
            scenario_id,
            metametric: v[0],
            average_displacement_error: v[1],
            min_average_displacement_error: v[2],
            linear_speed_likelihood: v[3],
            linear_acceleration_likelihood: v[4],
            angular_speed_likelihood: v[5],
            angular_acceleration_likelihood: v[6],
            distance_to_nearest_object_likelihood: v[7],
            collision_indication_likelihood: v[8],
            time_to_collision_likelihood: v[9],
            distance_to_road_edge_likelihood: v[10],
            offroad_indication_likelihood: v[11],
            traffic_light_violation_likelihood: v[12],
            simulated_collision_rate: v[13],
            simulated_offroad_rate: v[14],
            simulated_traffic_light_violation_rate: v[15],
        }
    }

    /// The mean of every field over `scenarios`, as the official aggregation takes it.
    pub fn mean(scenarios: &[Self]) -> Self {
        let rows: Vec<[(&str, f32); 16]> = scenarios.iter().map(Self::fields).collect();
        let values = std::array::from_fn(|i| {
            let sum: f64 = rows.iter().map(|row| f64::from(row[i].1)).sum();
            (sum / rows.len() as f64) as f32
        });
        Self::from_values(String::new(), values)
    }
}

/// The headline figures of the challenge's leaderboard.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Buckets {
    /// The realism meta metric.
    pub realism_meta_metric: f32,
    /// Weighted mean of the speed and acceleration likelihoods.
    pub kinematic_metrics: f32,
    /// Weighted mean of the distance, collision and time-to-collision likelihoods.
    pub interactive_metrics: f32,
    /// Weighted mean of the road-edge, off-road and traffic-light likelihoods.
    pub map_based_metrics: f32,
    /// The minimum average displacement error.
    pub min_ade: f32,
    /// Collision rate.
    pub simulated_collision_rate: f32,
    /// Off-road rate.
    pub simulated_offroad_rate: f32,
    /// Red-light rate.
    pub simulated_traffic_light_violation_rate: f32,
}

impl Buckets {
    /// The buckets of `metrics` (usually the aggregate).
    pub fn of(config: &SimAgentsConfig, metrics: &SimAgentMetrics) -> Self {
        let [kinematic, interactive, map_based] = config.buckets().map(|(_, features)| {
            let weights: f64 = features.iter().map(|(_, f)| f.weight).sum();
            let weighted: f64 = features
                .iter()
                .map(|(name, f)| f.weight * f64::from(metrics.likelihood(name)))
                .sum();
            (weighted / weights) as f32
        });
        Self {
            realism_meta_metric: metrics.metametric,
            kinematic_metrics: kinematic,
            interactive_metrics: interactive,
            map_based_metrics: map_based,
            min_ade: metrics.min_average_displacement_error,
            simulated_collision_rate: metrics.simulated_collision_rate,
            simulated_offroad_rate: metrics.simulated_offroad_rate,
            simulated_traffic_light_violation_rate: metrics.simulated_traffic_light_violation_rate,
        }
    }
}

/// A scored sim-agents submission.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SimAgentsReport {
    /// What computed the numbers.
    pub source: String,
    /// The configuration's name.
    pub config: String,
    /// Every scenario's metrics, in submission order.
    pub scenarios: Vec<SimAgentMetrics>,
    /// Their mean.
    pub aggregate: SimAgentMetrics,
    /// The aggregate's buckets.
    pub buckets: Buckets,
}

impl SimAgentsReport {
    /// The report of scored scenarios.
    pub fn new(config: &SimAgentsConfig, scenarios: Vec<SimAgentMetrics>) -> Self {
        let aggregate = SimAgentMetrics::mean(&scenarios);
        Self {
            source: format!(
                "amp-model {} metrics --sim-agents",
                env!("CARGO_PKG_VERSION")
            ),
            config: config.name.to_owned(),
            buckets: Buckets::of(config, &aggregate),
            aggregate,
            scenarios,
        }
    }

    /// The buckets and the aggregate as a text table.
    pub fn table(&self) -> String {
        let mut out = format!(
            "{} scenarios scored ({})\n\n",
            self.scenarios.len(),
            self.config
        );
        let b = &self.buckets;
        for (name, value) in [
            ("realism meta metric", b.realism_meta_metric),
            ("kinematic metrics", b.kinematic_metrics),
            ("interactive metrics", b.interactive_metrics),
            ("map-based metrics", b.map_based_metrics),
            ("minADE (m)", b.min_ade),
            ("collision rate", b.simulated_collision_rate),
            ("off-road rate", b.simulated_offroad_rate),
            ("red-light rate", b.simulated_traffic_light_violation_rate),
        ] {
            out.push_str(&format!("{name:<24} {value:>9.4}\n"));
        }
        out.push('\n');
        for (name, value) in self.aggregate.fields() {
            out.push_str(&format!("{name:<40} {value:>9.4}\n"));
        }
        out
    }
}

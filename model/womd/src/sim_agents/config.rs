//! The sim-agents metrics configuration: which estimator scores each feature, and its weight in
//! the realism meta metric.

/// Counts of a feature's simulated values in equal bins over `[min, max]` (values outside are
/// clipped to the end bins), smoothed by a pseudocount.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Histogram {
    /// Lower edge of the first bin.
    pub min: f32,
    /// Upper edge of the last bin.
    pub max: f32,
    /// Number of bins.
    pub bins: usize,
    /// Added to every bin's count, so no logged value has zero likelihood.
    pub pseudocount: f64,
}

/// How the rollouts' values of a feature become a distribution.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Estimator {
    /// A histogram of real values.
    Histogram(Histogram),
    /// The frequency of a yes/no indication, smoothed by a pseudocount.
    Bernoulli {
        /// Added to both outcomes' counts.
        pseudocount: f64,
    },
}

impl Estimator {
    /// The histogram that scores the feature; a Bernoulli indication is a two-bin histogram of
    /// 0 and 1, as in the official estimators.
    pub(super) fn histogram(&self) -> Histogram {
        match *self {
            Self::Histogram(histogram) => histogram,
            Self::Bernoulli { pseudocount } => Histogram {
                min: -0.5,
                max: 1.5,
                bins: 2,
                pseudocount,
            },
        }
    }
}

/// One feature's estimator and weight.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FeatureConfig {
    /// The estimator.
    pub estimator: Estimator,
    /// Pool an object's values over all steps into one distribution (`true`), or keep one
    /// distribution per step.
    pub independent_timesteps: bool,
    /// Weight in the realism meta metric.
    pub weight: f64,
}

/// Every feature's configuration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimAgentsConfig {
    /// Name of the configuration, as reports print it.
    pub name: &'static str,
    /// Linear speed, m/s.
    pub linear_speed: FeatureConfig,
    /// Linear acceleration, m/s².
    pub linear_acceleration: FeatureConfig,
    /// Angular speed, rad/s.
    pub angular_speed: FeatureConfig,
    /// Angular acceleration, rad/s².
    pub angular_acceleration: FeatureConfig,
    /// Signed distance to the nearest object, metres.
    pub distance_to_nearest_object: FeatureConfig,
    /// Whether the object collides during the rollout.
    pub collision_indication: FeatureConfig,
    /// Time to collision with the object followed, seconds.
    pub time_to_collision: FeatureConfig,
    /// Signed distance to the road edge, metres (positive off the road).
    pub distance_to_road_edge: FeatureConfig,
    /// Whether the object leaves the road during the rollout.
    pub offroad_indication: FeatureConfig,
    /// Whether the object runs a red light during the rollout.
    pub traffic_light_violation: FeatureConfig,
}

/// 3.14 as the official configuration writes it.
#[allow(clippy::approx_constant)]
const ROUNDED_PI: f32 = 3.14;

const fn histogram(min: f32, max: f32, bins: usize, weight: f64) -> FeatureConfig {
    FeatureConfig {
        estimator: Estimator::Histogram(Histogram {
            min,
            max,
            bins,
            pseudocount: 0.1,
        }),
        independent_timesteps: true,
        weight,
    }
}

const fn bernoulli(weight: f64) -> FeatureConfig {
    FeatureConfig {
        // The official proto's default pseudocount.
        estimator: Estimator::Bernoulli { pseudocount: 0.001 },
        independent_timesteps: false,
        weight,
    }
}

impl SimAgentsConfig {
    /// `challenge_2025_sim_agents_config.textproto` of waymo-open-dataset 1.6.7.
    pub const fn challenge_2025() -> Self {
        Self {
            name: "challenge_2025_sim_agents_config",
            linear_speed: histogram(0.0, 25.0, 10, 0.05),
            linear_acceleration: histogram(-12.0, 12.0, 11, 0.05),
            angular_speed: histogram(-0.628, 0.628, 11, 0.05),
            // The configuration's own rounding of pi, not pi: it sets the bin edges.
            angular_acceleration: histogram(-ROUNDED_PI, ROUNDED_PI, 11, 0.05),
            distance_to_nearest_object: histogram(-5.0, 40.0, 10, 0.1),
            collision_indication: bernoulli(0.25),
            time_to_collision: histogram(0.0, 5.0, 10, 0.1),
            distance_to_road_edge: histogram(-20.0, 40.0, 10, 0.05),
            offroad_indication: bernoulli(0.25),
            traffic_light_violation: bernoulli(0.05),
        }
    }

    /// The features of each bucket, by name, with their configurations.
    pub fn buckets(&self) -> [(&'static str, Vec<(&'static str, FeatureConfig)>); 3] {
        [
            (
                "kinematic",
                vec![
                    ("linear_speed", self.linear_speed),
                    ("linear_acceleration", self.linear_acceleration),
                    ("angular_speed", self.angular_speed),
                    ("angular_acceleration", self.angular_acceleration),
                ],
            ),
            (
                "interactive",
                vec![
                    (
                        "distance_to_nearest_object",
                        self.distance_to_nearest_object,
                    ),
                    ("collision_indication", self.collision_indication),
                    ("time_to_collision", self.time_to_collision),
                ],
            ),
            (
                "map_based",
                vec![
                    ("distance_to_road_edge", self.distance_to_road_edge),
                    ("offroad_indication", self.offroad_indication),
                    ("traffic_light_violation", self.traffic_light_violation),
                ],
            ),
        ]
    }
}

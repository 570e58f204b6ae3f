//! What traffic a WOMD file holds, as distributions, so that two sources (simulated training
//! data and real scenes) can be compared feature by feature ([`compare`]).
//!
//! Per agent type, from every logged track at 10 Hz: speed, acceleration, jerk, yaw rate and
//! curvature (central differences where the neighbouring states are valid), the signed
//! distance to the nearest other agent (rounded boxes, as the sim-agents metrics measure it)
//! and, for vehicles and cyclists, the signed distance of the box centre to the road edge
//! (every 10th step); per track, how often it stands still throughout, starts from standstill,
//! stops, turns, has holes in its history, and how much a standing track's position jitters;
//! per file, the map feature types' shares and how many scenes carry traffic-light states.

pub mod compare;

use std::collections::BTreeMap;

use crate::{
    pb,
    sim_agents::{
        interaction::{FAR, distance_to_nearest_object},
        kinematics::{central_validity, kinematics, wrap_angle},
        road_edge::RoadEdges,
        trajectories::{AgentTrack, STEP_SECONDS},
    },
    summary::feature_kind,
};

/// Below this speed (m/s) an agent stands.
const STANDING: f64 = 0.3;
/// Above this speed (m/s) an agent moves.
const MOVING: f64 = 3.0;
/// A track turns when its heading changes by more than this over its valid states (rad).
const TURN: f64 = std::f64::consts::FRAC_PI_4;
/// Steps between two samples of the distance features.
const DISTANCE_STRIDE: usize = 10;
/// Curvature is measured above this speed (m/s), where headings are not noise.
const CURVATURE_MIN_SPEED: f64 = 2.0;

/// The agent types reported, by `Track.ObjectType` number.
pub const TYPES: [(&str, i32); 3] = [("vehicle", 1), ("pedestrian", 2), ("cyclist", 3)];

/// Continuous features, in report order.
pub const FEATURES: [&str; 8] = [
    "speed",
    "acceleration",
    "jerk",
    "yaw_rate",
    "curvature",
    "nearest_agent_distance",
    "road_edge_distance",
    "standing_position_jitter",
];

/// Per-track events, in report order.
pub const EVENTS: [&str; 5] = [
    "stands_throughout",
    "starts_from_standstill",
    "stops",
    "turns",
    "has_gaps",
];

/// The distributions of one source.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TrafficStats {
    /// Scenarios read.
    pub scenarios: usize,
    /// `(type, feature)` -> values.
    pub values: BTreeMap<(&'static str, &'static str), Vec<f64>>,
    /// `(type, event)` -> (tracks with it, tracks).
    pub events: BTreeMap<(&'static str, &'static str), (usize, usize)>,
    /// Map feature kind -> count over all scenarios.
    pub map_features: BTreeMap<&'static str, usize>,
    /// Scenarios with any traffic-light state.
    pub signalled_scenarios: usize,
}

fn type_name(object_type: i32) -> Option<&'static str> {
    TYPES
        .iter()
        .find(|(_, t)| *t == object_type)
        .map(|(name, _)| *name)
}

/// The map feature's kind, lanes by their type.
fn map_kind(feature: &pb::MapFeature) -> &'static str {
    use pb::{lane_center::LaneType, map_feature::FeatureData};
    match &feature.feature_data {
        Some(FeatureData::Lane(lane)) => match lane.r#type() {
            LaneType::TypeFreeway => "lane_freeway",
            LaneType::TypeSurfaceStreet => "lane_surface_street",
            LaneType::TypeBikeLane => "lane_bike",
            LaneType::TypeUndefined => "lane_undefined",
        },
        _ => feature_kind(feature),
    }
}

impl TrafficStats {
    /// The statistics of `scenarios`.
    pub fn of(scenarios: &[pb::Scenario]) -> Self {
        let mut stats = Self::default();
        for scenario in scenarios {
            stats.add(scenario);
        }
        stats
    }

    fn push(&mut self, kind: &'static str, feature: &'static str, value: f64) {
        if value.is_finite() {
            self.values.entry((kind, feature)).or_default().push(value);
        }
    }

    fn count(&mut self, kind: &'static str, event: &'static str, happened: bool) {
        let entry = self.events.entry((kind, event)).or_default();
        entry.0 += usize::from(happened);
        entry.1 += 1;
    }

    fn add(&mut self, scenario: &pb::Scenario) {
        self.scenarios += 1;
        for feature in &scenario.map_features {
            *self.map_features.entry(map_kind(feature)).or_default() += 1;
        }
        if scenario
            .dynamic_map_states
            .iter()
            .any(|s| !s.lane_states.is_empty())
        {
            self.signalled_scenarios += 1;
        }
        let agents: Vec<AgentTrack> = scenario.tracks.iter().map(AgentTrack::logged).collect();
        let road_edges = RoadEdges::of(scenario);
        for (a, agent) in agents.iter().enumerate() {
            let Some(kind) = type_name(agent.object_type) else {
                continue;
            };
            self.add_track(kind, agent);
            for step in (0..agent.states.len()).step_by(DISTANCE_STRIDE) {
                let state = &agent.states[step];
                if !state.valid {
                    continue;
                }
                let nearest = distance_to_nearest_object(&agents, a, step);
                if nearest < FAR {
                    self.push(kind, "nearest_agent_distance", nearest);
                }
                if let (Some(edges), false) = (&road_edges, kind == "pedestrian") {
                    let distance = edges.signed_distance([state.x, state.y, state.z], &mut None);
                    self.push(kind, "road_edge_distance", distance);
                }
            }
        }
    }

    fn add_track(&mut self, kind: &'static str, agent: &AgentTrack) {
        let states = &agent.states;
        let valid: Vec<bool> = states.iter().map(|s| s.valid).collect();
        let Some(first) = valid.iter().position(|v| *v) else {
            return;
        };
        let last = valid.iter().rposition(|v| *v).unwrap_or(first);
        let [speed, acceleration, yaw_rate, _] = kinematics(states);
        let speed_valid = central_validity(&valid);
        let acceleration_valid = central_validity(&speed_valid);
        let jerk_valid = central_validity(&acceleration_valid);
        let valid_speeds: Vec<f64> = (0..states.len())
            .filter(|&i| speed_valid[i])
            .map(|i| speed[i])
            .collect();
        for i in 0..states.len() {
            if speed_valid[i] {
                self.push(kind, "speed", speed[i]);
                self.push(kind, "yaw_rate", yaw_rate[i]);
                if speed[i] > CURVATURE_MIN_SPEED {
                    self.push(kind, "curvature", yaw_rate[i] / speed[i]);
                }
            }
            if acceleration_valid[i] {
                self.push(kind, "acceleration", acceleration[i]);
            }
            if jerk_valid[i] {
                let jerk = (acceleration[i + 1] - acceleration[i - 1]) / 2.0 / STEP_SECONDS;
                self.push(kind, "jerk", jerk);
            }
        }
        if valid_speeds.len() < 10 {
            return;
        }
        let first_above = |threshold: f64, above: bool| {
            valid_speeds.iter().position(|&v| (v > threshold) == above)
        };
        let stands = valid_speeds.iter().all(|&v| v < STANDING);
        let starts = first_above(STANDING, false)
            .is_some_and(|i| valid_speeds[i..].iter().any(|&v| v > MOVING));
        let stops = first_above(MOVING, true)
            .is_some_and(|i| valid_speeds[i..].iter().any(|&v| v < STANDING));
        let turn = wrap_angle(states[last].heading - states[first].heading);
        self.count(kind, "stands_throughout", stands);
        self.count(kind, "starts_from_standstill", starts);
        self.count(kind, "stops", stops);
        self.count(kind, "turns", !stands && turn.abs() > TURN);
        self.count(kind, "has_gaps", valid[first..=last].iter().any(|v| !v));
        if stands {
            let points: Vec<[f64; 2]> = states
                .iter()
                .filter(|s| s.valid)
                .map(|s| [s.x, s.y])
                .collect();
            let n = points.len() as f64;
            let mean = [0, 1].map(|k| points.iter().map(|p| p[k]).sum::<f64>() / n);
            let spread = points
                .iter()
                .map(|p| (p[0] - mean[0]).powi(2) + (p[1] - mean[1]).powi(2))
                .sum::<f64>()
                / n;
            self.push(kind, "standing_position_jitter", spread.sqrt());
        }
    }
}

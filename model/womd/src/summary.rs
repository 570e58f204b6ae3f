//! What `amp-model inspect` reports of a scenario: enough to check a file against the dataset's
//! published counts at a glance.

use std::collections::BTreeMap;

use serde::Serialize;

use super::pb;

/// Counts of one scenario.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct ScenarioSummary {
    /// The scenario's id.
    pub scenario_id: String,
    /// Tracks of every kind.
    pub tracks: usize,
    /// Map features of every kind.
    pub map_features: usize,
    /// Map features by kind (`lane`, `road_line`, ...); kinds with none are left out.
    pub kinds: BTreeMap<&'static str, usize>,
    /// Entries of `tracks_to_predict`.
    pub tracks_to_predict: usize,
    /// The index of "now" in the scenario's timestamps.
    pub current_time_index: i32,
}

impl ScenarioSummary {
    /// Counts a scenario.
    pub fn of(scenario: &pb::Scenario) -> Self {
        let mut kinds = BTreeMap::new();
        for feature in &scenario.map_features {
            *kinds.entry(feature_kind(feature)).or_insert(0) += 1;
        }
        Self {
            scenario_id: scenario.scenario_id().to_owned(),
            tracks: scenario.tracks.len(),
            map_features: scenario.map_features.len(),
            kinds,
            tracks_to_predict: scenario.tracks_to_predict.len(),
            current_time_index: scenario.current_time_index(),
        }
    }
}

/// The name of a map feature's kind, as the proto's `feature_data` oneof names it.
pub fn feature_kind(feature: &pb::MapFeature) -> &'static str {
    use pb::map_feature::FeatureData;
    match &feature.feature_data {
        Some(FeatureData::Lane(_)) => "lane",
        Some(FeatureData::RoadLine(_)) => "road_line",
        Some(FeatureData::RoadEdge(_)) => "road_edge",
        Some(FeatureData::StopSign(_)) => "stop_sign",
        Some(FeatureData::Crosswalk(_)) => "crosswalk",
        Some(FeatureData::SpeedBump(_)) => "speed_bump",
        Some(FeatureData::Driveway(_)) => "driveway",
        None => "empty",
    }
}

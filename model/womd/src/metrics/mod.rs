//! The WOMD motion metrics, computed exactly as the official `motion_metrics` op does.
//!
//! For every prediction (of one object to predict, or jointly of the interacting pair) and
//! every scored horizon (3, 5 and 8 s in the challenge configuration): minADE and minFDE over the first six trajectories, the miss rate with
//! speed-scaled lateral/longitudinal thresholds in the ground truth's heading frame, the overlap
//! rate of the most confident trajectory with the other objects' logged boxes, and mAP over
//! trajectory-type buckets. Results are broken down by object type; `-1` marks a breakdown
//! with no objects. `../shared/data/womd/metrics/*/expected.json` are the official op's outputs
//! and a test reproduces them.
//!
//! - [`config`]: the challenge configuration.
//! - `ground_truth`: tracks as the op sees them (float32), displacements, trajectory types.
//! - `polygon`: oriented box intersection for the overlap rate.
//! - `precision`: precision-recall buckets and mAP.
//! - [`report`]: the per-breakdown numbers and their JSON form.
//!
//! [`score_scenarios`] keeps each scenario's statistics apart ([`ScenarioScores`]), so the
//! report of any subset or resample of the scenarios (a bootstrap's) is made without measuring
//! again; [`compute_metrics`] is the report over all of them.

pub mod config;
mod ground_truth;
mod object;
pub(crate) mod polygon;
mod precision;
pub mod report;

use std::collections::{HashMap, HashSet};

pub use config::{MetricsConfig, StepConfig};
pub use report::{Breakdown, MetricsReport, comparison_table};

use crate::pb;
use ground_truth::GtTrack;
use object::{ObjectPrediction, Stats};

/// A submission that cannot be scored against its scenarios.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("scenario {scenario_id}: {problem}")]
pub struct MetricsError {
    /// The scenario whose predictions or ground truth are at fault.
    pub scenario_id: String,
    /// What is wrong, naming the object or field.
    pub problem: String,
}

/// How a track moves from the current step to its last valid state, as the official metrics
/// bucket it for mAP: `stationary`, `straight`, `straight_left`, `straight_right`, `left_turn`,
/// `right_turn`, `left_u_turn`, `right_u_turn`; `None` without a valid current and later state.
pub fn trajectory_label(config: &MetricsConfig, track: &pb::Track) -> Option<&'static str> {
    ground_truth::classify(config, &GtTrack::of(track)).map(ground_truth::TrajectoryType::label)
}

/// Scores `submission` against `scenarios` (every predicted scenario must be among them;
/// scenarios without predictions are not scored, as in the official op).
pub fn compute_metrics(
    config: &MetricsConfig,
    scenarios: &[pb::Scenario],
    submission: &pb::MotionChallengeSubmission,
) -> Result<MetricsReport, MetricsError> {
    let scores = score_scenarios(config, scenarios, submission)?;
    let all: Vec<usize> = (0..scores.len()).collect();
    Ok(scores.report(config, &all))
}

/// The statistics of one submission, scenario by scenario (in submission order).
#[derive(Debug, Clone)]
pub struct ScenarioScores {
    ids: Vec<String>,
    stats: Vec<HashMap<(i32, usize), Stats>>,
}

impl ScenarioScores {
    /// Scenarios scored.
    pub fn len(&self) -> usize {
        self.ids.len()
    }

    /// Whether no scenario was scored.
    pub fn is_empty(&self) -> bool {
        self.ids.is_empty()
    }

    /// Their ids, in submission order.
    pub fn ids(&self) -> &[String] {
        &self.ids
    }

    /// The report over the scenarios at `indices` (into [`Self::ids`]; an index repeated
    /// counts its scenario again, as a bootstrap resample does).
    pub fn report(&self, config: &MetricsConfig, indices: &[usize]) -> MetricsReport {
        let mut merged: HashMap<(i32, usize), Stats> = HashMap::new();
        for &i in indices {
            for (key, stats) in &self.stats[i] {
                merged.entry(*key).or_default().merge(stats);
            }
        }
        let ids = indices.iter().map(|&i| self.ids[i].clone()).collect();
        MetricsReport::new(config, ids, &merged)
    }
}

/// Scores `submission` against `scenarios` as [`compute_metrics`] does, keeping every
/// scenario's statistics apart.
pub fn score_scenarios(
    config: &MetricsConfig,
    scenarios: &[pb::Scenario],
    submission: &pb::MotionChallengeSubmission,
) -> Result<ScenarioScores, MetricsError> {
    let by_id: HashMap<&str, &pb::Scenario> =
        scenarios.iter().map(|s| (s.scenario_id(), s)).collect();
    let mut scores = ScenarioScores {
        ids: Vec::new(),
        stats: Vec::new(),
    };
    for predictions in &submission.scenario_predictions {
        let id = predictions.scenario_id();
        let fail = |problem: String| MetricsError {
            scenario_id: id.to_owned(),
            problem,
        };
        let scenario = by_id
            .get(id)
            .ok_or_else(|| fail("is not among the scored scenarios".to_owned()))?;
        let objects = scenario_objects(config, scenario, predictions).map_err(fail)?;
        let others: Vec<GtTrack> = scenario
            .tracks
            .iter()
            .filter(|t| {
                t.states
                    .get(config.track_history_samples)
                    .is_some_and(|s| s.valid())
            })
            .map(GtTrack::of)
            .collect();
        let mut stats: HashMap<(i32, usize), Stats> = HashMap::new();
        for object in &objects {
            for step in &config.step_configurations {
                stats
                    .entry((object.object_type(), step.measurement_step))
                    .or_default()
                    .add(config, step, object, &others);
            }
        }
        scores.ids.push(id.to_owned());
        scores.stats.push(stats);
    }
    Ok(scores)
}

/// The predictions of one scenario, checked against its objects to predict: one per object
/// (the motion challenge), or one joint prediction of them all (the interaction challenge).
fn scenario_objects(
    config: &MetricsConfig,
    scenario: &pb::Scenario,
    predictions: &pb::ChallengeScenarioPredictions,
) -> Result<Vec<ObjectPrediction>, String> {
    use pb::challenge_scenario_predictions::PredictionSet;
    let required = required_tracks(config, scenario)?;
    match &predictions.prediction_set {
        Some(PredictionSet::SinglePredictions(set)) => single_objects(config, required, set),
        Some(PredictionSet::JointPrediction(joint)) => {
            joint_objects(config, required, joint).map(|p| vec![p])
        }
        None => Err("has no prediction set".to_owned()),
    }
}

/// The joint prediction of all the objects to predict.
fn joint_objects(
    config: &MetricsConfig,
    required: HashMap<i32, GtTrack>,
    joint: &pb::JointPrediction,
) -> Result<ObjectPrediction, String> {
    let first = joint
        .joint_trajectories
        .first()
        .ok_or("joint_prediction has no joint_trajectories")?;
    if first.trajectories.is_empty() {
        return Err("joint_trajectories[0] has no trajectories".to_owned());
    }
    let mut ids: Vec<i32> = first.trajectories.iter().map(|t| t.object_id()).collect();
    let tracks = ids
        .iter()
        .map(|id| {
            required.get(id).cloned().ok_or_else(|| {
                format!("joint_trajectories[0] has object {id}, which is not a track to predict")
            })
        })
        .collect::<Result<Vec<_>, String>>()?;
    ids.sort_unstable();
    ids.dedup();
    if ids.len() != required.len() || ids.len() != tracks.len() {
        let mut wanted: Vec<i32> = required.keys().copied().collect();
        wanted.sort_unstable();
        return Err(format!(
            "joint_trajectories[0] is of objects {:?}, the tracks to predict are {wanted:?}",
            tracks.iter().map(|t| t.id).collect::<Vec<_>>()
        ));
    }
    ObjectPrediction::joint(config, tracks, joint)
}

/// The tracks to predict by object id, each with the states the metrics need.
fn required_tracks(
    config: &MetricsConfig,
    scenario: &pb::Scenario,
) -> Result<HashMap<i32, GtTrack>, String> {
    let mut required: HashMap<i32, GtTrack> = HashMap::new();
    for (i, required_track) in scenario.tracks_to_predict.iter().enumerate() {
        let index = required_track.track_index();
        let track = usize::try_from(index)
            .ok()
            .and_then(|i| scenario.tracks.get(i))
            .ok_or_else(|| {
                format!(
                    "tracks_to_predict[{i}].track_index {index} is outside the {} tracks",
                    scenario.tracks.len()
                )
            })?;
        if track.states.len() != config.track_states() {
            return Err(format!(
                "track {} has {} states, the metrics need {}",
                track.id(),
                track.states.len(),
                config.track_states()
            ));
        }
        required.insert(track.id(), GtTrack::of(track));
    }
    Ok(required)
}

/// One prediction per object to predict.
fn single_objects(
    config: &MetricsConfig,
    required: HashMap<i32, GtTrack>,
    set: &pb::PredictionSet,
) -> Result<Vec<ObjectPrediction>, String> {
    let mut seen = HashSet::new();
    let mut objects = Vec::with_capacity(set.predictions.len());
    for (p, prediction) in set.predictions.iter().enumerate() {
        let object_id = prediction.object_id();
        let track = required.get(&object_id).ok_or_else(|| {
            format!("predictions[{p}] is for object {object_id}, which is not a track to predict")
        })?;
        seen.insert(object_id);
        objects.push(ObjectPrediction::single(
            config,
            track.clone(),
            prediction,
            p,
        )?);
    }
    let mut missing: Vec<i32> = required
        .keys()
        .filter(|id| !seen.contains(id))
        .copied()
        .collect();
    missing.sort_unstable();
    if !missing.is_empty() {
        return Err(format!(
            "no prediction for the tracks to predict {missing:?}"
        ));
    }
    Ok(objects)
}

//! The Waymo Open Sim Agents Challenge (WOSAC) metrics, computed as the official
//! `sim_agents_metrics` op of waymo-open-dataset 1.6.7 does with its 2025 configuration.
//!
//! A submission holds, per scenario, rollouts (`JointScene`s) of every agent valid at the
//! current step: 80 poses at 10 Hz. Each rollout, and the log, is measured the same way for
//! the evaluated agents (the SDC and the tracks to predict) over the 80 future steps:
//!
//! - [`kinematics`]: linear and angular speeds and accelerations, as central differences over
//!   the history-prefixed trajectory;
//! - [`interaction`]: the signed distance to the nearest agent between rounded boxes (below
//!   zero a collision), and the time to collision with the agent followed;
//! - [`road_edge`]: the signed distance of the box's corners to the road edge (above zero
//!   off-road);
//! - [`traffic_lights`]: crossing a red light's stop point.
//!
//! [`estimators`] scores the log's values under the rollouts' histograms (Bernoulli
//! frequencies for the collision, off-road and red-light indications); each likelihood is the
//! exponent of the mean log-likelihood over the log's valid steps, and the realism meta metric
//! is their weighted sum. `../shared/data/womd/sim_agents/expected.json` holds the official
//! op's outputs for a fixture submission; a test reproduces every field.

pub mod baseline;
pub mod config;
mod estimators;
mod features;
pub(crate) mod interaction;
pub(crate) mod kinematics;
pub mod report;
pub(crate) mod road_edge;
pub mod submission;
mod traffic_lights;
pub(crate) mod trajectories;

use std::collections::HashMap;

pub use config::SimAgentsConfig;
pub use report::{Buckets, SimAgentMetrics, SimAgentsReport};

use crate::{metrics::MetricsError, pb};
use estimators::Series;
use features::{Features, SceneMap};
use kinematics::central_validity;
use road_edge::RoadEdges;
use traffic_lights::TrafficLights;
pub use trajectories::{CURRENT_STEP, FUTURE_STEPS, simulated_tracks};
use trajectories::{STEPS, ScenarioAgents};

const VEHICLE: i32 = pb::track::ObjectType::TypeVehicle as i32;

/// Scores every scenario of `submission` against its logged scenario in `scenarios`.
pub fn compute_sim_agents_metrics(
    config: &SimAgentsConfig,
    scenarios: &[pb::Scenario],
    submission: &pb::SimAgentsChallengeSubmission,
) -> Result<SimAgentsReport, MetricsError> {
    let by_id: HashMap<&str, &pb::Scenario> =
        scenarios.iter().map(|s| (s.scenario_id(), s)).collect();
    let scored = submission
        .scenario_rollouts
        .iter()
        .map(|rollouts| {
            let id = rollouts.scenario_id();
            let scenario = by_id.get(id).ok_or_else(|| MetricsError {
                scenario_id: id.to_owned(),
                problem: "not among the scenarios given".to_owned(),
            })?;
            score_scenario(config, scenario, rollouts)
        })
        .collect::<Result<Vec<_>, _>>()?;
    Ok(SimAgentsReport::new(config, scored))
}

/// Mean of `values` where `valid`.
fn masked_mean<'a>(values: impl Iterator<Item = (&'a f64, &'a bool)>) -> f64 {
    let (mut sum, mut count) = (0.0, 0.0);
    for (v, _) in values.filter(|(_, valid)| **valid) {
        sum += v;
        count += 1.0;
    }
    sum / count
}

/// `exp` of the mean log-likelihood over the masked steps.
fn series_likelihood(log_likelihood: &Series, mask: &[[bool; FUTURE_STEPS]]) -> f64 {
    masked_mean(log_likelihood.iter().flatten().zip(mask.iter().flatten())).exp()
}

/// Per agent: whether `per_step` holds at any masked step.
fn indication(per_step: &[[bool; FUTURE_STEPS]], mask: &[[bool; FUTURE_STEPS]]) -> Vec<bool> {
    per_step
        .iter()
        .zip(mask)
        .map(|(steps, valid)| steps.iter().zip(valid).any(|(s, v)| *s && *v))
        .collect()
}

fn threshold(series: &Series, holds: impl Fn(f64) -> bool) -> Vec<[bool; FUTURE_STEPS]> {
    series.iter().map(|s| s.map(&holds)).collect()
}

fn rate(indications: &[Vec<bool>]) -> f64 {
    let all: Vec<bool> = indications.iter().flatten().copied().collect();
    all.iter().filter(|b| **b).count() as f64 / all.len() as f64
}

/// The metrics of one scenario's rollouts.
pub fn score_scenario(
    config: &SimAgentsConfig,
    scenario: &pb::Scenario,
    rollouts: &pb::ScenarioRollouts,
) -> Result<SimAgentMetrics, MetricsError> {
    let error = |problem: String| MetricsError {
        scenario_id: scenario.scenario_id().to_owned(),
        problem,
    };
    if rollouts.joint_scenes.is_empty() {
        return Err(error(
            "joint_scenes is empty: at least one rollout is needed".to_owned(),
        ));
    }
    let agents = ScenarioAgents::new(scenario)?;
    let map = SceneMap {
        road_edges: RoadEdges::of(scenario)
            .ok_or_else(|| error("the map has no road edge of two or more points".to_owned()))?,
        traffic_lights: TrafficLights::of(scenario, STEPS)?,
    };
    let logged_scene = agents.logged();
    let log = Features::of(&logged_scene, &logged_scene, &map);
    let sims = rollouts
        .joint_scenes
        .iter()
        .enumerate()
        .map(|(r, joint)| {
            Ok(Features::of(
                &agents.simulated(r, joint)?,
                &logged_scene,
                &map,
            ))
        })
        .collect::<Result<Vec<_>, MetricsError>>()?;

    let valid: Vec<[bool; FUTURE_STEPS]> = logged_scene
        .evaluated()
        .iter()
        .map(|a| std::array::from_fn(|k| a.states[CURRENT_STEP + 1 + k].valid))
        .collect();
    let central = |mask: &[[bool; FUTURE_STEPS]]| -> Vec<[bool; FUTURE_STEPS]> {
        mask.iter()
            .map(|m| {
                let c = central_validity(m);
                std::array::from_fn(|k| c[k])
            })
            .collect()
    };
    let speed_valid = central(&valid);
    let acceleration_valid = central(&speed_valid);
    let vehicle_valid: Vec<[bool; FUTURE_STEPS]> = logged_scene
        .evaluated()
        .iter()
        .zip(&valid)
        .map(|(a, v)| v.map(|b| b && a.object_type == VEHICLE))
        .collect();

    let timeseries = |feature: &config::FeatureConfig,
                      pick: fn(&Features) -> &Series,
                      mask: &[[bool; FUTURE_STEPS]]| {
        let simulated: Vec<&Series> = sims.iter().map(pick).collect();
        series_likelihood(
            &estimators::timeseries(feature, pick(&log), &simulated),
            mask,
        )
    };
    let indication_likelihood =
        |feature: &config::FeatureConfig, logged: &[bool], simulated: &[Vec<bool>]| {
            let ll = estimators::indication(feature, logged, simulated);
            (ll.iter().sum::<f64>() / ll.len() as f64).exp()
        };

    let collides = |f: &Features| threshold(&f.distance_to_nearest_object, |d| d < 0.0);
    let offroad = |f: &Features| threshold(&f.distance_to_road_edge, |d| d > 0.0);
    let sim_collisions: Vec<Vec<bool>> = sims
        .iter()
        .map(|s| indication(&collides(s), &valid))
        .collect();
    let sim_offroad: Vec<Vec<bool>> = sims
        .iter()
        .map(|s| indication(&offroad(s), &valid))
        .collect();
    let sim_red_lights: Vec<Vec<bool>> = sims
        .iter()
        .map(|s| indication(&s.traffic_light_violation, &vehicle_valid))
        .collect();
    let sim_red_light_rate: Vec<Vec<bool>> = sims
        .iter()
        .map(|s| indication(&s.traffic_light_violation, &valid))
        .collect();

    let ade: Vec<f64> = sims
        .iter()
        .map(|s| s.average_displacement.iter().sum::<f64>() / s.average_displacement.len() as f64)
        .collect();
    let likelihoods = [
        timeseries(&config.linear_speed, |f| &f.linear_speed, &speed_valid),
        timeseries(
            &config.linear_acceleration,
            |f| &f.linear_acceleration,
            &acceleration_valid,
        ),
        timeseries(&config.angular_speed, |f| &f.angular_speed, &speed_valid),
        timeseries(
            &config.angular_acceleration,
            |f| &f.angular_acceleration,
            &acceleration_valid,
        ),
        timeseries(
            &config.distance_to_nearest_object,
            |f| &f.distance_to_nearest_object,
            &valid,
        ),
        indication_likelihood(
            &config.collision_indication,
            &indication(&collides(&log), &valid),
            &sim_collisions,
        ),
        timeseries(
            &config.time_to_collision,
            |f| &f.time_to_collision,
            &vehicle_valid,
        ),
        timeseries(
            &config.distance_to_road_edge,
            |f| &f.distance_to_road_edge,
            &valid,
        ),
        indication_likelihood(
            &config.offroad_indication,
            &indication(&offroad(&log), &valid),
            &sim_offroad,
        ),
        indication_likelihood(
            &config.traffic_light_violation,
            &indication(&log.traffic_light_violation, &vehicle_valid),
            &sim_red_lights,
        ),
    ];
    let weights = config.buckets().map(|(_, features)| features).concat();
    let metametric: f64 = weights
        .iter()
        .zip(&likelihoods)
        .map(|((_, f), l)| f.weight * l)
        .sum();
    let [
        speed,
        acceleration,
        turn,
        turn_acceleration,
        distance,
        collision,
        ttc,
        road_edge,
        off_road,
        red_light,
    ] = likelihoods;
    let values = [
        metametric,
        ade.iter().sum::<f64>() / ade.len() as f64,
        ade.iter().copied().fold(f64::INFINITY, f64::min),
        speed,
        acceleration,
        turn,
        turn_acceleration,
        distance,
        collision,
        ttc,
        road_edge,
        off_road,
        red_light,
        rate(&sim_collisions),
        rate(&sim_offroad),
        rate(&sim_red_light_rate),
    ]
    .map(|v| v as f32);
    Ok(SimAgentMetrics::from_values(
        scenario.scenario_id().to_owned(),
        values,
    ))
}

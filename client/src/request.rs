//! Building prediction requests from WOMD scenarios or from the scene types.

use std::path::Path;

use amp_proto::amp::v1 as api;
use amp_scene::{PolylineChunking, Scene};
use amp_womd::{pb, read_scenarios, scenario_to_scene};

use crate::error::ClientError;

/// A request for `scene` as it stands (map inline or by id, its focal agents).
pub fn request_from_scene(
    scene: &Scene,
    options: Option<api::PredictOptions>,
) -> api::PredictRequest {
    api::PredictRequest {
        scene: Some(scene.to_proto()),
        options,
    }
}

/// A request for a WOMD scenario at its current time step: the 11 observed steps of every
/// track, the scenario's map inline, its tracks to predict as focal agents.
pub fn request_from_scenario(
    scenario: &pb::Scenario,
    options: Option<api::PredictOptions>,
) -> Result<api::PredictRequest, ClientError> {
    let scene = scenario_to_scene(scenario, &PolylineChunking::default())?;
    Ok(request_from_scene(&scene, options))
}

/// Every scenario of a TFRecord file as a request, in file order.
pub fn requests_from_file(
    path: &Path,
    options: Option<api::PredictOptions>,
) -> Result<Vec<api::PredictRequest>, ClientError> {
    read_scenarios(path)?
        .iter()
        .map(|scenario| request_from_scenario(scenario, options.clone()))
        .collect()
}

/// Asks `request` for the joint futures of agents `first` and `second` (ids of its scene's
/// agents): the pair becomes the request's one joint pair, and either agent not yet focal is
/// made focal (the server predicts jointly only focal agents). The server checks the rest: that
/// both are agents of the scene, different, and within the focal-agent limit.
pub fn ask_joint(request: &mut api::PredictRequest, first: i32, second: i32) {
    if let Some(scene) = request.scene.as_mut() {
        for id in [first, second] {
            if !scene.focal_agent_ids.contains(&id) {
                scene.focal_agent_ids.push(id);
            }
        }
    }
    request.options.get_or_insert_with(Default::default).joint = vec![api::AgentPair {
        first_agent_id: first,
        second_agent_id: second,
    }];
}

/// A rollout request for a WOMD scenario at its current time step: every track's 11 observed
/// steps and the map inline, and no agent named, so the server simulates every agent valid now
/// of a type it drives. (The Sim Agents Challenge also scores agents of other types, which
/// `amp-model rollouts` holds at their current pose.)
pub fn rollout_from_scenario(
    scenario: &pb::Scenario,
    options: Option<api::RolloutOptions>,
) -> Result<api::RolloutRequest, ClientError> {
    let mut scene = scenario_to_scene(scenario, &PolylineChunking::default())?.to_proto();
    scene.focal_agent_ids.clear();
    Ok(api::RolloutRequest {
        scene: Some(scene),
        options,
    })
}

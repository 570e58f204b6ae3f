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
        .map(|scenario| request_from_scenario(scenario, options))
        .collect()
}

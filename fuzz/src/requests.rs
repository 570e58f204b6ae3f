//! The API's request decoders and the server's validation and tokenization after them.

use amp_proto::amp::v1 as pb;
use amp_scene::{
    SceneLimits,
    config::AmpConfig,
    parse_request,
    tokens::{Pose, SceneTokens},
};
use amp_server::{Format, decode};
use axum::body::Bytes;
use prost::Message;

use crate::Outcome;

pub(crate) fn predict_proto(data: &[u8]) -> Outcome {
    let request = pb::PredictRequest::decode(data).map_err(|e| e.to_string())?;
    validate(&request)
}

pub(crate) fn predict_json(data: &[u8]) -> Outcome {
    let request: pb::PredictRequest =
        decode(Format::Json, &Bytes::copy_from_slice(data)).map_err(|e| e.to_string())?;
    validate(&request)
}

/// What the server does with a decoded request before queueing it: validation under the
/// default limits, then tokenization for the shipped `small` model. Every number of an accepted
/// request's tokens must be finite (a finding otherwise): one NaN would reach every token of
/// the scene through attention.
pub(crate) fn validate(request: &pb::PredictRequest) -> Outcome {
    let scene = parse_request(request, &SceneLimits::default())
        .map_err(|e| e.to_string())?
        .scene;
    let tokens = SceneTokens::new(&scene, &scene.map, &AmpConfig::small());
    assert!(
        all_finite(&tokens),
        "scene {:?} was accepted but tokenizes to a non-finite number",
        scene.id
    );
    Ok(())
}

fn all_finite(tokens: &SceneTokens) -> bool {
    let finite = |pose: &Pose, features: &[f32]| {
        pose.x.is_finite()
            && pose.y.is_finite()
            && pose.heading.is_finite()
            && features.iter().all(|v| v.is_finite())
    };
    tokens.map.iter().all(|t| finite(&t.pose, &t.features))
        && tokens
            .context_agents
            .iter()
            .chain(tokens.focal_history.iter().flatten().flatten())
            .all(|t| finite(&t.pose, &t.features))
}

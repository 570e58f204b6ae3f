//! The API's request decoders and the server's validation and tokenization after them.

use amp_proto::amp::v1 as pb;
use amp_scene::{SceneLimits, SceneMap, config::AmpConfig, parse_request, tokens::SceneTokens};
use amp_server::api::formats::{Format, decode};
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
/// default limits, then tokenization for the shipped `small` model.
pub(crate) fn validate(request: &pb::PredictRequest) -> Outcome {
    let (scene, _options) =
        parse_request(request, &SceneLimits::default()).map_err(|e| e.to_string())?;
    if let SceneMap::Inline(map) = &scene.map {
        SceneTokens::new(&scene, map, &AmpConfig::small());
    }
    Ok(())
}

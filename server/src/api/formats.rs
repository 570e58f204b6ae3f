//! How an HTTP body is encoded, and how it becomes a message: the one decoder of request
//! bodies (what the fuzz target `predict-json` runs).

use amp_scene::SceneError;
use axum::{
    body::Bytes,
    http::{HeaderMap, header},
};
use prost::Message;
use serde::de::DeserializeOwned;

use crate::error::ServeError;

/// How a body is encoded, by its Content-Type. Nothing else is read: a browser's cross-origin
/// form or `text/plain` post (which needs no CORS preflight) must not predict.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// proto3 JSON (`application/json`).
    Json,
    /// Binary protobuf (`application/x-protobuf` or `application/protobuf`).
    Protobuf,
}

/// The format a request's Content-Type names; 415 for any other.
pub(crate) fn format(headers: &HeaderMap) -> Result<Format, ServeError> {
    let value = headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .map(|v| {
            v.split(';')
                .next()
                .unwrap_or_default()
                .trim()
                .to_ascii_lowercase()
        });
    match value.as_deref() {
        Some("application/json") => Ok(Format::Json),
        Some("application/x-protobuf" | "application/protobuf") => Ok(Format::Protobuf),
        other => Err(ServeError::UnsupportedMediaType(
            other.unwrap_or("(none)").to_owned(),
        )),
    }
}

/// A JSON or binary protobuf body as a message. A JSON error inside the message names the
/// field it is in, as written (`options.horizonTokens`).
pub fn decode<T: Message + Default + DeserializeOwned>(
    format: Format,
    body: &Bytes,
) -> Result<T, ServeError> {
    if format == Format::Protobuf {
        T::decode(body.as_ref()).map_err(|e| ServeError::Malformed(format!("protobuf body: {e}")))
    } else {
        let mut json = serde_json::Deserializer::from_slice(body);
        let value = serde_path_to_error::deserialize(&mut json).map_err(|e| {
            let field = e.path().to_string();
            let inner = e.into_inner();
            if field == "." {
                ServeError::Malformed(format!("JSON body: {inner}"))
            } else {
                ServeError::Mistyped(SceneError::new(field, json_problem(&inner)))
            }
        })?;
        json.end()
            .map_err(|e| ServeError::Malformed(format!("JSON body: {e}")))?;
        Ok(value)
    }
}

/// What is wrong with a JSON value, in words a caller can act on. pbjson reads integers as a
/// number or a string, and when neither fits (a negative or too large number) serde only says
/// that no variant of its internal enum matched.
fn json_problem(error: &serde_json::Error) -> String {
    let message = error.to_string();
    let message = message
        .split(" at line ")
        .next()
        .unwrap_or(&message)
        .to_owned();
    if message.contains("untagged enum") {
        "expected an integer within the field's type (a JSON number or a decimal string)".into()
    } else {
        message
    }
}

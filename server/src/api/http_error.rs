//! How the HTTP API spells a [`ServeError`]: the status of each kind, what it means to a
//! caller (the OpenAPI descriptions are generated from it), and the JSON envelope every error
//! answer carries, `{"error": {"code", "status", "message", "field"}}`, unknown routes and
//! methods included. Fields are named as proto3 JSON names them (`options.decodeModes`),
//! however the request spelled them (the JSON parser takes both spellings); gRPC names them as
//! the `.proto` does.

use axum::{
    Json,
    http::{HeaderValue, Method, StatusCode, Uri, header},
    response::{IntoResponse, Response},
};

use crate::error::{ErrorKind, ServeError};

/// The HTTP status of each kind of error.
pub(super) fn status(kind: ErrorKind) -> StatusCode {
    match kind {
        ErrorKind::Invalid => StatusCode::UNPROCESSABLE_ENTITY,
        ErrorKind::Malformed => StatusCode::BAD_REQUEST,
        ErrorKind::TooLarge => StatusCode::PAYLOAD_TOO_LARGE,
        ErrorKind::UnsupportedMediaType => StatusCode::UNSUPPORTED_MEDIA_TYPE,
        ErrorKind::QueueFull => StatusCode::TOO_MANY_REQUESTS,
        ErrorKind::DeadlineExceeded => StatusCode::GATEWAY_TIMEOUT,
        ErrorKind::UnknownMap | ErrorKind::UnknownSession => StatusCode::NOT_FOUND,
        ErrorKind::SessionBusy => StatusCode::CONFLICT,
        ErrorKind::SessionLimit => StatusCode::TOO_MANY_REQUESTS,
        ErrorKind::Internal => StatusCode::INTERNAL_SERVER_ERROR,
        ErrorKind::Unavailable => StatusCode::SERVICE_UNAVAILABLE,
        ErrorKind::Unauthenticated => StatusCode::UNAUTHORIZED,
    }
}

/// What each kind of error means to an HTTP caller (the OpenAPI descriptions).
pub(super) fn meaning(kind: ErrorKind) -> &'static str {
    match kind {
        ErrorKind::Invalid => {
            "validation failed: error.field names the field and error.message the limit"
        }
        ErrorKind::Malformed => "malformed JSON or protobuf",
        ErrorKind::TooLarge => "body over the server's --max-request-bytes",
        ErrorKind::UnsupportedMediaType => {
            "Content-Type neither application/json nor application/x-protobuf"
        }
        ErrorKind::QueueFull => "queue full; see Retry-After",
        ErrorKind::DeadlineExceeded => "deadline (X-Timeout-Ms) exceeded",
        ErrorKind::UnknownMap => "unknown map id: never uploaded, deleted or evicted",
        ErrorKind::UnknownSession => {
            "unknown session id: never opened, closed, idle past the timeout, or another tenant's"
        }
        ErrorKind::SessionBusy => "the session is busy with another tick",
        ErrorKind::SessionLimit => {
            "the server keeps no more sessions (--max-sessions, --session-memory-mib)"
        }
        ErrorKind::Internal => "the model failed on this request's batch",
        ErrorKind::Unavailable => "not ready or shutting down",
        ErrorKind::Unauthenticated => "no valid bearer token (the server checks --api-keys)",
    }
}

impl IntoResponse for ServeError {
    fn into_response(self) -> Response {
        let status = status(self.kind());
        let mut response = (status, Json(error_body(&self))).into_response();
        if let Some(seconds) = self.retry_after() {
            response
                .headers_mut()
                .insert(header::RETRY_AFTER, HeaderValue::from(seconds));
        }
        response
    }
}

/// `{"error": {"code", "status", "message", "field"}}`, the field (and its mention in the
/// message) in proto3 JSON's spelling.
pub(super) fn error_body(error: &ServeError) -> serde_json::Value {
    let mut message = error.to_string();
    let field = error.field().map(|field| {
        let json = json_name(field);
        message = message.replacen(field, &json, 1);
        json
    });
    envelope(
        error.kind().code_name(),
        status(error.kind()),
        &message,
        field.as_deref(),
    )
}

/// The envelope of an error answer.
fn envelope(
    code: &str,
    status: StatusCode,
    message: &str,
    field: Option<&str>,
) -> serde_json::Value {
    serde_json::json!({
        "error": {
            "code": code,
            "status": status.as_u16(),
            "message": message,
            "field": field,
        }
    })
}

/// A field path (`scene.agents[3].map_id`) with each name in lowerCamelCase
/// (`scene.agents[3].mapId`), as the proto3 JSON mapping names fields.
fn json_name(path: &str) -> String {
    let mut out = String::with_capacity(path.len());
    let mut upper = false;
    for c in path.chars() {
        match c {
            '_' => upper = true,
            c if upper => {
                out.extend(c.to_uppercase());
                upper = false;
            }
            c => out.push(c),
        }
    }
    out
}

/// The answer to a path no route serves.
pub(super) async fn no_route(method: Method, uri: Uri) -> Response {
    let message = format!(
        "no route {method} {}: see /openapi.json for the routes",
        uri.path()
    );
    let status = StatusCode::NOT_FOUND;
    (status, Json(envelope("NOT_FOUND", status, &message, None))).into_response()
}

/// The answer to a method a route does not take.
pub(super) async fn wrong_method(method: Method, uri: Uri) -> Response {
    let message = format!(
        "{} does not take {method}: see /openapi.json for its methods",
        uri.path()
    );
    let status = StatusCode::METHOD_NOT_ALLOWED;
    (
        status,
        Json(envelope("UNIMPLEMENTED", status, &message, None)),
    )
        .into_response()
}

#[cfg(test)]
mod tests {
    use super::*;
    use amp_scene::SceneError;

    #[test]
    fn fields_are_named_as_proto3_json_names_them() {
        assert_eq!(json_name("options.decode_modes"), "options.decodeModes");
        assert_eq!(
            json_name("scene.agents[3].history[10].x"),
            "scene.agents[3].history[10].x"
        );
        assert_eq!(json_name("scene.mapId"), "scene.mapId");
        let error = ServeError::Invalid(SceneError::new("options.decode_modes", "too many"));
        let body = error_body(&error);
        assert_eq!(body["error"]["field"], "options.decodeModes");
        assert_eq!(body["error"]["message"], "options.decodeModes: too many");
        assert_eq!(body["error"]["status"], 422);
    }
}

//! The OpenAPI description of the HTTP API and a self-contained page that renders it (no
//! external assets: the server may run where nothing else can be reached).

use serde_json::{Value, json};

use super::http::{meaning, status};
use crate::error::ErrorKind;

/// What the HTTP layer answers by itself to a body over `--max-request-bytes`.
const BODY_TOO_LARGE: (u16, &str) = (413, "body larger than --max-request-bytes");

/// The error responses of a route: each kind through the HTTP mapping, plus the body limit's
/// for routes that take a body.
fn errors(kinds: &[ErrorKind], takes_body: bool) -> Vec<(u16, &'static str)> {
    let mut out: Vec<(u16, &'static str)> = kinds
        .iter()
        .map(|&kind| (status(kind).as_u16(), meaning(kind)))
        .collect();
    if takes_body {
        out.push(BODY_TOO_LARGE);
    }
    out.sort_unstable();
    out
}

fn operation(
    summary: &str,
    request: Option<&str>,
    response: &str,
    errors: &[(u16, &str)],
) -> Value {
    let mut responses = serde_json::Map::new();
    responses.insert("200".into(), json!({"description": response}));
    for (code, why) in errors {
        responses.insert(code.to_string(), json!({"description": why, "content": {"application/json": {"schema": {"$ref": "#/components/schemas/Error"}}}}));
    }
    let mut op = json!({"summary": summary, "responses": responses});
    if let Some(body) = request {
        op["requestBody"] = json!({
            "required": true,
            "description": body,
            "content": {"application/json": {"schema": {"type": "object"}}, "application/x-protobuf": {}}
        });
    }
    op
}

/// The OpenAPI 3.1 document.
pub(super) fn document() -> Value {
    let predict_errors = errors(&ErrorKind::ALL, true);
    let put_map_errors = errors(
        &[
            ErrorKind::Malformed,
            ErrorKind::TooLarge,
            ErrorKind::Invalid,
        ],
        true,
    );
    let ready_errors = errors(&[ErrorKind::Unavailable], false);
    json!({
        "openapi": "3.1.0",
        "info": {
            "title": "AMP Serve",
            "version": env!("CARGO_PKG_VERSION"),
            "description": "Autoregressive motion prediction. Messages are the amp.v1 protos in the proto3 JSON mapping (the one grpcurl prints); the same service is on gRPC as amp.v1.MotionPredictor."
        },
        "paths": {
            "/v1/predict": {"post": operation("Predict a scene (amp.v1.PredictRequest -> amp.v1.Prediction)", Some("amp.v1.PredictRequest"), "amp.v1.Prediction", &predict_errors)},
            "/v1/predict/stream": {"post": operation("Predict a scene, streaming each decoded step as a Server-Sent Event `step` (amp.v1.StepEvent), then `prediction`, or `error`", Some("amp.v1.PredictRequest"), "text/event-stream", &predict_errors)},
            "/v1/maps/{id}": {
                "put": operation("Upload a map once (amp.v1.Map); scenes then name it with map_id", Some("amp.v1.Map"), "amp.v1.PutMapResponse", &put_map_errors),
                "delete": operation("Forget a map", None, "amp.v1.DeleteMapResponse (404 if it was not there)", &[])
            },
            "/v1/model": {"get": operation("What is served (amp.v1.ModelInfo)", None, "amp.v1.ModelInfo", &[])},
            "/health": {"get": operation("Liveness", None, "ok", &[])},
            "/ready": {"get": operation("Readiness: 200 once the model is loaded and warmed up, 503 while draining", None, "ready", &ready_errors)},
            "/metrics": {"get": operation("Prometheus metrics", None, "text exposition format", &[])},
            "/openapi.json": {"get": operation("This document", None, "OpenAPI 3.1", &[])},
            "/docs": {"get": operation("This document as a page", None, "HTML", &[])}
        },
        "components": {"schemas": {"Error": {
            "type": "object",
            "properties": {"error": {"type": "object", "properties": {
                "code": {"type": "string", "description": "gRPC code name, e.g. INVALID_ARGUMENT"},
                "status": {"type": "integer"},
                "message": {"type": "string"},
                "field": {"type": ["string", "null"], "description": "path of the offending field"}
            }}}
        }}}
    })
}

/// A page listing every route of [`document`].
pub(super) fn docs_page() -> String {
    let doc = document();
    let mut rows = String::new();
    if let Some(paths) = doc["paths"].as_object() {
        for (path, methods) in paths {
            for (method, op) in methods.as_object().into_iter().flatten() {
                let summary = op["summary"].as_str().unwrap_or_default();
                let errors: Vec<String> = op["responses"]
                    .as_object()
                    .into_iter()
                    .flatten()
                    .filter(|(code, _)| code.as_str() != "200")
                    .map(|(code, r)| {
                        format!(
                            "<b>{code}</b> {}",
                            r["description"].as_str().unwrap_or_default()
                        )
                    })
                    .collect();
                rows.push_str(&format!(
                    "<tr><td><code>{} {}</code></td><td>{}</td><td>{}</td></tr>\n",
                    method.to_uppercase(),
                    path,
                    html_escape(summary),
                    errors.join("<br>")
                ));
            }
        }
    }
    format!(
        "<!doctype html><html><head><meta charset=\"utf-8\"><title>AMP Serve API</title>\
         <style>body{{font-family:sans-serif;margin:2em}}td{{border-top:1px solid #ddd;padding:6px;vertical-align:top}}</style></head>\
         <body><h1>AMP Serve HTTP API</h1><p>{}</p><p>Machine-readable: <a href=\"/openapi.json\">/openapi.json</a>. \
         Deadline header: <code>X-Timeout-Ms</code>.</p><table>{rows}</table></body></html>",
        html_escape(doc["info"]["description"].as_str().unwrap_or_default())
    )
}

fn html_escape(text: &str) -> String {
    text.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

//! The OpenAPI description of the HTTP API and a self-contained page that renders it (no
//! external assets: the server may run where nothing else can be reached).

use std::sync::OnceLock;

use serde_json::{Map, Value, json};

use super::{
    http_error::{meaning, status},
    schemas,
};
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

/// What a route takes or gives: an `amp.v1` message (JSON or binary protobuf), or a media
/// type with a description.
#[derive(Clone, Copy)]
enum Body {
    Message(&'static str),
    Other(&'static str, &'static str),
}

impl Body {
    fn content(self) -> Value {
        match self {
            Self::Message(name) => json!({
                "application/json": {"schema": schemas::reference(name)},
                "application/x-protobuf": {"schema": {"type": "string", "format": "binary", "description": format!("{name}, binary protobuf")}}
            }),
            Self::Other(media, description) => {
                json!({media: {"schema": {"type": "string", "description": description}}})
            }
        }
    }
}

/// The SSE stream of `/v1/predict/stream`: which event carries which message.
fn events() -> Body {
    Body::Other(
        "text/event-stream",
        "Server-Sent Events: `event: step` with `data:` an amp.v1.StepEvent per decoded token, then one `event: prediction` (amp.v1.Prediction), or `event: error` (Error) instead. The event schemas are under x-events.",
    )
}

/// The SSE stream of `/v1/rollout/stream`.
fn rollout_events() -> Body {
    Body::Other(
        "text/event-stream",
        "Server-Sent Events: `event: step` with `data:` an amp.v1.RolloutStep per decoded token (every rollout's 5 new states of every simulated agent), then one `event: rollout` (amp.v1.RolloutResult), or `event: error` (Error) instead. The event schemas are under x-events.",
    )
}

/// A streaming route's description of its events: `step`, then `done` (of message `answer`).
fn with_events(mut op: Value, step: &str, done: &str, answer: &str) -> Value {
    op["x-events"] = json!({
        "step": schemas::reference(step),
        done: schemas::reference(answer),
        "error": {"$ref": "#/components/schemas/Error"}
    });
    op
}

fn operation(
    summary: &str,
    request: Option<Body>,
    response: Body,
    errors: &[(u16, &str)],
) -> Value {
    let mut responses = Map::new();
    responses.insert(
        "200".into(),
        json!({"description": summary, "content": response.content()}),
    );
    for (code, why) in errors {
        // Kinds that share a status (404: an unknown map or session) share its description.
        let why = match responses.get(&code.to_string()) {
            Some(earlier) => format!(
                "{}; or {why}",
                earlier["description"].as_str().unwrap_or("")
            ),
            None => why.to_string(),
        };
        responses.insert(code.to_string(), json!({"description": why, "content": {"application/json": {"schema": {"$ref": "#/components/schemas/Error"}}}}));
    }
    let mut op = json!({"summary": summary, "responses": responses});
    if let Some(body) = request {
        op["requestBody"] = json!({"required": true, "content": body.content()});
    }
    op
}

/// A prediction or rollout route: its deadline header and its body, a `request` message.
fn prediction(
    summary: &str,
    request: &'static str,
    response: Body,
    errors: &[(u16, &str)],
) -> Value {
    let mut op = operation(summary, Some(Body::Message(request)), response, errors);
    op["parameters"] = json!([{
        "name": "X-Timeout-Ms", "in": "header", "required": false,
        "description": "Deadline of the call, milliseconds (the server's --default-timeout-ms when absent): a call that cannot finish by then is not started, one that runs past it ends 504.",
        "schema": {"type": "integer", "minimum": 0}
    }]);
    op
}

/// The OpenAPI 3.1 document as JSON, made once: it depends only on the build.
pub(super) fn document() -> &'static str {
    static DOCUMENT: OnceLock<String> = OnceLock::new();
    DOCUMENT.get_or_init(|| make_document().to_string())
}

fn make_document() -> Value {
    use ErrorKind::{
        Internal, Invalid, Malformed, QueueFull, SessionBusy, SessionLimit, TooLarge,
        Unauthenticated, Unavailable, UnknownMap, UnknownSession, UnsupportedMediaType,
    };
    let sessions_only = [UnknownSession, SessionBusy, SessionLimit];
    let calls: Vec<ErrorKind> = ErrorKind::ALL
        .into_iter()
        .filter(|k| !sessions_only.contains(k))
        .collect();
    let predict_errors = errors(&calls, true);
    let body = [
        Invalid,
        Malformed,
        TooLarge,
        UnsupportedMediaType,
        Unauthenticated,
    ];
    let open_errors = errors(
        &[
            &body[..],
            &[QueueFull, SessionLimit, UnknownMap, Internal, Unavailable],
        ]
        .concat(),
        true,
    );
    let tick_errors = errors(
        &[
            &body[..],
            &[UnknownSession, SessionBusy, Internal, Unavailable],
        ]
        .concat(),
        true,
    );
    let get_session_errors = errors(&[UnknownSession, Unauthenticated], false);
    let close_session_errors = errors(&[UnknownSession, SessionBusy, Unauthenticated], false);
    let session_id = json!([{"name": "id", "in": "path", "required": true, "schema": {"type": "string"}, "description": "The session's id, as POST /v1/sessions answered it"}]);
    let mut scene_parameters = session_id.clone();
    if let Some(parameters) = scene_parameters.as_array_mut() {
        parameters.push(json!({"name": "map", "in": "query", "required": false, "schema": {"type": "boolean"}, "description": "Whether to include the session's map (the outlines of its map tokens); false by default"}));
    }
    let put_map_errors = errors(
        &[
            Malformed,
            TooLarge,
            Invalid,
            Unauthenticated,
            UnsupportedMediaType,
        ],
        true,
    );
    let delete_map_errors = errors(&[Invalid, UnknownMap, Unauthenticated], false);
    let token = errors(&[Unauthenticated], false);
    let example_errors = errors(&[Invalid, Unauthenticated], false);
    let womd_errors = errors(&[Malformed, Invalid, Unauthenticated], true);
    let ready_errors = errors(&[ErrorKind::Unavailable], false);
    let text = |what| Body::Other("text/plain", what);
    let json = |what| Body::Other("application/json", what);
    let predict = "amp.v1.PredictRequest";
    let stream = with_events(
        prediction(
            "Predict a scene, streaming each decoded token",
            predict,
            events(),
            &predict_errors,
        ),
        "amp.v1.StepEvent",
        "prediction",
        "amp.v1.Prediction",
    );
    let rollout = "amp.v1.RolloutRequest";
    let rollout_stream = with_events(
        prediction(
            "Roll a scene forward in closed loop, streaming each decoded token of every rollout",
            rollout,
            rollout_events(),
            &predict_errors,
        ),
        "amp.v1.RolloutStep",
        "rollout",
        "amp.v1.RolloutResult",
    );
    let mut components = schemas::all();
    components.insert("Error".into(), error_schema());
    json!({
        "openapi": "3.1.0",
        "info": {
            "title": "AMP Serve",
            "version": env!("CARGO_PKG_VERSION"),
            "description": "Autoregressive motion prediction. Messages are the amp.v1 protos in the proto3 JSON mapping (the one grpcurl prints); the same service is on gRPC as amp.v1.MotionPredictor. With --api-keys every route but /, /health and /ready takes a bearer token. An unknown route answers 404 and a method a route does not take 405, both with the Error body."
        },
        "paths": {
            "/v1/predict": {"post": prediction("Predict a scene", predict, Body::Message("amp.v1.Prediction"), &predict_errors)},
            "/v1/predict/stream": {"post": stream},
            "/v1/rollout": {"post": prediction("Roll a scene forward in closed loop: every simulated agent driven by the model, reacting to the others, in each rollout", rollout, Body::Message("amp.v1.RolloutResult"), &predict_errors)},
            "/v1/rollout/stream": {"post": rollout_stream},
            "/v1/sessions": {"post": operation("Open a simulator session: the model drives some agents of the scene, the caller the others, tick by tick (0.1 s)", Some(Body::Message("amp.v1.OpenSessionRequest")), Body::Message("amp.v1.Session"), &open_errors)},
            "/v1/sessions/{id}/ticks": {
                "parameters": session_id,
                "post": operation("One tick: the caller's agents' states now; answers the model's agents' states (every 5th tick, answered at once, then starts decoding their next 0.5 s, which the next tick waits for). The body's sessionId may be left out", Some(Body::Message("amp.v1.TickRequest")), Body::Message("amp.v1.TickResponse"), &tick_errors)
            },
            "/v1/sessions/{id}": {
                "parameters": session_id,
                "get": operation("A session as the server holds it", None, Body::Message("amp.v1.Session"), &get_session_errors),
                "delete": operation("Close a session and free what it held", None, Body::Message("amp.v1.Session"), &close_session_errors)
            },
            "/v1/sessions/{id}/scene": {
                "parameters": scene_parameters,
                "get": operation("What a viewer draws of a session: every agent's last 1.1 s up to its last tick (the model's agents focal); reading it does not keep the session from its idle timeout. 409 while a tick has the session", None, Body::Message("amp.v1.Scene"), &close_session_errors)
            },
            "/v1/maps/{id}": {
                "parameters": [{"name": "id", "in": "path", "required": true, "schema": {"type": "string"}, "description": "The map's id; scenes name it with mapId"}],
                "put": operation("Upload a map once; scenes then name it with mapId", Some(Body::Message("amp.v1.Map")), Body::Message("amp.v1.PutMapResponse"), &put_map_errors),
                "delete": operation("Forget a map (404 if it is not stored)", None, Body::Message("amp.v1.DeleteMapResponse"), &delete_map_errors)
            },
            "/v1/model": {"get": operation("What is served", None, Body::Message("amp.v1.ModelInfo"), &token)},
            "/v1/examples": {"get": operation("The example scenes the viewer offers", None, json("{\"examples\": [{\"name\", \"description\"}]}: each name is a request GET /v1/examples/{name} gives"), &token)},
            "/v1/examples/{name}": {
                "parameters": [{"name": "name", "in": "path", "required": true, "schema": {"type": "string"}, "description": "An example's name, as GET /v1/examples lists them"}],
                "get": operation("One example scene as a ready request (422 for a name that is no example)", None, Body::Message("amp.v1.PredictRequest"), &example_errors)
            },
            "/v1/scenes/from-womd": {"post": operation("Every scenario of a WOMD Scenario TFRecord file (the body, any content type) as a request for its tracks to predict", Some(Body::Other("application/octet-stream", "a TFRecord file of waymo.open_dataset.Scenario protos")), json("{\"requests\": [amp.v1.PredictRequest, ...]}, one per scenario, in file order"), &womd_errors)},
            "/health": {"get": operation("Liveness", None, text("ok"), &[])},
            "/ready": {"get": operation("Readiness: 200 once the model is loaded and warmed up, 503 while draining", None, text("ready"), &ready_errors)},
            "/metrics": {"get": operation("Prometheus metrics (on the admin port when --admin-addr is set)", None, text("Prometheus text exposition format"), &token)},
            "/openapi.json": {"get": operation("This document", None, json("OpenAPI 3.1"), &token)},
            "/docs": {"get": operation("This document as a page", None, Body::Other("text/html", "HTML"), &token)}
        },
        "components": {"schemas": components}
    })
}

/// The JSON body of every error answer.
fn error_schema() -> Value {
    json!({
        "type": "object",
        "required": ["error"],
        "properties": {"error": {"type": "object", "required": ["code", "status", "message"], "properties": {
            "code": {"type": "string", "description": "gRPC code name, e.g. INVALID_ARGUMENT"},
            "status": {"type": "integer"},
            "message": {"type": "string"},
            "field": {"type": ["string", "null"], "description": "path of the offending field"}
        }}}
    })
}

/// The page of `/docs`: it renders [`document`] in the browser (routes, schemas, a form to
/// try each route), with nothing loaded from elsewhere.
pub(super) const DOCS_PAGE: &str = include_str!("docs.html");

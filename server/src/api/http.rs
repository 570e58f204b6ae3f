//! The HTTP API: the same messages as gRPC, as proto3 JSON (or binary protobuf with
//! `Content-Type: application/x-protobuf`), with SSE for streams.
//!
//! Routes: `POST /v1/predict`, `POST /v1/predict/stream`, `POST /v1/rollout`,
//! `POST /v1/rollout/stream`, `POST /v1/sessions`, `POST /v1/sessions/{id}/ticks`,
//! `GET`/`DELETE /v1/sessions/{id}`, `GET /v1/sessions/{id}/scene`, `PUT`/`DELETE /v1/maps/{id}`,
//! `GET /v1/model`, `GET /health`, `GET /ready`, `GET /metrics`, `GET /openapi.json`,
//! `GET /docs`, and the viewer's (`api/viewer.rs`): `GET /`, `GET /v1/examples`,
//! `GET /v1/examples/{name}`, `POST /v1/scenes/from-womd`. A deadline comes as `X-Timeout-Ms`. Errors are
//! `{"error": {"code", "status", "message", "field"}}` (`api/http_error.rs`).

use std::{convert::Infallible, sync::Arc, time::Duration};

use amp_proto::amp::v1 as pb;
use axum::{
    Json, Router,
    extract::{Path, Request, State},
    http::{HeaderMap, HeaderName, HeaderValue, Method, StatusCode, header},
    response::{
        Html, IntoResponse, Response,
        sse::{Event, Sse},
    },
    routing::{get, post, put},
};
use metrics_exporter_prometheus::PrometheusHandle;
use tower_http::cors::{AllowOrigin, CorsLayer};

use super::{
    bodies::Bodies,
    formats::{decode, format},
    http_error::{error_body, no_route, status, wrong_method},
    openapi, viewer,
};

use crate::{
    auth::Tenant,
    error::{ErrorKind, ServeError},
    events::{CallEvent, Events, Reply},
    observability::{self, Protocol},
    service::{Call, Service},
};

#[derive(Clone)]
struct AppState {
    service: Arc<Service>,
    metrics: Option<PrometheusHandle>,
    bodies: Arc<Bodies>,
}

/// The paths of the prediction and rollout calls: each unary, then server-sent events.
pub(crate) const PREDICTIONS: &[&str] = &[
    "/v1/predict",
    "/v1/predict/stream",
    "/v1/rollout",
    "/v1/rollout/stream",
];

/// The router, with bodies of at most `max_body_bytes` each and `body_budget_bytes` held at
/// once.
pub(crate) fn router(
    service: Arc<Service>,
    metrics: Option<PrometheusHandle>,
    max_body_bytes: usize,
    body_budget_bytes: usize,
) -> Router {
    let bodies = Arc::new(Bodies::new(body_budget_bytes, max_body_bytes));
    Router::new()
        .route(PREDICTIONS[0], post(predict))
        .route(PREDICTIONS[1], post(predict_stream))
        .route(PREDICTIONS[2], post(rollout))
        .route(PREDICTIONS[3], post(rollout_stream))
        .route("/v1/sessions", post(open_session))
        .route("/v1/sessions/{id}/ticks", post(tick))
        .route("/v1/sessions/{id}", get(get_session).delete(close_session))
        .route("/v1/sessions/{id}/scene", get(session_scene))
        .route("/v1/maps/{id}", put(put_map).delete(delete_map))
        .route("/v1/model", get(model))
        .route("/health", get(|| async { "ok" }))
        .route("/ready", get(ready))
        .route("/metrics", get(metrics_text))
        .route(
            "/openapi.json",
            get(|| async {
                (
                    [(header::CONTENT_TYPE, "application/json")],
                    openapi::document(),
                )
            }),
        )
        .route("/docs", get(|| async { Html(openapi::DOCS_PAGE) }))
        .with_state(AppState {
            service: service.clone(),
            metrics,
            bodies: bodies.clone(),
        })
        .merge(viewer::routes(service, bodies))
        .fallback(no_route)
        .method_not_allowed_fallback(wrong_method)
}

/// The CORS policy: cross-origin calls from `origins` only (validated by the config), with
/// the headers the API reads. Outside the token check, so a browser's preflight (which carries
/// no token) is answered; with no origins every preflight is answered without permission.
pub(crate) fn cors(origins: &[String]) -> CorsLayer {
    let origins: Vec<HeaderValue> = origins
        .iter()
        .filter_map(|o| HeaderValue::from_str(o).ok())
        .collect();
    CorsLayer::new()
        .allow_origin(AllowOrigin::list(origins))
        .allow_methods([Method::GET, Method::POST, Method::PUT, Method::DELETE])
        .allow_headers([
            header::CONTENT_TYPE,
            header::AUTHORIZATION,
            HeaderName::from_static("x-timeout-ms"),
        ])
        .max_age(Duration::from_secs(600))
}

fn timeout(headers: &HeaderMap) -> Result<Option<Duration>, ServeError> {
    match headers.get("x-timeout-ms") {
        None => Ok(None),
        Some(value) => value
            .to_str()
            .ok()
            .and_then(|v| v.trim().parse::<u64>().ok())
            .map(|ms| Some(Duration::from_millis(ms)))
            .ok_or_else(|| {
                ServeError::Malformed("X-Timeout-Ms must be a whole number of milliseconds".into())
            }),
    }
}

/// Reads a call's body into the call that decodes it as a `T` (the service runs it, and
/// counts the call, refused or not).
async fn read<T>(app: &AppState, request: Request) -> Result<(Tenant, impl Call<T>), ServeError>
where
    T: prost::Message + serde::de::DeserializeOwned + Default + Send + 'static,
{
    let (parts, body) = request.into_parts();
    let tenant = Tenant::required(parts.extensions.get())?;
    let body = async {
        let format = format(&parts.headers)?;
        Ok::<_, ServeError>((format, app.bodies.read(&parts.headers, body).await?))
    }
    .await;
    let headers = parts.headers;
    let call = move || {
        let (format, body) = body?;
        let request = decode::<T>(format, &body.bytes)?;
        Ok((request, timeout(&headers)?))
    };
    Ok((tenant, call))
}

/// The answer to a call without a valid token.
pub(crate) fn unauthenticated() -> Response {
    let mut response = before_the_body(ServeError::Unauthenticated);
    response
        .headers_mut()
        .insert(header::WWW_AUTHENTICATE, HeaderValue::from_static("Bearer"));
    response
}

/// The answer to a call refused before its body was read (no token, a full queue). The
/// connection then closes (the unread body is still on it), and says so: an HTTP/1 client
/// that reused it for its next call would see it end under that call. (HTTP/2 drops the
/// header; its streams end alone.)
pub(crate) fn before_the_body(error: ServeError) -> Response {
    let mut response = error.into_response();
    response
        .headers_mut()
        .insert(header::CONNECTION, HeaderValue::from_static("close"));
    response
}

async fn predict(
    State(app): State<AppState>,
    request: Request,
) -> Result<Json<pb::Prediction>, ServeError> {
    let (tenant, call) = read(&app, request).await?;
    let events = app.service.predict(tenant, call, Protocol::Http).await?;
    Ok(Json(events.answer().await?))
}

async fn predict_stream(
    State(app): State<AppState>,
    request: Request,
) -> Result<Response, ServeError> {
    let (tenant, call) = read(&app, request).await?;
    let events = app.service.predict(tenant, call, Protocol::Http).await?;
    Ok(sse(events, "prediction"))
}

async fn rollout(
    State(app): State<AppState>,
    request: Request,
) -> Result<Json<pb::RolloutResult>, ServeError> {
    let (tenant, call) = read(&app, request).await?;
    let events = app.service.rollout(tenant, call, Protocol::Http).await?;
    Ok(Json(events.answer().await?))
}

async fn rollout_stream(
    State(app): State<AppState>,
    request: Request,
) -> Result<Response, ServeError> {
    let (tenant, call) = read(&app, request).await?;
    let events = app.service.rollout(tenant, call, Protocol::Http).await?;
    Ok(sse(events, "rollout"))
}

async fn open_session(
    State(app): State<AppState>,
    request: Request,
) -> Result<Json<pb::Session>, ServeError> {
    let (tenant, call) = read(&app, request).await?;
    Ok(Json(app.service.open_session(tenant, call).await?))
}

/// A tick of the session the path names: the body's `sessionId` may be left out, and must
/// match the path when given.
async fn tick(
    State(app): State<AppState>,
    Path(id): Path<String>,
    request: Request,
) -> Result<Json<pb::TickResponse>, ServeError> {
    let (tenant, call) = read::<pb::TickRequest>(&app, request).await?;
    let (mut tick, _) = call()?;
    if !tick.session_id.is_empty() && tick.session_id != id {
        return Err(ServeError::Invalid(amp_scene::SceneError::new(
            "sessionId",
            format!(
                "{:?} differs from the path's session {id:?}",
                tick.session_id
            ),
        )));
    }
    tick.session_id = id;
    Ok(Json(app.service.tick(tenant, tick).await?))
}

async fn get_session(
    State(app): State<AppState>,
    Path(id): Path<String>,
    request: Request,
) -> Result<Json<pb::Session>, ServeError> {
    let tenant = Tenant::required(request.extensions().get())?;
    Ok(Json(app.service.get_session(&tenant, &id)?))
}

/// `GET /v1/sessions/{id}/scene`'s query.
#[derive(serde::Deserialize)]
struct SceneQuery {
    /// Whether to include the map (a viewer asks once, then follows the agents).
    #[serde(default)]
    map: bool,
}

async fn session_scene(
    State(app): State<AppState>,
    Path(id): Path<String>,
    axum::extract::Query(query): axum::extract::Query<SceneQuery>,
    request: Request,
) -> Result<Json<pb::Scene>, ServeError> {
    let tenant = Tenant::required(request.extensions().get())?;
    Ok(Json(app.service.session_scene(&tenant, &id, query.map)?))
}

async fn close_session(
    State(app): State<AppState>,
    Path(id): Path<String>,
    request: Request,
) -> Result<Json<pb::Session>, ServeError> {
    let tenant = Tenant::required(request.extensions().get())?;
    Ok(Json(app.service.close_session(&tenant, &id)?))
}

/// A queued call's events as server-sent events: `step` per decoded token, then `done` (the
/// answer's event name) or `error`.
fn sse<R>(events: Events<R>, done: &'static str) -> Response
where
    R: Reply,
    R::Step: serde::Serialize + Send,
    R::Done: serde::Serialize + Send,
{
    let stream = futures::stream::unfold(Some(events), move |events| async move {
        let mut events = events?;
        let (event, more) = match events.next().await? {
            CallEvent::Step(step) => (Event::default().event("step").json_data(step), true),
            CallEvent::Done(answer) => (Event::default().event(done).json_data(answer), false),
            CallEvent::Failed(error) => (
                Event::default()
                    .event("error")
                    .json_data(error_body(&error)),
                false,
            ),
        };
        let event = event.unwrap_or_else(|e| Event::default().event("error").data(e.to_string()));
        Some((Ok::<_, Infallible>(event), more.then_some(events)))
    });
    Sse::new(stream).into_response()
}

async fn put_map(
    State(app): State<AppState>,
    Path(id): Path<String>,
    request: Request,
) -> Result<Json<pb::PutMapResponse>, ServeError> {
    let (parts, body) = request.into_parts();
    let tenant = Tenant::required(parts.extensions.get())?;
    let format = format(&parts.headers)?;
    let body = app.bodies.read(&parts.headers, body).await?;
    let request = move || {
        Ok(pb::PutMapRequest {
            map_id: id,
            map: Some(decode(format, &body.bytes)?),
        })
    };
    Ok(Json(app.service.put_map(tenant, request).await?))
}

async fn delete_map(
    State(app): State<AppState>,
    Path(id): Path<String>,
    request: Request,
) -> Result<Json<pb::DeleteMapResponse>, ServeError> {
    let tenant = Tenant::required(request.extensions().get())?;
    Ok(Json(app.service.delete_map(&tenant, &id)?))
}

async fn model(State(app): State<AppState>) -> Json<pb::ModelInfo> {
    Json(app.service.model_info())
}

async fn ready(State(app): State<AppState>) -> (StatusCode, &'static str) {
    if app.service.is_ready() {
        (StatusCode::OK, "ready")
    } else {
        (status(ErrorKind::Unavailable), "not ready")
    }
}

async fn metrics_text(State(app): State<AppState>) -> Response {
    render(app.metrics.as_ref())
}

fn render(metrics: Option<&PrometheusHandle>) -> Response {
    match metrics {
        Some(handle) => {
            observability::allocator();
            handle.render().into_response()
        }
        None => (
            StatusCode::NOT_FOUND,
            "metrics are not served on this port (see --admin-addr)",
        )
            .into_response(),
    }
}

/// The admin port's router (`--admin-addr`): `/metrics` and `/health`, without a token, for
/// the scraper and the operator; bind it where only they reach.
pub(crate) fn admin_router(metrics: Option<PrometheusHandle>) -> Router {
    Router::new()
        .route(
            "/metrics",
            get(move || {
                let metrics = metrics.clone();
                async move { render(metrics.as_ref()) }
            }),
        )
        .route("/health", get(|| async { "ok" }))
        .fallback(no_route)
        .method_not_allowed_fallback(wrong_method)
}

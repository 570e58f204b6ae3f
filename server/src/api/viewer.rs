//! The viewer: a page (`GET /`) that draws a scene and its prediction as the steps stream in,
//! the example scenes it offers, and the conversion of a dropped WOMD TFRecord into requests.
//! Everything is compiled in: the page must work where nothing else can be reached.

use std::sync::Arc;

use amp_proto::amp::v1 as pb;
use amp_scene::SceneError;
use axum::{
    Json, Router,
    extract::{Path, Request, State},
    response::Html,
    routing::{get, post},
};
use bytes::Bytes;
use serde_json::{Value, json};
use tokio::sync::OnceCell;

use super::{bodies::Bodies, formats::Format, formats::decode};
use crate::{auth::Tenant, error::ServeError, service::Service};

/// The page: HTML, CSS and JavaScript in one file, no external assets.
const PAGE: &str = include_str!("viewer.html");
/// The README's example request.
const README_EXAMPLE: &str = include_str!("../../examples/predict.json");
/// Two scenes of the generated SUMO cities, as a WOMD TFRecord (the format users drop).
const SUMO_EXAMPLES: &[u8] = include_bytes!("../../examples/sumo-scenes.tfrecord");

#[derive(Clone)]
struct ViewerState {
    service: Arc<Service>,
    bodies: Arc<Bodies>,
    /// Converted on first use, then kept: they never change.
    examples: Arc<OnceCell<Vec<Example>>>,
}

/// A scene the page offers.
struct Example {
    name: String,
    description: &'static str,
    request: pb::PredictRequest,
}

/// The viewer's routes, with dropped files read under `bodies`' limits.
pub(super) fn routes(service: Arc<Service>, bodies: Arc<Bodies>) -> Router {
    Router::new()
        .route("/", get(|| async { Html(PAGE) }))
        .route("/v1/examples", get(examples))
        .route("/v1/examples/{name}", get(example))
        .route("/v1/scenes/from-womd", post(from_womd))
        .with_state(ViewerState {
            service,
            bodies,
            examples: Arc::default(),
        })
}

impl ViewerState {
    /// The README's request first, then the SUMO scenes by scenario id.
    async fn examples(&self) -> Result<&[Example], ServeError> {
        let all = self
            .examples
            .get_or_try_init(|| async {
                let readme = Example {
                    name: "readme".to_owned(),
                    description: "the README's request: two cars and a pedestrian on a straight road",
                    request: decode(Format::Json, &Bytes::from_static(README_EXAMPLE.as_bytes()))?,
                };
                let sumo = self
                    .service
                    .requests_from_womd(Bytes::from_static(SUMO_EXAMPLES))
                    .await?
                    .into_iter()
                    .map(|request| Example {
                        name: request
                            .scene
                            .as_ref()
                            .map(|s| s.scene_id.clone())
                            .unwrap_or_default(),
                        description: "a generated SUMO city (like the training data)",
                        request,
                    });
                Ok::<_, ServeError>(std::iter::once(readme).chain(sumo).collect())
            })
            .await?;
        Ok(all)
    }
}

async fn examples(State(state): State<ViewerState>) -> Result<Json<Value>, ServeError> {
    let list: Vec<Value> = state
        .examples()
        .await?
        .iter()
        .map(|e| json!({"name": e.name, "description": e.description}))
        .collect();
    Ok(Json(json!({ "examples": list })))
}

async fn example(
    State(state): State<ViewerState>,
    Path(name): Path<String>,
) -> Result<Json<pb::PredictRequest>, ServeError> {
    state
        .examples()
        .await?
        .iter()
        .find(|e| e.name == name)
        .map(|e| Json(e.request.clone()))
        .ok_or_else(|| {
            ServeError::Invalid(SceneError::new(
                "name",
                format!("{name:?} is no example: GET /v1/examples lists them"),
            ))
        })
}

/// A WOMD `Scenario` TFRecord file (the body, any content type) as one request per scenario.
async fn from_womd(
    State(state): State<ViewerState>,
    request: Request,
) -> Result<Json<Value>, ServeError> {
    let (parts, body) = request.into_parts();
    Tenant::required(parts.extensions.get())?;
    let body = state.bodies.read(&parts.headers, body).await?;
    let requests = state.service.requests_from_womd(body.bytes).await?;
    Ok(Json(json!({ "requests": requests })))
}

//! `amp.v1.MotionPredictor` over gRPC.

use std::{pin::Pin, sync::Arc, time::Duration};

use amp_proto::amp::v1::{self as pb, motion_predictor_server::MotionPredictor};
use futures::Stream;
use tonic::{Request, Response, Status};

use crate::{
    error::{ErrorKind, ServeError},
    observability,
    service::{Events, PredictEvent, Service},
};

/// The gRPC service.
#[derive(Debug, Clone)]
pub struct GrpcApi {
    service: Arc<Service>,
}

impl GrpcApi {
    /// Serves `service`.
    pub fn new(service: Arc<Service>) -> Self {
        Self { service }
    }

    /// Queues a prediction under the call's deadline; a refusal is counted and mapped.
    fn submit(&self, request: &Request<pb::PredictRequest>) -> Result<Events, Status> {
        self.service
            .predict(request.get_ref(), grpc_timeout(request))
            .map_err(refused)
    }
}

/// The client's own timer cuts a call at its `grpc-timeout`, counting from before the request
/// was sent, and reports a local error; answering 10 ms plus a tenth of the budget earlier
/// makes the client see the server's DEADLINE_EXCEEDED, which is what happened.
fn grpc_timeout<T>(request: &Request<T>) -> Option<Duration> {
    header_timeout(request).map(|t| t.saturating_sub(Duration::from_millis(10) + t / 10))
}

fn header_timeout<T>(request: &Request<T>) -> Option<Duration> {
    let value = request.metadata().get("grpc-timeout")?.to_str().ok()?;
    let (digits, unit) = value.split_at(value.len().checked_sub(1)?);
    let n: u64 = digits.parse().ok()?;
    Some(match unit {
        "H" => Duration::from_secs(n.saturating_mul(3600)),
        "M" => Duration::from_secs(n.saturating_mul(60)),
        "S" => Duration::from_secs(n),
        "m" => Duration::from_millis(n),
        "u" => Duration::from_micros(n),
        "n" => Duration::from_nanos(n),
        _ => return None,
    })
}

/// The gRPC status code of each kind of error.
pub fn code(kind: ErrorKind) -> tonic::Code {
    match kind {
        ErrorKind::Invalid | ErrorKind::Malformed => tonic::Code::InvalidArgument,
        ErrorKind::QueueFull => tonic::Code::ResourceExhausted,
        ErrorKind::DeadlineExceeded => tonic::Code::DeadlineExceeded,
        ErrorKind::UnknownMap => tonic::Code::NotFound,
        ErrorKind::Internal => tonic::Code::Internal,
        ErrorKind::Unavailable => tonic::Code::Unavailable,
    }
}

impl From<ServeError> for Status {
    fn from(error: ServeError) -> Self {
        let mut status = Status::new(code(error.kind()), error.to_string());
        if let Some(seconds) = error.retry_after() {
            status
                .metadata_mut()
                .insert("retry-after", tonic::metadata::MetadataValue::from(seconds));
        }
        status
    }
}

fn refused(error: ServeError) -> Status {
    observability::request("grpc", error.kind().outcome());
    error.into()
}

type EventStream = Pin<Box<dyn Stream<Item = Result<pb::PredictStreamResponse, Status>> + Send>>;

#[tonic::async_trait]
impl MotionPredictor for GrpcApi {
    async fn predict(
        &self,
        request: Request<pb::PredictRequest>,
    ) -> Result<Response<pb::Prediction>, Status> {
        let prediction = self.submit(&request)?.prediction().await.map_err(refused)?;
        observability::request("grpc", "ok");
        Ok(Response::new(prediction))
    }

    type PredictStreamStream = EventStream;

    async fn predict_stream(
        &self,
        request: Request<pb::PredictRequest>,
    ) -> Result<Response<Self::PredictStreamStream>, Status> {
        use pb::predict_stream_response::Event;
        let events = self.submit(&request)?;
        let stream = futures::stream::unfold(events, |mut events| async move {
            let item = match events.next().await? {
                PredictEvent::Step(step) => Ok(pb::PredictStreamResponse {
                    event: Some(Event::Step(step)),
                }),
                PredictEvent::Done(prediction) => {
                    observability::request("grpc", "ok");
                    Ok(pb::PredictStreamResponse {
                        event: Some(Event::Prediction(prediction)),
                    })
                }
                PredictEvent::Failed(error) => Err(refused(error)),
            };
            Some((item, events))
        });
        Ok(Response::new(Box::pin(stream)))
    }

    async fn put_map(
        &self,
        request: Request<pb::PutMapRequest>,
    ) -> Result<Response<pb::PutMapResponse>, Status> {
        Ok(Response::new(
            self.service.put_map(request.get_ref()).map_err(refused)?,
        ))
    }

    async fn delete_map(
        &self,
        request: Request<pb::DeleteMapRequest>,
    ) -> Result<Response<pb::DeleteMapResponse>, Status> {
        Ok(Response::new(
            self.service
                .delete_map(&request.get_ref().map_id)
                .map_err(refused)?,
        ))
    }

    async fn get_model_info(
        &self,
        _request: Request<pb::GetModelInfoRequest>,
    ) -> Result<Response<pb::ModelInfo>, Status> {
        Ok(Response::new(self.service.model_info()))
    }
}

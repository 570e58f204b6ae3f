//! `amp.v1.MotionPredictor` over gRPC.

use std::{
    future::Future,
    pin::Pin,
    sync::Arc,
    task::{Context, Poll},
    time::Duration,
};

use amp_proto::amp::v1::{self as pb, motion_predictor_server::MotionPredictor};
use futures::Stream;
use tonic::{Request, Response, Status, Streaming};

use super::session_stream;
use crate::{
    auth::Tenant,
    error::{ErrorKind, ServeError},
    events::{CallEvent, Events, PredictReply, Reply, RolloutReply},
    observability::{self, Protocol},
    service::{Call, Service},
};

/// The gRPC service.
#[derive(Debug, Clone)]
pub(crate) struct GrpcApi {
    service: Arc<Service>,
}

impl GrpcApi {
    /// Serves `service`.
    pub(crate) fn new(service: Arc<Service>) -> Self {
        Self { service }
    }

    /// Queues a prediction under the call's deadline.
    async fn submit(
        &self,
        request: Request<pb::PredictRequest>,
    ) -> Result<Events<PredictReply>, Status> {
        let (tenant, call) = decoded(request)?;
        Ok(self.service.predict(tenant, call, Protocol::Grpc).await?)
    }

    /// Queues a rollout under the call's deadline.
    async fn submit_rollout(
        &self,
        request: Request<pb::RolloutRequest>,
    ) -> Result<Events<RolloutReply>, Status> {
        let (tenant, call) = decoded(request)?;
        Ok(self.service.rollout(tenant, call, Protocol::Grpc).await?)
    }
}

/// A call's tenant, and its message with its deadline.
fn decoded<T: Send + 'static>(request: Request<T>) -> Result<(Tenant, impl Call<T>), ServeError> {
    let tenant = tenant(&request)?;
    let timeout = grpc_timeout(&request);
    let request = request.into_inner();
    Ok((tenant, move || Ok((request, timeout?))))
}

/// A queued call's events as a gRPC response stream: each step wrapped by `step`, then the
/// answer by `done`; a failure ends it with its status.
fn stream<R, M>(events: Events<R>, step: fn(R::Step) -> M, done: fn(R::Done) -> M) -> EventStream<M>
where
    R: Reply,
    R::Step: Send,
    R::Done: Send,
    M: Send + 'static,
{
    Box::pin(futures::stream::unfold(
        events,
        move |mut events| async move {
            let item = match events.next().await? {
                CallEvent::Step(s) => Ok(step(s)),
                CallEvent::Done(d) => Ok(done(d)),
                CallEvent::Failed(error) => Err(error.into()),
            };
            Some((item, events))
        },
    ))
}

fn tenant<T>(request: &Request<T>) -> Result<Tenant, ServeError> {
    Tenant::required(request.extensions().get())
}

/// The answer to a call without a valid token.
pub(crate) fn unauthenticated() -> http::Response<tonic::body::Body> {
    refused(ServeError::Unauthenticated)
}

/// The answer to a call refused by a layer, before any handler.
pub(crate) fn refused(error: ServeError) -> http::Response<tonic::body::Body> {
    Status::from(error).into_http()
}

/// The client's own timer cuts a call at its `grpc-timeout`, counting from before the request
/// was sent, and reports a local error; answering 10 ms plus a tenth of the budget earlier
/// makes the client see the server's DEADLINE_EXCEEDED, which is what happened.
fn grpc_timeout<T>(request: &Request<T>) -> Result<Option<Duration>, ServeError> {
    Ok(header_timeout(request)?.map(|t| t.saturating_sub(Duration::from_millis(10) + t / 10)))
}

/// The `grpc-timeout` header: 1 to 8 digits and a unit, as the gRPC wire spec writes it.
fn header_timeout<T>(request: &Request<T>) -> Result<Option<Duration>, ServeError> {
    let Some(value) = request.metadata().get("grpc-timeout") else {
        return Ok(None);
    };
    let malformed = || {
        ServeError::Malformed(format!(
            "grpc-timeout must be 1 to 8 digits and a unit (H, M, S, m, u or n), got {value:?}"
        ))
    };
    let value = value.to_str().map_err(|_| malformed())?;
    let digits = value.len().checked_sub(1).ok_or_else(malformed)?;
    let (digits, unit) = (&value[..digits], &value[digits..]);
    if !(1..=8).contains(&digits.len()) || !digits.bytes().all(|b| b.is_ascii_digit()) {
        return Err(malformed());
    }
    let n: u64 = digits.parse().map_err(|_| malformed())?;
    Ok(Some(match unit {
        "H" => Duration::from_secs(n * 3600),
        "M" => Duration::from_secs(n * 60),
        "S" => Duration::from_secs(n),
        "m" => Duration::from_millis(n),
        "u" => Duration::from_micros(n),
        "n" => Duration::from_nanos(n),
        _ => return Err(malformed()),
    }))
}

/// How tonic's messages for a request it could not decode begin (spaces percent-encoded, as
/// they are in `grpc-message`).
const DECODE_FAILURES: [&str; 3] = [
    "failed%20to%20decode%20Protobuf%20message",
    "Unexpected%20EOF%20decoding%20stream",
    "protocol%20error:%20received%20message%20with",
];

/// Wraps the gRPC routes so that tonic's own refusals of a request follow the error contract.
/// tonic answers a message it cannot decode with INTERNAL (the gRPC status-code guide's advice
/// for parse errors) and one over the size limit with OUT_OF_RANGE; both are the client's
/// mistake, and here INTERNAL means a model failure, so those trailers-only answers become
/// INVALID_ARGUMENT and RESOURCE_EXHAUSTED.
#[derive(Debug, Clone)]
pub(crate) struct ClientErrors<S>(pub S);

impl<S, B, RB> tower_service::Service<http::Request<B>> for ClientErrors<S>
where
    S: tower_service::Service<http::Request<B>, Response = http::Response<RB>>,
    S::Future: Send + 'static,
{
    type Response = S::Response;
    type Error = S::Error;
    type Future = Pin<Box<dyn Future<Output = Result<S::Response, S::Error>> + Send>>;

    fn poll_ready(&mut self, cx: &mut Context<'_>) -> Poll<Result<(), S::Error>> {
        self.0.poll_ready(cx)
    }

    fn call(&mut self, request: http::Request<B>) -> Self::Future {
        let prediction = PREDICTIONS.contains(&request.uri().path());
        let response = self.0.call(request);
        Box::pin(async move {
            let mut response = response.await?;
            if let Some(kind) = client_error(response.headers_mut())
                && prediction
            {
                // Refused before the handler, so not counted by the service.
                observability::request(Protocol::Grpc, kind.outcome());
            }
            Ok(response)
        })
    }
}

/// The paths of the prediction and rollout calls (what `amp_requests_total` counts).
pub(crate) const PREDICTIONS: &[&str] = &[
    "/amp.v1.MotionPredictor/Predict",
    "/amp.v1.MotionPredictor/PredictStream",
    "/amp.v1.MotionPredictor/Rollout",
    "/amp.v1.MotionPredictor/RolloutStream",
];

/// Rewrites tonic's refusal in `headers` to the client error it is, if it is one.
fn client_error(headers: &mut http::HeaderMap) -> Option<ErrorKind> {
    let status = headers
        .get("grpc-status")
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.parse::<i32>().ok())?;
    let message = headers
        .get("grpc-message")
        .and_then(|v| v.to_str().ok())
        .unwrap_or_default();
    let kind = match tonic::Code::from(status) {
        tonic::Code::Internal if DECODE_FAILURES.iter().any(|p| message.starts_with(p)) => {
            ErrorKind::Malformed
        }
        tonic::Code::OutOfRange => ErrorKind::TooLarge,
        _ => return None,
    };
    headers.insert("grpc-status", http::HeaderValue::from(code(kind) as i32));
    Some(kind)
}

/// The gRPC status code of each kind of error.
pub(crate) fn code(kind: ErrorKind) -> tonic::Code {
    match kind {
        ErrorKind::Invalid | ErrorKind::Malformed | ErrorKind::UnsupportedMediaType => {
            tonic::Code::InvalidArgument
        }
        ErrorKind::TooLarge | ErrorKind::QueueFull | ErrorKind::SessionLimit => {
            tonic::Code::ResourceExhausted
        }
        ErrorKind::DeadlineExceeded => tonic::Code::DeadlineExceeded,
        ErrorKind::UnknownMap | ErrorKind::UnknownSession => tonic::Code::NotFound,
        ErrorKind::SessionBusy => tonic::Code::Aborted,
        ErrorKind::Internal => tonic::Code::Internal,
        ErrorKind::Unavailable => tonic::Code::Unavailable,
        ErrorKind::Unauthenticated => tonic::Code::Unauthenticated,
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

type EventStream<M> = Pin<Box<dyn Stream<Item = Result<M, Status>> + Send>>;

#[tonic::async_trait]
impl MotionPredictor for GrpcApi {
    async fn predict(
        &self,
        request: Request<pb::PredictRequest>,
    ) -> Result<Response<pb::Prediction>, Status> {
        let prediction = self.submit(request).await?.answer().await?;
        Ok(Response::new(prediction))
    }

    type PredictStreamStream = EventStream<pb::PredictStreamResponse>;

    async fn predict_stream(
        &self,
        request: Request<pb::PredictRequest>,
    ) -> Result<Response<Self::PredictStreamStream>, Status> {
        use pb::predict_stream_response::Event;
        let events = self.submit(request).await?;
        Ok(Response::new(stream(
            events,
            |step| pb::PredictStreamResponse {
                event: Some(Event::Step(step)),
            },
            |prediction| pb::PredictStreamResponse {
                event: Some(Event::Prediction(prediction)),
            },
        )))
    }

    async fn rollout(
        &self,
        request: Request<pb::RolloutRequest>,
    ) -> Result<Response<pb::RolloutResult>, Status> {
        let result = self.submit_rollout(request).await?.answer().await?;
        Ok(Response::new(result))
    }

    type RolloutStreamStream = EventStream<pb::RolloutStreamResponse>;

    async fn rollout_stream(
        &self,
        request: Request<pb::RolloutRequest>,
    ) -> Result<Response<Self::RolloutStreamStream>, Status> {
        use pb::rollout_stream_response::Event;
        let events = self.submit_rollout(request).await?;
        Ok(Response::new(stream(
            events,
            |step| pb::RolloutStreamResponse {
                event: Some(Event::Step(step)),
            },
            |result| pb::RolloutStreamResponse {
                event: Some(Event::Result(result)),
            },
        )))
    }

    async fn open_session(
        &self,
        request: Request<pb::OpenSessionRequest>,
    ) -> Result<Response<pb::Session>, Status> {
        let (tenant, call) = decoded(request)?;
        Ok(Response::new(
            self.service.open_session(tenant, call).await?,
        ))
    }

    async fn tick(
        &self,
        request: Request<pb::TickRequest>,
    ) -> Result<Response<pb::TickResponse>, Status> {
        let tenant = tenant(&request)?;
        Ok(Response::new(
            self.service.tick(tenant, request.into_inner()).await?,
        ))
    }

    type SessionStreamStream = EventStream<pb::SessionStreamResponse>;

    async fn session_stream(
        &self,
        request: Request<Streaming<pb::SessionStreamRequest>>,
    ) -> Result<Response<Self::SessionStreamStream>, Status> {
        let tenant = tenant(&request)?;
        let answers = session_stream::serve(self.service.clone(), tenant, request.into_inner());
        Ok(Response::new(Box::pin(futures::stream::unfold(
            answers,
            |mut answers| async move { answers.recv().await.map(|answer| (answer, answers)) },
        ))))
    }

    async fn get_session(
        &self,
        request: Request<pb::SessionRequest>,
    ) -> Result<Response<pb::Session>, Status> {
        Ok(Response::new(self.service.get_session(
            &tenant(&request)?,
            &request.get_ref().session_id,
        )?))
    }

    async fn close_session(
        &self,
        request: Request<pb::SessionRequest>,
    ) -> Result<Response<pb::Session>, Status> {
        Ok(Response::new(self.service.close_session(
            &tenant(&request)?,
            &request.get_ref().session_id,
        )?))
    }

    async fn put_map(
        &self,
        request: Request<pb::PutMapRequest>,
    ) -> Result<Response<pb::PutMapResponse>, Status> {
        let tenant = tenant(&request)?;
        let request = request.into_inner();
        Ok(Response::new(
            self.service.put_map(tenant, move || Ok(request)).await?,
        ))
    }

    async fn delete_map(
        &self,
        request: Request<pb::DeleteMapRequest>,
    ) -> Result<Response<pb::DeleteMapResponse>, Status> {
        Ok(Response::new(self.service.delete_map(
            &tenant(&request)?,
            &request.get_ref().map_id,
        )?))
    }

    async fn get_model_info(
        &self,
        _request: Request<pb::GetModelInfoRequest>,
    ) -> Result<Response<pb::ModelInfo>, Status> {
        Ok(Response::new(self.service.model_info()))
    }
}

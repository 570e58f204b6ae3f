//! The client: every call of the `amp.v1.MotionPredictor` service, with deadlines, retries
//! and balancing over the configured servers.

use std::{
    collections::HashMap,
    future::Future,
    sync::{Arc, Mutex},
};

use amp_proto::amp::v1::{self as pb, predict_stream_response, rollout_stream_response};
use futures::{StreamExt, stream::BoxStream};
use tonic::{
    Code, Status,
    metadata::{Ascii, MetadataValue},
    transport::Channel,
};

use crate::{
    balance::{Endpoints, predictor},
    config::ClientConfig,
    encoded::{self, Encoded, EncodedRequest, EncodedRollout},
    error::ClientError,
    retry::retryable,
};

/// One item of a prediction stream.
#[derive(Clone, Debug, PartialEq)]
pub enum StreamEvent {
    /// One decoded future token (0.5 s more of every focal agent's modes).
    Step(pb::StepEvent),
    /// The final trajectories; always the last item of a stream that did not fail.
    Prediction(pb::Prediction),
}

/// The steps of one prediction, then the prediction.
pub type PredictionStream = BoxStream<'static, Result<StreamEvent, ClientError>>;

/// One item of a rollout stream.
#[derive(Clone, Debug, PartialEq)]
pub enum RolloutEvent {
    /// One decoded future token of every rollout (0.5 s more of every simulated agent).
    Step(pb::RolloutStep),
    /// Every rollout whole; always the last item of a stream that did not fail.
    Result(pb::RolloutResult),
}

/// The steps of one rollout call, then its rollouts.
pub type RolloutStream = BoxStream<'static, Result<RolloutEvent, ClientError>>;

/// A handle on one or more AMP servers; cheap to clone and share between tasks.
#[derive(Clone, Debug)]
pub struct Client {
    inner: Arc<Inner>,
}

#[derive(Debug)]
struct Inner {
    config: ClientConfig,
    /// `Bearer <token>`, checked once.
    authorization: Option<MetadataValue<Ascii>>,
    endpoints: Endpoints,
    /// Maps put through this client: a server that answers NOT_FOUND for one (it restarted,
    /// or never had it) gets it again before the retry.
    maps: Mutex<HashMap<String, pb::Map>>,
}

impl Client {
    /// A client for `config`'s endpoints. Connections open on first use (and reopen after a
    /// server restarts), so this only fails on a configuration that cannot work.
    pub async fn connect(config: ClientConfig) -> Result<Self, ClientError> {
        let endpoints = Endpoints::new(&config)?;
        let authorization = config
            .token
            .as_ref()
            .map(|token| {
                format!("Bearer {token}")
                    .parse::<MetadataValue<Ascii>>()
                    .map_err(|_| ClientError::Token)
            })
            .transpose()?;
        Ok(Self {
            inner: Arc::new(Inner {
                config,
                authorization,
                endpoints,
                maps: Mutex::new(HashMap::new()),
            }),
        })
    }

    /// Predicts a scene; answers with the final trajectories.
    pub async fn predict(
        &self,
        request: pb::PredictRequest,
    ) -> Result<pb::Prediction, ClientError> {
        self.predict_encoded(&EncodedRequest::new(&request)).await
    }

    /// [`Self::predict`] with a request encoded beforehand: one that is sent many times is
    /// encoded once.
    pub async fn predict_encoded(
        &self,
        request: &EncodedRequest,
    ) -> Result<pb::Prediction, ClientError> {
        self.unary(request, "/amp.v1.MotionPredictor/Predict").await
    }

    /// Predicts a scene, streaming every decoded step and then the final trajectories. Retries
    /// cover opening the stream; a stream that breaks after it started is reported, not
    /// repeated (its steps were already handed out).
    pub async fn predict_stream(
        &self,
        request: pb::PredictRequest,
    ) -> Result<PredictionStream, ClientError> {
        self.predict_stream_encoded(&EncodedRequest::new(&request))
            .await
    }

    /// [`Self::predict_stream`] with a request encoded beforehand (what `amp load` sends).
    pub async fn predict_stream_encoded(
        &self,
        request: &EncodedRequest,
    ) -> Result<PredictionStream, ClientError> {
        let path = "/amp.v1.MotionPredictor/PredictStream";
        self.streaming(
            request,
            path,
            |message: pb::PredictStreamResponse| match message.event? {
                predict_stream_response::Event::Step(step) => {
                    Some((StreamEvent::Step(step), false))
                }
                predict_stream_response::Event::Prediction(prediction) => {
                    Some((StreamEvent::Prediction(prediction), true))
                }
            },
        )
        .await
    }

    /// Rolls a scene forward in closed loop (`scene.focal_agent_ids` the simulated agents,
    /// every drivable agent when empty); answers with every rollout.
    pub async fn rollout(
        &self,
        request: pb::RolloutRequest,
    ) -> Result<pb::RolloutResult, ClientError> {
        self.rollout_encoded(&EncodedRollout::new(&request)).await
    }

    /// [`Self::rollout`] with a request encoded beforehand.
    pub async fn rollout_encoded(
        &self,
        request: &EncodedRollout,
    ) -> Result<pb::RolloutResult, ClientError> {
        self.unary(request, "/amp.v1.MotionPredictor/Rollout").await
    }

    /// [`Self::rollout`], streaming every decoded token of every rollout, then the rollouts.
    /// Retries cover opening the stream, as for [`Self::predict_stream`].
    pub async fn rollout_stream(
        &self,
        request: pb::RolloutRequest,
    ) -> Result<RolloutStream, ClientError> {
        self.rollout_stream_encoded(&EncodedRollout::new(&request))
            .await
    }

    /// [`Self::rollout_stream`] with a request encoded beforehand (what `amp load --rollouts`
    /// sends).
    pub async fn rollout_stream_encoded(
        &self,
        request: &EncodedRollout,
    ) -> Result<RolloutStream, ClientError> {
        let path = "/amp.v1.MotionPredictor/RolloutStream";
        self.streaming(
            request,
            path,
            |message: pb::RolloutStreamResponse| match message.event? {
                rollout_stream_response::Event::Step(step) => {
                    Some((RolloutEvent::Step(step), false))
                }
                rollout_stream_response::Event::Result(result) => {
                    Some((RolloutEvent::Result(result), true))
                }
            },
        )
        .await
    }

    /// The unary call of `path` with an encoded request, retried as [`Self::call`] retries.
    async fn unary<T, U>(&self, request: &Encoded<T>, path: &'static str) -> Result<U, ClientError>
    where
        U: prost::Message + Default + Send + 'static,
    {
        let map = request.map_id().map(str::to_owned);
        self.call(map, |channel| {
            encoded::unary(channel, self.request(request.bytes()), path)
        })
        .await
        .map(|(_, answer)| answer)
    }

    /// The server-streaming call of `path` with an encoded request (opening it retried), its
    /// messages read by `event` (see [`events`]).
    async fn streaming<T, M, E>(
        &self,
        request: &Encoded<T>,
        path: &'static str,
        event: fn(M) -> Option<(E, bool)>,
    ) -> Result<BoxStream<'static, Result<E, ClientError>>, ClientError>
    where
        M: prost::Message + Default + Send + 'static,
        E: Send + 'static,
    {
        let map = request.map_id().map(str::to_owned);
        let (endpoint, streaming) = self
            .call(map, |channel| {
                encoded::server_streaming(channel, self.request(request.bytes()), path)
            })
            .await?;
        Ok(events(streaming, endpoint, event))
    }

    /// Uploads a map to every configured server (each keeps its own maps) and remembers it,
    /// so that a server that loses it gets it again. Answers with the first server's reply.
    pub async fn put_map(
        &self,
        map_id: &str,
        map: pb::Map,
    ) -> Result<pb::PutMapResponse, ClientError> {
        let request = pb::PutMapRequest {
            map_id: map_id.to_owned(),
            map: Some(map.clone()),
        };
        let mut first = None;
        for index in 0..self.inner.endpoints.len() {
            let reply = self.put_map_on(index, &request).await?;
            first.get_or_insert(reply);
        }
        self.maps().insert(map_id.to_owned(), map);
        first.ok_or(ClientError::NoEndpoint)
    }

    /// Deletes a map from every server; `true` when any of them had it.
    pub async fn delete_map(&self, map_id: &str) -> Result<bool, ClientError> {
        self.maps().remove(map_id);
        let request = pb::DeleteMapRequest {
            map_id: map_id.to_owned(),
        };
        let mut deleted = false;
        for index in 0..self.inner.endpoints.len() {
            let (endpoint, channel) = self.inner.endpoints.get(index);
            // A server that does not hold the map answers NOT_FOUND: not an error here.
            match predictor(channel)
                .delete_map(self.request(request.clone()))
                .await
            {
                Ok(reply) => deleted |= reply.into_inner().deleted,
                Err(status) if status.code() == tonic::Code::NotFound => {}
                Err(status) => return Err(status_error(endpoint, status)),
            }
        }
        Ok(deleted)
    }

    /// The served model and the limits a request must respect.
    pub async fn model_info(&self) -> Result<pb::ModelInfo, ClientError> {
        self.call(None, |channel| {
            let request = self.request(pb::GetModelInfoRequest {});
            async move { predictor(channel).get_model_info(request).await }
        })
        .await
        .map(|(_, info)| info)
    }

    fn maps(&self) -> std::sync::MutexGuard<'_, HashMap<String, pb::Map>> {
        // A poisoned lock only means another task panicked mid-insert; the map is still whole.
        self.inner
            .maps
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// The put request of a map this client uploaded before.
    fn stored_map(&self, id: &str) -> Option<pb::PutMapRequest> {
        let map = self.maps().get(id).cloned()?;
        Some(pb::PutMapRequest {
            map_id: id.to_owned(),
            map: Some(map),
        })
    }

    async fn put_map_on(
        &self,
        index: usize,
        request: &pb::PutMapRequest,
    ) -> Result<pb::PutMapResponse, ClientError> {
        let (endpoint, channel) = self.inner.endpoints.get(index);
        predictor(channel)
            .put_map(self.request(request.clone()))
            .await
            .map(tonic::Response::into_inner)
            .map_err(|status| status_error(endpoint, status))
    }

    /// The configured servers.
    pub(crate) fn endpoints(&self) -> &Endpoints {
        &self.inner.endpoints
    }

    /// How calls are retried.
    pub(crate) fn retry(&self) -> crate::RetryPolicy {
        self.inner.config.retry
    }

    /// A message with this client's deadline and token.
    pub(crate) fn request<T>(&self, message: T) -> tonic::Request<T> {
        let mut request = tonic::Request::new(message);
        if let Some(timeout) = self.inner.config.request_timeout {
            request.set_timeout(timeout);
        }
        if let Some(authorization) = &self.inner.authorization {
            request
                .metadata_mut()
                .insert("authorization", authorization.clone());
        }
        request
    }

    /// Runs `attempt` until it succeeds, fails for good, or the attempts are spent; each retry
    /// on the next endpoint, after the policy's wait. A NOT_FOUND for `map` (a map this client put) puts
    /// it on that server and tries again. Returns the endpoint that answered.
    async fn call<T, F, Fut>(
        &self,
        map: Option<String>,
        attempt: F,
    ) -> Result<(String, T), ClientError>
    where
        F: Fn(Channel) -> Fut,
        Fut: Future<Output = Result<tonic::Response<T>, Status>>,
    {
        let policy = self.inner.config.retry;
        let mut index = self.inner.endpoints.start();
        let mut retries = 0;
        loop {
            let (endpoint, channel) = self.inner.endpoints.get(index);
            let status = match attempt(channel).await {
                Ok(response) => return Ok((endpoint.to_owned(), response.into_inner())),
                Err(status) => status,
            };
            if retries + 1 >= policy.max_attempts.max(1) {
                return Err(status_error(endpoint, status));
            }
            let lost = match &map {
                Some(id) if status.code() == Code::NotFound => self.stored_map(id),
                _ => None,
            };
            if let Some(request) = lost {
                self.put_map_on(index, &request).await?;
                retries += 1;
                continue;
            }
            if !retryable(&status) {
                return Err(status_error(endpoint, status));
            }
            tokio::time::sleep(policy.wait(retries, &status)).await;
            retries += 1;
            index += 1;
        }
    }
}

/// A server stream's messages as events: `event` reads one message (with whether it is the
/// last); a stream that ends before its last message, or carries an empty one, is
/// [`ClientError::Truncated`]; nothing follows an error or the last event.
fn events<M, E>(
    streaming: tonic::Streaming<M>,
    endpoint: String,
    event: fn(M) -> Option<(E, bool)>,
) -> BoxStream<'static, Result<E, ClientError>>
where
    M: Send + 'static,
    E: Send + 'static,
{
    let state = (streaming, endpoint, false);
    futures::stream::unfold(state, move |(mut streaming, endpoint, done)| async move {
        if done {
            return None;
        }
        let (item, last) = match streaming.message().await {
            Ok(Some(message)) => match event(message) {
                Some((event, last)) => (Ok(event), last),
                None => (
                    Err(ClientError::Truncated {
                        endpoint: endpoint.clone(),
                    }),
                    true,
                ),
            },
            Ok(None) => (
                Err(ClientError::Truncated {
                    endpoint: endpoint.clone(),
                }),
                true,
            ),
            Err(status) => (Err(status_error(&endpoint, status)), true),
        };
        Some((item, (streaming, endpoint, last)))
    })
    .boxed()
}

pub(crate) fn status_error(endpoint: &str, status: Status) -> ClientError {
    ClientError::Status {
        endpoint: endpoint.to_owned(),
        status: Box::new(status),
    }
}

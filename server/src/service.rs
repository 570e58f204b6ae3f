//! What every protocol does with a request, once: validate, resolve the map, tokenize, queue,
//! and hand back the stream of the job's events.

use std::{
    sync::{Arc, Mutex},
    time::{Duration, Instant},
};

use amp_network::engine::{DecodePlan, JOINT_MODES_PER_RETURNED};
use amp_proto::amp::v1 as pb;
use amp_scene::{
    ParsedRequest, ParsedRollout, PolylineChunking, PredictOptions, Scene, SceneError, SceneLimits,
    config::AmpConfig,
    parse_map, parse_map_id, parse_request, parse_rollout_request,
    tokens::{EncodedMap, STEP_SECONDS, SceneTokens},
};
use amp_womd::{WomdError, scenario_to_scene, scenarios_in, tfrecord::TfRecordReader};
use tokio::sync::{Semaphore, mpsc};

use crate::{
    auth::Tenant,
    config::DecodeModes,
    error::ServeError,
    events::{Events, PredictReply, Reply, RolloutReply},
    lifecycle::{Lifecycle, Phase},
    maps::{MapStore, SharedMaps},
    observability::{self, Protocol, RequestOutcome},
    priority::ComputePriority,
    scheduler::{Job, Scheduler, Work},
    sessions::{Session, SessionLimits, SessionStore},
};

/// What the serving core is set to, from the server's flags.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct ServiceConfig {
    /// Memory for each tenant's uploaded maps, bytes.
    pub map_cache_bytes: usize,
    /// Deadline for requests that bring none.
    pub default_timeout: Option<Duration>,
    /// Goal modes requests decode.
    pub decode_modes: DecodeModes,
    /// Requests decoded, validated and tokenized at once at most, each on a blocking thread.
    pub decode_workers: usize,
    /// Priority of those threads.
    pub compute_priority: ComputePriority,
    /// Sequences the scheduler decodes together at most: the most one rollout call may ask.
    pub max_active_sequences: usize,
    /// The limits of simulator sessions.
    pub sessions: SessionLimits,
}

/// Scenarios one [`Service::requests_from_womd`] call converts at most.
pub(crate) const MAX_SCENARIOS: usize = 64;

/// A WOMD file that does not read or convert, as the client's mistake.
fn malformed_file(error: WomdError) -> ServeError {
    ServeError::Malformed(format!("not a WOMD Scenario TFRecord: {error}"))
}

/// The serving core the gRPC and HTTP front ends share.
#[derive(Debug)]
pub(crate) struct Service {
    scheduler: Scheduler,
    maps: Mutex<MapStore>,
    shared_maps: Mutex<SharedMaps>,
    model: AmpConfig,
    parameters: u64,
    limits: SceneLimits,
    lifecycle: Lifecycle,
    default_timeout: Option<Duration>,
    decode_modes: DecodeModes,
    decoders: Semaphore,
    compute_priority: ComputePriority,
    max_active_sequences: usize,
    sessions: SessionStore<Session>,
}

/// A call as its front end decoded it: the request and its deadline, or why not. Run on a
/// blocking thread, so decoding a large body costs no async worker.
pub(crate) trait Call<T>:
    FnOnce() -> Result<(T, Option<Duration>), ServeError> + Send + 'static
{
}

impl<T, F> Call<T> for F where
    F: FnOnce() -> Result<(T, Option<Duration>), ServeError> + Send + 'static
{
}

impl Service {
    /// A service over a started scheduler, in the server's `lifecycle`, serving a model of
    /// `model`'s shape with `parameters` parameters.
    pub(crate) fn new(
        scheduler: Scheduler,
        lifecycle: Lifecycle,
        config: ServiceConfig,
        model: AmpConfig,
        parameters: u64,
    ) -> Self {
        Self {
            scheduler,
            maps: Mutex::new(MapStore::new(config.map_cache_bytes)),
            shared_maps: Mutex::default(),
            model,
            parameters,
            limits: SceneLimits::default(),
            lifecycle,
            default_timeout: config.default_timeout,
            decode_modes: config.decode_modes,
            decoders: Semaphore::new(config.decode_workers.max(1)),
            compute_priority: config.compute_priority,
            max_active_sequences: config.max_active_sequences,
            sessions: SessionStore::new(config.sessions),
        }
    }

    /// The open simulator sessions.
    pub(crate) fn sessions(&self) -> &SessionStore<Session> {
        &self.sessions
    }

    /// The served model's shape.
    pub(crate) fn model(&self) -> &AmpConfig {
        &self.model
    }

    /// The limits every incoming scene must respect.
    pub(crate) fn limits(&self) -> &SceneLimits {
        &self.limits
    }

    /// Decodes, validates and queues a prediction off the async workers; errors come before
    /// any event.
    pub(crate) async fn predict(
        self: &Arc<Self>,
        tenant: Tenant,
        call: impl Call<pb::PredictRequest>,
        protocol: Protocol,
    ) -> Result<Events<PredictReply>, ServeError> {
        self.accept(protocol, move |service| {
            let (request, timeout) = call()?;
            service.queue(&tenant, &request, timeout)
        })
        .await
    }

    /// Decodes, validates and queues a closed-loop rollout off the async workers; errors come
    /// before any event.
    pub(crate) async fn rollout(
        self: &Arc<Self>,
        tenant: Tenant,
        call: impl Call<pb::RolloutRequest>,
        protocol: Protocol,
    ) -> Result<Events<RolloutReply>, ServeError> {
        self.accept(protocol, move |service| {
            let (request, timeout) = call()?;
            service.queue_rollout(&tenant, &request, timeout)
        })
        .await
    }

    /// Runs `queue` off the async workers if there is room. Every prediction and rollout call
    /// passes through here, so each is counted exactly once (here if refused, else by its
    /// events).
    async fn accept<R: Reply>(
        self: &Arc<Self>,
        protocol: Protocol,
        queue: impl FnOnce(&Service) -> Result<Events<R>, ServeError> + Send + 'static,
    ) -> Result<Events<R>, ServeError> {
        let mut outcome = RequestOutcome::new(protocol);
        let service = self.clone();
        // Checked again before any decoding (the front ends check before reading the body): a
        // draining or full server spends nothing on new calls.
        let queued = match self.room() {
            Err(refused) => Err(refused),
            Ok(()) => self.off_the_workers(move || queue(&service)).await,
        };
        match queued {
            Ok(events) => Ok(Events { outcome, ..events }),
            Err(error) => {
                outcome.finish(error.kind().outcome());
                Err(error)
            }
        }
    }

    /// Refuses a prediction call from its headers alone, counted, while the server is unready
    /// or its queue is full (see [`crate::api::admission`]).
    pub(crate) fn admit(&self, protocol: Protocol) -> Result<(), ServeError> {
        self.room()
            .inspect_err(|refused| RequestOutcome::new(protocol).finish(refused.kind().outcome()))
    }

    /// Whether a new prediction call can be taken now.
    pub(crate) fn room(&self) -> Result<(), ServeError> {
        self.ready()?;
        self.scheduler.has_room()
    }

    /// Whether the server takes calls at all (a session's tick needs no room in the queue).
    pub(crate) fn ready(&self) -> Result<(), ServeError> {
        if !self.is_ready() {
            return Err(ServeError::Unavailable(
                "the server is not ready (warming up or shutting down)",
            ));
        }
        Ok(())
    }

    /// Runs CPU-heavy request work (decoding, validation, tokenization, map encoding) on a
    /// blocking thread, at most `decode_workers` at once: on an async worker, ten large bodies
    /// kept `/health` waiting for seconds.
    pub(crate) async fn off_the_workers<T: Send + 'static>(
        &self,
        work: impl FnOnce() -> Result<T, ServeError> + Send + 'static,
    ) -> Result<T, ServeError> {
        let _worker = self
            .decoders
            .acquire()
            .await
            .map_err(|_| ServeError::Unavailable("shutting down"))?;
        let priority = self.compute_priority;
        tokio::task::spawn_blocking(move || {
            priority.apply_to_this_thread();
            work()
        })
        .await
        .map_err(|e| ServeError::Internal(format!("decoding a request: {e}")))?
    }

    /// Runs one prediction of a generated scene through the whole path, before readiness.
    pub(crate) async fn warm_up(&self) -> Result<(), ServeError> {
        let scene = amp_scene::synthetic::womd_like_scene(
            1,
            amp_scene::synthetic::SceneSize {
                focal: 2,
                others: 8,
                polylines: 32,
            },
        );
        let request = pb::PredictRequest {
            scene: Some(scene.to_proto()),
            options: None,
        };
        self.queue(&Tenant::anonymous(), &request, None)?
            .answer()
            .await
            .map(|_| ())
    }

    fn queue(
        &self,
        tenant: &Tenant,
        request: &pb::PredictRequest,
        timeout: Option<Duration>,
    ) -> Result<Events<PredictReply>, ServeError> {
        let received = Instant::now();
        let ParsedRequest {
            scene,
            map_id,
            options,
        } = parse_request(request, &self.limits)?;
        let tokens = self.tokens(tenant, &scene, map_id.as_deref())?;
        let plan = self.plan(&tokens, &options)?;
        let reply = PredictReply {
            agent_ids: scene.focal_agents().map(|a| a.id).collect(),
            scene_id: scene.id,
            options,
            seconds_per_token: self.seconds_per_token(),
        };
        self.submit(tokens, options, plan, (received, timeout), reply)
    }

    fn queue_rollout(
        &self,
        tenant: &Tenant,
        request: &pb::RolloutRequest,
        timeout: Option<Duration>,
    ) -> Result<Events<RolloutReply>, ServeError> {
        let received = Instant::now();
        let ParsedRollout {
            scene,
            map_id,
            options,
        } = parse_rollout_request(request, &self.limits)?;
        let tokens = self.tokens(tenant, &scene, map_id.as_deref())?;
        let plan = DecodePlan::new(&self.model, &tokens, options.horizon_tokens).with_rollouts(
            options.rollouts,
            options.seed,
            options.temperature,
        );
        if plan.sequences() > self.max_active_sequences {
            return Err(ServeError::Invalid(SceneError::new(
                "options.rollouts",
                format!(
                    "{} rollouts x {} simulated agents = {} sequences, more than the server \
                     decodes at once (--max-active-sequences {})",
                    options.rollouts,
                    tokens.focal.len(),
                    plan.sequences(),
                    self.max_active_sequences
                ),
            )));
        }
        let (rollouts, sequences) = (options.rollouts, plan.sequences());
        let reply = RolloutReply {
            agent_ids: scene.focal_agents().map(|a| a.id).collect(),
            scene_id: scene.id,
            seconds_per_token: self.seconds_per_token(),
        };
        // A rollout keeps no trajectories: the prediction options are the defaults, unread.
        let events = self.submit(
            tokens,
            PredictOptions::default(),
            plan,
            (received, timeout),
            reply,
        )?;
        observability::rollout_queued(rollouts, sequences);
        Ok(events)
    }

    /// The tokens of `scene`, with its map or the stored map `map_id` of `tenant`.
    fn tokens(
        &self,
        tenant: &Tenant,
        scene: &Scene,
        map_id: Option<&str>,
    ) -> Result<SceneTokens, ServeError> {
        Ok(match map_id {
            None => SceneTokens::new(scene, &scene.map, &self.model),
            Some(id) => {
                let map = self.stored_map(tenant, id)?;
                SceneTokens::with_encoded_map(scene, &map, &self.model)
            }
        })
    }

    /// `scene`'s map encoded (one copy for all of `tenant`'s open sessions of an equal map), or
    /// the stored map `map_id` of `tenant`: what a session keeps to tokenize its later anchors
    /// without encoding the map again.
    pub(crate) fn encoded_map(
        &self,
        tenant: &Tenant,
        scene: &Scene,
        map_id: Option<&str>,
    ) -> Result<Arc<EncodedMap>, ServeError> {
        match map_id {
            None => {
                let map = EncodedMap::new(&scene.map, &self.model);
                let fingerprint = map.fingerprint();
                Ok(match self.shared_maps.lock() {
                    Ok(mut shared) => shared.share(tenant, map, fingerprint),
                    Err(_) => Arc::new(map),
                })
            }
            Some(id) => self.stored_map(tenant, id),
        }
    }

    fn stored_map(&self, tenant: &Tenant, id: &str) -> Result<Arc<EncodedMap>, ServeError> {
        let found = self
            .maps
            .lock()
            .ok()
            .and_then(|mut maps| maps.get(tenant, id));
        observability::map_cache(found.is_some());
        found.ok_or_else(|| ServeError::UnknownMap(id.to_owned()))
    }

    /// Queues a job made elsewhere (a session's), or refuses it at once.
    pub(crate) fn submit_job(&self, job: Job) -> Result<(), ServeError> {
        self.scheduler.submit(job)
    }

    fn seconds_per_token(&self) -> f32 {
        (STEP_SECONDS * self.model.steps_per_token as f64) as f32
    }

    /// Queues a job decoding `plan` of `tokens`, received at `arrival.0` with the timeout
    /// `arrival.1`, whose events `reply` spells.
    fn submit<R: Reply>(
        &self,
        tokens: SceneTokens,
        options: PredictOptions,
        plan: DecodePlan,
        arrival: (Instant, Option<Duration>),
        reply: R,
    ) -> Result<Events<R>, ServeError> {
        let (received, timeout) = arrival;
        let (events, receiver) = mpsc::unbounded_channel();
        let deadline = timeout.or(self.default_timeout).map(|t| received + t);
        let span = tracing::info_span!("call", scene_id = %reply.scene_id());
        self.scheduler.submit(Job {
            scene_id: reply.scene_id().to_owned(),
            work: Work::Scene {
                tokens,
                hold: false,
            },
            options,
            plan,
            received,
            deadline,
            events,
            span,
        })?;
        Ok(Events {
            receiver,
            // Replaced by the call's own in `accept`; the warm-up is not a call.
            outcome: RequestOutcome::uncounted(),
            deadline,
            received,
            reply,
        })
    }

    /// What a request decodes, resolved once: its goal modes ([`DecodeModes::resolve`]) and,
    /// with a joint pair, [`JOINT_MODES_PER_RETURNED`] joint modes per returned joint future.
    /// The scheduler budgets by this plan and the engine decodes it as it stands.
    fn plan(
        &self,
        tokens: &SceneTokens,
        options: &PredictOptions,
    ) -> Result<DecodePlan, ServeError> {
        let modes = self
            .decode_modes
            .resolve(options.decode_modes, options.num_trajectories)
            .map_err(ServeError::Invalid)?;
        let plan =
            DecodePlan::new(&self.model, tokens, options.horizon_tokens).with_decode_modes(modes);
        Ok(match options.joint {
            Some(pair) => {
                plan.with_joint_rollout(pair, JOINT_MODES_PER_RETURNED * options.num_trajectories)
            }
            None => plan,
        })
    }

    /// Decodes, validates, encodes and stores a map, off the async workers.
    pub(crate) async fn put_map(
        self: &Arc<Self>,
        tenant: Tenant,
        request: impl FnOnce() -> Result<pb::PutMapRequest, ServeError> + Send + 'static,
    ) -> Result<pb::PutMapResponse, ServeError> {
        let service = self.clone();
        self.off_the_workers(move || service.store_map(&tenant, &request()?))
            .await
    }

    /// Every scenario of a WOMD `Scenario` TFRecord file as a request for its tracks to
    /// predict (the viewer's dropped files), decoded off the async workers; at most
    /// [`MAX_SCENARIOS`] of them.
    pub(crate) async fn requests_from_womd(
        &self,
        file: bytes::Bytes,
    ) -> Result<Vec<pb::PredictRequest>, ServeError> {
        self.off_the_workers(move || {
            let records = TfRecordReader::new(file.as_ref(), "body");
            let scenarios: Vec<_> = scenarios_in(records, "body")
                .take(MAX_SCENARIOS + 1)
                .collect::<Result<_, _>>()
                .map_err(malformed_file)?;
            if scenarios.len() > MAX_SCENARIOS {
                return Err(ServeError::Invalid(SceneError::new(
                    "body",
                    format!("holds more than {MAX_SCENARIOS} scenarios"),
                )));
            }
            scenarios
                .iter()
                .map(|scenario| {
                    let scene = scenario_to_scene(scenario, &PolylineChunking::default())
                        .map_err(malformed_file)?;
                    Ok(pb::PredictRequest {
                        scene: Some(scene.to_proto()),
                        options: None,
                    })
                })
                .collect()
        })
        .await
    }

    fn store_map(
        &self,
        tenant: &Tenant,
        request: &pb::PutMapRequest,
    ) -> Result<pb::PutMapResponse, ServeError> {
        let id = parse_map_id(&request.map_id, "map_id")?;
        let map = request
            .map
            .as_ref()
            .ok_or_else(|| ServeError::Invalid(SceneError::new("map", "is required")))?;
        let map = parse_map(map, "map", &self.limits)?;
        let encoded = EncodedMap::new(&map, &self.model);
        let tokens = encoded.tokens() as u32;
        let mut maps = self
            .maps
            .lock()
            .map_err(|_| ServeError::Internal("map cache poisoned".into()))?;
        if !maps.insert(tenant, id.clone(), encoded) {
            return Err(ServeError::Invalid(SceneError::new(
                "map",
                "is larger than the whole map cache (--map-cache-mib)",
            )));
        }
        Ok(pb::PutMapResponse { map_id: id, tokens })
    }

    /// Removes one of `tenant`'s stored maps; one it does not hold (never uploaded, deleted,
    /// evicted, or another tenant's) is [`ServeError::UnknownMap`].
    pub(crate) fn delete_map(
        &self,
        tenant: &Tenant,
        map_id: &str,
    ) -> Result<pb::DeleteMapResponse, ServeError> {
        let id = parse_map_id(map_id, "map_id")?;
        let deleted = self
            .maps
            .lock()
            .map(|mut m| m.remove(tenant, &id))
            .unwrap_or(false);
        if !deleted {
            return Err(ServeError::UnknownMap(id));
        }
        Ok(pb::DeleteMapResponse { deleted })
    }

    /// What is served.
    pub(crate) fn model_info(&self) -> pb::ModelInfo {
        let l = &self.limits;
        pb::ModelInfo {
            name: format!("AMP {}", self.model.name),
            config: Some(model_config(&self.model)),
            parameters: self.parameters,
            history_steps: amp_scene::HISTORY_STEPS as u32,
            max_horizon_tokens: self.model.future_tokens as u32,
            steps_per_token: self.model.steps_per_token as u32,
            modes: self.model.modes as u32,
            max_trajectories: amp_scene::MAX_TRAJECTORIES as u32,
            limits: Some(pb::SceneLimits {
                max_agents: l.max_agents as u32,
                max_focal_agents: l.max_focal_agents as u32,
                max_polylines: l.max_polylines as u32,
                max_points_per_polyline: l.max_points_per_polyline as u32,
                max_total_points: l.max_total_points as u32,
                max_abs_coordinate: l.max_abs_coordinate,
                max_speed: l.max_speed,
                max_agent_size: l.max_agent_size,
                max_simulated_agents: l.max_simulated_agents as u32,
            }),
        }
    }

    /// Whether new work is accepted.
    pub(crate) fn is_ready(&self) -> bool {
        self.lifecycle.is_ready()
    }

    /// Resolves once the server drains: what waits on a caller (a session stream) ends then.
    pub(crate) async fn draining(&self) {
        self.lifecycle.reached(Phase::Draining).await;
    }

    /// Blocks until every admitted request is done.
    pub(crate) fn join(&self) {
        self.scheduler.join();
    }
}

/// The served network's configuration as the API spells it.
fn model_config(config: &AmpConfig) -> pb::ModelConfig {
    // The ablation switches by their serde names, so a new switch is listed without an edit.
    let ablated = match serde_json::to_value(config.ablation) {
        Ok(serde_json::Value::Object(switches)) => switches
            .into_iter()
            .filter(|(_, on)| *on == serde_json::Value::Bool(false))
            .map(|(name, _)| name)
            .collect(),
        _ => Vec::new(),
    };
    pb::ModelConfig {
        name: config.name.clone(),
        hidden: config.hidden as u32,
        heads: config.heads as u32,
        encoder_layers: config.encoder_layers as u32,
        decoder_layers: config.decoder_layers as u32,
        pose_hidden: config.pose_hidden as u32,
        fourier_bands: config.fourier_bands as u32,
        map_points: config.map_points as u32,
        max_map_tokens: config.max_map_tokens as u32,
        max_context_agents: config.max_context_agents as u32,
        encoder_neighbors: config.encoder_neighbors as u32,
        decoder_map_neighbors: config.decoder_map_neighbors as u32,
        decoder_agent_neighbors: config.decoder_agent_neighbors as u32,
        modes: config.modes as u32,
        short_modes: config.short_modes as u32,
        steps_per_token: config.steps_per_token as u32,
        history_tokens: config.history_tokens as u32,
        future_tokens: config.future_tokens as u32,
        fuse_tau: config.fuse_tau,
        nms_distance: config.nms_distance,
        calibrated_confidence: config.confidence.is_some(),
        ablated,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_model_config_lists_what_is_switched_off() {
        let mut config = AmpConfig::tiny();
        assert!(model_config(&config).ablated.is_empty());
        config.ablation.rope = false;
        config.ablation.short_goals = false;
        let api = model_config(&config);
        assert_eq!(api.ablated, ["rope", "short_goals"]);
        assert_eq!((api.name.as_str(), api.hidden), ("tiny", 32));
        assert!(!api.calibrated_confidence);
    }
}

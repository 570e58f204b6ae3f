//! Simulator sessions: open a scene once, then tick it at 10 Hz, the caller driving some
//! agents and the model the others, without resending the scene or re-encoding anything the
//! model has seen ([`session`] has the tick model). Every session job (an opening, a step, a
//! re-anchor) goes through the scheduler's queue and batches with every other call; between
//! ticks the session holds its engine state in the [`store`], which owns the limits.
//!
//! A tick is validated whole before anything changes, so a refused tick leaves the session
//! as it was. A tick that fails in the model closes the session (its state went with the job).

mod session;
mod store;

use std::{
    sync::Arc,
    time::{Duration, Instant},
};

use amp_network::engine::{DecodePlan, SceneState, StepOutput};
use amp_proto::amp::v1 as pb;
use amp_scene::{
    Map, ParsedSession, parse_session_request, parse_tick,
    tokens::{EncodedMap, Pose, SceneTokens},
};
use amp_support::unique::unique_hex;
use tokio::sync::mpsc;

pub(crate) use session::Session;
use session::{Decoded, Next};
use store::Closed;
use store::Use;
pub(crate) use store::{SessionLimits, SessionStore};

use crate::{
    auth::Tenant,
    error::ServeError,
    observability,
    scheduler::{Job, JobEvent, Work},
    service::{Call, Service},
};

impl Service {
    /// Validates and opens a session: its scene prefilled in the continuous batch, its first
    /// 0.5 s decoded; answers with the session.
    pub(crate) async fn open_session(
        self: &Arc<Self>,
        tenant: Tenant,
        call: impl Call<pb::OpenSessionRequest>,
    ) -> Result<pb::Session, ServeError> {
        self.room()?;
        let service = self.clone();
        let opening = self
            .off_the_workers(move || {
                let (request, _) = call()?;
                let parsed = parse_session_request(&request, service.limits())?;
                let map = service.encoded_map(&tenant, &parsed.scene, parsed.map_id.as_deref())?;
                let tokens = SceneTokens::with_encoded_map(&parsed.scene, &map, service.model());
                Ok((tenant, parsed, map, tokens))
            })
            .await?;
        // Run to the end even if the caller goes away: a reserved slot is only ever freed here.
        let service = self.clone();
        tokio::spawn(async move { service.opened(opening).await })
            .await
            .map_err(|e| ServeError::Internal(format!("opening a session: {e}")))?
    }

    /// The rest of an opening, once the request is decoded and tokenized.
    async fn opened(
        self: &Arc<Self>,
        (tenant, parsed, map, tokens): (Tenant, ParsedSession, Arc<EncodedMap>, SceneTokens),
    ) -> Result<pb::Session, ServeError> {
        let ParsedSession {
            mut scene,
            callers,
            options,
            map_id,
        } = parsed;
        // The window keeps agents only: its map is kept encoded.
        scene.map = Map::default();
        let plan = Session::plan(self.model(), &tokens, &options, 0);
        // 128 bits no caller can guess.
        let id = unique_hex();
        let sessions = self.sessions();
        sessions.reserve(&tenant, &id, Instant::now())?;
        let work = Work::Scene { tokens, hold: true };
        let decoded = match self.run_session_job(&id, work, plan).await {
            Ok(decoded) => decoded,
            Err(error) => {
                let _ = sessions.remove(&tenant, &id, Closed::Failed);
                return Err(error);
            }
        };
        let map = (map, map_id.is_none());
        let session = Session::new(scene, map, (callers, options, plan), decoded, self.model());
        let info = self.session_info(&id, &session, true);
        let bytes = session.memory_bytes();
        sessions.put(&id, session, bytes, Instant::now());
        Ok(info)
    }

    /// One tick of a session: the caller's agents' states validated against the session, the
    /// model's agents' states of the tick answered; every 5th tick starts decoding the next 0.5 s
    /// after its answer, and the tick after it waits for that.
    pub(crate) async fn tick(
        self: &Arc<Self>,
        tenant: Tenant,
        request: pb::TickRequest,
    ) -> Result<pb::TickResponse, ServeError> {
        let started = Instant::now();
        // Run to the end even if the caller goes away: a session taken out for a tick is only
        // ever put back (or closed) by the tick itself.
        let service = self.clone();
        let answer = tokio::spawn(async move { service.ticked(&tenant, &request).await })
            .await
            .unwrap_or_else(|e| Err(ServeError::Internal(format!("a session's tick: {e}"))));
        observability::session_tick(
            started,
            answer
                .as_ref()
                .map(|a| a.decoded)
                .map_err(|e| e.kind().outcome()),
        );
        answer
    }

    async fn ticked(
        self: &Arc<Self>,
        tenant: &Tenant,
        request: &pb::TickRequest,
    ) -> Result<pb::TickResponse, ServeError> {
        self.ready()?;
        let id = &request.session_id;
        let sessions = self.sessions();
        let mut session = sessions.take(tenant, id, Instant::now())?;
        if let Some(last) = session.repeated(request.tick) {
            // The caller missed the answer (a lost reply, a retry): the same answer again.
            let bytes = session.memory_bytes();
            sessions.put(id, session, bytes, Instant::now());
            return Ok(last);
        }
        // The chunk the last boundary tick started decoding covers this tick: wait for it.
        if let Some(decoding) = session.take_decoding() {
            let decoded = decoding
                .await
                .unwrap_or_else(|e| Err(ServeError::Internal(format!("a session's step: {e}"))));
            match decoded {
                Ok((state, step)) => {
                    session.resume(state, &step);
                    self.prefill_ahead(&mut session, id);
                }
                Err(error) => {
                    // A step refused because the server began to drain is a drained session.
                    let why = if self.is_ready() {
                        Closed::Failed
                    } else {
                        Closed::Drained
                    };
                    let _ = sessions.remove(tenant, id, why);
                    return Err(error);
                }
            }
        }
        let parsed = match parse_tick(request, session.tick(), session.window(), self.limits()) {
            Ok(parsed) => parsed,
            Err(error) => {
                let bytes = session.memory_bytes();
                sessions.put(id, session, bytes, Instant::now());
                return Err(error.into());
            }
        };
        let mut answer = session.advance(&parsed.states);
        // A boundary tick's answer is the last state of the chunk it closes: it answers at
        // once, and the next chunk decodes while the caller simulates its next 0.1 s.
        let decode = match session.next_after(&parsed.change, self.model()) {
            Next::Nothing => None,
            Next::Rearranged(rearranged, tokens, plan) => {
                answer = rearranged;
                Some((Work::Scene { tokens, hold: true }, plan))
            }
            Next::Step(state, plan) => Some((Work::Held(state), plan)),
            Next::Anchor(tokens, plan) => Some((Work::Scene { tokens, hold: true }, plan)),
            Next::Adopt(pending, forced, plan) => Some(match pending.await {
                Ok(Ok((mut state, _))) => {
                    for (agent, poses) in forced.iter().enumerate() {
                        state.force(agent, poses, session.steps_per_token());
                    }
                    (Work::Held(state), plan)
                }
                // The prefill ahead failed: anchor now, from the window as it stands.
                Ok(Err(_)) | Err(_) => {
                    let (tokens, plan) = session.anchor_now(self.model());
                    (Work::Scene { tokens, hold: true }, plan)
                }
            }),
        };
        if let Some((work, plan)) = decode {
            let (service, id) = (self.clone(), id.clone());
            let decoding =
                tokio::spawn(async move { service.run_session_job(&id, work, plan).await });
            session.set_decoding(decoding);
        }
        let models = session.agent_ids().1;
        let response = pb::TickResponse {
            session_id: id.clone(),
            tick: session.tick(),
            agents: models
                .iter()
                .zip(&answer.model_states)
                .map(|(&agent_id, pose)| tick_state(agent_id, pose))
                .collect(),
            decoded: answer.boundary,
        };
        session.answered(response.clone());
        let bytes = session.memory_bytes();
        sessions.put(id, session, bytes, Instant::now());
        Ok(response)
    }

    /// When the held scene has just decoded its last token, starts prefilling the next anchor
    /// in the background (see [`Session::anchor_ahead`]).
    fn prefill_ahead(self: &Arc<Self>, session: &mut Session, id: &str) {
        if let Some((tokens, plan)) = session.anchor_ahead(self.model()) {
            let (service, id) = (self.clone(), id.to_owned());
            let pending = tokio::spawn(async move { service.anchor(&id, tokens, plan).await });
            session.set_pending(pending, plan);
        }
    }

    /// Session `id` of `tenant` as it stands.
    pub(crate) fn get_session(&self, tenant: &Tenant, id: &str) -> Result<pb::Session, ServeError> {
        self.sessions()
            .inspect(tenant, id, Use::Call, |session| match session {
                Some(session) => self.session_info(id, session, true),
                None => pb::Session {
                    session_id: id.to_owned(),
                    open: true,
                    idle_timeout_s: self.sessions().limits().idle_timeout.as_secs_f64(),
                    ..pb::Session::default()
                },
            })
    }

    /// What a viewer draws of session `id` of `tenant` (see [`Session::view`]); reading it
    /// does not keep the session from its idle timeout. SessionBusy while a tick has it.
    pub(crate) fn session_scene(
        &self,
        tenant: &Tenant,
        id: &str,
        with_map: bool,
    ) -> Result<pb::Scene, ServeError> {
        self.sessions()
            .inspect(tenant, id, Use::Watch, |session| {
                session.map(|s| s.view(id, with_map))
            })?
            .ok_or_else(|| ServeError::SessionBusy(id.to_owned()))
    }

    /// Closes session `id` of `tenant`, freeing what it held.
    pub(crate) fn close_session(
        &self,
        tenant: &Tenant,
        id: &str,
    ) -> Result<pb::Session, ServeError> {
        let closed = self.sessions().remove(tenant, id, Closed::ByCaller)?;
        Ok(match closed {
            Some(session) => pb::Session {
                cache_bytes: 0,
                ..self.session_info(id, &session, false)
            },
            None => pb::Session {
                session_id: id.to_owned(),
                ..pb::Session::default()
            },
        })
    }

    fn session_info(&self, id: &str, session: &Session, open: bool) -> pb::Session {
        let (callers, models) = session.agent_ids();
        pb::Session {
            session_id: id.to_owned(),
            tick: session.tick(),
            caller_agent_ids: callers,
            model_agent_ids: models,
            idle_timeout_s: self.sessions().limits().idle_timeout.as_secs_f64(),
            open,
            anchors: session.anchors(),
            cache_bytes: session.cache_bytes() as u64,
        }
    }

    /// Prefills a new anchor of session `id`.
    async fn anchor(&self, id: &str, tokens: SceneTokens, plan: DecodePlan) -> Decoded {
        let work = Work::Scene { tokens, hold: true };
        self.run_session_job(id, work, plan).await
    }

    /// Runs one job of session `id` through the scheduler and waits for its scene and its one
    /// decoded chunk.
    async fn run_session_job(
        &self,
        id: &str,
        work: Work,
        plan: DecodePlan,
    ) -> Result<(Box<SceneState>, StepOutput), ServeError> {
        let (events, mut receiver) = mpsc::unbounded_channel();
        let received = Instant::now();
        self.submit_job(Job {
            scene_id: id.to_owned(),
            work,
            options: amp_scene::PredictOptions::default(),
            plan,
            received,
            deadline: None,
            events,
            span: tracing::info_span!("session", session_id = %id),
        })?;
        let mut step = None;
        loop {
            match receiver.recv().await {
                Some(JobEvent::Step(output)) => step = Some(output),
                Some(JobEvent::Done(finished)) => {
                    return match (finished.held, step) {
                        (Some(state), Some(step)) => Ok((state, step)),
                        _ => Err(ServeError::Internal(
                            "a session job came back without its scene".into(),
                        )),
                    };
                }
                Some(JobEvent::Failed(error)) => return Err(error),
                None => {
                    return Err(ServeError::Internal(
                        "the inference thread dropped a session job".into(),
                    ));
                }
            }
        }
    }
}

/// How often idle sessions are looked for: a session lives at most this much past its idle
/// timeout, and its memory is freed without any call arriving.
const SWEEP_INTERVAL: Duration = Duration::from_secs(1);

/// Closes idle sessions every [`SWEEP_INTERVAL`] until the server stops.
pub(crate) async fn sweep(service: Arc<Service>, stopped: impl Future<Output = ()>) {
    let mut every = tokio::time::interval(SWEEP_INTERVAL);
    tokio::pin!(stopped);
    loop {
        tokio::select! {
            _ = every.tick() => {
                service.sessions().sweep(Instant::now());
            }
            () = &mut stopped => return,
        }
    }
}

/// A model agent's state at a tick.
fn tick_state(agent_id: i32, pose: &Pose) -> pb::TickState {
    pb::TickState {
        agent_id,
        x: pose.x,
        y: pose.y,
        heading: pose.heading as f32,
    }
}

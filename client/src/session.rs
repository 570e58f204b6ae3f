//! A simulator session from the client's side: every tick goes to the server that opened it
//! (a session lives in one server's memory), and the session reopens by itself when that
//! server loses it (a restart, the idle timeout, a model failure) or cannot be reached, on
//! the same server or the next. To reopen, the client keeps what the server would need: the
//! open request (map or map id, options) and every agent's last 1.1 s, the caller's agents as
//! it reported them and the model's as they were answered. A reopened session starts its own
//! ticks at 0; the client goes on numbering them as before.
//!
//! Every call of a session carries its affinity key ([`SESSION_KEY_HEADER`]), one random value
//! for the session's whole life, reopens included: an L7 proxy in front of several servers that
//! hashes it consistently sends the opening and every tick to the same server
//! (`deploy/proxy/`).

use amp_proto::amp::v1 as pb;
use amp_scene::{
    AgentState, RosterChange, Scene, SceneLimits, moved_to, observed_only, parse_session_request,
    slide_window,
};
use tonic::Code;

use crate::{Client, ClientError, balance::predictor, retry::retryable};

/// The gRPC metadata key of a session's affinity key (see the module docs).
pub const SESSION_KEY_HEADER: &str = "x-amp-session-key";

/// An open session (see the module docs). Not `Clone`: its ticks go one at a time.
#[derive(Debug)]
pub struct Session {
    client: Client,
    /// Its affinity key, sent with every call.
    key: tonic::metadata::AsciiMetadataValue,
    /// The endpoint it lives on (an index of the client's endpoints).
    endpoint: usize,
    id: String,
    /// What opened it; the scene's agents are replaced by the window on a reopen.
    open: pb::OpenSessionRequest,
    /// Every agent's last 1.1 s; `focal` the caller's agents, then the model's.
    window: Scene,
    callers: Vec<i32>,
    models: Vec<i32>,
    /// The client's tick at which the server's session started (0 until a reopen).
    offset: u32,
    /// The last tick answered, the client's numbering.
    tick: u32,
    reopened: u32,
}

impl Client {
    /// Opens a simulator session (see [`Session`]): `request.scene.focal_agent_ids` the
    /// agents the model drives (every drivable agent the caller does not when empty),
    /// `request.caller_agent_ids` the caller's.
    pub async fn open_session(
        &self,
        request: pb::OpenSessionRequest,
    ) -> Result<Session, ClientError> {
        let start = self.endpoints().start() % self.endpoints().len();
        let key = affinity_key();
        let (endpoint, opened) = self.open_on(start, &request, &key).await?;
        let window = window_of(&request)?;
        Ok(Session {
            client: self.clone(),
            key,
            endpoint,
            id: opened.session_id,
            open: request,
            window,
            callers: opened.caller_agent_ids,
            models: opened.model_agent_ids,
            offset: 0,
            tick: 0,
            reopened: 0,
        })
    }

    /// Opens `request` on endpoint `first`, or on the next ones while the failures are
    /// transient and the attempts last; answers with the endpoint that opened it.
    async fn open_on(
        &self,
        first: usize,
        request: &pb::OpenSessionRequest,
        key: &tonic::metadata::AsciiMetadataValue,
    ) -> Result<(usize, pb::Session), ClientError> {
        let policy = self.retry();
        let mut retries = 0;
        loop {
            let index = (first + retries as usize) % self.endpoints().len();
            let (name, channel) = self.endpoints().get(index);
            match predictor(channel)
                .open_session(keyed(self.request(request.clone()), key))
                .await
            {
                Ok(opened) => return Ok((index, opened.into_inner())),
                Err(status) if retryable(&status) && retries + 1 < policy.max_attempts => {
                    tokio::time::sleep(policy.wait(retries, &status)).await;
                    retries += 1;
                }
                Err(status) => return Err(crate::client::status_error(name, status)),
            }
        }
    }
}

impl Session {
    /// The server's id of the session (a new one after each reopen).
    pub fn id(&self) -> &str {
        &self.id
    }

    /// The endpoint it lives on.
    pub fn endpoint(&self) -> &str {
        self.client.endpoints().get(self.endpoint).0
    }

    /// The last tick answered.
    pub fn last_tick(&self) -> u32 {
        self.tick
    }

    /// Times it was reopened after the server lost it.
    pub fn reopened(&self) -> u32 {
        self.reopened
    }

    /// The agents the caller drives.
    pub fn caller_agent_ids(&self) -> &[i32] {
        &self.callers
    }

    /// The agents the model drives, in the order each tick answers them.
    pub fn model_agent_ids(&self) -> &[i32] {
        &self.models
    }

    /// The next tick: the caller's agents' states now (each once); answers the model's
    /// agents' states at the same tick. A session the server lost is reopened from the last
    /// 1.1 s and the tick sent again; a refused tick (a bad state) leaves it as it was.
    pub async fn tick(
        &mut self,
        agents: Vec<pb::TickState>,
    ) -> Result<pb::TickResponse, ClientError> {
        self.tick_with_changes(agents, Vec::new(), Vec::new()).await
    }

    /// The next tick with agents entering the scene (each with its last 1.1 s, driven by the
    /// caller or the model) and leaving it (`left`, ids): as [`Self::tick`], and from this tick
    /// on the session's agents (and [`Self::caller_agent_ids`], [`Self::model_agent_ids`]) are
    /// the new ones. `agents` gives every caller agent that does not leave.
    pub async fn tick_with_changes(
        &mut self,
        agents: Vec<pb::TickState>,
        appeared: Vec<pb::AppearingAgent>,
        left: Vec<i32>,
    ) -> Result<pb::TickResponse, ClientError> {
        // Read before anything is sent: once the server answers, the window takes it as is.
        let change =
            RosterChange::accepted(&appeared, &left, &unlimited()).map_err(ClientError::Scene)?;
        let attempts = self.client.retry().max_attempts.max(1);
        let mut tries = 0;
        loop {
            let request = pb::TickRequest {
                session_id: self.id.clone(),
                tick: self.tick + 1 - self.offset,
                agents: agents.clone(),
                appeared: appeared.clone(),
                left_agent_ids: left.clone(),
            };
            let (name, channel) = self.client.endpoints().get(self.endpoint);
            let call = keyed(self.client.request(request), &self.key);
            let status = match predictor(channel).tick(call).await {
                Ok(answer) => {
                    let mut answer = answer.into_inner();
                    answer.tick += self.offset;
                    self.slide(&agents, &answer);
                    self.rearrange(&change);
                    return Ok(answer);
                }
                Err(status) => status,
            };
            tries += 1;
            if !lost(&status) || tries >= attempts {
                return Err(crate::client::status_error(name, status));
            }
            self.reopen().await?;
        }
    }

    /// Closes it on its server.
    pub async fn close(self) -> Result<pb::Session, ClientError> {
        let (name, channel) = self.client.endpoints().get(self.endpoint);
        let request = pb::SessionRequest {
            session_id: self.id,
        };
        predictor(channel)
            .close_session(keyed(self.client.request(request), &self.key))
            .await
            .map(tonic::Response::into_inner)
            .map_err(|status| crate::client::status_error(name, status))
    }

    /// Its affinity key (see the module docs).
    pub fn key(&self) -> &str {
        self.key.to_str().unwrap_or_default()
    }

    /// Opens it again from its window, on its endpoint or the next ones.
    async fn reopen(&mut self) -> Result<(), ClientError> {
        // What the new session holds: an agent out of view for the whole window is left out.
        let kept = observed_only(&self.window);
        let mut scene = kept.to_proto();
        scene.map_source = self.open.scene.as_ref().and_then(|s| s.map_source.clone());
        scene.focal_agent_ids = self.models.clone();
        let request = pb::OpenSessionRequest {
            scene: Some(scene),
            caller_agent_ids: self.callers.clone(),
            options: self.open.options,
        };
        let (endpoint, opened) = self
            .client
            .open_on(self.endpoint, &request, &self.key)
            .await?;
        self.endpoint = endpoint;
        self.id = opened.session_id;
        self.window = kept;
        self.offset = self.tick;
        self.reopened += 1;
        Ok(())
    }

    /// Slides the window over an answered tick: the caller's agents to what it sent, the
    /// model's to what came back.
    fn slide(&mut self, sent: &[pb::TickState], answer: &pb::TickResponse) {
        let state = |now: &AgentState, id: i32, states: &[pb::TickState]| {
            states
                .iter()
                .find(|s| s.agent_id == id)
                .map_or(*now, |s| moved_to(now, s.x, s.y, s.heading))
        };
        let driven: Vec<AgentState> = self
            .window
            .focal_agents()
            .enumerate()
            .map(|(k, agent)| {
                let states = if k < self.callers.len() {
                    sent
                } else {
                    &answer.agents
                };
                state(agent.current(), agent.id, states)
            })
            .collect();
        self.tick = answer.tick;
        slide_window(&mut self.window, &driven);
    }

    /// Takes the agents that entered and left at the tick just answered into the window, as
    /// the server did.
    fn rearrange(&mut self, change: &RosterChange) {
        if change.is_empty() {
            return;
        }
        let callers = change.apply(&mut self.window, self.callers.len());
        let ids: Vec<i32> = self.window.focal_agents().map(|a| a.id).collect();
        self.models = ids[callers..].to_vec();
        self.callers = ids[..callers].to_vec();
    }
}

/// No limit: the server applied its own to what the client keeps.
fn unlimited() -> SceneLimits {
    SceneLimits {
        max_agents: usize::MAX,
        max_simulated_agents: usize::MAX,
        max_scene_id_bytes: usize::MAX,
        max_abs_coordinate: f64::INFINITY,
        max_speed: f32::INFINITY,
        max_agent_size: f32::INFINITY,
        ..SceneLimits::default()
    }
}

/// Whether a tick's failure means the server no longer holds the session, or could not be
/// asked: it is reopened then.
fn lost(status: &tonic::Status) -> bool {
    matches!(status.code(), Code::NotFound | Code::Internal) || retryable(status)
}

/// The window of an opened request: its agents (the map left to the server), the caller's
/// agents and the model's as the server chose them, under no limit (the server applied its
/// own).
fn window_of(request: &pb::OpenSessionRequest) -> Result<Scene, ClientError> {
    let mut agents_only = request.clone();
    if let Some(scene) = &mut agents_only.scene {
        scene.map_source = None;
    }
    parse_session_request(&agents_only, &unlimited())
        .map(|parsed| parsed.scene)
        .map_err(ClientError::Scene)
}

/// `request` with a session's affinity key.
fn keyed<T>(
    mut request: tonic::Request<T>,
    key: &tonic::metadata::AsciiMetadataValue,
) -> tonic::Request<T> {
    request
        .metadata_mut()
        .insert(SESSION_KEY_HEADER, key.clone());
    request
}

/// A new affinity key: 32 hex digits no two sessions share.
fn affinity_key() -> tonic::metadata::AsciiMetadataValue {
    amp_support::unique::unique_hex()
        .parse()
        .unwrap_or_else(|_| tonic::metadata::AsciiMetadataValue::from_static("0"))
}

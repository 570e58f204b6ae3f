//! One simulator session: a closed-loop rollout of one scene advanced tick by tick, the
//! caller's agents teacher-forced with the states the caller reports and the model's agents
//! following their own decoded tokens.
//!
//! Tick `t` is `t x 0.1 s` after the scene's current step. The model decodes 0.5 s tokens: the
//! chunk decoded at tick `T` holds every driven agent's states of ticks `T+1 ..= T+5`. At tick
//! `T+5` the caller has reported its agents' five real states of that chunk; they replace the
//! model's guess of them, and the next token is decoded from them. Nothing seen is encoded
//! again: the map and the observed prefix stay projected in the engine's state, each token is
//! projected once. The engine's state holds at most the model's future tokens (16, 8 s); when
//! they are used up, the session re-anchors: it tokenizes its last 1.1 s (which it keeps,
//! caller and model states alike) as a new scene and prefills it, so the cache stays bounded
//! however long the session runs. The prefill runs while the old anchor plays its last chunk,
//! and sessions of different seeds re-anchor at different ticks ([`Session::plan`]).
//!
//! Agents entering or leaving at a tick re-anchor the session at that tick: the window takes
//! them (an entering agent comes with its own last 1.1 s) and is prefilled as a new scene, whose
//! first chunk starts at that tick; the chunks' boundaries move with it.

use std::sync::Arc;

use amp_network::engine::{DecodePlan, SceneState, StepOutput};
use amp_proto::amp::v1 as pb;

use amp_support::seeded::mix;

use crate::error::ServeError;

/// First anchors of sessions of different seeds end up to this many tokens apart.
const ANCHOR_SPREAD: u64 = 8;
use amp_scene::{
    Agent, AgentState, RosterChange, Scene, SessionOptions,
    config::AmpConfig,
    moved_to, slide_window,
    tokens::{EncodedMap, Pose, SceneTokens},
};

/// A scene prefilled (or being prefilled) for a session, with its first chunk.
pub(crate) type Decoded = Result<(Box<SceneState>, StepOutput), ServeError>;

/// A session's engine job running off its ticks' path: the next anchor prefilled while the old
/// one plays its last chunk, or the next chunk decoded after a boundary tick has answered.
pub(crate) type Background = tokio::task::JoinHandle<Decoded>;

/// What a session needs next from the engine.
#[derive(Debug)]
pub(crate) enum Next {
    /// Nothing: the current chunk still covers the next tick.
    Nothing,
    /// One more token of the held scene (the caller's agents already forced).
    Step(Box<SceneState>, DecodePlan),
    /// The anchor prefilled in the background: once in, its first chunk is forced to what
    /// happened (`forced`, per driven agent: the caller's reports, the model's answers), then
    /// it is stepped by `DecodePlan`.
    Adopt(Background, Vec<Vec<Pose>>, DecodePlan),
    /// A new anchor now: the last 1.1 s as a fresh scene, to prefill (when none was prefilled
    /// ahead, or that one failed).
    Anchor(SceneTokens, DecodePlan),
    /// Agents entered or left: the tick's answer as the model's agents are now, and a new
    /// anchor with them to prefill.
    Rearranged(TickAnswer, SceneTokens, DecodePlan),
}

/// An open session.
#[derive(Debug)]
pub(crate) struct Session {
    /// Every agent's last [`HISTORY_STEPS`] states, as of the last tick; `focal` are the
    /// driven agents, the caller's first. Its map is empty: `map` is kept encoded.
    window: Scene,
    map: Arc<EncodedMap>,
    /// Whether `map` came inline (shared with the tenant's other sessions of an equal map)
    /// rather than from the map store.
    inline_map: bool,
    callers: usize,
    options: SessionOptions,
    /// The last tick answered.
    tick: u32,
    /// The tick at which the current chunk was decoded (its first state is the next tick's).
    chunk_tick: u32,
    /// Per driven agent, the current chunk's states.
    chunk: Vec<Vec<Pose>>,
    /// Per caller agent, the states it reported since `chunk_tick`.
    reported: Vec<Vec<Pose>>,
    /// The engine's state; `None` while a job has it.
    state: Option<Box<SceneState>>,
    /// What the current anchor decodes (the scheduler budgets a step by it).
    plan: DecodePlan,
    /// The next anchor, prefilled while the current one plays its last chunk.
    pending: Option<(Background, DecodePlan)>,
    /// Times it re-anchored.
    anchors: u32,
    steps_per_token: usize,
    /// The answer of the last tick, for a caller that asks it again.
    last_answer: Option<pb::TickResponse>,
    /// The next chunk, decoding since the boundary tick that answered without waiting for it.
    decoding: Option<Background>,
    /// Bytes the engine state held when last resumed (what it holds while a job has it).
    resumed_bytes: usize,
}

impl Drop for Session {
    fn drop(&mut self) {
        // A session closed, expired or drained while its next anchor was being prefilled, or
        // its next chunk decoded.
        if let Some((pending, _)) = self.pending.take() {
            pending.abort();
        }
        if let Some(decoding) = self.decoding.take() {
            decoding.abort();
        }
    }
}

/// What a tick answers.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct TickAnswer {
    /// Every model agent's state at the tick, in the model agents' order.
    pub model_states: Vec<Pose>,
    /// Whether the tick closed a chunk (the model decodes the next one, after the answer: the
    /// next tick waits for it).
    pub boundary: bool,
}

impl Session {
    /// A session over `window` (the opened scene; its `focal` the caller's `callers` agents,
    /// then the model's), with its map (`inline`: sent with the scene, not stored), prefilled
    /// by `plan` into `state` whose first chunk is `first`.
    pub(crate) fn new(
        window: Scene,
        (map, inline_map): (Arc<EncodedMap>, bool),
        (callers, options, plan): (usize, SessionOptions, DecodePlan),
        (state, first): (Box<SceneState>, StepOutput),
        config: &AmpConfig,
    ) -> Self {
        let mut session = Self {
            window,
            map,
            inline_map,
            callers,
            options,
            tick: 0,
            chunk_tick: 0,
            chunk: Vec::new(),
            reported: vec![Vec::new(); callers],
            state: None,
            plan,
            pending: None,
            anchors: 0,
            steps_per_token: config.steps_per_token,
            last_answer: None,
            decoding: None,
            resumed_bytes: 0,
        };
        session.resume(state, &first);
        session
    }

    /// The plan of one anchor of a session: one interactive rollout of every driven agent to
    /// the model's horizon, or to the session's re-anchor period and the token the next anchor
    /// repeats, its draws numbered by the anchor so that each anchor draws anew. The first
    /// anchor is up to [`ANCHOR_SPREAD`] - 1 tokens shorter (never shorter than the period
    /// allows), by the seed: sessions opened together (a fleet of simulators started at once)
    /// then re-anchor at different ticks from the first on, where they would all prefill in
    /// the same 0.5 s and hold up every tick behind them.
    pub(crate) fn plan(
        config: &AmpConfig,
        tokens: &SceneTokens,
        options: &SessionOptions,
        anchor: u32,
    ) -> DecodePlan {
        let full = options
            .anchor_tokens
            .map_or(config.future_tokens, |period| period + 1)
            .min(config.future_tokens);
        let shorter = if anchor == 0 {
            let spread = ANCHOR_SPREAD.min(full.saturating_sub(1) as u64).max(1);
            (mix(options.seed) % spread) as usize
        } else {
            0
        };
        let horizon = full.saturating_sub(shorter).max(1);
        DecodePlan::new(config, tokens, horizon)
            .with_rollouts(1, options.seed, options.temperature)
            .from_rollout(anchor as usize)
    }

    /// The last tick answered.
    pub(crate) fn tick(&self) -> u32 {
        self.tick
    }

    /// Times it re-anchored.
    pub(crate) fn anchors(&self) -> u32 {
        self.anchors
    }

    /// Keeps the answer of the tick just answered.
    pub(crate) fn answered(&mut self, answer: pb::TickResponse) {
        self.last_answer = Some(answer);
    }

    /// The answer of tick `tick` if it is the last one answered: a caller that missed it (a
    /// lost reply) asks again and gets the same answer, the session unchanged.
    pub(crate) fn repeated(&self, tick: u32) -> Option<pb::TickResponse> {
        self.last_answer
            .clone()
            .filter(|a| a.tick == tick && tick > 0)
    }

    /// What a viewer draws of it: every agent's last 1.1 s up to the last tick, the model's
    /// agents focal; with `with_map` its map as the outlines of its map tokens (the session
    /// keeps the map only encoded, so the polylines' kinds are gone).
    pub(crate) fn view(&self, id: &str, with_map: bool) -> pb::Scene {
        let mut scene = self.window.to_proto();
        scene.scene_id = format!("session {id}, tick {}", self.tick);
        scene.focal_agent_ids = self.agent_ids().1;
        scene.map_source = with_map.then(|| {
            let polylines = (0..)
                .zip(self.map.outlines())
                .map(|(id, points)| pb::Polyline {
                    id,
                    r#type: pb::PolylineType::Unspecified as i32,
                    points: points.iter().flatten().copied().collect(),
                })
                .collect();
            pb::scene::MapSource::Map(pb::Map { polylines })
        });
        scene
    }

    /// The caller's agents' ids, then the model's.
    pub(crate) fn agent_ids(&self) -> (Vec<i32>, Vec<i32>) {
        let ids: Vec<i32> = self.window.focal_agents().map(|a| a.id).collect();
        (ids[..self.callers].to_vec(), ids[self.callers..].to_vec())
    }

    /// Its window (every agent's last 1.1 s) and how many of its focal agents, the first ones,
    /// the caller drives: what a tick is validated against.
    pub(crate) fn window(&self) -> (&Scene, usize) {
        (&self.window, self.callers)
    }

    /// Bytes its engine state holds; while a job has it, what it held when last resumed.
    pub(crate) fn cache_bytes(&self) -> usize {
        self.state
            .as_ref()
            .map_or(self.resumed_bytes, |s| s.cache_bytes())
    }

    /// Bytes it holds against the sessions' memory budget: its engine state, and its share of
    /// its map when that came inline (about half of what a real scene's session holds; a
    /// stored map counts in the map store's own budget instead).
    pub(crate) fn memory_bytes(&self) -> usize {
        let map = if self.inline_map {
            self.map.heap_bytes() / Arc::strong_count(&self.map).max(1)
        } else {
            0
        };
        self.cache_bytes() + map
    }

    /// Advances one tick with the caller's agents' validated new states (their order): every
    /// agent's window slides, and the model's agents take their states of this tick.
    pub(crate) fn advance(&mut self, caller_states: &[AgentState]) -> TickAnswer {
        let step = (self.tick - self.chunk_tick) as usize;
        let model_states: Vec<Pose> = self
            .window
            .focal_agents()
            .zip(&self.chunk)
            .skip(self.callers)
            .map(|(agent, states)| {
                let held = agent.current_pose();
                states.get(step).or(states.last()).copied().unwrap_or(held)
            })
            .collect();
        for (reported, state) in self.reported.iter_mut().zip(caller_states) {
            reported.push(Pose::new(state.x, state.y, f64::from(state.heading)));
        }
        let driven: Vec<AgentState> = self
            .window
            .focal_agents()
            .enumerate()
            .map(|(k, agent)| match k.checked_sub(self.callers) {
                None => caller_states.get(k).copied().unwrap_or(*agent.current()),
                Some(m) => model_states.get(m).map_or(*agent.current(), |pose| {
                    moved_to(agent.current(), pose.x, pose.y, pose.heading as f32)
                }),
            })
            .collect();
        slide_window(&mut self.window, &driven);
        self.tick += 1;
        TickAnswer {
            model_states,
            boundary: (self.tick - self.chunk_tick) as usize >= self.steps_per_token,
        }
    }

    /// Agents entering and leaving at the tick just advanced: the window takes them, and the
    /// session re-anchors at once from it (the held state and any anchor prefilled ahead were
    /// encoded without them), its next chunk starting at this tick. Returns the tick's answer
    /// for the model's agents as they are now, and the anchor to prefill, which the next tick
    /// waits for.
    fn rearrange(
        &mut self,
        change: &RosterChange,
        config: &AmpConfig,
    ) -> (TickAnswer, (SceneTokens, DecodePlan)) {
        self.callers = change.apply(&mut self.window, self.callers);
        self.reported = vec![Vec::new(); self.callers];
        self.chunk.clear();
        self.state = None;
        self.resumed_bytes = 0;
        if let Some((pending, _)) = self.pending.take() {
            pending.abort();
        }
        let answer = TickAnswer {
            model_states: self
                .window
                .focal_agents()
                .skip(self.callers)
                .map(Agent::current_pose)
                .collect(),
            boundary: true,
        };
        (answer, self.anchor_now(config))
    }

    /// After the tick just advanced, what the engine must do: with agents entering or
    /// leaving, a new anchor with them ([`Self::rearrange`]); after a boundary tick, the held
    /// scene forced with the caller's reported states and stepped, or with its tokens used up,
    /// the anchor prefilled ahead adopted, or a new anchor now.
    pub(crate) fn next_after(&mut self, change: &RosterChange, config: &AmpConfig) -> Next {
        if !change.is_empty() {
            let (answer, (tokens, plan)) = self.rearrange(change, config);
            return Next::Rearranged(answer, tokens, plan);
        }
        if ((self.tick - self.chunk_tick) as usize) < self.steps_per_token {
            return Next::Nothing;
        }
        let Some(mut state) = self.state.take() else {
            return Next::Nothing;
        };
        if !state.is_finished() {
            for (agent, poses) in self.reported.iter().enumerate() {
                state.force(agent, poses, self.steps_per_token);
            }
            return Next::Step(state, self.plan);
        }
        if let Some((pending, plan)) = self.pending.take() {
            self.anchors += 1;
            self.plan = plan;
            let forced = self
                .reported
                .iter()
                .cloned()
                .chain(self.chunk.iter().skip(self.callers).cloned())
                .collect();
            return Next::Adopt(pending, forced, plan);
        }
        let (tokens, plan) = self.anchor_now(config);
        Next::Anchor(tokens, plan)
    }

    /// A new anchor from the window as it stands, used at once.
    pub(crate) fn anchor_now(&mut self, config: &AmpConfig) -> (SceneTokens, DecodePlan) {
        let anchor = self.new_anchor(config);
        self.anchors += 1;
        anchor
    }

    /// When the held scene has just decoded its last token, the next anchor to prefill now,
    /// off the ticks' path: the last 1.1 s as of this tick, whose first chunk covers the same
    /// ticks as the old anchor's last (and is forced to what happened in them).
    pub(crate) fn anchor_ahead(&mut self, config: &AmpConfig) -> Option<(SceneTokens, DecodePlan)> {
        let exhausted = self.state.as_ref().is_some_and(|s| s.is_finished());
        (exhausted && self.pending.is_none()).then(|| self.new_anchor(config))
    }

    /// Keeps the job decoding the next chunk, which the next tick waits for.
    pub(crate) fn set_decoding(&mut self, decoding: Background) {
        self.decoding = Some(decoding);
    }

    /// The job decoding the next chunk, if one was started and not yet waited for.
    pub(crate) fn take_decoding(&mut self) -> Option<Background> {
        self.decoding.take()
    }

    /// Keeps the anchor being prefilled ahead.
    pub(crate) fn set_pending(&mut self, pending: Background, plan: DecodePlan) {
        self.pending = Some((pending, plan));
    }

    /// The tokens and plan of the next anchor from the window as it stands.
    fn new_anchor(&mut self, config: &AmpConfig) -> (SceneTokens, DecodePlan) {
        let tokens = SceneTokens::with_encoded_map(&self.window, &self.map, config);
        self.plan = Self::plan(config, &tokens, &self.options, self.anchors + 1);
        (tokens, self.plan)
    }

    /// The steps per token, for forcing an adopted anchor's first chunk.
    pub(crate) fn steps_per_token(&self) -> usize {
        self.steps_per_token
    }

    /// Takes the engine's state back after a step or an anchor, with the chunk it decoded.
    pub(crate) fn resume(&mut self, state: Box<SceneState>, step: &StepOutput) {
        self.chunk = step
            .rollouts
            .first()
            .map(|agents| agents.iter().map(|a| a.states.clone()).collect())
            .unwrap_or_default();
        self.chunk_tick = self.tick;
        for reported in &mut self.reported {
            reported.clear();
        }
        self.resumed_bytes = state.cache_bytes();
        self.state = Some(state);
    }
}

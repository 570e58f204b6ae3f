//! What a simulator asks of a session: the scene, which of its agents the caller drives and
//! which the model drives, and then at every 0.1 s tick where the caller's agents went.

use amp_proto::amp::v1 as pb;

use super::{
    Agent, AgentState, HISTORY_STEPS, MAX_HORIZON_TOKENS, Scene, SceneError, SceneLimits,
    from_proto::{Focal, drivable_ids, parse_scene},
    rollout::temperature,
    roster::RosterChange,
    wrap_angle,
};

/// Seconds between two ticks of a session.
pub const TICK_SECONDS: f64 = 0.1;

/// Validated session options.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SessionOptions {
    /// Seed of the model agents' goal-mode draws.
    pub seed: u64,
    /// Above 0, at most [`super::MAX_TEMPERATURE`].
    pub temperature: f64,
    /// Tokens between re-anchors, 1 to [`MAX_ANCHOR_TOKENS`]; `None`: the model's horizon
    /// less one.
    pub anchor_tokens: Option<usize>,
}

/// The longest re-anchor period a session may ask for, in tokens: a later anchor's first token
/// repeats the last of the one before, so an anchor of [`MAX_HORIZON_TOKENS`] tokens plays
/// one fewer.
pub const MAX_ANCHOR_TOKENS: usize = MAX_HORIZON_TOKENS - 1;

/// A validated request to open a session.
#[derive(Clone, Debug, PartialEq)]
pub struct ParsedSession {
    /// Its scene; `focal` are every driven agent, the caller's first, then the model's.
    pub scene: Scene,
    /// How many of `scene.focal` the caller drives (the first ones).
    pub callers: usize,
    /// The stored map it names instead of sending one, for the server to resolve.
    pub map_id: Option<String>,
    /// Its options.
    pub options: SessionOptions,
}

impl ParsedSession {
    /// The caller's agents' ids, in request order.
    pub fn caller_ids(&self) -> Vec<i32> {
        self.scene
            .focal_agents()
            .take(self.callers)
            .map(|a| a.id)
            .collect()
    }

    /// The model's agents' ids, in request order.
    pub fn model_ids(&self) -> Vec<i32> {
        self.scene
            .focal_agents()
            .skip(self.callers)
            .map(|a| a.id)
            .collect()
    }
}

/// Validates a request to open a session: the scene as a rollout's (its `focal_agent_ids`
/// the model's agents, every drivable agent the caller does not drive when unset), the
/// caller's agents, and together at most `limits.max_simulated_agents` driven agents.
pub fn parse_session_request(
    request: &pb::OpenSessionRequest,
    limits: &SceneLimits,
) -> Result<ParsedSession, SceneError> {
    let proto = request
        .scene
        .as_ref()
        .ok_or_else(|| SceneError::new("scene", "is required"))?;
    let (mut scene, map_id) = parse_scene(proto, limits, Focal::Simulated)?;
    let max = limits.max_simulated_agents;
    let callers = drivable_ids(
        &request.caller_agent_ids,
        &scene.agents,
        max,
        "caller_agent_ids",
    )?;
    let named = !proto.focal_agent_ids.is_empty();
    let mut model = Vec::with_capacity(scene.focal.len());
    for (k, &agent) in scene.focal.iter().enumerate() {
        match callers.iter().position(|&c| c == agent) {
            Some(c) if named => {
                return Err(SceneError::new(
                    format!("scene.focal_agent_ids[{k}]"),
                    format!(
                        "agent {} is driven by the caller (caller_agent_ids[{c}])",
                        scene.agents[agent].id
                    ),
                ));
            }
            Some(_) => {}
            None => model.push(agent),
        }
    }
    if model.is_empty() {
        return Err(SceneError::new(
            "scene.focal_agent_ids",
            "leaves the model no agent to drive: every drivable agent is the caller's",
        ));
    }
    if callers.len() + model.len() > max {
        return Err(SceneError::new(
            "caller_agent_ids",
            format!(
                "{} caller agents and {} model agents are {} driven agents, more than {max}",
                callers.len(),
                model.len(),
                callers.len() + model.len()
            ),
        ));
    }
    let options = request.options.unwrap_or_default();
    scene.focal = callers.iter().chain(&model).copied().collect();
    Ok(ParsedSession {
        scene,
        callers: callers.len(),
        map_id,
        options: SessionOptions {
            seed: options.seed,
            temperature: temperature(options.temperature, "options.temperature")?,
            anchor_tokens: anchor_tokens(options.anchor_tokens)?,
        },
    })
}

/// A session's re-anchor period, checked against 1 to [`MAX_ANCHOR_TOKENS`].
fn anchor_tokens(value: Option<u32>) -> Result<Option<usize>, SceneError> {
    match value.map(|v| v as usize) {
        Some(k) if !(1..=MAX_ANCHOR_TOKENS).contains(&k) => Err(SceneError::new(
            "options.anchor_tokens",
            format!("must be 1 to {MAX_ANCHOR_TOKENS} tokens, got {k}"),
        )),
        value => Ok(value),
    }
}

/// A validated tick: the caller's agents' new states and the agents entering or leaving.
#[derive(Clone, Debug, PartialEq)]
pub struct ParsedTick {
    /// The caller's agents' new states, in the window's order; one leaving at this tick holds
    /// its last state.
    pub states: Vec<AgentState>,
    /// The agents entering and leaving at this tick.
    pub change: RosterChange,
}

/// Validates one tick of a session whose last answered tick is `last_tick`, whose `window`
/// holds every agent's last 1.1 s with the caller's `callers` agents first among its focal
/// ones: the tick must be the next one, and give every caller agent that does not leave once,
/// at a finite position within the limits that it could have reached in 0.1 s; the agents
/// entering and leaving must be valid ([`RosterChange`]). The caller agents' new states come
/// in the window's order, headings wrapped and velocities from the last states.
pub fn parse_tick(
    request: &pb::TickRequest,
    last_tick: u32,
    (window, callers): (&Scene, usize),
    limits: &SceneLimits,
) -> Result<ParsedTick, SceneError> {
    let expected = last_tick.saturating_add(1);
    if request.tick != expected {
        return Err(SceneError::new(
            "tick",
            format!(
                "expected {expected}, one more than the last tick answered ({last_tick}), got {}",
                request.tick
            ),
        ));
    }
    let change = RosterChange::parse(request, window, callers, limits)?;
    let driven: Vec<&Agent> = window.focal_agents().take(callers).collect();
    let ids: Vec<i32> = driven.iter().map(|a| a.id).collect();
    let mut states: Vec<Option<(usize, AgentState)>> = vec![None; driven.len()];
    for (k, given) in request.agents.iter().enumerate() {
        let field = format!("agents[{k}]");
        let c = ids
            .iter()
            .position(|&id| id == given.agent_id)
            .ok_or_else(|| {
                SceneError::new(
                    format!("{field}.agent_id"),
                    format!(
                        "agent {} is not driven by the caller (caller_agent_ids: {ids:?})",
                        given.agent_id
                    ),
                )
            })?;
        if let Some(j) = change.left.iter().position(|&id| id == given.agent_id) {
            return Err(SceneError::new(
                format!("{field}.agent_id"),
                format!(
                    "agent {} leaves at this tick (left_agent_ids[{j}]): give no state of it",
                    given.agent_id
                ),
            ));
        }
        if let Some((earlier, _)) = states[c] {
            return Err(SceneError::new(
                format!("{field}.agent_id"),
                format!(
                    "agent {} is already given (agents[{earlier}])",
                    given.agent_id
                ),
            ));
        }
        states[c] = Some((k, tick_state(given, driven[c].current(), limits, &field)?));
    }
    let states = states
        .into_iter()
        .zip(&driven)
        .map(|(state, agent)| match state {
            Some((_, s)) => Ok(s),
            None if change.left.contains(&agent.id) => Ok(*agent.current()),
            None => Err(SceneError::new(
                "agents",
                format!(
                    "misses caller agent {}: every tick gives each that does not leave",
                    agent.id
                ),
            )),
        })
        .collect::<Result<_, _>>()?;
    Ok(ParsedTick { states, change })
}

/// One caller agent's new state, from `given` and its last state `previous`.
fn tick_state(
    given: &pb::TickState,
    previous: &AgentState,
    limits: &SceneLimits,
    field: &str,
) -> Result<AgentState, SceneError> {
    let bound = limits.max_abs_coordinate;
    for (name, value) in [("x", given.x), ("y", given.y)] {
        if !value.is_finite() || value.abs() > bound {
            return Err(SceneError::new(
                format!("{field}.{name}"),
                format!("must be finite and at most {bound} in magnitude, got {value}"),
            ));
        }
    }
    if !given.heading.is_finite() {
        return Err(SceneError::new(
            format!("{field}.heading"),
            format!("must be finite, got {}", given.heading),
        ));
    }
    let state = moved_to(previous, given.x, given.y, given.heading);
    let speed = state.vx.hypot(state.vy);
    if speed > limits.max_speed {
        return Err(SceneError::new(
            field,
            format!(
                "moved {:.2} m in 0.1 s ({speed:.1} m/s) from its last state, faster than {} m/s",
                speed * TICK_SECONDS as f32,
                limits.max_speed
            ),
        ));
    }
    Ok(state)
}

/// Slides every agent's history of `scene` on by one tick: driven agent `k` (the agent
/// `scene.focal[k]`) to `driven[k]`, every other agent held where it is, still. What a session
/// keeps of its last 1.1 s, on the server and in a client that may reopen it.
pub fn slide_window(scene: &mut Scene, driven: &[AgentState]) {
    let Scene { agents, focal, .. } = scene;
    // Each agent's driven state, by agent: one pass, not a search of `focal` per agent (this
    // runs every tick of every session).
    let mut next_of: Vec<Option<AgentState>> = vec![None; agents.len()];
    for (&f, state) in focal.iter().zip(driven) {
        if let Some(slot) = next_of.get_mut(f) {
            *slot = Some(*state);
        }
    }
    for (agent, driven) in agents.iter_mut().zip(next_of) {
        let now = *agent.current();
        let next = driven.unwrap_or(AgentState {
            vx: 0.0,
            vy: 0.0,
            ..now
        });
        agent.history.rotate_left(1);
        agent.history[HISTORY_STEPS - 1] = next;
    }
}

/// `scene` without the agents that have no observed state left in their window (out of view
/// for 1.1 s: a scene is refused with them), its focal indices moved to the same agents: a
/// window as a scene to send.
pub fn observed_only(scene: &Scene) -> Scene {
    let kept: Vec<usize> = (0..scene.agents.len())
        .filter(|&a| scene.agents[a].history.iter().any(|s| s.valid))
        .collect();
    Scene {
        id: scene.id.clone(),
        agents: kept.iter().map(|&a| scene.agents[a].clone()).collect(),
        map: scene.map.clone(),
        focal: scene
            .focal
            .iter()
            .filter_map(|f| kept.iter().position(|k| k == f))
            .collect(),
    }
}

/// An agent's state after moving from `now` to `(x, y)` facing `heading` in one tick: its
/// velocity by the difference, its heading wrapped.
pub fn moved_to(now: &AgentState, x: f64, y: f64, heading: f32) -> AgentState {
    AgentState {
        x,
        y,
        heading: wrap_angle(heading),
        vx: ((x - now.x) / TICK_SECONDS) as f32,
        vy: ((y - now.y) / TICK_SECONDS) as f32,
        valid: true,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic::{SceneSize, parked_vehicles, womd_like_scene};

    fn scene() -> Scene {
        let mut scene = womd_like_scene(
            4,
            SceneSize {
                focal: 1,
                others: 6,
                polylines: 4,
            },
        );
        for agent in &mut scene.agents {
            agent.id += 100;
        }
        scene
    }

    fn request(scene: &Scene, model: &[i32], callers: &[i32]) -> pb::OpenSessionRequest {
        let mut proto = scene.to_proto();
        proto.focal_agent_ids = model.to_vec();
        pb::OpenSessionRequest {
            scene: Some(proto),
            caller_agent_ids: callers.to_vec(),
            options: None,
        }
    }

    fn drivable(scene: &Scene) -> Vec<i32> {
        scene
            .agents
            .iter()
            .filter(|a| a.is_drivable())
            .map(|a| a.id)
            .collect()
    }

    #[test]
    fn the_model_drives_every_drivable_agent_the_caller_does_not() {
        let scene = scene();
        let all = drivable(&scene);
        assert!(all.len() >= 3, "{all:?}");
        let parsed =
            parse_session_request(&request(&scene, &[], &[all[1]]), &SceneLimits::default())
                .unwrap();
        assert_eq!(parsed.caller_ids(), [all[1]]);
        let mut expected = all.clone();
        expected.remove(1);
        assert_eq!(parsed.model_ids(), expected);
        assert_eq!(parsed.options.temperature, 1.0);
        assert_eq!(parsed.options.anchor_tokens, None);
        let named = parse_session_request(
            &request(&scene, &[all[2]], &[all[0]]),
            &SceneLimits::default(),
        )
        .unwrap();
        assert_eq!(
            (named.caller_ids(), named.model_ids()),
            (vec![all[0]], vec![all[2]])
        );
    }

    #[test]
    fn a_bad_open_names_its_field() {
        let scene = scene();
        let all = drivable(&scene);
        let limits = SceneLimits::default();
        let problem = |r: &pb::OpenSessionRequest| parse_session_request(r, &limits).unwrap_err();
        let overlap = problem(&request(&scene, &[all[0], all[1]], &[all[1]]));
        assert_eq!(overlap.field, "scene.focal_agent_ids[1]");
        assert!(overlap.problem.contains("caller_agent_ids[0]"), "{overlap}");
        assert_eq!(
            problem(&request(&scene, &[], &[all[0], 9999])).field,
            "caller_agent_ids[1]"
        );
        assert_eq!(
            problem(&request(&scene, &[], &[all[0], all[0]])).field,
            "caller_agent_ids[1]"
        );
        assert_eq!(
            problem(&request(&scene, &[], &all)).field,
            "scene.focal_agent_ids"
        );
        let small = SceneLimits {
            max_simulated_agents: 2,
            ..SceneLimits::default()
        };
        let over = parse_session_request(&request(&scene, &all[1..3], &[all[0]]), &small);
        assert_eq!(over.unwrap_err().field, "caller_agent_ids");
        let mut hot = request(&scene, &[], &[]);
        hot.options = Some(pb::SessionOptions {
            seed: 1,
            temperature: Some(f64::NAN),
            anchor_tokens: None,
        });
        assert_eq!(problem(&hot).field, "options.temperature");
        for (k, valid) in [
            (0, false),
            (1, true),
            (15, true),
            (16, false),
            (u32::MAX, false),
        ] {
            let mut periodic = request(&scene, &[], &[]);
            periodic.options = Some(pb::SessionOptions {
                seed: 1,
                temperature: None,
                anchor_tokens: Some(k),
            });
            match parse_session_request(&periodic, &SceneLimits::default()) {
                Ok(parsed) => {
                    assert!(valid, "anchor_tokens {k} accepted");
                    assert_eq!(parsed.options.anchor_tokens, Some(k as usize));
                }
                Err(e) => {
                    assert!(!valid, "anchor_tokens {k} refused: {e}");
                    assert_eq!(e.field, "options.anchor_tokens");
                    assert!(e.problem.contains("1 to 15"), "{}", e.problem);
                }
            }
        }
    }

    #[test]
    fn the_window_slides_driven_agents_on_and_holds_the_others() {
        let mut scene = scene();
        scene.focal = vec![2];
        let before = scene.clone();
        let now = *before.agents[2].current();
        let next = moved_to(&now, now.x + 1.0, now.y, 7.0);
        assert!((next.vx - 10.0).abs() < 1e-4 && next.heading.abs() <= std::f32::consts::PI);
        slide_window(&mut scene, &[next]);
        assert_eq!(
            scene.agents[2].history[..HISTORY_STEPS - 1],
            before.agents[2].history[1..]
        );
        assert_eq!(*scene.agents[2].current(), next);
        let held = scene.agents[0].current();
        let was = before.agents[0].current();
        assert_eq!(
            (held.x, held.y, held.vx, held.valid),
            (was.x, was.y, 0.0, was.valid)
        );
    }

    #[test]
    fn a_window_sends_only_agents_still_observed() {
        let mut scene = scene();
        let gone = scene.agents.len() - 1;
        for state in &mut scene.agents[gone].history {
            *state = AgentState::default();
        }
        scene.focal = vec![gone - 1, 0];
        let sent = observed_only(&scene);
        assert_eq!(sent.agents.len(), scene.agents.len() - 1);
        assert_eq!(
            sent.focal,
            [gone - 1, 0],
            "the same agents, before the one dropped"
        );
        assert!(
            sent.agents
                .iter()
                .all(|a| a.history.iter().any(|s| s.valid))
        );
    }

    fn tick(tick: u32, agents: &[(i32, f64, f64, f32)]) -> pb::TickRequest {
        pb::TickRequest {
            session_id: "s".into(),
            tick,
            agents: agents
                .iter()
                .map(|&(agent_id, x, y, heading)| pb::TickState {
                    agent_id,
                    x,
                    y,
                    heading,
                })
                .collect(),
            ..pb::TickRequest::default()
        }
    }

    #[test]
    fn a_tick_gives_every_caller_agent_once_at_the_next_tick() {
        let limits = SceneLimits::default();
        let window = parked_vehicles(&[7, 8, 9]);
        let parse = |t: &pb::TickRequest| parse_tick(t, 4, (&window, 2), &limits);
        let parsed = parse(&tick(5, &[(8, 11.0, 0.0, 7.0), (7, 10.5, 0.0, 0.1)])).unwrap();
        assert!(parsed.change.is_empty());
        let states = parsed.states;
        assert!((states[0].x - 10.5).abs() < 1e-12 && (states[0].vx - 5.0).abs() < 1e-4);
        assert!((states[1].vx - 10.0).abs() < 1e-4);
        assert!(states[1].heading.abs() <= std::f32::consts::PI, "wrapped");
        let cases: [(pb::TickRequest, &str, &str); 8] = [
            (tick(4, &[]), "tick", "expected 5"),
            (tick(7, &[]), "tick", "got 7"),
            (
                tick(5, &[(7, 10.0, 0.0, 0.0)]),
                "agents",
                "misses caller agent 8",
            ),
            (
                tick(5, &[(9, 10.0, 0.0, 0.0)]),
                "agents[0].agent_id",
                "not driven",
            ),
            (
                tick(5, &[(7, 10.0, 0.0, 0.0), (7, 10.0, 0.0, 0.0)]),
                "agents[1].agent_id",
                "already given (agents[0])",
            ),
            (tick(5, &[(7, f64::NAN, 0.0, 0.0)]), "agents[0].x", "finite"),
            (
                tick(5, &[(7, 10.0, 0.0, f32::INFINITY)]),
                "agents[0].heading",
                "finite",
            ),
            (
                tick(5, &[(7, 30.0, 0.0, 0.0)]),
                "agents[0]",
                "faster than 100 m/s",
            ),
        ];
        for (request, field, problem) in cases {
            let error = parse(&request).unwrap_err();
            assert_eq!(error.field, field, "{error}");
            assert!(error.problem.contains(problem), "{error}");
        }
    }
}

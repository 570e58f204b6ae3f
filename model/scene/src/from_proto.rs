//! Validation of `amp.v1` requests into scene types.
//!
//! Every rule names the field path as the caller wrote it and the limit it broke. Checks on
//! counts run before the elements are read, so an oversized request is refused without walking
//! it. Nothing here panics on any input.

use std::collections::HashMap;

use amp_proto::amp::v1 as pb;

use super::{
    Agent, AgentState, AgentType, HISTORY_STEPS, MAX_FOCAL_AGENTS, Map, Polyline, PolylineType,
    PredictOptions, Scene, SceneError, SceneLimits, wrap_angle,
};

/// Longest map id, in bytes.
const MAX_MAP_ID_BYTES: usize = 128;

/// Validates a whole prediction request.
pub fn parse_request(
    request: &pb::PredictRequest,
    limits: &SceneLimits,
) -> Result<ParsedRequest, SceneError> {
    let scene = request
        .scene
        .as_ref()
        .ok_or_else(|| SceneError::new("scene", "is required"))?;
    let (scene, map_id) = parse_scene(scene, limits, Focal::Predicted)?;
    let focal_ids: Vec<i32> = scene.focal_agents().map(|a| a.id).collect();
    let options = PredictOptions::from_proto(request.options.as_ref(), &focal_ids)?;
    Ok(ParsedRequest {
        scene,
        map_id,
        options,
    })
}

/// A validated prediction request.
#[derive(Clone, Debug, PartialEq)]
pub struct ParsedRequest {
    /// Its scene, with the map it sent (none: an empty one).
    pub scene: Scene,
    /// The stored map it names instead of sending one, for the server to resolve.
    pub map_id: Option<String>,
    /// Its options.
    pub options: PredictOptions,
}

impl Scene {
    /// Validates a scene that carries its map (or none); field paths start with `scene.`. A
    /// scene naming a stored map is refused: only a server holds stored maps, and
    /// [`parse_request`] hands their ids to it.
    pub fn from_proto(scene: &pb::Scene, limits: &SceneLimits) -> Result<Self, SceneError> {
        match parse_scene(scene, limits, Focal::Predicted)? {
            (scene, None) => Ok(scene),
            (_, Some(_)) => Err(SceneError::new(
                "scene.map_id",
                "names a stored map, which only a server resolves: send the map inline",
            )),
        }
    }
}

/// What a scene's `focal_agent_ids` name.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Focal {
    /// The agents to predict: 1 to `max_focal_agents`.
    Predicted,
    /// The agents a rollout simulates: up to `max_simulated_agents`, none meaning every agent
    /// the model can drive.
    Simulated,
}

/// Validates a scene, and the stored map id it names instead of a map.
pub(crate) fn parse_scene(
    scene: &pb::Scene,
    limits: &SceneLimits,
    focal: Focal,
) -> Result<(Scene, Option<String>), SceneError> {
    if scene.scene_id.len() > limits.max_scene_id_bytes {
        return Err(SceneError::new(
            "scene.scene_id",
            format!(
                "at most {} bytes, got {}",
                limits.max_scene_id_bytes,
                scene.scene_id.len()
            ),
        ));
    }
    let (map, map_id) = match &scene.map_source {
        None => (Map::default(), None),
        Some(pb::scene::MapSource::Map(map)) => (parse_map(map, "scene.map", limits)?, None),
        Some(pb::scene::MapSource::MapId(id)) => {
            (Map::default(), Some(parse_map_id(id, "scene.map_id")?))
        }
    };
    let agents = parse_agents(&scene.agents, limits)?;
    let focal = match focal {
        Focal::Predicted => parse_focal(
            &scene.focal_agent_ids,
            &agents,
            limits.max_focal_agents.min(MAX_FOCAL_AGENTS),
        )?,
        Focal::Simulated if scene.focal_agent_ids.is_empty() => {
            drivable(&agents, limits.max_simulated_agents)?
        }
        Focal::Simulated => {
            parse_focal(&scene.focal_agent_ids, &agents, limits.max_simulated_agents)?
        }
    };
    let scene = Scene {
        id: scene.scene_id.clone(),
        agents,
        map,
        focal,
    };
    Ok((scene, map_id))
}

/// Validates a map id: 1 to 128 characters of `[A-Za-z0-9._-]`.
pub fn parse_map_id(id: &str, field: &str) -> Result<String, SceneError> {
    if id.is_empty() || id.len() > MAX_MAP_ID_BYTES {
        return Err(SceneError::new(
            field,
            format!(
                "must be 1 to {MAX_MAP_ID_BYTES} characters, got {}",
                id.len()
            ),
        ));
    }
    if let Some(bad) = id
        .chars()
        .find(|c| !(c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-')))
    {
        return Err(SceneError::new(
            field,
            format!("may hold only [A-Za-z0-9._-], got {bad:?}"),
        ));
    }
    Ok(id.to_owned())
}

/// Validates a map; `field` is its path in the request (`scene.map`, `map`).
pub fn parse_map(map: &pb::Map, field: &str, limits: &SceneLimits) -> Result<Map, SceneError> {
    if map.polylines.len() > limits.max_polylines {
        return Err(SceneError::new(
            format!("{field}.polylines"),
            format!(
                "at most {} polylines, got {}",
                limits.max_polylines,
                map.polylines.len()
            ),
        ));
    }
    let total: usize = map.polylines.iter().map(|p| p.points.len() / 2).sum();
    if total > limits.max_total_points {
        return Err(SceneError::new(
            format!("{field}.polylines"),
            format!(
                "at most {} points in all, got {total}",
                limits.max_total_points
            ),
        ));
    }
    let polylines = map
        .polylines
        .iter()
        .enumerate()
        .map(|(i, p)| parse_polyline(p, &format!("{field}.polylines[{i}]"), limits))
        .collect::<Result<_, _>>()?;
    Ok(Map { polylines })
}

fn parse_polyline(
    polyline: &pb::Polyline,
    field: &str,
    limits: &SceneLimits,
) -> Result<Polyline, SceneError> {
    let kind = PolylineType::from_proto(polyline.r#type).ok_or_else(|| {
        SceneError::new(
            format!("{field}.type"),
            unknown_enum("polyline type", polyline.r#type),
        )
    })?;
    let values = &polyline.points;
    if !values.len().is_multiple_of(2) {
        return Err(SceneError::new(
            format!("{field}.points"),
            format!("must hold x, y pairs, got {} values", values.len()),
        ));
    }
    let count = values.len() / 2;
    if count < 2 {
        return Err(SceneError::new(
            format!("{field}.points"),
            format!("a polyline needs at least 2 points, got {count}"),
        ));
    }
    if count > limits.max_points_per_polyline {
        return Err(SceneError::new(
            format!("{field}.points"),
            format!(
                "at most {} points per polyline, got {count}",
                limits.max_points_per_polyline
            ),
        ));
    }
    let mut points = Vec::with_capacity(count);
    for (i, pair) in values.chunks_exact(2).enumerate() {
        let x = coordinate(pair[0], limits, || format!("{field}.points[{}]", 2 * i))?;
        let y = coordinate(pair[1], limits, || format!("{field}.points[{}]", 2 * i + 1))?;
        points.push([x, y]);
    }
    Ok(Polyline {
        id: polyline.id,
        kind,
        points,
    })
}

fn parse_agents(agents: &[pb::Agent], limits: &SceneLimits) -> Result<Vec<Agent>, SceneError> {
    if agents.len() > limits.max_agents {
        return Err(SceneError::new(
            "scene.agents",
            format!("at most {} agents, got {}", limits.max_agents, agents.len()),
        ));
    }
    let mut first_index: HashMap<i32, usize> = HashMap::with_capacity(agents.len());
    let mut parsed = Vec::with_capacity(agents.len());
    for (i, agent) in agents.iter().enumerate() {
        let field = format!("scene.agents[{i}]");
        if let Some(first) = first_index.insert(agent.id, i) {
            return Err(SceneError::new(
                format!("{field}.id"),
                format!(
                    "duplicate agent id {} (first at scene.agents[{first}])",
                    agent.id
                ),
            ));
        }
        parsed.push(parse_agent(agent, &field, limits)?);
    }
    Ok(parsed)
}

pub(crate) fn parse_agent(
    agent: &pb::Agent,
    field: &str,
    limits: &SceneLimits,
) -> Result<Agent, SceneError> {
    let kind = AgentType::from_proto(agent.r#type).ok_or_else(|| {
        SceneError::new(
            format!("{field}.type"),
            unknown_enum("agent type", agent.r#type),
        )
    })?;
    let length = size(agent.length, limits, || format!("{field}.length"))?;
    let width = size(agent.width, limits, || format!("{field}.width"))?;
    if agent.history.len() != HISTORY_STEPS {
        return Err(SceneError::new(
            format!("{field}.history"),
            format!(
                "expected {HISTORY_STEPS} states (1.1 s at 10 Hz, oldest first), got {}",
                agent.history.len()
            ),
        ));
    }
    let mut history = [AgentState::default(); HISTORY_STEPS];
    for (t, (state, out)) in agent.history.iter().zip(history.iter_mut()).enumerate() {
        if state.valid {
            *out = parse_state(state, &format!("{field}.history[{t}]"), limits)?;
        }
    }
    if !history.iter().any(|s| s.valid) {
        return Err(SceneError::new(
            format!("{field}.history"),
            "no valid state: at least one of the 11 must be valid",
        ));
    }
    Ok(Agent {
        id: agent.id,
        kind,
        length,
        width,
        history,
    })
}

fn parse_state(
    state: &pb::AgentState,
    field: &str,
    limits: &SceneLimits,
) -> Result<AgentState, SceneError> {
    let heading = finite(state.heading, || format!("{field}.heading"))?;
    Ok(AgentState {
        x: coordinate(state.x, limits, || format!("{field}.x"))?,
        y: coordinate(state.y, limits, || format!("{field}.y"))?,
        heading: wrap_angle(heading),
        vx: speed(state.vx, limits, || format!("{field}.vx"))?,
        vy: speed(state.vy, limits, || format!("{field}.vy"))?,
        valid: true,
    })
}

/// Every agent valid now of a type the model drives, in scene order: 1 to `max` of them.
fn drivable(agents: &[Agent], max: usize) -> Result<Vec<usize>, SceneError> {
    let all: Vec<usize> = (0..agents.len())
        .filter(|&a| agents[a].is_drivable())
        .collect();
    if all.is_empty() {
        return Err(SceneError::new(
            "scene.agents",
            "no agent is valid at the current step with a vehicle, pedestrian or cyclist type: \
             nothing to simulate",
        ));
    }
    if all.len() > max {
        return Err(SceneError::new(
            "scene.focal_agent_ids",
            format!(
                "is empty, so every drivable agent would be simulated: {} of them, more than \
                 {max}; name at most {max}",
                all.len()
            ),
        ));
    }
    Ok(all)
}

/// The focal agents `ids` name, 1 to `max` of them.
fn parse_focal(ids: &[i32], agents: &[Agent], max: usize) -> Result<Vec<usize>, SceneError> {
    if ids.is_empty() || ids.len() > max {
        return Err(SceneError::new(
            "scene.focal_agent_ids",
            format!("must name 1 to {max} agents, got {}", ids.len()),
        ));
    }
    drivable_ids(ids, agents, max, "scene.focal_agent_ids")
}

/// The agents `ids` (the list at `field`) name, at most `max` of them, each once, valid at the
/// current step and of a type the model drives: their indices in `agents`.
pub(crate) fn drivable_ids(
    ids: &[i32],
    agents: &[Agent],
    max: usize,
    field: &str,
) -> Result<Vec<usize>, SceneError> {
    if ids.len() > max {
        return Err(SceneError::new(
            field,
            format!("must name at most {max} agents, got {}", ids.len()),
        ));
    }
    let list = field;
    let index: HashMap<i32, usize> = agents.iter().enumerate().map(|(i, a)| (a.id, i)).collect();
    let mut focal: Vec<usize> = Vec::with_capacity(ids.len());
    for (k, id) in ids.iter().enumerate() {
        let field = format!("{list}[{k}]");
        let &i = index
            .get(id)
            .ok_or_else(|| SceneError::new(&field, format!("agent {id} is not in scene.agents")))?;
        if let Some(earlier) = focal.iter().position(|&f| f == i) {
            return Err(SceneError::new(
                &field,
                format!("agent {id} is already named ({list}[{earlier}])"),
            ));
        }
        let agent = &agents[i];
        if !agent.current().valid {
            return Err(SceneError::new(
                &field,
                format!(
                    "agent {id} is not valid at the current step (scene.agents[{i}].history[10].valid is false)"
                ),
            ));
        }
        if !agent.kind.is_predictable() {
            return Err(SceneError::new(
                &field,
                format!("agent {id} is of type AGENT_TYPE_OTHER, which cannot be predicted"),
            ));
        }
        focal.push(i);
    }
    Ok(focal)
}

fn unknown_enum(what: &str, value: i32) -> String {
    if value == 0 {
        format!("{what} is required (0 means unspecified)")
    } else {
        format!("unknown {what} {value}")
    }
}

fn finite(value: f32, field: impl FnOnce() -> String) -> Result<f32, SceneError> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(SceneError::new(
            field(),
            format!("must be finite, got {value}"),
        ))
    }
}

fn coordinate(
    value: f64,
    limits: &SceneLimits,
    field: impl FnOnce() -> String,
) -> Result<f64, SceneError> {
    if !value.is_finite() {
        return Err(SceneError::new(
            field(),
            format!("must be finite, got {value}"),
        ));
    }
    if value.abs() > limits.max_abs_coordinate {
        return Err(SceneError::new(
            field(),
            format!(
                "|value| must be at most {} m, got {value}",
                limits.max_abs_coordinate
            ),
        ));
    }
    Ok(value)
}

fn speed(value: f32, limits: &SceneLimits, field: impl Fn() -> String) -> Result<f32, SceneError> {
    let value = finite(value, &field)?;
    if value.abs() > limits.max_speed {
        return Err(SceneError::new(
            field(),
            format!(
                "|value| must be at most {} m/s, got {value}",
                limits.max_speed
            ),
        ));
    }
    Ok(value)
}

fn size(value: f32, limits: &SceneLimits, field: impl Fn() -> String) -> Result<f32, SceneError> {
    let value = finite(value, &field)?;
    if !(0.0..=limits.max_agent_size).contains(&value) {
        return Err(SceneError::new(
            field(),
            format!("must be in 0..={} m, got {value}", limits.max_agent_size),
        ));
    }
    Ok(value)
}

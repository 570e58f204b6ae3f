//! Agents entering and leaving a session at a tick: a car that drives into the simulator's
//! range, a pedestrian who steps out of a building, a vehicle that parks out of sight. The
//! change is validated whole against the session's window, then applied to it the same way on
//! the server and in a client that keeps the window to reopen a lost session.

use std::collections::HashMap;

use amp_proto::amp::v1 as pb;

use super::{Agent, Scene, SceneError, SceneLimits, from_proto::parse_agent};

/// A validated change of a session's agents at one tick.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RosterChange {
    /// The agents entering, each with whether the caller drives it, in request order.
    pub appeared: Vec<(Agent, bool)>,
    /// The ids of the agents leaving.
    pub left: Vec<i32>,
}

impl RosterChange {
    /// Whether nothing enters or leaves.
    pub fn is_empty(&self) -> bool {
        self.appeared.is_empty() && self.left.is_empty()
    }

    /// Applies it to a session's `window`, whose first `callers` focal agents are the
    /// caller's and the rest the model's: the leaving agents removed, the entering ones added
    /// (the caller's after the caller's, the model's last). Returns how many agents the
    /// caller drives now.
    pub fn apply(&self, window: &mut Scene, callers: usize) -> usize {
        let staying = |id: &i32| !self.left.contains(id);
        let focal: Vec<i32> = window.focal_agents().map(|a| a.id).collect();
        let (old_callers, old_models) = focal.split_at(callers.min(focal.len()));
        // One side's ids after the change: those that stay, then those entering on that side.
        let after = |old: &[i32], caller: bool| -> Vec<i32> {
            let entering = self.appeared.iter().filter(move |(_, c)| *c == caller);
            (old.iter().copied().filter(staying))
                .chain(entering.map(|(a, _)| a.id))
                .collect()
        };
        let (caller_ids, model_ids) = (after(old_callers, true), after(old_models, false));
        window.agents.retain(|a| staying(&a.id));
        window
            .agents
            .extend(self.appeared.iter().map(|(a, _)| a.clone()));
        let index: HashMap<i32, usize> =
            (0..).zip(&window.agents).map(|(i, a)| (a.id, i)).collect();
        window.focal = caller_ids
            .iter()
            .chain(&model_ids)
            .filter_map(|id| index.get(id).copied())
            .collect();
        caller_ids.len()
    }

    /// Validates the agents a tick adds and removes against the session's `window` (its
    /// first `callers` focal agents the caller's): each leaving agent is in the session, once;
    /// each entering one is not among the session's agents now, a vehicle, pedestrian or
    /// cyclist valid now, a well-formed agent within `limits`; afterwards the model still
    /// drives an agent, and the agents and driven agents are within `limits`.
    pub fn parse(
        request: &pb::TickRequest,
        window: &Scene,
        callers: usize,
        limits: &SceneLimits,
    ) -> Result<Self, SceneError> {
        let mut left: Vec<i32> = Vec::with_capacity(request.left_agent_ids.len());
        for (k, &id) in request.left_agent_ids.iter().enumerate() {
            let field = format!("left_agent_ids[{k}]");
            if !window.agents.iter().any(|a| a.id == id) {
                return Err(SceneError::new(
                    field,
                    format!("agent {id} is not in the session"),
                ));
            }
            if let Some(earlier) = left.iter().position(|&l| l == id) {
                return Err(SceneError::new(
                    field,
                    format!("agent {id} is already leaving (left_agent_ids[{earlier}])"),
                ));
            }
            left.push(id);
        }
        // Before any entering agent is read: a request may hold far more than a session can.
        let staying = window.agents.len() - left.len();
        let room = limits.max_agents.saturating_sub(staying);
        if request.appeared.len() > room {
            return Err(SceneError::new(
                "appeared",
                format!(
                    "{} agents entering where {staying} stay make more than {} agents",
                    request.appeared.len(),
                    limits.max_agents
                ),
            ));
        }
        let mut appeared: Vec<(Agent, bool)> = Vec::with_capacity(request.appeared.len());
        for (k, appearing) in request.appeared.iter().enumerate() {
            let (agent, caller_drives) = entering(appearing, k, limits)?;
            let field = format!("appeared[{k}].agent");
            if window.agents.iter().any(|a| a.id == agent.id) {
                return Err(SceneError::new(
                    format!("{field}.id"),
                    format!("agent {} is already in the session", agent.id),
                ));
            }
            if let Some(earlier) = appeared.iter().position(|(a, _)| a.id == agent.id) {
                return Err(SceneError::new(
                    format!("{field}.id"),
                    format!(
                        "agent {} is already appearing (appeared[{earlier}])",
                        agent.id
                    ),
                ));
            }
            if !agent.is_drivable() {
                return Err(SceneError::new(
                    &field,
                    format!(
                        "agent {} must be a vehicle, pedestrian or cyclist valid now (history[10]): \
                         someone drives it from this tick on",
                        agent.id
                    ),
                ));
            }
            appeared.push((agent, caller_drives));
        }
        let change = RosterChange { appeared, left };
        check_driven(&change, window, callers, limits)?;
        Ok(change)
    }

    /// The change of a tick (its `appeared` and `left_agent_ids`) as the server accepts it,
    /// for a client's copy of the window: its
    /// entering agents read under `limits`, nothing checked against the window (the server
    /// did that against its own).
    pub fn accepted(
        appeared: &[pb::AppearingAgent],
        left: &[i32],
        limits: &SceneLimits,
    ) -> Result<Self, SceneError> {
        Ok(RosterChange {
            appeared: (0..)
                .zip(appeared)
                .map(|(k, appearing)| entering(appearing, k, limits))
                .collect::<Result<_, _>>()?,
            left: left.to_vec(),
        })
    }
}

/// Entering agent `k` of a tick, read under `limits`, with whether the caller drives it.
fn entering(
    appearing: &pb::AppearingAgent,
    k: usize,
    limits: &SceneLimits,
) -> Result<(Agent, bool), SceneError> {
    let field = format!("appeared[{k}].agent");
    let agent = appearing
        .agent
        .as_ref()
        .ok_or_else(|| SceneError::new(&field, "is required"))?;
    Ok((parse_agent(agent, &field, limits)?, appearing.caller_drives))
}

/// The session after `change` within `limits`' driven agents, and the model still driving one.
fn check_driven(
    change: &RosterChange,
    window: &Scene,
    callers: usize,
    limits: &SceneLimits,
) -> Result<(), SceneError> {
    let leaving = |agent: &&Agent| change.left.contains(&agent.id);
    let models_left = window
        .focal_agents()
        .skip(callers)
        .filter(|a| !leaving(a))
        .count()
        + change.appeared.iter().filter(|(_, c)| !c).count();
    if models_left == 0 {
        return Err(SceneError::new(
            "left_agent_ids",
            "leaves the model no agent to drive: end the session instead",
        ));
    }
    let driven = window.focal_agents().filter(|a| !leaving(a)).count() + change.appeared.len();
    if driven > limits.max_simulated_agents {
        return Err(SceneError::new(
            "appeared",
            format!(
                "makes {driven} driven agents, more than {}",
                limits.max_simulated_agents
            ),
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic::parked_vehicles;

    /// Agent `id` as a request gives it: a still vehicle valid for its whole 1.1 s.
    fn appearing(id: i32, caller_drives: bool) -> pb::AppearingAgent {
        pb::AppearingAgent {
            agent: parked_vehicles(&[id]).to_proto().agents.pop(),
            caller_drives,
        }
    }

    fn change(appeared: Vec<pb::AppearingAgent>, left: &[i32]) -> pb::TickRequest {
        pb::TickRequest {
            appeared,
            left_agent_ids: left.to_vec(),
            ..pb::TickRequest::default()
        }
    }

    #[test]
    fn entering_agents_join_their_driver_and_leaving_ones_go_everywhere() {
        // 1 and 2 the caller's, 3 and 4 the model's, 5 only seen.
        let mut window = parked_vehicles(&[1, 2, 3, 4, 5]);
        window.focal.truncate(4);
        let limits = SceneLimits::default();
        let request = change(vec![appearing(7, false), appearing(6, true)], &[2, 3, 5]);
        let parsed = RosterChange::parse(&request, &window, 2, &limits).unwrap();
        let callers = parsed.apply(&mut window, 2);
        let ids: Vec<i32> = window.focal_agents().map(|a| a.id).collect();
        assert_eq!((callers, ids), (2, vec![1, 6, 4, 7]));
        let mut all: Vec<i32> = window.agents.iter().map(|a| a.id).collect();
        all.sort_unstable();
        assert_eq!(all, vec![1, 4, 6, 7]);
    }

    #[test]
    fn every_bad_change_is_refused_by_field() {
        let window = parked_vehicles(&[1, 2, 3]);
        let limits = SceneLimits {
            max_agents: 4,
            ..SceneLimits::default()
        };
        let mut pedestrian_later = appearing(8, false);
        if let Some(agent) = &mut pedestrian_later.agent {
            agent.history[10].valid = false;
        }
        let mut bad_type = appearing(8, false);
        if let Some(agent) = &mut bad_type.agent {
            agent.r#type = pb::AgentType::Other as i32;
        }
        let mut nan = appearing(8, false);
        if let Some(agent) = &mut nan.agent {
            agent.history[3].x = f64::NAN;
        }
        let missing = pb::AppearingAgent {
            agent: None,
            caller_drives: false,
        };
        let cases: Vec<(pb::TickRequest, &str, &str)> = vec![
            (
                change(vec![], &[9]),
                "left_agent_ids[0]",
                "not in the session",
            ),
            (
                change(vec![], &[2, 2]),
                "left_agent_ids[1]",
                "already leaving",
            ),
            (
                change(vec![], &[2, 3]),
                "left_agent_ids",
                "no agent to drive",
            ),
            (
                change(vec![appearing(3, false)], &[]),
                "appeared[0].agent.id",
                "already in",
            ),
            (
                change(vec![appearing(8, true), appearing(8, false)], &[2]),
                "appeared[1].agent.id",
                "already appearing (appeared[0])",
            ),
            (
                change(vec![pedestrian_later], &[]),
                "appeared[0].agent",
                "valid now",
            ),
            (
                change(vec![bad_type], &[]),
                "appeared[0].agent",
                "vehicle, pedestrian",
            ),
            (
                change(vec![nan], &[]),
                "appeared[0].agent.history[3].x",
                "finite",
            ),
            (change(vec![missing], &[]), "appeared[0].agent", "required"),
            (
                change((100..2100).map(|id| appearing(id, false)).collect(), &[]),
                "appeared",
                "2000 agents entering",
            ),
            (
                change(vec![appearing(8, false), appearing(9, false)], &[]),
                "appeared",
                "2 agents entering where 3 stay make more than 4 agents",
            ),
        ];
        for (request, field, problem) in cases {
            let error = RosterChange::parse(&request, &window, 1, &limits).unwrap_err();
            assert_eq!(error.field, field, "{error}");
            assert!(error.problem.contains(problem), "{field}: {error}");
        }
    }
}

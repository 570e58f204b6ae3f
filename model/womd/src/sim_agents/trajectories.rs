//! The trajectories the features are measured on: every simulated agent's 11 logged history
//! steps followed by 80 future steps, from one rollout or from the log, rounded to float32 as
//! the official op's tensors hold them.

use std::collections::HashMap;

use crate::{metrics::MetricsError, pb};

/// Index of the current step: the last logged one a rollout starts from.
pub const CURRENT_STEP: usize = 10;
/// Simulated steps after the current one.
pub const FUTURE_STEPS: usize = 80;
/// History and future.
pub(super) const STEPS: usize = CURRENT_STEP + 1 + FUTURE_STEPS;
/// Seconds between two steps.
pub(crate) const STEP_SECONDS: f64 = 0.1;

/// One agent's box at one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct BoxState {
    pub(crate) x: f64,
    pub(crate) y: f64,
    pub(crate) z: f64,
    pub(crate) heading: f64,
    pub(crate) length: f64,
    pub(crate) width: f64,
    pub(crate) height: f64,
    pub(crate) valid: bool,
}

/// One agent over all [`STEPS`].
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct AgentTrack {
    pub(crate) object_type: i32,
    pub(crate) states: Vec<BoxState>,
}

impl AgentTrack {
    /// A logged track as it is.
    pub(crate) fn logged(track: &pb::Track) -> Self {
        Self {
            object_type: track.object_type.unwrap_or(0),
            states: track.states.iter().map(logged_state).collect(),
        }
    }
}

/// Every simulated agent of one rollout (or of the log), the evaluated ones first.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct SceneTracks {
    pub(super) agents: Vec<AgentTrack>,
    pub(super) evaluated: usize,
}

impl SceneTracks {
    /// The evaluated agents: the SDC and the tracks to predict, by ascending id.
    pub(super) fn evaluated(&self) -> &[AgentTrack] {
        &self.agents[..self.evaluated]
    }
}

/// The tracks a rollout simulates: every one valid at the current step, in track order.
pub fn simulated_tracks(scenario: &pb::Scenario) -> Vec<&pb::Track> {
    scenario
        .tracks
        .iter()
        .filter(|t| {
            t.states
                .get(CURRENT_STEP)
                .is_some_and(pb::ObjectState::valid)
        })
        .collect()
}

fn rounded(v: f64) -> f64 {
    f64::from(v as f32)
}

fn logged_state(state: &pb::ObjectState) -> BoxState {
    BoxState {
        x: rounded(state.center_x()),
        y: rounded(state.center_y()),
        z: rounded(state.center_z()),
        heading: f64::from(state.heading()),
        length: f64::from(state.length()),
        width: f64::from(state.width()),
        height: f64::from(state.height()),
        valid: state.valid(),
    }
}

/// A scenario's simulated agents: every track valid at the current step, the evaluated ones
/// (by ascending id) first, then the others in track order.
#[derive(Debug)]
pub(super) struct ScenarioAgents<'a> {
    scenario_id: &'a str,
    tracks: Vec<&'a pb::Track>,
    evaluated: usize,
}

impl<'a> ScenarioAgents<'a> {
    pub(super) fn new(scenario: &'a pb::Scenario) -> Result<Self, MetricsError> {
        let error = |problem: String| MetricsError {
            scenario_id: scenario.scenario_id().to_owned(),
            problem,
        };
        let track_at = |index: i32, field: &str| {
            usize::try_from(index)
                .ok()
                .and_then(|i| scenario.tracks.get(i))
                .ok_or_else(|| {
                    error(format!(
                        "{field} {index} is not a track index (the scenario has {} tracks)",
                        scenario.tracks.len()
                    ))
                })
        };
        let mut evaluated_ids = vec![track_at(scenario.sdc_track_index(), "sdc_track_index")?.id()];
        for required in &scenario.tracks_to_predict {
            evaluated_ids
                .push(track_at(required.track_index(), "tracks_to_predict.track_index")?.id());
        }
        evaluated_ids.sort_unstable();
        evaluated_ids.dedup();
        let simulated = simulated_tracks(scenario);
        if let Some(short) = simulated.iter().find(|t| t.states.len() != STEPS) {
            return Err(error(format!(
                "track {} has {} states; the sim-agents protocol needs {STEPS} (11 history, 80 future)",
                short.id(),
                short.states.len()
            )));
        }
        let mut tracks = Vec::with_capacity(simulated.len());
        for id in &evaluated_ids {
            let track = simulated.iter().find(|t| t.id() == *id).ok_or_else(|| {
                error(format!(
                    "evaluated track {id} is not valid at the current step {CURRENT_STEP}"
                ))
            })?;
            tracks.push(*track);
        }
        tracks.extend(
            simulated
                .iter()
                .filter(|t| !evaluated_ids.contains(&t.id())),
        );
        Ok(Self {
            scenario_id: scenario.scenario_id(),
            tracks,
            evaluated: evaluated_ids.len(),
        })
    }

    /// Ids of the agents a rollout must simulate, in scene order.
    pub(super) fn ids(&self) -> impl Iterator<Item = i32> + '_ {
        self.tracks.iter().map(|t| t.id())
    }

    /// The logged scene: history and future from the log, valid where the log is. Future boxes
    /// keep the current step's size, as the op's do.
    pub(super) fn logged(&self) -> SceneTracks {
        self.scene(|agent, step| {
            let state = &self.tracks[agent].states[step];
            let logged = logged_state(state);
            ([logged.x, logged.y, logged.z, logged.heading], logged.valid)
        })
    }

    /// One rollout's scene: history from the log, the simulated future valid throughout.
    pub(super) fn simulated(
        &self,
        rollout: usize,
        joint: &pb::JointScene,
    ) -> Result<SceneTracks, MetricsError> {
        let error = |problem: String| MetricsError {
            scenario_id: self.scenario_id.to_owned(),
            problem: format!("joint_scenes[{rollout}]: {problem}"),
        };
        let mut by_id: HashMap<i32, usize> = HashMap::new();
        for (i, trajectory) in joint.simulated_trajectories.iter().enumerate() {
            let field = format!("simulated_trajectories[{i}]");
            let id = trajectory.object_id();
            if !self.ids().any(|known| known == id) {
                return Err(error(format!(
                    "{field}.object_id {id} is not an agent valid at the current step"
                )));
            }
            if by_id.insert(id, i).is_some() {
                return Err(error(format!("{field}.object_id {id} is simulated twice")));
            }
            for (name, values) in [
                ("center_x", &trajectory.center_x),
                ("center_y", &trajectory.center_y),
                ("center_z", &trajectory.center_z),
                ("heading", &trajectory.heading),
            ] {
                if values.len() != FUTURE_STEPS {
                    return Err(error(format!(
                        "{field}.{name} has {} values; the protocol needs {FUTURE_STEPS}",
                        values.len()
                    )));
                }
                if let Some(step) = values.iter().position(|v| !v.is_finite()) {
                    return Err(error(format!(
                        "{field}.{name}[{step}] is not a finite number"
                    )));
                }
            }
        }
        if let Some(missing) = self.ids().find(|id| !by_id.contains_key(id)) {
            return Err(error(format!(
                "agent {missing} is valid at the current step but not simulated"
            )));
        }
        let trajectories: Vec<&pb::SimulatedTrajectory> = self
            .ids()
            .map(|id| &joint.simulated_trajectories[by_id[&id]])
            .collect();
        Ok(self.scene(|agent, step| {
            let t = trajectories[agent];
            let k = step - CURRENT_STEP - 1;
            let pose = [t.center_x[k], t.center_y[k], t.center_z[k], t.heading[k]];
            (pose.map(f64::from), true)
        }))
    }

    /// The scene with history from the log and `future(agent, step)`'s poses after it.
    fn scene(&self, future: impl Fn(usize, usize) -> ([f64; 4], bool)) -> SceneTracks {
        let agents = self
            .tracks
            .iter()
            .enumerate()
            .map(|(agent, track)| {
                let current = logged_state(&track.states[CURRENT_STEP]);
                let mut states: Vec<BoxState> = track.states[..=CURRENT_STEP]
                    .iter()
                    .map(logged_state)
                    .collect();
                for step in CURRENT_STEP + 1..STEPS {
                    let ([x, y, z, heading], valid) = future(agent, step);
                    states.push(BoxState {
                        x,
                        y,
                        z,
                        heading,
                        valid,
                        ..current
                    });
                }
                AgentTrack {
                    object_type: track.object_type.unwrap_or(0),
                    states,
                }
            })
            .collect();
        SceneTracks {
            agents,
            evaluated: self.evaluated,
        }
    }
}

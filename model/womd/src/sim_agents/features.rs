//! The features of one scene (one rollout, or the log) that the metrics compare: each
//! evaluated agent over the 80 future steps.

use super::{
    estimators::Series,
    interaction::{self, FAR},
    kinematics::{kinematics, linear_speed},
    road_edge::RoadEdges,
    traffic_lights::TrafficLights,
    trajectories::{CURRENT_STEP, FUTURE_STEPS, SceneTracks},
};

/// The scenario's map, which every scene of it is measured against.
pub(super) struct SceneMap {
    pub(super) road_edges: RoadEdges,
    pub(super) traffic_lights: Option<TrafficLights>,
}

/// One scene's features, per evaluated agent.
pub(super) struct Features {
    /// Mean 3D distance to the logged position over the steps the log is valid.
    pub(super) average_displacement: Vec<f64>,
    pub(super) linear_speed: Series,
    pub(super) linear_acceleration: Series,
    pub(super) angular_speed: Series,
    pub(super) angular_acceleration: Series,
    pub(super) distance_to_nearest_object: Series,
    pub(super) time_to_collision: Series,
    pub(super) distance_to_road_edge: Series,
    pub(super) traffic_light_violation: Vec<[bool; FUTURE_STEPS]>,
}

/// The future part of a whole-trajectory feature.
fn future<T: Copy + Default>(whole: &[T]) -> [T; FUTURE_STEPS] {
    let mut out = [T::default(); FUTURE_STEPS];
    out.copy_from_slice(&whole[CURRENT_STEP + 1..CURRENT_STEP + 1 + FUTURE_STEPS]);
    out
}

fn per_step(mut f: impl FnMut(usize) -> f64) -> [f64; FUTURE_STEPS] {
    std::array::from_fn(|k| f(CURRENT_STEP + 1 + k))
}

impl Features {
    /// Measures `scene`; `logged` is the log's scene of the same agents.
    pub(super) fn of(scene: &SceneTracks, logged: &SceneTracks, map: &SceneMap) -> Self {
        let evaluated = scene.evaluated();
        let kinematic: Vec<[Vec<f64>; 4]> =
            evaluated.iter().map(|a| kinematics(&a.states)).collect();
        let series = |i: usize| kinematic.iter().map(|k| future(&k[i])).collect::<Series>();
        let ground_speeds: Vec<Vec<f64>> = scene
            .agents
            .iter()
            .map(|a| linear_speed(&a.states, false))
            .collect();
        let average_displacement = evaluated
            .iter()
            .zip(logged.evaluated())
            .map(|(sim, log)| {
                let (mut sum, mut count) = (0.0, 0.0);
                for (s, l) in sim.states.iter().zip(&log.states) {
                    if l.valid {
                        sum += ((s.x - l.x).powi(2) + (s.y - l.y).powi(2) + (s.z - l.z).powi(2))
                            .sqrt();
                        count += 1.0;
                    }
                }
                sum / count
            })
            .collect();
        let distance_to_road_edge = evaluated
            .iter()
            .map(|agent| {
                let mut hints = [None; 4];
                per_step(|step| {
                    let state = &agent.states[step];
                    if !state.valid {
                        return -FAR;
                    }
                    let corners = interaction::corners(state, state.length, state.width);
                    let z = state.z - state.height / 2.0;
                    corners
                        .iter()
                        .zip(hints.iter_mut())
                        .map(|(c, hint)| map.road_edges.signed_distance([c[0], c[1], z], hint))
                        .fold(f64::NEG_INFINITY, f64::max)
                })
            })
            .collect();
        Self {
            average_displacement,
            linear_speed: series(0),
            linear_acceleration: series(1),
            angular_speed: series(2),
            angular_acceleration: series(3),
            distance_to_nearest_object: (0..evaluated.len())
                .map(|e| {
                    per_step(|step| interaction::distance_to_nearest_object(&scene.agents, e, step))
                })
                .collect(),
            time_to_collision: (0..evaluated.len())
                .map(|e| {
                    per_step(|step| {
                        interaction::time_to_collision(&scene.agents, &ground_speeds, e, step)
                    })
                })
                .collect(),
            distance_to_road_edge,
            traffic_light_violation: evaluated
                .iter()
                .map(|agent| {
                    map.traffic_lights
                        .as_ref()
                        .map_or([false; FUTURE_STEPS], |lights| {
                            future(&lights.violations(agent))
                        })
                })
                .collect(),
        }
    }
}

//! Cutting a simulation into WOMD scenarios: 9.1 s windows (11 observed and 80 future steps)
//! around an ego vehicle, the tracks near it, up to 8 tracks to predict and the map around it.
//!
//! Tracks to predict favour what makes prediction hard: turning vehicles and cyclists first,
//! then anything that moves, and at most two that stand still. Where two of the candidates
//! interact ([`pairs`]), the strongest pair is the scenario's `objects_of_interest` and both are
//! among its tracks to predict, as in WOMD's interactive split.

use std::collections::HashMap;

use super::{
    demand::class_of,
    fcd::{FcdState, Timeline},
    map::{MapElement, crop},
    pairs,
};
use amp_scene::MAX_FOCAL_AGENTS;
use amp_support::seeded::{hash_text, mix};
use amp_womd::pb;

/// Steps of one scenario.
pub const WINDOW_STEPS: usize = 91;
/// Index of the current step.
pub const CURRENT_INDEX: usize = 10;

/// How scenes are cut.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cutting {
    /// First window start, in steps (lets traffic build up).
    pub warmup_steps: usize,
    /// Steps between window starts.
    pub stride_steps: usize,
    /// Egos (scenes) per window, at least `ego_spacing` apart.
    pub egos_per_window: usize,
    /// Metres between two egos of one window.
    pub ego_spacing: f64,
    /// Objects that come this close to the ego are tracks, metres.
    pub track_radius: f64,
    /// Tracks to predict are this close to the ego now, metres.
    pub predict_radius: f64,
    /// Map features are cropped to this radius, metres.
    pub map_radius: f64,
    /// At most this many tracks per scene (nearest kept).
    pub max_tracks: usize,
}

impl Default for Cutting {
    /// The cut of the shipped data: 30 s warm-up, a window every 3 s around two egos 60 m
    /// apart, tracks within 60 m, targets within 40 m, map within 80 m, at most 96 tracks.
    fn default() -> Self {
        Self {
            warmup_steps: 300,
            stride_steps: 30,
            egos_per_window: 2,
            ego_spacing: 60.0,
            track_radius: 60.0,
            predict_radius: 40.0,
            map_radius: 80.0,
            max_tracks: 96,
        }
    }
}

/// An object of the simulation with its states as a dense array over steps.
struct Object<'a> {
    key: &'a str,
    object_type: pb::track::ObjectType,
    length: f64,
    width: f64,
    timeline: &'a Timeline,
}

impl Object<'_> {
    fn at(&self, step: usize) -> Option<&FcdState> {
        self.timeline.states.get(&step)
    }
}

/// Cuts every window of a simulation of `steps` steps; ids start with `prefix`.
pub fn cut_scenes(
    timelines: &HashMap<String, Timeline>,
    steps: usize,
    map: &[MapElement],
    cutting: &Cutting,
    prefix: &str,
    seed: u64,
) -> Vec<pb::Scenario> {
    let mut keys: Vec<&String> = timelines.keys().collect();
    keys.sort();
    let objects: Vec<Object<'_>> = keys
        .into_iter()
        .filter_map(|key| {
            let timeline = &timelines[key];
            let class = class_of(&timeline.class)?;
            Some(Object {
                key,
                object_type: class.object_type,
                length: class.length,
                width: class.width,
                timeline,
            })
        })
        .collect();
    let mut scenarios = Vec::new();
    let mut start = cutting.warmup_steps;
    let mut window = 0usize;
    while start + WINDOW_STEPS <= steps {
        let now = start + CURRENT_INDEX;
        let mut egos: Vec<(u64, usize)> = objects
            .iter()
            .enumerate()
            .filter(|(_, o)| o.object_type == pb::track::ObjectType::TypeVehicle)
            .filter(|(_, o)| (start..start + WINDOW_STEPS).all(|s| o.at(s).is_some()))
            .map(|(i, o)| (mix(seed ^ window as u64 ^ hash_text(o.key)), i))
            .collect();
        egos.sort_unstable();
        let mut chosen: Vec<[f64; 2]> = Vec::new();
        for (_, ego) in egos {
            if chosen.len() >= cutting.egos_per_window {
                break;
            }
            let Some(e) = objects[ego].at(now) else {
                continue;
            };
            let centre = [e.x, e.y];
            if chosen
                .iter()
                .any(|c| (c[0] - centre[0]).hypot(c[1] - centre[1]) < cutting.ego_spacing)
            {
                continue;
            }
            let id = format!("{prefix}-{window:04}-{}", chosen.len());
            if let Some(s) = scenario(&objects, ego, start, centre, map, cutting, &id, seed) {
                scenarios.push(s);
                chosen.push(centre);
            }
        }
        start += cutting.stride_steps;
        window += 1;
    }
    scenarios
}

#[allow(clippy::too_many_arguments)]
fn scenario(
    objects: &[Object<'_>],
    ego: usize,
    start: usize,
    centre: [f64; 2],
    map: &[MapElement],
    cutting: &Cutting,
    id: &str,
    seed: u64,
) -> Option<pb::Scenario> {
    let distance = |s: &FcdState| (s.x - centre[0]).hypot(s.y - centre[1]);
    let mut near: Vec<(f64, usize)> = objects
        .iter()
        .enumerate()
        .filter_map(|(i, o)| {
            let closest = (start..start + WINDOW_STEPS)
                .filter_map(|s| o.at(s).map(distance))
                .fold(f64::INFINITY, f64::min);
            (closest <= cutting.track_radius || i == ego)
                .then_some((if i == ego { -1.0 } else { closest }, i))
        })
        .collect();
    near.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    near.truncate(cutting.max_tracks);
    let tracks: Vec<pb::Track> = near
        .iter()
        .enumerate()
        .map(|(t, &(_, i))| track(&objects[i], t as i32, start))
        .collect();

    let now = start + CURRENT_INDEX;
    let mut candidates: Vec<(u8, u64, usize)> = near
        .iter()
        .enumerate()
        .filter_map(|(t, &(_, i))| {
            let o = &objects[i];
            let current = o.at(now)?;
            if distance(current) > cutting.predict_radius
                || (now + 1..start + WINDOW_STEPS).any(|s| o.at(s).is_none())
                || (start..now).all(|s| o.at(s).is_none())
            {
                return None;
            }
            let end = o.at(start + WINDOW_STEPS - 1)?;
            let moved = (end.x - current.x).hypot(end.y - current.y);
            let turn = amp_scene::wrap_angle((end.heading - current.heading) as f32).abs();
            let rank = match (o.object_type, moved > 3.0, turn > 0.5) {
                (pb::track::ObjectType::TypePedestrian, true, _) => 2,
                (_, true, true) => 3,
                (_, true, false) => 2,
                _ => 0,
            };
            Some((rank, mix(seed ^ hash_text(o.key) ^ start as u64), t))
        })
        .collect();
    candidates.sort_by(|a, b| b.0.cmp(&a.0).then(a.1.cmp(&b.1)));
    let candidate_tracks: Vec<usize> = candidates.iter().map(|c| c.2).collect();
    let mut still = 0;
    let mut predict = Vec::new();
    for (rank, _, t) in candidates {
        if predict.len() >= MAX_FOCAL_AGENTS {
            break;
        }
        if rank == 0 {
            if still >= 2 {
                continue;
            }
            still += 1;
        }
        predict.push(t);
    }
    if predict.is_empty() {
        return None;
    }
    let mut scenario = pb::Scenario {
        scenario_id: Some(id.to_owned()),
        timestamps_seconds: (0..WINDOW_STEPS).map(|s| s as f64 * 0.1).collect(),
        current_time_index: Some(CURRENT_INDEX as i32),
        tracks,
        dynamic_map_states: Vec::new(),
        map_features: crop(map, centre, cutting.map_radius),
        sdc_track_index: Some(0),
        objects_of_interest: Vec::new(),
        tracks_to_predict: Vec::new(),
    };
    if let Some(pair) = pairs::interacting_pair(&scenario, &candidate_tracks) {
        let pair = pair.tracks();
        for t in pair {
            if predict.contains(&t) {
                continue;
            }
            if predict.len() >= MAX_FOCAL_AGENTS
                && let Some(last) = predict.iter().rposition(|p| !pair.contains(p))
            {
                predict.remove(last);
            }
            predict.push(t);
        }
        scenario.objects_of_interest = pair.iter().map(|&t| scenario.tracks[t].id()).collect();
    }
    scenario.tracks_to_predict = predict
        .into_iter()
        .map(|t| pb::RequiredPrediction {
            track_index: Some(t as i32),
            difficulty: Some(pb::required_prediction::DifficultyLevel::Level1 as i32),
        })
        .collect();
    Some(scenario)
}

fn track(object: &Object<'_>, id: i32, start: usize) -> pb::Track {
    let states = (start..start + WINDOW_STEPS)
        .map(|s| match object.at(s) {
            Some(state) => pb::ObjectState {
                center_x: Some(state.x),
                center_y: Some(state.y),
                center_z: Some(0.0),
                length: Some(object.length as f32),
                width: Some(object.width as f32),
                height: Some(1.5),
                heading: Some(amp_scene::wrap_angle(state.heading as f32)),
                velocity_x: Some((state.speed * state.heading.cos()) as f32),
                velocity_y: Some((state.speed * state.heading.sin()) as f32),
                valid: Some(true),
            },
            None => pb::ObjectState {
                length: Some(object.length as f32),
                width: Some(object.width as f32),
                valid: Some(false),
                ..Default::default()
            },
        })
        .collect();
    pb::Track {
        id: Some(id),
        object_type: Some(object.object_type as i32),
        states,
    }
}

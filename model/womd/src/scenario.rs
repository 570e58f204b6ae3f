//! WOMD `Scenario` protos: decoding them, and turning one into the scene the model predicts.
//!
//! The scene is the scenario as seen at `current_time_index`: every track observed at least once
//! in the 11 steps up to it becomes an agent, the tracks to predict become the focal agents, and
//! every map feature becomes one or more polylines of at most 20 points. Traffic-signal states
//! are not part of the scene (the model does not read them).

use std::{collections::HashMap, path::Path};

use prost::Message;

use super::{WomdError, pb, tfrecord::TfRecordReader};
use amp_scene::{
    Agent, AgentState, AgentType, CURRENT_STEP, HISTORY_STEPS, Map, Polyline, PolylineChunking,
    PolylineType, Scene, chunk_polyline, close_polygon, wrap_angle,
};

/// Half the length of the segment that stands for a stop sign, metres.
const STOP_SIGN_HALF_LENGTH: f64 = 0.5;

/// Decodes one `Scenario`; `file` and `offset` say where its bytes came from, for errors.
pub fn decode_scenario(bytes: &[u8], file: &str, offset: u64) -> Result<pb::Scenario, WomdError> {
    pb::Scenario::decode(bytes).map_err(|source| WomdError::Decode {
        file: file.to_owned(),
        offset,
        message: "waymo.open_dataset.Scenario",
        source,
    })
}

/// Reads every scenario of a TFRecord file, checksums verified.
pub fn read_scenarios(path: &Path) -> Result<Vec<pb::Scenario>, WomdError> {
    let name = path.display().to_string();
    scenarios_in(TfRecordReader::open(path)?, &name).collect()
}

/// The scenarios of `records` (a file called `name`, for errors), one by one.
pub fn scenarios_in<R: std::io::Read>(
    records: TfRecordReader<R>,
    name: &str,
) -> impl Iterator<Item = Result<pb::Scenario, WomdError>> {
    records.map(move |record| record.and_then(|r| decode_scenario(&r.data, name, r.offset)))
}

/// The tracks to predict, in `tracks_to_predict` order (indices outside the tracks skipped).
pub fn tracks_to_predict(scenario: &pb::Scenario) -> impl Iterator<Item = &pb::Track> {
    scenario.tracks_to_predict.iter().filter_map(|r| {
        usize::try_from(r.track_index())
            .ok()
            .and_then(|i| scenario.tracks.get(i))
    })
}

/// The scene of a scenario at its current time index. A NaN or an infinity in a valid state
/// or in a map point of the scene is an error naming it: a file is not validated against the
/// API's bounds, but nothing non-finite may reach the network.
pub fn scenario_to_scene(
    scenario: &pb::Scenario,
    chunking: &PolylineChunking,
) -> Result<Scene, WomdError> {
    let fail = |problem: String| WomdError::Scenario {
        scenario_id: scenario.scenario_id().to_owned(),
        problem,
    };
    let current = usize::try_from(scenario.current_time_index())
        .ok()
        .filter(|&c| c >= CURRENT_STEP)
        .ok_or_else(|| {
            fail(format!(
                "current_time_index must be at least {CURRENT_STEP}, got {}",
                scenario.current_time_index()
            ))
        })?;

    let mut agents = Vec::new();
    let mut agent_of_track = HashMap::new();
    let first = current + 1 - HISTORY_STEPS;
    for (index, track) in scenario.tracks.iter().enumerate() {
        let window = track.states.get(first..=current).ok_or_else(|| {
            fail(format!(
                "tracks[{index}] has {} states, current_time_index is {current}",
                track.states.len()
            ))
        })?;
        if let Some(agent) = track_to_agent(track, window).map_err(|(step, field)| {
            fail(format!(
                "tracks[{index}].states[{}].{field} is not a finite number",
                first + step
            ))
        })? {
            agent_of_track.insert(index, agents.len());
            agents.push(agent);
        }
    }

    let mut focal = Vec::with_capacity(scenario.tracks_to_predict.len());
    for (k, required) in scenario.tracks_to_predict.iter().enumerate() {
        let track = required.track_index();
        let agent = usize::try_from(track)
            .ok()
            .and_then(|t| agent_of_track.get(&t))
            .copied()
            .filter(|&a| agents[a].is_drivable())
            .ok_or_else(|| {
                fail(format!(
                    "tracks_to_predict[{k}] names track index {track}, which is not a vehicle, \
                     pedestrian or cyclist valid at the current step"
                ))
            })?;
        focal.push(agent);
    }

    let map = map_from_features(&scenario.map_features, chunking);
    if let Some(polyline) = map
        .polylines
        .iter()
        .find(|p| p.points.iter().flatten().any(|v| !v.is_finite()))
    {
        return Err(fail(format!(
            "map feature {} has a point that is not a finite number",
            polyline.id
        )));
    }
    Ok(Scene {
        id: scenario.scenario_id().to_owned(),
        agents,
        map,
        focal,
    })
}

/// The agent of a track, or `None` if it was never observed in the history window; `Err` names
/// the window's step and the field of a valid state that is not finite (NaN would reach every
/// token of the scene through attention).
fn track_to_agent(
    track: &pb::Track,
    window: &[pb::ObjectState],
) -> Result<Option<Agent>, (usize, &'static str)> {
    let Some(latest) = window.iter().rev().find(|s| s.valid()) else {
        return Ok(None);
    };
    let kind = match track.object_type() {
        pb::track::ObjectType::TypeVehicle => AgentType::Vehicle,
        pb::track::ObjectType::TypePedestrian => AgentType::Pedestrian,
        pb::track::ObjectType::TypeCyclist => AgentType::Cyclist,
        pb::track::ObjectType::TypeOther | pb::track::ObjectType::TypeUnset => AgentType::Other,
    };
    let mut history = [AgentState::default(); HISTORY_STEPS];
    for (step, (state, out)) in window.iter().zip(&mut history).enumerate() {
        if !state.valid() {
            continue;
        }
        let fields = [
            ("center_x", state.center_x()),
            ("center_y", state.center_y()),
            ("heading", f64::from(state.heading())),
            ("velocity_x", f64::from(state.velocity_x())),
            ("velocity_y", f64::from(state.velocity_y())),
            ("length", f64::from(state.length())),
            ("width", f64::from(state.width())),
        ];
        if let Some((field, _)) = fields.iter().find(|(_, v)| !v.is_finite()) {
            return Err((step, field));
        }
        *out = AgentState {
            x: state.center_x(),
            y: state.center_y(),
            heading: wrap_angle(state.heading()),
            vx: state.velocity_x(),
            vy: state.velocity_y(),
            valid: true,
        };
    }
    Ok(Some(Agent {
        id: track.id(),
        kind,
        length: latest.length(),
        width: latest.width(),
        history,
    }))
}

/// WOMD map features as a scene map: lanes, lines and edges chunked into polylines, polygons
/// closed, stop signs as short segments along the lanes they control.
pub fn map_from_features(features: &[pb::MapFeature], chunking: &PolylineChunking) -> Map {
    use pb::map_feature::FeatureData;
    let lanes: HashMap<i64, &pb::LaneCenter> = features
        .iter()
        .filter_map(|f| match &f.feature_data {
            Some(FeatureData::Lane(lane)) => Some((f.id(), lane)),
            _ => None,
        })
        .collect();
    let mut polylines = Vec::new();
    for feature in features {
        let Some(data) = &feature.feature_data else {
            continue;
        };
        let (kind, points) = match data {
            FeatureData::Lane(lane) => (lane_type(lane.r#type()), open_line(&lane.polyline)),
            FeatureData::RoadLine(line) => {
                (road_line_type(line.r#type()), open_line(&line.polyline))
            }
            FeatureData::RoadEdge(edge) => {
                (road_edge_type(edge.r#type()), open_line(&edge.polyline))
            }
            FeatureData::StopSign(sign) => {
                (PolylineType::StopSign, stop_sign_segment(sign, &lanes))
            }
            FeatureData::Crosswalk(area) => (PolylineType::Crosswalk, polygon(&area.polygon)),
            FeatureData::SpeedBump(area) => (PolylineType::SpeedBump, polygon(&area.polygon)),
            FeatureData::Driveway(area) => (PolylineType::Driveway, polygon(&area.polygon)),
        };
        let chunking = match data {
            FeatureData::Crosswalk(_) | FeatureData::SpeedBump(_) | FeatureData::Driveway(_) => {
                // A polygon's edges are legitimately long: never split one at its corners.
                PolylineChunking {
                    max_gap: f64::INFINITY,
                    ..*chunking
                }
            }
            _ => *chunking,
        };
        polylines.extend(
            chunk_polyline(&points, &chunking)
                .into_iter()
                .map(|points| Polyline {
                    id: feature.id(),
                    kind,
                    points,
                }),
        );
    }
    Map { polylines }
}

fn xy(points: &[pb::MapPoint]) -> impl Iterator<Item = [f64; 2]> + '_ {
    points.iter().map(|p| [p.x(), p.y()])
}

fn open_line(points: &[pb::MapPoint]) -> Vec<[f64; 2]> {
    xy(points).collect()
}

fn polygon(points: &[pb::MapPoint]) -> Vec<[f64; 2]> {
    close_polygon(&open_line(points))
}

/// A stop sign as a short segment through its position, along the nearest segment of the
/// first lane it controls (so the model sees which way the traffic it stops is going), or
/// along +x when it controls no known lane.
fn stop_sign_segment(sign: &pb::StopSign, lanes: &HashMap<i64, &pb::LaneCenter>) -> Vec<[f64; 2]> {
    let Some(position) = &sign.position else {
        return Vec::new();
    };
    let (px, py) = (position.x(), position.y());
    let direction = sign
        .lane
        .iter()
        .find_map(|id| lanes.get(id))
        .and_then(|lane| {
            lane.polyline
                .windows(2)
                .map(|w| {
                    let (mx, my) = ((w[0].x() + w[1].x()) / 2.0, (w[0].y() + w[1].y()) / 2.0);
                    (
                        (mx - px).hypot(my - py),
                        w[1].x() - w[0].x(),
                        w[1].y() - w[0].y(),
                    )
                })
                .filter(|&(_, dx, dy)| dx.hypot(dy) > 0.0)
                .min_by(|a, b| a.0.total_cmp(&b.0))
                .map(|(_, dx, dy)| (dx / dx.hypot(dy), dy / dx.hypot(dy)))
        })
        .unwrap_or((1.0, 0.0));
    let (dx, dy) = (
        direction.0 * STOP_SIGN_HALF_LENGTH,
        direction.1 * STOP_SIGN_HALF_LENGTH,
    );
    vec![[px - dx, py - dy], [px + dx, py + dy]]
}

fn lane_type(kind: pb::lane_center::LaneType) -> PolylineType {
    use pb::lane_center::LaneType;
    match kind {
        LaneType::TypeUndefined => PolylineType::LaneUndefined,
        LaneType::TypeFreeway => PolylineType::LaneFreeway,
        LaneType::TypeSurfaceStreet => PolylineType::LaneSurfaceStreet,
        LaneType::TypeBikeLane => PolylineType::LaneBike,
    }
}

fn road_line_type(kind: pb::road_line::RoadLineType) -> PolylineType {
    use pb::road_line::RoadLineType;
    match kind {
        RoadLineType::TypeUnknown => PolylineType::RoadLineUnknown,
        RoadLineType::TypeBrokenSingleWhite => PolylineType::RoadLineBrokenSingleWhite,
        RoadLineType::TypeSolidSingleWhite => PolylineType::RoadLineSolidSingleWhite,
        RoadLineType::TypeSolidDoubleWhite => PolylineType::RoadLineSolidDoubleWhite,
        RoadLineType::TypeBrokenSingleYellow => PolylineType::RoadLineBrokenSingleYellow,
        RoadLineType::TypeBrokenDoubleYellow => PolylineType::RoadLineBrokenDoubleYellow,
        RoadLineType::TypeSolidSingleYellow => PolylineType::RoadLineSolidSingleYellow,
        RoadLineType::TypeSolidDoubleYellow => PolylineType::RoadLineSolidDoubleYellow,
        RoadLineType::TypePassingDoubleYellow => PolylineType::RoadLinePassingDoubleYellow,
    }
}

fn road_edge_type(kind: pb::road_edge::RoadEdgeType) -> PolylineType {
    use pb::road_edge::RoadEdgeType;
    match kind {
        RoadEdgeType::TypeUnknown => PolylineType::RoadEdgeUnknown,
        RoadEdgeType::TypeRoadEdgeBoundary => PolylineType::RoadEdgeBoundary,
        RoadEdgeType::TypeRoadEdgeMedian => PolylineType::RoadEdgeMedian,
    }
}

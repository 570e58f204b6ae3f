//! Red-light violations: an agent on a surface-street lane whose signal says stop, crossing the
//! signal's stop point from one step to the next.
//!
//! The agent's lane at each step is the lane of the segment nearest to it. The official op
//! measures that nearness as `|p - a + (b - a) t|` (the clipped foot mirrored behind the
//! segment's start) over polylines padded with zeros to the longest one, where the segment
//! from a lane's last point to the padding counts; both are reproduced here, as the
//! challenge's numbers depend on them.

use std::collections::BTreeSet;

use crate::{metrics::MetricsError, pb};

use super::trajectories::AgentTrack;

type Point = [f64; 2];

/// Segments per bounding box of the search.
const CHUNK: usize = 8;

/// Surface-street lanes as the op tensorises them.
#[derive(Debug, Clone)]
struct Lanes {
    ids: Vec<i32>,
    /// Each lane's points, padded with the origin to the longest lane's length.
    points: Vec<Vec<Point>>,
    /// Each lane's counted segments (those whose start point is real), in runs with the
    /// bounding box of the points the op's measure reaches: `a - (b - a) t`, t in [0, 1].
    chunks: Vec<Vec<(std::ops::Range<usize>, Point, Point)>>,
}

/// The op's measure from `q` to segment `a`-`b`, squared.
fn mirrored_distance2(q: Point, a: Point, b: Point) -> f64 {
    let to_point = [q[0] - a[0], q[1] - a[1]];
    let to_end = [b[0] - a[0], b[1] - a[1]];
    let length2 = to_end[0] * to_end[0] + to_end[1] * to_end[1];
    let dot = to_point[0] * to_end[0] + to_point[1] * to_end[1];
    let t = if length2 == 0.0 { 0.0 } else { dot / length2 }.clamp(0.0, 1.0);
    (to_point[0] + to_end[0] * t).powi(2) + (to_point[1] + to_end[1] * t).powi(2)
}

impl Lanes {
    fn new(ids: Vec<i32>, lines: Vec<Vec<Point>>) -> Self {
        let longest = lines.iter().map(Vec::len).max().unwrap_or(0);
        let chunks = lines
            .iter()
            .map(|line| {
                let counted = line.len().min(longest - 1);
                (0..counted)
                    .step_by(CHUNK)
                    .map(|first| {
                        let segments = first..(first + CHUNK).min(counted);
                        let reach: Vec<Point> = segments
                            .clone()
                            .flat_map(|j| {
                                let (a, b) =
                                    (line[j], line.get(j + 1).copied().unwrap_or([0.0, 0.0]));
                                [a, [2.0 * a[0] - b[0], 2.0 * a[1] - b[1]]]
                            })
                            .collect();
                        let bound = |pick: fn(f64, f64) -> f64| {
                            [0, 1].map(|k| reach.iter().map(|p| p[k]).fold(reach[0][k], pick))
                        };
                        (segments, bound(f64::min), bound(f64::max))
                    })
                    .collect()
            })
            .collect();
        let points = lines
            .into_iter()
            .map(|mut line| {
                line.resize(longest, [0.0, 0.0]);
                line
            })
            .collect();
        Self {
            ids,
            points,
            chunks,
        }
    }

    /// Index of the lane and segment nearest to `q` by the op's measure, among `lanes` (the
    /// first on ties). `hint`, a lane and segment near `q`, only bounds the search.
    fn nearest(
        &self,
        lanes: impl Iterator<Item = usize>,
        q: Point,
        hint: Option<(usize, usize)>,
    ) -> (usize, usize) {
        let segment = |lane: usize, j: usize| (self.points[lane][j], self.points[lane][j + 1]);
        let mut bound = hint.map_or(f64::INFINITY, |(lane, j)| {
            let (a, b) = segment(lane, j);
            mirrored_distance2(q, a, b)
        });
        let mut best: Option<(f64, usize, usize)> = None;
        for lane in lanes {
            for (segments, low, high) in &self.chunks[lane] {
                let gap = |k: usize| (low[k] - q[k]).max(q[k] - high[k]).max(0.0);
                if gap(0).powi(2) + gap(1).powi(2) > bound {
                    continue;
                }
                for j in segments.clone() {
                    let (a, b) = segment(lane, j);
                    let distance2 = mirrored_distance2(q, a, b);
                    if best.is_none_or(|(d, ..)| distance2 < d) {
                        best = Some((distance2, lane, j));
                        bound = bound.min(distance2);
                    }
                }
            }
        }
        best.map_or((0, 0), |(_, lane, j)| (lane, j))
    }
}

/// One signalled lane at one step.
#[derive(Debug, Clone, Copy)]
struct Signal {
    lane_id: i32,
    /// Red: `LANE_STATE_STOP` or `LANE_STATE_ARROW_STOP`.
    stop: bool,
    /// Index of the signalled lane among the surface-street lanes, if it is one.
    lane: Option<usize>,
    /// The segment of that lane nearest the stop point, and the stop point's position along it.
    segment: (Point, Point),
    stop_along: f64,
}

impl Signal {
    /// Position of `q` along the stop point's segment (0 at its start, 1 at its end).
    fn along(&self, q: Point) -> f64 {
        let (a, b) = self.segment;
        let to_end = [b[0] - a[0], b[1] - a[1]];
        let length2 = to_end[0] * to_end[0] + to_end[1] * to_end[1];
        let dot = (q[0] - a[0]) * to_end[0] + (q[1] - a[1]) * to_end[1];
        if length2 == 0.0 { 0.0 } else { dot / length2 }
    }
}

/// The signals of one scenario at each step, and its lanes.
#[derive(Debug, Clone)]
pub(super) struct TrafficLights {
    lanes: Lanes,
    /// `signals[step][k]`: every lane any step signals, at every step (unknown when absent).
    signals: Vec<Vec<Signal>>,
}

const ARROW_STOP: i32 = pb::traffic_signal_lane_state::State::LaneStateArrowStop as i32;
const STOP: i32 = pb::traffic_signal_lane_state::State::LaneStateStop as i32;

impl TrafficLights {
    /// `None` when the scenario has no surface-street lane or no signal states: then nobody
    /// can run a light. `steps` is the trajectories' length, which the states must match.
    pub(super) fn of(scenario: &pb::Scenario, steps: usize) -> Result<Option<Self>, MetricsError> {
        use pb::map_feature::FeatureData;
        let mut ids = Vec::new();
        let mut lines = Vec::new();
        for feature in &scenario.map_features {
            if let Some(FeatureData::Lane(lane)) = &feature.feature_data
                && lane.r#type() == pb::lane_center::LaneType::TypeSurfaceStreet
                && lane.polyline.len() >= 2
            {
                ids.push(feature.id() as i32);
                lines.push(
                    lane.polyline
                        .iter()
                        .map(|p| [p.x(), p.y()].map(|v| f64::from(v as f32)))
                        .collect::<Vec<Point>>(),
                );
            }
        }
        if lines.is_empty() || scenario.dynamic_map_states.is_empty() {
            return Ok(None);
        }
        if scenario.dynamic_map_states.len() != steps {
            return Err(MetricsError {
                scenario_id: scenario.scenario_id().to_owned(),
                problem: format!(
                    "dynamic_map_states has {} steps; the tracks have {steps}",
                    scenario.dynamic_map_states.len()
                ),
            });
        }
        let lanes = Lanes::new(ids, lines);
        let signalled: BTreeSet<i32> = scenario
            .dynamic_map_states
            .iter()
            .flat_map(|s| s.lane_states.iter().map(|l| l.lane() as i32))
            .collect();
        let signals = scenario
            .dynamic_map_states
            .iter()
            .map(|state| {
                signalled
                    .iter()
                    .map(|&lane_id| {
                        let here = state
                            .lane_states
                            .iter()
                            .find(|l| l.lane() as i32 == lane_id);
                        let stop =
                            here.is_some_and(|l| matches!(l.state.unwrap_or(0), ARROW_STOP | STOP));
                        let stop_point = here
                            .and_then(|l| l.stop_point.as_ref())
                            .map_or([0.0, 0.0], |p| [p.x(), p.y()].map(|v| f64::from(v as f32)));
                        let lane = lanes.ids.iter().position(|&id| id == lane_id);
                        let (_, j) =
                            lanes.nearest(std::iter::once(lane.unwrap_or(0)), stop_point, None);
                        let line = &lanes.points[lane.unwrap_or(0)];
                        let mut signal = Signal {
                            lane_id,
                            stop,
                            lane,
                            segment: (line[j], line[j + 1]),
                            stop_along: 0.0,
                        };
                        signal.stop_along = signal.along(stop_point);
                        signal
                    })
                    .collect()
            })
            .collect();
        Ok(Some(Self { lanes, signals }))
    }

    /// Whether `agent` runs a red light at each step.
    pub(super) fn violations(&self, agent: &AgentTrack) -> Vec<bool> {
        let positions: Vec<Point> = agent.states.iter().map(|s| [s.x, s.y]).collect();
        // The agent's lane is looked up only where it crosses a red light's stop point: the
        // nearest-segment search is the expensive part, and most steps cross nothing.
        let mut hint = None;
        let mut lane_at = |q: Point| {
            let nearest = self.lanes.nearest(0..self.lanes.ids.len(), q, hint);
            hint = Some(nearest);
            self.lanes.ids[nearest.0]
        };
        (0..positions.len())
            .map(|step| {
                if step == 0 || !agent.states[step].valid {
                    return false;
                }
                let crossed: Vec<i32> = self.signals[step]
                    .iter()
                    .zip(&self.signals[step - 1])
                    .filter(|(now, before)| {
                        now.stop
                            && now.lane.is_some()
                            && before.along(positions[step - 1]) < before.stop_along
                            && now.along(positions[step]) > now.stop_along
                    })
                    .map(|(now, _)| now.lane_id)
                    .collect();
                !crossed.is_empty() && crossed.contains(&lane_at(positions[step]))
            })
            .collect()
    }
}

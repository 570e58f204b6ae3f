//! Signed distance from a point to the road edge: negative on the road, positive off it.
//!
//! Road edges are polylines with the road on their left. A point is paired with the segment
//! nearest to it in 3D, heights weighted three times (so an overpass's edges are not picked),
//! and its sign comes from the side of that segment it lies on; past a segment's end the sign
//! of the neighbouring segment decides, by whether the corner between them is convex.

use crate::pb;

/// Weight of height differences when pairing a point with a segment.
const Z_STRETCH: f64 = 3.0;
/// A polyline whose ends lie closer than 1 m (squared: 1 m²) is a closed loop.
const CYCLE_TOLERANCE_M2: f64 = 1.0;

type Point3 = [f64; 3];

/// Segments per bounding box of the search.
const CHUNK: usize = 8;

/// The bounding box of a run of segments, to skip it when it cannot hold the nearest.
#[derive(Debug, Clone)]
struct Chunk {
    segments: std::ops::Range<usize>,
    low: Point3,
    high: Point3,
}

impl Chunk {
    /// A lower bound of the stretched distance from `q` to any of the chunk's segments: their
    /// nearest points lie in the box.
    fn lower_bound2(&self, q: Point3) -> f64 {
        let gap = |k: usize| (self.low[k] - q[k]).max(q[k] - self.high[k]).max(0.0);
        gap(0).powi(2) + gap(1).powi(2) + (Z_STRETCH * gap(2)).powi(2)
    }
}

#[derive(Debug, Clone)]
struct Polyline {
    points: Vec<Point3>,
    /// A closed loop whose wrap-around segments are neighbours. The official op pads every
    /// polyline to the longest one's length, which leaves only the longest loops wrapped.
    wraps: bool,
    chunks: Vec<Chunk>,
}

/// The road edges of one scenario.
#[derive(Debug, Clone)]
pub(crate) struct RoadEdges {
    polylines: Vec<Polyline>,
}

/// One segment measured from a point.
struct Measure {
    /// Squared 3D distance with stretched heights.
    stretched2: f64,
    /// Ground-plane offset from the segment's nearest point.
    flat: [f64; 2],
    /// Position of the foot along the segment, unclipped.
    along: f64,
    /// Side of the segment: -1 left (on the road), 1 right, 0 on it.
    side: f64,
}

fn measure(q: Point3, start: Point3, end: Point3) -> Measure {
    let to_point = [q[0] - start[0], q[1] - start[1], q[2] - start[2]];
    let to_end = [end[0] - start[0], end[1] - start[1], end[2] - start[2]];
    let length2 = to_end[0] * to_end[0] + to_end[1] * to_end[1];
    let dot = to_point[0] * to_end[0] + to_point[1] * to_end[1];
    let along = if length2 == 0.0 { 0.0 } else { dot / length2 };
    let t = along.clamp(0.0, 1.0);
    let off = [
        to_point[0] - to_end[0] * t,
        to_point[1] - to_end[1] * t,
        to_point[2] - to_end[2] * t,
    ];
    let cross = to_point[0] * to_end[1] - to_point[1] * to_end[0];
    let side = if cross > 0.0 {
        1.0
    } else if cross < 0.0 {
        -1.0
    } else {
        0.0
    };
    Measure {
        stretched2: off[0] * off[0] + off[1] * off[1] + (Z_STRETCH * off[2]).powi(2),
        flat: [off[0], off[1]],
        along,
        side,
    }
}

fn cross2(a: Point3, b: Point3, c: Point3, d: Point3) -> f64 {
    (b[0] - a[0]) * (d[1] - c[1]) - (b[1] - a[1]) * (d[0] - c[0])
}

impl Polyline {
    fn segments(&self) -> usize {
        self.points.len() - 1
    }

    fn segment(&self, j: usize) -> (Point3, Point3) {
        (self.points[j], self.points[j + 1])
    }

    /// The sign of `q`'s distance when segment `j` is the nearest.
    fn sign(&self, q: Point3, j: usize) -> f64 {
        let last = self.segments() - 1;
        let (start, end) = self.segment(j);
        let here = measure(q, start, end);
        let neighbour = |k: usize, before: bool| {
            let (a, b) = self.segment(k);
            let side = measure(q, a, b).side;
            let convex = if before {
                cross2(a, b, start, end) > 0.0
            } else {
                cross2(start, end, a, b) > 0.0
            };
            if convex {
                here.side.max(side)
            } else {
                here.side.min(side)
            }
        };
        if here.along < 0.0 {
            match j {
                0 if self.wraps => neighbour(last, true),
                0 => here.side,
                _ => neighbour(j - 1, true),
            }
        } else if here.along > 1.0 {
            match j {
                _ if j == last && self.wraps => neighbour(0, false),
                _ if j == last => here.side,
                _ => neighbour(j + 1, false),
            }
        } else {
            here.side
        }
    }
}

impl RoadEdges {
    /// The scenario's road edges of two or more points; `None` when it has none.
    pub(crate) fn of(scenario: &pb::Scenario) -> Option<Self> {
        use pb::map_feature::FeatureData;
        let lines: Vec<Vec<Point3>> = scenario
            .map_features
            .iter()
            .filter_map(|f| match &f.feature_data {
                Some(FeatureData::RoadEdge(edge)) => Some(
                    edge.polyline
                        .iter()
                        .map(|p| [p.x(), p.y(), p.z()].map(|v| f64::from(v as f32)))
                        .collect::<Vec<_>>(),
                ),
                _ => None,
            })
            .filter(|points| points.len() >= 2)
            .collect();
        let longest = lines.iter().map(Vec::len).max()?;
        let polylines = lines
            .into_iter()
            .map(|points| {
                let (first, last) = (points[0], points[points.len() - 1]);
                let gap2: f64 = (0..3).map(|k| (first[k] - last[k]).powi(2)).sum();
                let chunks = (0..points.len() - 1)
                    .step_by(CHUNK)
                    .map(|first| {
                        let segments = first..(first + CHUNK).min(points.len() - 1);
                        let span = &points[segments.start..=segments.end];
                        let bound = |pick: fn(f64, f64) -> f64| {
                            std::array::from_fn(|k| {
                                span.iter().map(|p| p[k]).fold(span[0][k], pick)
                            })
                        };
                        Chunk {
                            low: bound(f64::min),
                            high: bound(f64::max),
                            segments,
                        }
                    })
                    .collect();
                Polyline {
                    wraps: gap2 < CYCLE_TOLERANCE_M2 && points.len() == longest,
                    chunks,
                    points,
                }
            })
            .collect();
        Some(Self { polylines })
    }

    /// Signed ground-plane distance from `q` to the nearest road edge segment. `hint` is a
    /// segment near `q` (the last answer's, for a point that moved little) to bound the search;
    /// the answer is the same with or without it, and the hint is updated.
    pub(crate) fn signed_distance(&self, q: Point3, hint: &mut Option<(usize, usize)>) -> f64 {
        let mut bound = hint.map_or(f64::INFINITY, |(p, j)| {
            let (start, end) = self.polylines[p].segment(j);
            measure(q, start, end).stretched2
        });
        let mut best: Option<(f64, [f64; 2], usize, usize)> = None;
        for (p, line) in self.polylines.iter().enumerate() {
            for chunk in &line.chunks {
                if chunk.lower_bound2(q) > bound {
                    continue;
                }
                for j in chunk.segments.clone() {
                    let (start, end) = line.segment(j);
                    let m = measure(q, start, end);
                    if best.is_none_or(|(stretched2, ..)| m.stretched2 < stretched2) {
                        best = Some((m.stretched2, m.flat, p, j));
                        bound = bound.min(m.stretched2);
                    }
                }
            }
        }
        let Some((_, flat, p, j)) = best else {
            unreachable!("a scenario's road edges have at least one segment")
        };
        *hint = Some((p, j));
        self.polylines[p].sign(q, j) * flat[0].hypot(flat[1])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn edges(lines: &[&[[f64; 2]]]) -> RoadEdges {
        let features = lines
            .iter()
            .map(|line| pb::MapFeature {
                id: Some(1),
                feature_data: Some(pb::map_feature::FeatureData::RoadEdge(pb::RoadEdge {
                    r#type: None,
                    polyline: line
                        .iter()
                        .map(|p| pb::MapPoint {
                            x: Some(p[0]),
                            y: Some(p[1]),
                            z: Some(0.0),
                        })
                        .collect(),
                })),
            })
            .collect();
        let scenario = pb::Scenario {
            map_features: features,
            ..Default::default()
        };
        RoadEdges::of(&scenario).unwrap()
    }

    #[test]
    fn inside_a_counter_clockwise_loop_is_on_the_road() {
        let square = edges(&[&[
            [0.0, 0.0],
            [10.0, 0.0],
            [10.0, 10.0],
            [0.0, 10.0],
            [0.0, 0.0],
        ]]);
        let mut hint = None;
        assert!((square.signed_distance([5.0, 2.0, 0.0], &mut hint) + 2.0).abs() < 1e-12);
        assert!((square.signed_distance([5.0, -3.0, 0.0], &mut hint) - 3.0).abs() < 1e-12);
        // Beyond a corner: the convex corner makes the outside positive.
        let outside = square.signed_distance([13.0, -4.0, 0.0], &mut hint);
        assert!((outside - 5.0).abs() < 1e-12, "{outside}");
    }

    #[test]
    fn the_hint_never_changes_the_answer() {
        let two = edges(&[
            &[[0.0, 0.0], [10.0, 0.0]],
            &[[0.0, 20.0], [10.0, 20.0], [20.0, 25.0]],
        ]);
        for q in [
            [5.0, 1.0, 0.0],
            [5.0, 19.0, 0.0],
            [15.0, 30.0, 0.0],
            [-4.0, 8.0, 0.0],
        ] {
            let mut none = None;
            let plain = two.signed_distance(q, &mut none);
            for hint in [(0, 0), (1, 0), (1, 1)] {
                assert_eq!(two.signed_distance(q, &mut Some(hint)), plain);
            }
        }
    }
}

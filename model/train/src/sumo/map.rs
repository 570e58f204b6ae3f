//! A SUMO network as WOMD map features, and the crop of it one scene carries.
//!
//! Lane centres (SUMO's lane shapes, through junctions too), white lines between lanes of one
//! road, a double yellow line where a road has a reverse direction, road edges at the kerb and
//! where there is no reverse direction, crosswalks as polygons. Everything is resampled every
//! 0.5 m, WOMD's spacing, so a map token covers the same length of road as on real data.
//!
//! Where a road has a reverse direction is found one of two ways ([`CentreLines`]). By
//! junctions, the rule the shipped model's data was made with, a reverse direction is an edge
//! between the same two junctions the other way round; netgenerate's `--turn-lanes` splits the
//! two directions of most two-way roads at different nodes, so most road centres get a kerb
//! instead of the double yellow line (in `amp-model sumo-city --seed 2026`, 6 of 152 driving
//! edges match, while 77 have an opposite lane alongside). Alongside, a reverse direction is a
//! driving lane of another road whose left boundary passes within [`ALONGSIDE_METRES`] of the
//! middle of this one's, pointing the other way.

use super::net::{EdgeKind, LaneUse, Network, offset_polyline, resample};
use amp_womd::pb;

/// WOMD samples map polylines every half metre.
const SPACING: f64 = 0.5;

/// How a road's reverse direction is recognised, which decides whether its left boundary is a
/// centre line or a kerb (`amp-model sumo --centre-lines`, named so in its manifest).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum CentreLines {
    /// An edge between the same two junctions the other way round (misses most two-way roads:
    /// turn lanes split their directions at different nodes).
    #[default]
    ByJunctions,
    /// Another road's leftmost driving lane whose left boundary passes within
    /// [`ALONGSIDE_METRES`] of the middle of this one's, pointing the other way.
    /// A divided road whose two directions lie further apart gets kerbs, as its median has.
    Alongside,
}

/// How far apart two left boundaries may be to make one road's two directions: SUMO lays the
/// two directions' lanes side by side, so their boundaries coincide up to rounding.
pub const ALONGSIDE_METRES: f64 = 0.5;

/// What a map element is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ElementKind {
    /// A lane centre for motor traffic.
    Lane,
    /// A bicycle lane centre.
    BikeLane,
    /// A broken white line between two lanes.
    LaneLine,
    /// The double yellow line between the two directions of a road.
    CentreLine,
    /// The kerb.
    RoadEdge,
    /// A pedestrian crossing (a closed polygon).
    Crosswalk,
}

/// One element of the whole network's map.
#[derive(Debug, Clone, PartialEq)]
pub struct MapElement {
    /// Its kind.
    pub kind: ElementKind,
    /// Points (a polygon for crosswalks, otherwise a polyline).
    pub points: Vec<[f64; 2]>,
}

/// Every map element of a network.
pub fn map_elements(network: &Network, centre_lines: CentreLines) -> Vec<MapElement> {
    let mut out = Vec::new();
    let pairs: std::collections::HashSet<(&str, &str)> = network
        .edges
        .iter()
        .filter(|e| e.kind == EdgeKind::Normal)
        .map(|e| (e.from.as_str(), e.to.as_str()))
        .collect();
    // Each normal edge's left boundary, indexed like the edges: a centre line or a kerb.
    let left_boundaries: Vec<Option<Vec<[f64; 2]>>> = network
        .edges
        .iter()
        .map(|e| {
            let left = e.driving_lanes().last()?;
            (e.kind == EdgeKind::Normal).then(|| offset_polyline(&left.shape, left.width / 2.0))
        })
        .collect();
    let has_reverse = |i: usize| {
        let edge = &network.edges[i];
        match centre_lines {
            CentreLines::ByJunctions => pairs.contains(&(edge.to.as_str(), edge.from.as_str())),
            CentreLines::Alongside => left_boundaries[i]
                .as_deref()
                .and_then(middle_and_direction)
                .is_some_and(|middle| {
                    left_boundaries.iter().enumerate().any(|(j, other)| {
                        j != i && other.as_deref().is_some_and(|o| runs_against(middle, o))
                    })
                }),
        }
    };
    let mut push = |kind, points: Vec<[f64; 2]>| {
        if points.len() >= 2 {
            out.push(MapElement { kind, points });
        }
    };
    for (i, edge) in network.edges.iter().enumerate() {
        match edge.kind {
            EdgeKind::Crossing => {
                for lane in &edge.lanes {
                    let left = offset_polyline(&lane.shape, lane.width / 2.0);
                    let mut polygon = offset_polyline(&lane.shape, -lane.width / 2.0);
                    polygon.extend(left.into_iter().rev());
                    push(ElementKind::Crosswalk, polygon);
                }
            }
            EdgeKind::Internal | EdgeKind::Normal => {
                let lanes: Vec<_> = edge.driving_lanes().collect();
                for lane in &lanes {
                    let kind = if lane.usage == LaneUse::Bicycles {
                        ElementKind::BikeLane
                    } else {
                        ElementKind::Lane
                    };
                    push(kind, resample(&lane.shape, SPACING));
                }
                if edge.kind == EdgeKind::Internal {
                    continue;
                }
                for lane in lanes.iter().take(lanes.len().saturating_sub(1)) {
                    let line = offset_polyline(&lane.shape, lane.width / 2.0);
                    push(ElementKind::LaneLine, resample(&line, SPACING));
                }
                if let (Some(right), Some(outer)) = (lanes.first(), &left_boundaries[i]) {
                    let kerb = offset_polyline(&right.shape, -right.width / 2.0);
                    push(ElementKind::RoadEdge, resample(&kerb, SPACING));
                    let kind = if has_reverse(i) {
                        ElementKind::CentreLine
                    } else {
                        ElementKind::RoadEdge
                    };
                    push(kind, resample(outer, SPACING));
                }
            }
        }
    }
    out
}

/// Whether a point of a polyline, with the polyline's direction there (from
/// [`middle_and_direction`]), lies within [`ALONGSIDE_METRES`] of a segment of `b` that points
/// the other way (more than 150 degrees from that direction).
fn runs_against((middle, direction): ([f64; 2], [f64; 2]), b: &[[f64; 2]]) -> bool {
    b.windows(2).any(|w| {
        let (dx, dy) = (w[1][0] - w[0][0], w[1][1] - w[0][1]);
        let length = dx.hypot(dy);
        if length == 0.0 {
            return false;
        }
        let cos = (dx * direction[0] + dy * direction[1]) / length;
        let t = (((middle[0] - w[0][0]) * dx + (middle[1] - w[0][1]) * dy) / (length * length))
            .clamp(0.0, 1.0);
        let distance = (middle[0] - w[0][0] - t * dx).hypot(middle[1] - w[0][1] - t * dy);
        cos < 150f64.to_radians().cos() && distance <= ALONGSIDE_METRES
    })
}

/// The point halfway along a polyline and the unit direction of the segment it lies on.
fn middle_and_direction(points: &[[f64; 2]]) -> Option<([f64; 2], [f64; 2])> {
    let half = super::net::polyline_length(points) / 2.0;
    let mut walked = 0.0;
    for w in points.windows(2) {
        let (dx, dy) = (w[1][0] - w[0][0], w[1][1] - w[0][1]);
        let length = dx.hypot(dy);
        if length > 0.0 && walked + length >= half {
            let t = (half - walked) / length;
            return Some((
                [w[0][0] + t * dx, w[0][1] + t * dy],
                [dx / length, dy / length],
            ));
        }
        walked += length;
    }
    None
}

/// The elements within `radius` of `centre` as WOMD map features: polylines cut to their runs
/// of points inside the circle, polygons kept whole if any corner is inside.
pub fn crop(elements: &[MapElement], centre: [f64; 2], radius: f64) -> Vec<pb::MapFeature> {
    let inside = |p: &[f64; 2]| (p[0] - centre[0]).hypot(p[1] - centre[1]) <= radius;
    let mut features = Vec::new();
    for element in elements {
        if element.kind == ElementKind::Crosswalk {
            if element.points.iter().any(inside) {
                features.push(feature(element.kind, &element.points));
            }
            continue;
        }
        let mut run: Vec<[f64; 2]> = Vec::new();
        for p in element
            .points
            .iter()
            .chain(std::iter::once(&[f64::NAN, f64::NAN]))
        {
            if inside(p) {
                run.push(*p);
            } else {
                if run.len() >= 2 {
                    features.push(feature(element.kind, &run));
                }
                run.clear();
            }
        }
    }
    for (id, f) in features.iter_mut().enumerate() {
        f.id = Some(id as i64);
    }
    features
}

fn feature(kind: ElementKind, points: &[[f64; 2]]) -> pb::MapFeature {
    use pb::map_feature::FeatureData;
    let polyline: Vec<pb::MapPoint> = points
        .iter()
        .map(|p| pb::MapPoint {
            x: Some(p[0]),
            y: Some(p[1]),
            z: Some(0.0),
        })
        .collect();
    let lane = |kind: pb::lane_center::LaneType| {
        FeatureData::Lane(pb::LaneCenter {
            speed_limit_mph: Some(31.0),
            r#type: Some(kind as i32),
            polyline: polyline.clone(),
            ..Default::default()
        })
    };
    let line = |kind: pb::road_line::RoadLineType| {
        FeatureData::RoadLine(pb::RoadLine {
            r#type: Some(kind as i32),
            polyline: polyline.clone(),
        })
    };
    let data = match kind {
        ElementKind::Lane => lane(pb::lane_center::LaneType::TypeSurfaceStreet),
        ElementKind::BikeLane => lane(pb::lane_center::LaneType::TypeBikeLane),
        ElementKind::LaneLine => line(pb::road_line::RoadLineType::TypeBrokenSingleWhite),
        ElementKind::CentreLine => line(pb::road_line::RoadLineType::TypeSolidDoubleYellow),
        ElementKind::RoadEdge => FeatureData::RoadEdge(pb::RoadEdge {
            r#type: Some(pb::road_edge::RoadEdgeType::TypeRoadEdgeBoundary as i32),
            polyline: polyline.clone(),
        }),
        ElementKind::Crosswalk => FeatureData::Crosswalk(pb::Crosswalk {
            polygon: polyline.clone(),
        }),
    };
    pb::MapFeature {
        id: None,
        feature_data: Some(data),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sumo::net::{Edge, Lane, LaneUse};

    fn edge(id: &str, from: &str, to: &str, centre: &[[f64; 2]]) -> Edge {
        Edge {
            id: id.to_owned(),
            from: from.to_owned(),
            to: to.to_owned(),
            kind: EdgeKind::Normal,
            lanes: vec![Lane {
                shape: centre.to_vec(),
                width: 3.2,
                usage: LaneUse::Vehicles,
            }],
        }
    }

    fn count(elements: &[MapElement], kind: ElementKind) -> usize {
        elements.iter().filter(|e| e.kind == kind).count()
    }

    /// A two-way road whose directions are split at different nodes (as `--turn-lanes` splits
    /// them), a one-way road and a divided road with 10 m between its lane centres (6.8 m
    /// between its left boundaries).
    fn network() -> Network {
        Network {
            edges: vec![
                edge("e1", "a", "m1", &[[0.0, -1.6], [60.0, -1.6]]),
                edge("e2", "m1", "b", &[[60.0, -1.6], [100.0, -1.6]]),
                edge("w1", "b", "m2", &[[100.0, 1.6], [40.0, 1.6]]),
                edge("w2", "m2", "a", &[[40.0, 1.6], [0.0, 1.6]]),
                edge("one-way", "c", "d", &[[0.0, 50.0], [100.0, 50.0]]),
                edge("north", "e", "f", &[[0.0, 95.0], [100.0, 95.0]]),
                edge("south", "f", "e", &[[100.0, 105.0], [0.0, 105.0]]),
            ],
        }
    }

    #[test]
    fn split_two_way_roads_get_centre_lines_only_when_found_alongside() {
        // By junctions the split road gets kerbs in its middle, and the divided road, whose
        // two edges join the same junctions, centre lines 6.8 m apart.
        let by_junctions = map_elements(&network(), CentreLines::ByJunctions);
        let centres = |elements: &[MapElement]| -> Vec<f64> {
            elements
                .iter()
                .filter(|e| e.kind == ElementKind::CentreLine)
                .map(|e| e.points[0][1])
                .collect()
        };
        let found = centres(&by_junctions);
        assert!(
            found.len() == 2 && (found[0] - 96.6).abs() < 1e-9 && (found[1] - 103.4).abs() < 1e-9,
            "{found:?}"
        );
        assert_eq!(count(&by_junctions, ElementKind::RoadEdge), 12);
        let alongside = map_elements(&network(), CentreLines::Alongside);
        assert_eq!(centres(&alongside).len(), 4);
        assert!(centres(&alongside).iter().all(|y| y.abs() < 1e-9));
        assert_eq!(count(&alongside, ElementKind::RoadEdge), 10);
        assert_eq!(
            count(&alongside, ElementKind::Lane),
            count(&by_junctions, ElementKind::Lane)
        );
    }

    #[test]
    fn an_unsplit_two_way_road_gets_its_centre_line_under_both_rules() {
        let mut network = network();
        network
            .edges
            .push(edge("back", "d", "c", &[[100.0, 53.2], [0.0, 53.2]]));
        for rule in [CentreLines::ByJunctions, CentreLines::Alongside] {
            let elements = map_elements(&network, rule);
            let centres = elements
                .iter()
                .filter(|e| e.kind == ElementKind::CentreLine)
                .filter(|e| e.points.iter().all(|p| (p[1] - 51.6).abs() < 1e-9))
                .count();
            assert_eq!(centres, 2, "{rule:?}");
        }
    }

    #[test]
    fn alongside_needs_the_other_way_and_at_most_half_a_metre() {
        // An eastbound road's left boundary is y = 0; a westbound one's is its centre less 1.6.
        for (gap, centres) in [(0.4, 2), (1.0, 0)] {
            let network = Network {
                edges: vec![
                    edge("east", "a", "b", &[[0.0, -1.6], [100.0, -1.6]]),
                    edge("west", "c", "d", &[[100.0, 1.6 + gap], [0.0, 1.6 + gap]]),
                ],
            };
            let elements = map_elements(&network, CentreLines::Alongside);
            assert_eq!(
                count(&elements, ElementKind::CentreLine),
                centres,
                "{gap} m"
            );
        }
        let same_way = Network {
            edges: vec![
                edge("east", "a", "b", &[[0.0, -1.6], [100.0, -1.6]]),
                edge("east-again", "c", "d", &[[0.0, -1.6], [100.0, -1.6]]),
            ],
        };
        let elements = map_elements(&same_way, CentreLines::Alongside);
        assert_eq!(count(&elements, ElementKind::CentreLine), 0);
        assert_eq!(count(&elements, ElementKind::RoadEdge), 4);
    }

    #[test]
    fn the_rules_are_named_as_the_command_line_and_the_manifest_write_them() {
        use clap::ValueEnum;
        for (rule, name) in [
            (CentreLines::ByJunctions, "by-junctions"),
            (CentreLines::Alongside, "alongside"),
        ] {
            assert_eq!(rule.to_possible_value().unwrap().get_name(), name);
            assert_eq!(serde_json::to_value(rule).unwrap(), name);
        }
    }
}

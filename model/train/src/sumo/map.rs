//! A SUMO network as WOMD map features, and the crop of it one scene carries.
//!
//! Lane centres (SUMO's lane shapes, through junctions too), white lines between lanes of one
//! road, a double yellow line where a road has a reverse direction, road edges at the kerb and
//! where there is no reverse direction, crosswalks as polygons. Everything is resampled every
//! 0.5 m, WOMD's spacing, so a map token covers the same length of road as on real data.
//!
//! Known gap: a reverse direction is recognised only as an edge between the same two junctions
//! the other way round, and netgenerate's `--turn-lanes` splits the two directions of most
//! two-way roads at different nodes, so most road centres get a kerb instead of the double
//! yellow line (in `amp-model sumo-city --seed 2026`, 6 of 152 driving edges match, while 77
//! have an opposite lane alongside). Mending it changes every generated scene, so it waits for
//! a model retrained on the mended data.

use super::net::{EdgeKind, LaneUse, Network, offset_polyline, resample};
use amp_womd::pb;

/// WOMD samples map polylines every half metre.
const SPACING: f64 = 0.5;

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
pub fn map_elements(network: &Network) -> Vec<MapElement> {
    let mut out = Vec::new();
    let pairs: std::collections::HashSet<(&str, &str)> = network
        .edges
        .iter()
        .filter(|e| e.kind == EdgeKind::Normal)
        .map(|e| (e.from.as_str(), e.to.as_str()))
        .collect();
    let mut push = |kind, points: Vec<[f64; 2]>| {
        if points.len() >= 2 {
            out.push(MapElement { kind, points });
        }
    };
    for edge in &network.edges {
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
                if let (Some(right), Some(left)) = (lanes.first(), lanes.last()) {
                    let kerb = offset_polyline(&right.shape, -right.width / 2.0);
                    push(ElementKind::RoadEdge, resample(&kerb, SPACING));
                    let outer = offset_polyline(&left.shape, left.width / 2.0);
                    let kind = if pairs.contains(&(edge.to.as_str(), edge.from.as_str())) {
                        ElementKind::CentreLine
                    } else {
                        ElementKind::RoadEdge
                    };
                    push(kind, resample(&outer, SPACING));
                }
            }
        }
    }
    out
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

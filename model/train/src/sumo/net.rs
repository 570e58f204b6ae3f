//! The parts of a SUMO `.net.xml` road network that become a WOMD map and trip endpoints.
//!
//! Lane `shape`s are centre lines; a lane without `width` is SUMO's default 3.2 m wide. A lane
//! that allows only pedestrians is a sidewalk; `function="internal"` edges are the connections
//! through junctions, `function="crossing"` edges are pedestrian crossings.

use super::SumoError;

/// SUMO's lane width when the file leaves it out, metres.
const DEFAULT_LANE_WIDTH: f64 = 3.2;

/// What a lane carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LaneUse {
    /// Motor vehicles (and bicycles sharing the lane).
    Vehicles,
    /// Bicycles only.
    Bicycles,
    /// Pedestrians only.
    Sidewalk,
}

/// One lane.
#[derive(Debug, Clone, PartialEq)]
pub struct Lane {
    /// Centre line.
    pub shape: Vec<[f64; 2]>,
    /// Width, metres.
    pub width: f64,
    /// What uses it.
    pub usage: LaneUse,
}

/// What kind of edge.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EdgeKind {
    /// A road between junctions.
    Normal,
    /// A connection through a junction.
    Internal,
    /// A pedestrian crossing.
    Crossing,
}

/// One edge with its lanes, rightmost (index 0) first.
#[derive(Debug, Clone, PartialEq)]
pub struct Edge {
    /// The SUMO id.
    pub id: String,
    /// Junction it leaves (normal edges).
    pub from: String,
    /// Junction it reaches (normal edges).
    pub to: String,
    /// Its kind.
    pub kind: EdgeKind,
    /// Lanes, rightmost first.
    pub lanes: Vec<Lane>,
}

impl Edge {
    /// The lanes vehicles drive on.
    pub fn driving_lanes(&self) -> impl Iterator<Item = &Lane> {
        self.lanes.iter().filter(|l| l.usage != LaneUse::Sidewalk)
    }

    /// Length of the first lane, metres.
    pub fn length(&self) -> f64 {
        self.lanes
            .first()
            .map_or(0.0, |l| polyline_length(&l.shape))
    }
}

/// A parsed network.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Network {
    /// Every edge but walking areas.
    pub edges: Vec<Edge>,
}

impl Network {
    /// Parses the text of a `.net.xml` file.
    pub fn parse(text: &str) -> Result<Self, SumoError> {
        let doc = roxmltree::Document::parse(text)
            .map_err(|e| SumoError::Parse(format!("network: {e}")))?;
        let mut edges = Vec::new();
        for edge in doc
            .root_element()
            .children()
            .filter(|n| n.has_tag_name("edge"))
        {
            let kind = match edge.attribute("function") {
                None | Some("normal") => EdgeKind::Normal,
                Some("internal") => EdgeKind::Internal,
                Some("crossing") => EdgeKind::Crossing,
                Some(_) => continue,
            };
            let lanes = edge
                .children()
                .filter(|n| n.has_tag_name("lane"))
                .map(|lane| {
                    let shape = parse_shape(lane.attribute("shape").unwrap_or(""))?;
                    let width = lane
                        .attribute("width")
                        .map(str::parse)
                        .transpose()
                        .map_err(|e| SumoError::Parse(format!("lane width: {e}")))?
                        .unwrap_or(DEFAULT_LANE_WIDTH);
                    let usage = match lane.attribute("allow") {
                        Some("pedestrian") => LaneUse::Sidewalk,
                        Some("bicycle") => LaneUse::Bicycles,
                        _ => LaneUse::Vehicles,
                    };
                    Ok(Lane {
                        shape,
                        width,
                        usage,
                    })
                })
                .collect::<Result<Vec<_>, SumoError>>()?;
            edges.push(Edge {
                id: edge.attribute("id").unwrap_or_default().to_owned(),
                from: edge.attribute("from").unwrap_or_default().to_owned(),
                to: edge.attribute("to").unwrap_or_default().to_owned(),
                kind,
                lanes,
            });
        }
        Ok(Self { edges })
    }
}

fn parse_shape(text: &str) -> Result<Vec<[f64; 2]>, SumoError> {
    text.split_whitespace()
        .map(|pair| {
            let mut xy = pair.split(',').map(str::parse::<f64>);
            match (xy.next(), xy.next()) {
                (Some(Ok(x)), Some(Ok(y))) => Ok([x, y]),
                _ => Err(SumoError::Parse(format!("bad shape point {pair:?}"))),
            }
        })
        .collect()
}

/// Length of a polyline.
pub fn polyline_length(points: &[[f64; 2]]) -> f64 {
    points
        .windows(2)
        .map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]))
        .sum()
}

/// The polyline shifted sideways by `offset` (positive: left of the direction of travel),
/// each vertex moved along the mean normal of its segments.
pub fn offset_polyline(points: &[[f64; 2]], offset: f64) -> Vec<[f64; 2]> {
    let normal = |a: [f64; 2], b: [f64; 2]| {
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        let length = dx.hypot(dy).max(1e-9);
        [-dy / length, dx / length]
    };
    (0..points.len())
        .map(|i| {
            let before = (i > 0).then(|| normal(points[i - 1], points[i]));
            let after = (i + 1 < points.len()).then(|| normal(points[i], points[i + 1]));
            let n = match (before, after) {
                (Some(a), Some(b)) => {
                    let (x, y) = (a[0] + b[0], a[1] + b[1]);
                    let length = x.hypot(y).max(1e-9);
                    [x / length, y / length]
                }
                (Some(a), None) | (None, Some(a)) => a,
                (None, None) => [0.0, 0.0],
            };
            [points[i][0] + n[0] * offset, points[i][1] + n[1] * offset]
        })
        .collect()
}

/// Points along the polyline every `spacing` metres (both ends kept).
pub fn resample(points: &[[f64; 2]], spacing: f64) -> Vec<[f64; 2]> {
    let Some(&first) = points.first() else {
        return Vec::new();
    };
    let mut out = vec![first];
    let mut carried = 0.0;
    for w in points.windows(2) {
        let (a, b) = (w[0], w[1]);
        let length = (b[0] - a[0]).hypot(b[1] - a[1]);
        let mut at = spacing - carried;
        while at < length {
            let t = at / length;
            out.push([a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])]);
            at += spacing;
        }
        carried = (carried + length) % spacing;
    }
    if let Some(&last) = points.last()
        && out.last() != Some(&last)
    {
        out.push(last);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn offsets_and_resampling_keep_the_geometry() {
        let line = [[0.0, 0.0], [10.0, 0.0]];
        assert_eq!(offset_polyline(&line, 1.5), vec![[0.0, 1.5], [10.0, 1.5]]);
        let points = resample(&line, 0.5);
        assert_eq!(points.len(), 21);
        assert!((points[3][0] - 1.5).abs() < 1e-12);
        assert_eq!(resample(&[[0.0, 0.0], [1.2, 0.0]], 0.5).len(), 4);
        assert!((polyline_length(&[[0.0, 0.0], [3.0, 4.0], [3.0, 5.0]]) - 6.0).abs() < 1e-12);
    }

    #[test]
    fn a_network_excerpt_parses_into_edges_and_lanes() {
        let text = r#"<net>
          <edge id="-166" from="165" to="166" priority="-1">
            <lane id="-166_0" index="0" allow="pedestrian" speed="13.89" length="64.40" width="2.00" shape="119.00,344.90 158.88,294.33"/>
            <lane id="-166_1" index="1" disallow="pedestrian" speed="13.89" length="64.40" shape="121.0,346.0 160.0,296.0"/>
          </edge>
          <edge id=":1_c0" function="crossing" crossingEdges="9">
            <lane id=":1_c0_0" index="0" allow="pedestrian" width="4.00" shape="163.70,146.31 149.74,154.21"/>
          </edge>
          <edge id=":1_w0" function="walkingarea"><lane id="w" index="0" shape="0,0 1,0 1,1"/></edge>
        </net>"#;
        let net = Network::parse(text).unwrap();
        assert_eq!(net.edges.len(), 2);
        assert_eq!(net.edges[0].lanes[0].usage, LaneUse::Sidewalk);
        assert_eq!(net.edges[0].lanes[1].width, DEFAULT_LANE_WIDTH);
        assert_eq!(net.edges[0].driving_lanes().count(), 1);
        assert_eq!(net.edges[1].kind, EdgeKind::Crossing);
        assert!(Network::parse("<net><edge id='x'><lane shape='1,a'/></edge></net>").is_err());
    }
}

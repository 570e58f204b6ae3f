//! Who drives and walks: the vehicle and pedestrian types (with the box sizes the scenarios
//! record, since SUMO's FCD output does not carry them) and seeded random trips between edges.

use std::fmt::Write as _;

use super::net::{EdgeKind, LaneUse, Network};
use amp_support::seeded::Uniform;
use amp_womd::pb::track::ObjectType;

/// One kind of road user.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AgentClass {
    /// The vType id.
    pub id: &'static str,
    /// SUMO vehicle class.
    pub vclass: &'static str,
    /// Box length, metres.
    pub length: f64,
    /// Box width, metres.
    pub width: f64,
    /// WOMD object type.
    pub object_type: ObjectType,
    /// Share among vehicle trips (pedestrians have their own rate).
    pub share: f64,
    /// Extra vType attributes.
    pub extra: &'static str,
}

/// The road users of every simulation.
pub const CLASSES: [AgentClass; 6] = [
    AgentClass {
        id: "car",
        vclass: "passenger",
        length: 4.5,
        width: 1.8,
        object_type: ObjectType::TypeVehicle,
        share: 0.62,
        extra: r#"minGap="2.5" accel="2.6" decel="4.5" sigma="0.5""#,
    },
    AgentClass {
        id: "van",
        vclass: "delivery",
        length: 6.0,
        width: 2.1,
        object_type: ObjectType::TypeVehicle,
        share: 0.1,
        extra: r#"minGap="2.5" accel="2.0" decel="4.0""#,
    },
    AgentClass {
        id: "truck",
        vclass: "truck",
        length: 10.0,
        width: 2.5,
        object_type: ObjectType::TypeVehicle,
        share: 0.06,
        extra: r#"minGap="3.0" accel="1.3" decel="4.0""#,
    },
    AgentClass {
        id: "bus",
        vclass: "bus",
        length: 12.0,
        width: 2.55,
        object_type: ObjectType::TypeVehicle,
        share: 0.04,
        extra: r#"minGap="3.0" accel="1.2" decel="4.0""#,
    },
    AgentClass {
        id: "bike",
        vclass: "bicycle",
        length: 1.8,
        width: 0.65,
        object_type: ObjectType::TypeCyclist,
        share: 0.18,
        extra: r#"minGap="0.5" maxSpeed="5.5" accel="1.2" decel="3.0""#,
    },
    AgentClass {
        id: "ped",
        vclass: "pedestrian",
        length: 0.25,
        width: 0.6,
        object_type: ObjectType::TypePedestrian,
        share: 0.0,
        extra: r#"minGap="0.25" maxSpeed="1.4""#,
    },
];

/// The class of a vType id.
pub fn class_of(id: &str) -> Option<&'static AgentClass> {
    CLASSES.iter().find(|c| c.id == id)
}

/// Pedestrian vType attributes where each draws its own walking speed: 1.4 m/s times a factor
/// from a normal distribution (deviation 0.35) cut to [0.3, 2], so 0.4 to 2.8 m/s.
const PEDESTRIAN_SPEED_SPREAD: &str =
    r#"minGap="0.25" maxSpeed="3.0" desiredMaxSpeed="1.4" speedFactor="normc(1,0.35,0.3,2.0)""#;

/// The `additional` file declaring every vType; with `pedestrian_speed_spread` pedestrians walk
/// at speeds of their own instead of all at 1.4 m/s.
pub fn types_xml(pedestrian_speed_spread: bool) -> String {
    let mut out = String::from("<additional>\n");
    for c in &CLASSES {
        let extra = if pedestrian_speed_spread && c.object_type == ObjectType::TypePedestrian {
            PEDESTRIAN_SPEED_SPREAD
        } else {
            c.extra
        };
        let _ = writeln!(
            out,
            r#"    <vType id="{}" vClass="{}" length="{}" width="{}" {extra}/>"#,
            c.id, c.vclass, c.length, c.width
        );
    }
    out.push_str("</additional>\n");
    out
}

/// How much traffic.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Demand {
    /// Vehicle and bicycle departures per simulated minute.
    pub vehicles_per_minute: f64,
    /// Pedestrian departures per simulated minute.
    pub persons_per_minute: f64,
    /// Departures happen in `[0, until)` seconds.
    pub until: f64,
}

/// Edges shorter than this make poor trip ends (turn-pocket stubs), metres.
const MIN_TRIP_EDGE: f64 = 10.0;

/// Random trips (sorted by departure) between edges that suit each class, from `seed`.
pub fn trips_xml(network: &Network, demand: &Demand, seed: u64) -> String {
    let edges = |wanted: LaneUse| -> Vec<&str> {
        network
            .edges
            .iter()
            .filter(|e| e.kind == EdgeKind::Normal && e.length() > MIN_TRIP_EDGE)
            .filter(|e| match wanted {
                LaneUse::Sidewalk => e.lanes.iter().any(|l| l.usage == LaneUse::Sidewalk),
                _ => e.driving_lanes().next().is_some(),
            })
            .map(|e| e.id.as_str())
            .collect()
    };
    let (roads, walks) = (edges(LaneUse::Vehicles), edges(LaneUse::Sidewalk));
    let mut random = Uniform::new(seed);
    let mut trips: Vec<(f64, String)> = Vec::new();
    let minutes = demand.until / 60.0;
    if roads.len() >= 2 {
        for i in 0..(demand.vehicles_per_minute * minutes) as usize {
            let depart = random.next_f64() * demand.until;
            let mut pick = random.next_f64();
            let class = CLASSES
                .iter()
                .find(|c| {
                    pick -= c.share;
                    pick <= 0.0 && c.share > 0.0
                })
                .unwrap_or(&CLASSES[0]);
            let from = roads[random.index(roads.len())];
            let to = roads[random.index(roads.len())];
            if from != to {
                trips.push((
                    depart,
                    format!(
                        r#"<trip id="v{i}" type="{}" depart="{depart:.1}" from="{from}" to="{to}" departLane="best" departSpeed="max"/>"#,
                        class.id
                    ),
                ));
            }
        }
    }
    if walks.len() >= 2 {
        for i in 0..(demand.persons_per_minute * minutes) as usize {
            let depart = random.next_f64() * demand.until;
            let from = walks[random.index(walks.len())];
            let to = walks[random.index(walks.len())];
            if from != to {
                trips.push((
                    depart,
                    format!(
                        r#"<person id="p{i}" type="ped" depart="{depart:.1}" departPos="random"><personTrip from="{from}" to="{to}" arrivalPos="random"/></person>"#
                    ),
                ));
            }
        }
    }
    trips.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut out = String::from("<routes>\n");
    for (_, trip) in trips {
        let _ = writeln!(out, "    {trip}");
    }
    out.push_str("</routes>\n");
    out
}

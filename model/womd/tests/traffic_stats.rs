//! `amp_womd::traffic`: the statistics of known tracks, and a comparison's sense.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test code: failing loudly is the point

use amp_test_kit::data;
use amp_womd::{
    pb, read_scenarios,
    traffic::{TrafficStats, compare::compare},
};

fn track(id: i32, states: impl Iterator<Item = Option<(f64, f64, f32)>>) -> pb::Track {
    pb::Track {
        id: Some(id),
        object_type: Some(pb::track::ObjectType::TypeVehicle as i32),
        states: states
            .map(|s| match s {
                Some((x, y, heading)) => pb::ObjectState {
                    center_x: Some(x),
                    center_y: Some(y),
                    center_z: Some(0.0),
                    length: Some(4.5),
                    width: Some(2.0),
                    height: Some(1.5),
                    heading: Some(heading),
                    valid: Some(true),
                    ..Default::default()
                },
                None => pb::ObjectState {
                    valid: Some(false),
                    ..Default::default()
                },
            })
            .collect(),
    }
}

/// A vehicle cruising at 10 m/s, one parked 20 m beside its path, and one with a hole in its
/// history.
fn scenario() -> pb::Scenario {
    let steps = 0..91;
    pb::Scenario {
        scenario_id: Some("known".into()),
        tracks: vec![
            track(1, steps.clone().map(|i| Some((f64::from(i), 0.0, 0.0)))),
            track(2, steps.clone().map(|_| Some((40.0, 20.0, 0.0)))),
            track(
                3,
                steps.map(|i| (i % 30 != 15).then_some((f64::from(i) * 0.5, -30.0, 0.0))),
            ),
        ],
        ..Default::default()
    }
}

fn median(stats: &TrafficStats, feature: &'static str) -> f64 {
    let mut v = stats.values[&("vehicle", feature)].clone();
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

#[test]
fn known_tracks_give_known_statistics() {
    let stats = TrafficStats::of(&[scenario()]);
    assert!(
        (median(&stats, "speed") - 5.0).abs() < 1e-9,
        "speeds 10, 0 and 5 m/s"
    );
    assert!(median(&stats, "acceleration").abs() < 1e-9);
    assert!(median(&stats, "yaw_rate").abs() < 1e-9);
    assert_eq!(stats.events[&("vehicle", "stands_throughout")], (1, 3));
    assert_eq!(stats.events[&("vehicle", "has_gaps")], (1, 3));
    assert_eq!(stats.events[&("vehicle", "stops")], (0, 3));
    let nearest = &stats.values[&("vehicle", "nearest_agent_distance")];
    assert!(nearest.iter().all(|d| *d > 10.0), "{nearest:?}");
}

#[test]
fn a_source_matches_itself_and_differs_from_another() {
    let sumo =
        TrafficStats::of(&read_scenarios(&data("womd/metrics/sumo40/scenarios.tfrecord")).unwrap());
    let real = TrafficStats::of(&read_scenarios(&data("womd/real45/scenarios.tfrecord")).unwrap());
    let same = compare(&real, &real);
    assert!(
        same.features
            .iter()
            .all(|r| r.ks == 0.0 && r.median[0] == r.median[1])
    );
    assert!(
        same.events
            .iter()
            .chain(&same.map)
            .all(|r| r.rate[0] == r.rate[1] || r.rate[0].is_nan())
    );
    let gap = compare(&sumo, &real);
    assert_eq!(gap.scenarios, [40, 45]);
    assert!(
        gap.features
            .windows(2)
            .all(|w| w[0].ks >= w[1].ks || w[1].ks.is_nan()),
        "largest mismatch first"
    );
    assert!(gap.features[0].ks > 0.3);
    let table = gap.table();
    assert!(
        table.contains("vehicle") && table.contains("nearest_agent_distance"),
        "{table}"
    );
}

//! `amp_train::sumo` end to end with the real SUMO tools (`pip install eclipse-sumo`, which
//! `.ci/run` installs): the scenarios are WOMD scenarios the rest of the crate reads, and the
//! same seed simulates the same scenes.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test code: failing loudly is the point

use amp_scene::{MAX_FOCAL_AGENTS, PolylineChunking};
use amp_train::sumo::{
    SumoOptions, layout, map::CentreLines, network_seed, pairs, scenes::Cutting, simulate_network,
    write_city,
};
use amp_womd::{
    metrics::{MetricsConfig, trajectory_label},
    pb, scenario_to_scene,
};

fn options(split: &str) -> SumoOptions {
    SumoOptions {
        seed: 3,
        split: split.to_owned(),
        duration: 70.0,
        demand_per_minute: (90.0, 45.0),
        varied: false,
        centre_lines: CentreLines::default(),
        cutting: Cutting {
            stride_steps: 100,
            ..Cutting::default()
        },
        bin_dir: None,
    }
}

#[test]
fn simulated_windows_are_womd_scenarios_and_reproducible() {
    let first = simulate_network(&options("train"), 0).unwrap();
    assert!(
        first.scenarios.len() >= 2,
        "{} scenes",
        first.scenarios.len()
    );
    let metrics = MetricsConfig::challenge();
    let mut kinds = std::collections::BTreeSet::new();
    for scenario in &first.scenarios {
        assert_eq!(scenario.current_time_index(), 10);
        assert!(scenario.tracks.iter().all(|t| t.states.len() == 91));
        let ego = &scenario.tracks[scenario.sdc_track_index() as usize];
        assert!(
            ego.states.iter().all(|s| s.valid()),
            "the ego is valid throughout"
        );
        assert!(
            !scenario.tracks_to_predict.is_empty()
                && scenario.tracks_to_predict.len() <= MAX_FOCAL_AGENTS
        );
        for required in &scenario.tracks_to_predict {
            let track = &scenario.tracks[required.track_index() as usize];
            assert!(
                track.states[10..].iter().all(|s| s.valid()),
                "targets are valid now and after"
            );
            assert!(trajectory_label(&metrics, track).is_some());
            kinds.insert(track.object_type());
        }
        for feature in &scenario.map_features {
            assert_supported_feature(feature);
        }
        assert!(scenario.map_features.len() > 20);
        let scene = scenario_to_scene(scenario, &PolylineChunking::default()).unwrap();
        assert_eq!(scene.focal.len(), scenario.tracks_to_predict.len());
    }
    assert!(kinds.contains(&pb::track::ObjectType::TypeVehicle));

    // Interacting pairs: marked where found, both agents among the tracks to predict, and the
    // pair does interact by the rule that chose it.
    let paired: Vec<&pb::Scenario> = first
        .scenarios
        .iter()
        .filter(|s| !s.objects_of_interest.is_empty())
        .collect();
    assert!(!paired.is_empty(), "city traffic has interacting pairs");
    for scenario in paired {
        assert_eq!(scenario.objects_of_interest.len(), 2);
        let index = |id: i32| scenario.tracks.iter().position(|t| t.id() == id).unwrap();
        let [a, b] = [0, 1].map(|k| index(scenario.objects_of_interest[k]));
        let predicted: Vec<usize> = scenario
            .tracks_to_predict
            .iter()
            .map(|r| r.track_index() as usize)
            .collect();
        assert!(
            predicted.contains(&a) && predicted.contains(&b),
            "the pair is predicted"
        );
        let interaction = pairs::interaction(scenario, a, b).expect("the pair interacts");
        let mut tracks = interaction.tracks();
        tracks.sort_unstable();
        let mut asked = [a, b];
        asked.sort_unstable();
        assert_eq!(tracks, asked);
        let reason = interaction.reason(scenario);
        let crossing = matches!(interaction, pairs::Interaction::Crossing { .. });
        assert_eq!(reason.starts_with("paths cross"), crossing, "{reason}");
        for id in &scenario.objects_of_interest {
            assert!(reason.contains(&id.to_string()), "{reason} names {id}");
        }
    }

    let again = simulate_network(&options("train"), 0).unwrap();
    assert_eq!(again, first, "same seed, same scenarios");
    let other = simulate_network(&options("val"), 0).unwrap();
    assert_ne!(
        other.network_seed, first.network_seed,
        "validation uses other networks"
    );
    assert_ne!(other.scenarios, first.scenarios);
}

fn assert_supported_feature(feature: &pb::MapFeature) {
    use pb::map_feature::FeatureData;
    let points = match &feature.feature_data {
        Some(FeatureData::Lane(l)) => l.polyline.len(),
        Some(FeatureData::RoadLine(l)) => l.polyline.len(),
        Some(FeatureData::RoadEdge(l)) => l.polyline.len(),
        Some(FeatureData::Crosswalk(c)) => c.polygon.len(),
        other => panic!("unexpected map feature {other:?}"),
    };
    assert!(points >= 2);
}

/// Varied cities are grids and spider webs too, and SUMO simulates every kind into scenes.
#[test]
fn varied_grid_and_spider_cities_simulate_into_scenes() {
    let options = SumoOptions {
        varied: true,
        ..options("train")
    };
    for layout in ["--grid", "--spider"] {
        let index = (0..64)
            .find(|&i| layout::plan(network_seed(&options, i), true).netgenerate[0] == layout)
            .expect("64 varied networks draw every layout");
        let city = simulate_network(&options, index).unwrap();
        assert_eq!(city.netgenerate[0], layout);
        assert!(
            !city.scenarios.is_empty(),
            "{layout} city {index}: no scenes"
        );
        for scenario in &city.scenarios {
            let scene = scenario_to_scene(scenario, &PolylineChunking::default()).unwrap();
            assert!(!scene.focal.is_empty());
        }
    }
}

/// netgenerate's turn lanes split most two-way roads' directions at different nodes: found by
/// their junctions, few road centres become double yellow lines (the rest are written as
/// kerbs); found alongside, most do, and nothing else about the map changes.
#[test]
fn centre_lines_found_alongside_cover_the_two_way_roads_junctions_miss() {
    let types = |centre_lines: CentreLines| {
        let dir = tempfile::tempdir().unwrap();
        let options = SumoOptions {
            centre_lines,
            ..options("city")
        };
        write_city(&options, 0, dir.path()).unwrap();
        let map: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.path().join("map.json")).unwrap())
                .unwrap();
        let mut counts = std::collections::BTreeMap::<String, usize>::new();
        for polyline in map["polylines"].as_array().unwrap() {
            *counts
                .entry(polyline["type"].as_str().unwrap().to_owned())
                .or_default() += 1;
        }
        counts
    };
    let (by_junctions, alongside) = (
        types(CentreLines::ByJunctions),
        types(CentreLines::Alongside),
    );
    let yellow = |c: &std::collections::BTreeMap<String, usize>| {
        c.get("POLYLINE_TYPE_ROAD_LINE_SOLID_DOUBLE_YELLOW")
            .copied()
            .unwrap_or(0)
    };
    let kerbs =
        |c: &std::collections::BTreeMap<String, usize>| c["POLYLINE_TYPE_ROAD_EDGE_BOUNDARY"];
    assert!(
        yellow(&alongside) > 3 * yellow(&by_junctions) + 10,
        "{by_junctions:?} {alongside:?}"
    );
    assert!(kerbs(&alongside) < kerbs(&by_junctions));
    // Each road's left boundary is one or the other; nothing else moves.
    assert_eq!(
        yellow(&alongside) + kerbs(&alongside),
        yellow(&by_junctions) + kerbs(&by_junctions)
    );
    let others = |c: &std::collections::BTreeMap<String, usize>| {
        let mut c = c.clone();
        c.remove("POLYLINE_TYPE_ROAD_LINE_SOLID_DOUBLE_YELLOW");
        c.remove("POLYLINE_TYPE_ROAD_EDGE_BOUNDARY");
        c
    };
    assert_eq!(others(&alongside), others(&by_junctions));
    for kind in [
        "POLYLINE_TYPE_LANE_SURFACE_STREET",
        "POLYLINE_TYPE_CROSSWALK",
    ] {
        assert!(others(&alongside).contains_key(kind), "{kind}");
    }
}

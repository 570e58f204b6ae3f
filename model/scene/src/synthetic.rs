//! WOMD-like scenes made on the spot, for benchmarks and load tests: a grid of two-way roads
//! (lane centres, road edges, crosswalks at the junctions) with vehicles, cyclists and
//! pedestrians moving along it. Deterministic by seed; sizes are exact, so a benchmark knows
//! what it measures.

use crate::{Agent, AgentState, AgentType, HISTORY_STEPS, Map, Polyline, PolylineType, Scene};

/// How big a generated scene is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SceneSize {
    /// Focal agents (at most 8).
    pub focal: usize,
    /// Other agents.
    pub others: usize,
    /// Polylines of 20 points (10 m).
    pub polylines: usize,
}

/// A small deterministic generator (SplitMix64), so scenes need no RNG crate.
struct Random(u64);

impl Random {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }

    fn range(&mut self, low: f64, high: f64) -> f64 {
        low + (high - low) * self.next()
    }
}

/// A scene of exactly `size`, around an origin picked by `seed`.
pub fn womd_like_scene(seed: u64, size: SceneSize) -> Scene {
    let mut random = Random(seed);
    let origin = (random.range(-5000.0, 5000.0), random.range(-5000.0, 5000.0));
    let polylines = (0..size.polylines)
        .map(|i| {
            // Roads every 40 m in both directions; each polyline one 10 m piece of a lane.
            let kinds = [
                PolylineType::LaneSurfaceStreet,
                PolylineType::RoadEdgeBoundary,
                PolylineType::RoadLineBrokenSingleWhite,
            ];
            let kind = if i % 16 == 15 {
                PolylineType::Crosswalk
            } else {
                kinds[i % 3]
            };
            let road = (i / 3) % 8;
            let piece = (i / 24) as f64;
            let vertical = (i / 3) % 2 == 1;
            let offset = road as f64 * 40.0 - 160.0 + [0.0, 5.0, 2.5][i % 3];
            let start = piece * 10.0 - 100.0;
            let points = (0..20)
                .map(|p| {
                    let along = start + p as f64 * 0.5;
                    let (x, y) = if vertical {
                        (offset, along)
                    } else {
                        (along, offset)
                    };
                    [origin.0 + x, origin.1 + y]
                })
                .collect();
            Polyline {
                id: i as i64,
                kind,
                points,
            }
        })
        .collect();
    let agents = (0..size.focal + size.others)
        .map(|i| {
            let kind = match i % 7 {
                5 => AgentType::Cyclist,
                6 => AgentType::Pedestrian,
                _ => AgentType::Vehicle,
            };
            let speed = match kind {
                AgentType::Pedestrian => random.range(0.5, 1.8),
                AgentType::Cyclist => random.range(3.0, 7.0),
                _ => random.range(0.0, 15.0),
            };
            let heading = (random.range(0.0, 4.0).floor() * std::f64::consts::FRAC_PI_2)
                + random.range(-0.1, 0.1);
            let radius = if i < size.focal { 30.0 } else { 90.0 };
            let (x0, y0) = (
                origin.0 + random.range(-radius, radius),
                origin.1 + random.range(-radius, radius),
            );
            let history = std::array::from_fn(|t| {
                let back = (HISTORY_STEPS - 1 - t) as f64 * 0.1 * speed;
                AgentState {
                    x: x0 - back * heading.cos(),
                    y: y0 - back * heading.sin(),
                    heading: heading as f32,
                    vx: (speed * heading.cos()) as f32,
                    vy: (speed * heading.sin()) as f32,
                    valid: true,
                }
            });
            let (length, width) = match kind {
                AgentType::Pedestrian => (0.6, 0.6),
                AgentType::Cyclist => (1.8, 0.7),
                _ => (4.6, 1.9),
            };
            Agent {
                id: i as i32,
                kind,
                length,
                width,
                history,
            }
        })
        .collect();
    Scene {
        id: format!("synthetic-{seed}"),
        agents,
        map: Map { polylines },
        focal: (0..size.focal.min(crate::MAX_FOCAL_AGENTS)).collect(),
    }
}

/// Vehicles `ids` standing at x = 10 m for 1.1 s, every one focal, no map: the smallest
/// session window, for tests of what a tick may change.
pub fn parked_vehicles(ids: &[i32]) -> Scene {
    let now = AgentState {
        x: 10.0,
        valid: true,
        ..AgentState::default()
    };
    Scene {
        id: "parked".into(),
        agents: ids
            .iter()
            .map(|&id| Agent {
                id,
                kind: AgentType::Vehicle,
                length: 4.5,
                width: 2.0,
                history: [now; HISTORY_STEPS],
            })
            .collect(),
        map: Map::default(),
        focal: (0..ids.len()).collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::SceneLimits;

    #[test]
    fn scenes_have_the_asked_size_and_validate() {
        let size = SceneSize {
            focal: 8,
            others: 64,
            polylines: 256,
        };
        let scene = womd_like_scene(3, size);
        assert_eq!(scene.agents.len(), 72);
        assert_eq!(scene.focal.len(), 8);
        assert_eq!(scene.map.polylines.len(), 256);
        assert!(Scene::from_proto(&scene.to_proto(), &SceneLimits::default()).is_ok());
        assert_eq!(womd_like_scene(3, size), scene, "deterministic by seed");
        assert_ne!(womd_like_scene(4, size), scene);
    }
}

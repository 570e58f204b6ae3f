//! Scene types back into `amp.v1` messages: what a client sends when it builds a request from a
//! WOMD scenario, and the inverse that the round-trip tests check against validation.

use amp_proto::amp::v1 as pb;

use super::{Agent, Map, Scene};

impl Scene {
    /// The scene as the API carries it.
    pub fn to_proto(&self) -> pb::Scene {
        pb::Scene {
            scene_id: self.id.clone(),
            agents: self.agents.iter().map(Agent::to_proto).collect(),
            map_source: Some(pb::scene::MapSource::Map(self.map.to_proto())),
            focal_agent_ids: self.focal_agents().map(|a| a.id).collect(),
        }
    }
}

impl Agent {
    /// The agent as the API carries it.
    pub fn to_proto(&self) -> pb::Agent {
        pb::Agent {
            id: self.id,
            r#type: self.kind.to_proto() as i32,
            length: self.length,
            width: self.width,
            history: self
                .history
                .iter()
                .map(|s| pb::AgentState {
                    x: s.x,
                    y: s.y,
                    heading: s.heading,
                    vx: s.vx,
                    vy: s.vy,
                    valid: s.valid,
                })
                .collect(),
        }
    }
}

impl Map {
    /// The map as the API carries it.
    pub fn to_proto(&self) -> pb::Map {
        pb::Map {
            polylines: self
                .polylines
                .iter()
                .map(|p| pb::Polyline {
                    id: p.id,
                    r#type: p.kind.to_proto() as i32,
                    points: p.points.iter().flatten().copied().collect(),
                })
                .collect(),
        }
    }
}

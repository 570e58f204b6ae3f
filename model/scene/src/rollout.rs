//! What a caller asks of a closed-loop rollout: the scene, with `focal_agent_ids` naming the
//! agents the model drives, and how many rollouts of how long.

use amp_proto::amp::v1 as pb;

use super::{
    MAX_HORIZON_TOKENS, Scene, SceneError, SceneLimits,
    from_proto::{Focal, parse_scene},
    options::in_range,
};

/// Rollouts one request may ask for.
pub const MAX_ROLLOUTS: usize = 64;
/// Rollouts of a request that does not say: the Sim Agents Challenge's.
pub const DEFAULT_ROLLOUTS: usize = 32;
/// The hottest temperature a request may ask for.
pub const MAX_TEMPERATURE: f64 = 100.0;

/// Validated rollout options.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RolloutOptions {
    /// 1 to [`MAX_ROLLOUTS`].
    pub rollouts: usize,
    /// 1 to [`MAX_HORIZON_TOKENS`].
    pub horizon_tokens: usize,
    /// Seed of the goal-mode draws.
    pub seed: u64,
    /// Above 0, at most [`MAX_TEMPERATURE`].
    pub temperature: f64,
}

impl Default for RolloutOptions {
    fn default() -> Self {
        Self {
            rollouts: DEFAULT_ROLLOUTS,
            horizon_tokens: MAX_HORIZON_TOKENS,
            seed: 0,
            temperature: 1.0,
        }
    }
}

impl RolloutOptions {
    /// Validates `options`; absent options and fields take the defaults.
    pub fn from_proto(options: Option<&pb::RolloutOptions>) -> Result<Self, SceneError> {
        let Some(options) = options else {
            return Ok(Self::default());
        };
        let defaults = Self::default();
        let temperature = temperature(options.temperature, "options.temperature")?;
        Ok(Self {
            rollouts: in_range(
                options.rollouts,
                defaults.rollouts,
                MAX_ROLLOUTS,
                "options.rollouts",
            )?,
            horizon_tokens: in_range(
                options.horizon_tokens,
                defaults.horizon_tokens,
                MAX_HORIZON_TOKENS,
                "options.horizon_tokens",
            )?,
            seed: options.seed,
            temperature,
        })
    }
}

/// A temperature of goal-mode draws (the one at `field`): above 0, at most
/// [`MAX_TEMPERATURE`]; unset means 1.
pub(crate) fn temperature(value: Option<f64>, field: &str) -> Result<f64, SceneError> {
    match value {
        None => Ok(1.0),
        Some(t) if t.is_finite() && t > 0.0 && t <= MAX_TEMPERATURE => Ok(t),
        Some(t) => Err(SceneError::new(
            field,
            format!("must be above 0 and at most {MAX_TEMPERATURE}, got {t}"),
        )),
    }
}

/// A validated rollout request.
#[derive(Clone, Debug, PartialEq)]
pub struct ParsedRollout {
    /// Its scene; `focal` are the simulated agents.
    pub scene: Scene,
    /// The stored map it names instead of sending one, for the server to resolve.
    pub map_id: Option<String>,
    /// Its options.
    pub options: RolloutOptions,
}

/// Validates a whole rollout request.
pub fn parse_rollout_request(
    request: &pb::RolloutRequest,
    limits: &SceneLimits,
) -> Result<ParsedRollout, SceneError> {
    let scene = request
        .scene
        .as_ref()
        .ok_or_else(|| SceneError::new("scene", "is required"))?;
    let (scene, map_id) = parse_scene(scene, limits, Focal::Simulated)?;
    Ok(ParsedRollout {
        scene,
        map_id,
        options: RolloutOptions::from_proto(request.options.as_ref())?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic::{SceneSize, womd_like_scene};

    fn request(scene: &Scene, options: Option<pb::RolloutOptions>) -> pb::RolloutRequest {
        let mut scene = scene.to_proto();
        scene.focal_agent_ids.clear();
        pb::RolloutRequest {
            scene: Some(scene),
            options,
        }
    }

    fn problem(request: &pb::RolloutRequest) -> SceneError {
        parse_rollout_request(request, &SceneLimits::default()).unwrap_err()
    }

    #[test]
    fn every_drivable_agent_is_simulated_unless_some_are_named() {
        let mut scene = womd_like_scene(
            2,
            SceneSize {
                focal: 1,
                others: 20,
                polylines: 4,
            },
        );
        // Ids apart from positions; agent 4 of a type the model cannot drive, agent 5 not
        // observed now: neither is simulated by default.
        for agent in &mut scene.agents {
            agent.id += 100;
        }
        scene.agents[4].kind = crate::AgentType::Other;
        scene.agents[5].history[crate::CURRENT_STEP] = crate::AgentState::default();
        let parsed =
            parse_rollout_request(&request(&scene, None), &SceneLimits::default()).unwrap();
        let drivable: Vec<usize> = (0..21).filter(|&a| a != 4 && a != 5).collect();
        assert_eq!(parsed.scene.focal, drivable);
        assert_eq!(parsed.options, RolloutOptions::default());
        let mut named = request(&scene, None);
        named.scene.as_mut().unwrap().focal_agent_ids = vec![107, 103];
        let parsed = parse_rollout_request(&named, &SceneLimits::default()).unwrap();
        assert_eq!(parsed.scene.focal, [7, 3]);
        let limits = SceneLimits {
            max_simulated_agents: 1,
            ..SceneLimits::default()
        };
        let error = parse_rollout_request(&named, &limits).unwrap_err();
        assert_eq!(error.field, "scene.focal_agent_ids");
        assert!(error.problem.contains("1 to 1 agents, got 2"), "{error}");
        let error = parse_rollout_request(&request(&scene, None), &limits).unwrap_err();
        assert_eq!(error.field, "scene.focal_agent_ids");
        assert!(error.problem.contains("19 of them, more than 1"), "{error}");
    }

    #[test]
    fn bad_options_and_undrivable_scenes_name_the_field_and_the_limit() {
        let mut scene = womd_like_scene(
            2,
            SceneSize {
                focal: 1,
                others: 2,
                polylines: 4,
            },
        );
        let bad = |options: pb::RolloutOptions| problem(&request(&scene, Some(options)));
        let error = bad(pb::RolloutOptions {
            rollouts: Some(65),
            ..Default::default()
        });
        assert_eq!(error.field, "options.rollouts");
        assert!(error.problem.contains("1..=64, got 65"), "{error}");
        let error = bad(pb::RolloutOptions {
            horizon_tokens: Some(0),
            ..Default::default()
        });
        assert_eq!(error.field, "options.horizon_tokens");
        for t in [0.0, -1.0, f64::NAN, f64::INFINITY, 101.0] {
            let error = bad(pb::RolloutOptions {
                temperature: Some(t),
                ..Default::default()
            });
            assert_eq!(error.field, "options.temperature", "{t}");
        }
        for agent in &mut scene.agents {
            agent.history[crate::CURRENT_STEP].valid = false;
        }
        let error = problem(&request(&scene, None));
        assert_eq!(error.field, "scene.agents");
        assert!(error.problem.contains("nothing to simulate"), "{error}");
        assert_eq!(problem(&pb::RolloutRequest::default()).field, "scene");
    }
}

//! What a caller asks of one prediction, beyond the scene itself.

use amp_proto::amp::v1 as pb;

use super::SceneError;

/// Trajectories per focal agent after non-maximum suppression (the WOMD challenge's six).
pub const MAX_TRAJECTORIES: usize = 6;
/// Future tokens of 0.5 s: 8 s in all.
pub const MAX_HORIZON_TOKENS: usize = 16;
/// Goal modes of the API: the most a request may ask to decode.
pub const MAX_DECODE_MODES: usize = 64;

/// Which modes each streamed step carries.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum StepModes {
    /// The `num_trajectories` best modes by score.
    #[default]
    Top,
    /// All modes.
    All,
}

/// Validated request options.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PredictOptions {
    /// 1 to [`MAX_TRAJECTORIES`].
    pub num_trajectories: usize,
    /// 1 to [`MAX_HORIZON_TOKENS`].
    pub horizon_tokens: usize,
    /// What the streamed steps carry.
    pub step_modes: StepModes,
    /// Goal modes to decode per focal agent, `num_trajectories` to [`MAX_DECODE_MODES`];
    /// `None` leaves it to the server.
    pub decode_modes: Option<usize>,
    /// The pair to predict jointly, as positions in the scene's focal agents (two different
    /// ones); `None` for marginal predictions only.
    pub joint: Option<[usize; 2]>,
}

impl Default for PredictOptions {
    fn default() -> Self {
        Self {
            num_trajectories: MAX_TRAJECTORIES,
            horizon_tokens: MAX_HORIZON_TOKENS,
            step_modes: StepModes::Top,
            decode_modes: None,
            joint: None,
        }
    }
}

impl PredictOptions {
    /// Validates the options of a request whose focal agents are `focal_ids` (in request
    /// order); absent options and absent fields take the defaults.
    pub fn from_proto(
        options: Option<&pb::PredictOptions>,
        focal_ids: &[i32],
    ) -> Result<Self, SceneError> {
        let Some(options) = options else {
            return Ok(Self::default());
        };
        let defaults = Self::default();
        let step_modes = match pb::StepModes::try_from(options.step_modes) {
            Ok(pb::StepModes::Unspecified | pb::StepModes::Top) => StepModes::Top,
            Ok(pb::StepModes::All) => StepModes::All,
            Err(_) => {
                return Err(SceneError::new(
                    "options.step_modes",
                    format!("unknown step modes value {}", options.step_modes),
                ));
            }
        };
        let num_trajectories = in_range(
            options.num_trajectories,
            defaults.num_trajectories,
            MAX_TRAJECTORIES,
            "options.num_trajectories",
        )?;
        let decode_modes = match options.decode_modes {
            None => None,
            Some(value) => match usize::try_from(value) {
                Ok(v) if (num_trajectories..=MAX_DECODE_MODES).contains(&v) => Some(v),
                _ => {
                    return Err(SceneError::new(
                        "options.decode_modes",
                        format!(
                            "must be in {num_trajectories}..={MAX_DECODE_MODES} (at least \
                             num_trajectories), got {value}"
                        ),
                    ));
                }
            },
        };
        Ok(Self {
            num_trajectories,
            horizon_tokens: in_range(
                options.horizon_tokens,
                defaults.horizon_tokens,
                MAX_HORIZON_TOKENS,
                "options.horizon_tokens",
            )?,
            step_modes,
            decode_modes,
            joint: joint_pair(&options.joint, focal_ids)?,
        })
    }
}

/// The one pair of `pairs`, as positions in `focal_ids`.
fn joint_pair(
    pairs: &[pb::AgentPair],
    focal_ids: &[i32],
) -> Result<Option<[usize; 2]>, SceneError> {
    let pair = match pairs {
        [] => return Ok(None),
        [pair] => pair,
        more => {
            return Err(SceneError::new(
                "options.joint",
                format!("at most 1 pair per request, got {}", more.len()),
            ));
        }
    };
    let position = |id: i32, field: &str| {
        focal_ids.iter().position(|&f| f == id).ok_or_else(|| {
            SceneError::new(
                format!("options.joint[0].{field}"),
                format!(
                    "agent {id} is not among scene.focal_agent_ids {focal_ids:?}: a jointly \
                     predicted agent must be focal"
                ),
            )
        })
    };
    let first = position(pair.first_agent_id, "first_agent_id")?;
    let second = position(pair.second_agent_id, "second_agent_id")?;
    if first == second {
        return Err(SceneError::new(
            "options.joint[0].second_agent_id",
            format!(
                "a pair needs two different agents, got agent {} twice",
                pair.second_agent_id
            ),
        ));
    }
    Ok(Some([first, second]))
}

pub(crate) fn in_range(
    value: Option<u32>,
    default: usize,
    max: usize,
    field: &str,
) -> Result<usize, SceneError> {
    let Some(value) = value else {
        return Ok(default);
    };
    match usize::try_from(value) {
        Ok(v) if (1..=max).contains(&v) => Ok(v),
        _ => Err(SceneError::new(
            field,
            format!("must be in 1..={max}, got {value}"),
        )),
    }
}

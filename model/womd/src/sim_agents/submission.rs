//! `SimAgentsChallengeSubmission` files: one serialized proto, as the challenge takes them.

use std::path::Path;

use prost::Message;

use crate::{WomdError, pb};

/// Decodes a submission; `file` names the source in errors. Its rollouts are checked against
/// their scenarios when scored.
pub fn decode_sim_agents_submission(
    bytes: &[u8],
    file: &str,
) -> Result<pb::SimAgentsChallengeSubmission, WomdError> {
    let submission =
        pb::SimAgentsChallengeSubmission::decode(bytes).map_err(|source| WomdError::Decode {
            file: file.to_owned(),
            offset: 0,
            message: "waymo.open_dataset.SimAgentsChallengeSubmission",
            source,
        })?;
    for (i, rollouts) in submission.scenario_rollouts.iter().enumerate() {
        if rollouts.scenario_id.is_none() {
            return Err(WomdError::Submission {
                file: file.to_owned(),
                field: format!("scenario_rollouts[{i}].scenario_id"),
                problem: "missing".to_owned(),
            });
        }
    }
    Ok(submission)
}

/// Reads a submission file.
pub fn read_sim_agents_submission(
    path: &Path,
) -> Result<pb::SimAgentsChallengeSubmission, WomdError> {
    let name = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|e| WomdError::io(&name, e))?;
    decode_sim_agents_submission(&bytes, &name)
}

/// Writes a submission file, replacing any file at `path`.
pub fn write_sim_agents_submission(
    path: &Path,
    submission: &pb::SimAgentsChallengeSubmission,
) -> Result<(), WomdError> {
    let name = path.display().to_string();
    std::fs::write(path, submission.encode_to_vec()).map_err(|e| WomdError::io(&name, e))
}

/// A Sim Agents Challenge submission of `rollouts` (one per scenario) by method `method`.
pub fn sim_agents_submission(
    method: &str,
    rollouts: Vec<pb::ScenarioRollouts>,
) -> pb::SimAgentsChallengeSubmission {
    pb::SimAgentsChallengeSubmission {
        scenario_rollouts: rollouts,
        submission_type: Some(
            pb::sim_agents_challenge_submission::SubmissionType::SimAgentsSubmission as i32,
        ),
        unique_method_name: Some(method.to_owned()),
        ..Default::default()
    }
}

/// One submission of every scenario of `parts` (the shards' outputs, in order); `names` name
/// the parts in errors. A scenario rolled out by two parts is refused, naming both.
pub fn merge_sim_agents_submissions(
    parts: Vec<pb::SimAgentsChallengeSubmission>,
    names: &[String],
) -> Result<pb::SimAgentsChallengeSubmission, WomdError> {
    let mut seen: std::collections::HashMap<String, usize> = std::collections::HashMap::new();
    let method = parts
        .first()
        .and_then(|p| p.unique_method_name.clone())
        .unwrap_or_default();
    let mut merged = sim_agents_submission(&method, Vec::new());
    for (p, part) in parts.into_iter().enumerate() {
        let name = names.get(p).cloned().unwrap_or_else(|| format!("part {p}"));
        for (i, rollouts) in part.scenario_rollouts.into_iter().enumerate() {
            let id = rollouts.scenario_id().to_owned();
            if let Some(&earlier) = seen.get(&id) {
                return Err(WomdError::Submission {
                    file: name,
                    field: format!("scenario_rollouts[{i}].scenario_id"),
                    problem: format!(
                        "scenario {id} is already rolled out by {}",
                        names
                            .get(earlier)
                            .cloned()
                            .unwrap_or_else(|| format!("part {earlier}"))
                    ),
                });
            }
            seen.insert(id, p);
            merged.scenario_rollouts.push(rollouts);
        }
    }
    Ok(merged)
}

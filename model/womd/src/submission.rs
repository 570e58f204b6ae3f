//! WOMD `MotionChallengeSubmission` files: one serialized proto, not a TFRecord.
//!
//! The challenge scores 16 positions per trajectory at 2 Hz, for the scenario steps 15, 20, ...,
//! 90: 0.5 s to 8 s after the current step. [`sample_trajectory`] cuts a 10 Hz prediction down
//! to exactly those.

use std::path::Path;

use prost::Message;

use super::{WomdError, pb};

/// Positions per submitted trajectory.
pub const SUBMISSION_POINTS: usize = 16;
/// 10 Hz steps between two submitted positions.
pub const SUBMISSION_STRIDE: usize = 5;

/// Decodes and checks a submission; `file` names the source in errors.
pub fn decode_submission(
    bytes: &[u8],
    file: &str,
) -> Result<pb::MotionChallengeSubmission, WomdError> {
    let submission =
        pb::MotionChallengeSubmission::decode(bytes).map_err(|source| WomdError::Decode {
            file: file.to_owned(),
            offset: 0,
            message: "waymo.open_dataset.MotionChallengeSubmission",
            source,
        })?;
    check(&submission, file)?;
    Ok(submission)
}

/// Reads and checks a submission file.
pub fn read_submission(path: &Path) -> Result<pb::MotionChallengeSubmission, WomdError> {
    let name = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|e| WomdError::io(&name, e))?;
    decode_submission(&bytes, &name)
}

/// Checks and writes a submission file, replacing any file at `path`.
pub fn write_submission(
    path: &Path,
    submission: &pb::MotionChallengeSubmission,
) -> Result<(), WomdError> {
    let name = path.display().to_string();
    check(submission, &name)?;
    std::fs::write(path, submission.encode_to_vec()).map_err(|e| WomdError::io(&name, e))
}

/// The submitted trajectory of a 10 Hz prediction whose first state is 0.1 s after now.
/// Returns `None` unless the prediction covers the full 8 s (80 states).
pub fn sample_trajectory(states: &[[f32; 2]]) -> Option<pb::Trajectory> {
    let picked: Vec<[f32; 2]> = (1..=SUBMISSION_POINTS)
        .map(|k| states.get(k * SUBMISSION_STRIDE - 1).copied())
        .collect::<Option<_>>()?;
    Some(pb::Trajectory {
        center_x: picked.iter().map(|p| p[0]).collect(),
        center_y: picked.iter().map(|p| p[1]).collect(),
    })
}

/// A motion-prediction submission of single-object predictions, one entry per scenario id.
pub fn motion_submission(
    method: &str,
    scenarios: Vec<(String, Vec<pb::SingleObjectPrediction>)>,
) -> pb::MotionChallengeSubmission {
    use pb::challenge_scenario_predictions::PredictionSet;
    pb::MotionChallengeSubmission {
        scenario_predictions: scenarios
            .into_iter()
            .map(|(id, predictions)| pb::ChallengeScenarioPredictions {
                scenario_id: Some(id),
                prediction_set: Some(PredictionSet::SinglePredictions(pb::PredictionSet {
                    predictions,
                })),
            })
            .collect(),
        submission_type: Some(
            pb::motion_challenge_submission::SubmissionType::MotionPrediction as i32,
        ),
        unique_method_name: Some(method.to_owned()),
        ..Default::default()
    }
}

/// An interaction submission: one joint prediction (modes of one trajectory per object of the
/// pair, each with its confidence) per scenario id.
pub fn interaction_submission(
    method: &str,
    scenarios: Vec<(String, Vec<pb::ScoredJointTrajectory>)>,
) -> pb::MotionChallengeSubmission {
    use pb::challenge_scenario_predictions::PredictionSet;
    pb::MotionChallengeSubmission {
        scenario_predictions: scenarios
            .into_iter()
            .map(
                |(id, joint_trajectories)| pb::ChallengeScenarioPredictions {
                    scenario_id: Some(id),
                    prediction_set: Some(PredictionSet::JointPrediction(pb::JointPrediction {
                        joint_trajectories,
                    })),
                },
            )
            .collect(),
        submission_type: Some(
            pb::motion_challenge_submission::SubmissionType::InteractionPrediction as i32,
        ),
        unique_method_name: Some(method.to_owned()),
        ..Default::default()
    }
}

/// Every trajectory, single or joint, must hold exactly 16 finite positions.
fn check(submission: &pb::MotionChallengeSubmission, file: &str) -> Result<(), WomdError> {
    use pb::challenge_scenario_predictions::PredictionSet;
    for (s, scenario) in submission.scenario_predictions.iter().enumerate() {
        let trajectories: Vec<(String, Option<&pb::Trajectory>)> = match &scenario.prediction_set {
            Some(PredictionSet::SinglePredictions(set)) => set
                .predictions
                .iter()
                .enumerate()
                .flat_map(|(p, prediction)| {
                    prediction.trajectories.iter().enumerate().map(move |(t, scored)| {
                        (
                            format!("scenario_predictions[{s}].single_predictions.predictions[{p}].trajectories[{t}]"),
                            scored.trajectory.as_ref(),
                        )
                    })
                })
                .collect(),
            Some(PredictionSet::JointPrediction(joint)) => joint
                .joint_trajectories
                .iter()
                .enumerate()
                .flat_map(|(m, mode)| {
                    mode.trajectories.iter().enumerate().map(move |(a, object)| {
                        (
                            format!("scenario_predictions[{s}].joint_prediction.joint_trajectories[{m}].trajectories[{a}]"),
                            object.trajectory.as_ref(),
                        )
                    })
                })
                .collect(),
            None => Vec::new(),
        };
        for (field, trajectory) in trajectories {
            check_trajectory(&field, trajectory).map_err(|(field, problem)| {
                WomdError::Submission {
                    file: file.to_owned(),
                    field,
                    problem,
                }
            })?;
        }
    }
    Ok(())
}

/// One trajectory at `field`: present, 16 positions, all finite; else the field and why.
fn check_trajectory(
    field: &str,
    trajectory: Option<&pb::Trajectory>,
) -> Result<(), (String, String)> {
    let trajectory =
        trajectory.ok_or_else(|| (format!("{field}.trajectory"), "is required".to_owned()))?;
    for (name, values) in [
        ("center_x", &trajectory.center_x),
        ("center_y", &trajectory.center_y),
    ] {
        if values.len() != SUBMISSION_POINTS {
            return Err((
                format!("{field}.trajectory.{name}"),
                format!(
                    "expected {SUBMISSION_POINTS} positions at 2 Hz, got {}",
                    values.len()
                ),
            ));
        }
        if let Some(i) = values.iter().position(|v| !v.is_finite()) {
            return Err((
                format!("{field}.trajectory.{name}[{i}]"),
                format!("must be finite, got {}", values[i]),
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sampling_takes_every_fifth_state_from_half_a_second() {
        let states: Vec<[f32; 2]> = (1..=80).map(|i| [i as f32, -(i as f32)]).collect();
        let t = sample_trajectory(&states).unwrap();
        assert_eq!(t.center_x.len(), SUBMISSION_POINTS);
        assert_eq!(t.center_x[0], 5.0);
        assert_eq!(t.center_x[15], 80.0);
        assert_eq!(t.center_y[1], -10.0);
        assert!(sample_trajectory(&states[..79]).is_none());
    }

    #[test]
    fn short_or_non_finite_trajectories_are_rejected_with_their_path() {
        let scored = |x: Vec<f32>| pb::ScoredTrajectory {
            trajectory: Some(pb::Trajectory {
                center_y: vec![0.0; x.len()],
                center_x: x,
            }),
            confidence: Some(1.0),
        };
        let submission = |x: Vec<f32>| pb::MotionChallengeSubmission {
            scenario_predictions: vec![pb::ChallengeScenarioPredictions {
                scenario_id: Some("s".into()),
                prediction_set: Some(
                    pb::challenge_scenario_predictions::PredictionSet::SinglePredictions(
                        pb::PredictionSet {
                            predictions: vec![pb::SingleObjectPrediction {
                                object_id: Some(1),
                                trajectories: vec![scored(x)],
                            }],
                        },
                    ),
                ),
            }],
            ..Default::default()
        };
        let ok = submission(vec![1.0; 16]).encode_to_vec();
        assert!(decode_submission(&ok, "f").is_ok());
        let short = submission(vec![1.0; 15]).encode_to_vec();
        let err = decode_submission(&short, "f").unwrap_err().to_string();
        assert!(
            err.contains("trajectories[0].trajectory.center_x: expected 16"),
            "{err}"
        );
        let mut x = vec![1.0; 16];
        x[3] = f32::NAN;
        let err = decode_submission(&submission(x).encode_to_vec(), "f")
            .unwrap_err()
            .to_string();
        assert!(err.contains("center_x[3]: must be finite"), "{err}");
    }
}

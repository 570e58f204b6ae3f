//! The one error of the scene layer: which field of the request is wrong and why.

/// A scene or request that breaks a rule. `field` is a path into the request as the caller
/// wrote it (`scene.agents[3].history[10].x`), so the message can be acted on without reading
/// our code.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{field}: {problem}")]
pub struct SceneError {
    /// Path of the offending field.
    pub field: String,
    /// What is wrong with it, with the limit where one applies.
    pub problem: String,
}

impl SceneError {
    /// The error of `field`, with what is wrong with it.
    pub fn new(field: impl Into<String>, problem: impl Into<String>) -> Self {
        Self {
            field: field.into(),
            problem: problem.into(),
        }
    }
}

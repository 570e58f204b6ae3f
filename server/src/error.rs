//! The one error of the serving layer, and how each protocol spells it: the gRPC status code
//! and the HTTP status are decided here and nowhere else.

use amp_model::scene::SceneError;
use axum::http::StatusCode;

/// Why a request did not get its prediction.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ServeError {
    /// The request breaks a validation rule; nothing was queued.
    #[error("{0}")]
    Invalid(SceneError),
    /// The body is not a message of the expected type.
    #[error("malformed request: {0}")]
    Malformed(String),
    /// The queue is at capacity; try again after `retry_after_s`.
    #[error("queue full: {capacity} requests already waiting; retry after {retry_after_s} s")]
    QueueFull {
        /// The queue bound.
        capacity: usize,
        /// Suggested wait, seconds.
        retry_after_s: u64,
    },
    /// The request's deadline passed before its prediction was complete.
    #[error("deadline exceeded after {elapsed_ms} ms")]
    DeadlineExceeded {
        /// Time spent, milliseconds.
        elapsed_ms: u64,
    },
    /// The scene names a map that was never uploaded or was evicted.
    #[error("unknown map {0:?}: upload it with PutMap (PUT /v1/maps/{{id}}) first")]
    UnknownMap(String),
    /// The model failed on this request's batch.
    #[error("model failure: {0}")]
    Internal(String),
    /// The server is draining for shutdown, or not ready yet.
    #[error("{0}")]
    Unavailable(&'static str),
}

impl ServeError {
    /// The gRPC status code.
    pub fn grpc_code(&self) -> tonic::Code {
        match self {
            Self::Invalid(_) | Self::Malformed(_) => tonic::Code::InvalidArgument,
            Self::QueueFull { .. } => tonic::Code::ResourceExhausted,
            Self::DeadlineExceeded { .. } => tonic::Code::DeadlineExceeded,
            Self::UnknownMap(_) => tonic::Code::NotFound,
            Self::Internal(_) => tonic::Code::Internal,
            Self::Unavailable(_) => tonic::Code::Unavailable,
        }
    }

    /// The gRPC code's canonical name, as HTTP error bodies spell it.
    pub fn code_name(&self) -> &'static str {
        match self {
            Self::Invalid(_) | Self::Malformed(_) => "INVALID_ARGUMENT",
            Self::QueueFull { .. } => "RESOURCE_EXHAUSTED",
            Self::DeadlineExceeded { .. } => "DEADLINE_EXCEEDED",
            Self::UnknownMap(_) => "NOT_FOUND",
            Self::Internal(_) => "INTERNAL",
            Self::Unavailable(_) => "UNAVAILABLE",
        }
    }

    /// The HTTP status.
    pub fn http_status(&self) -> StatusCode {
        match self {
            Self::Invalid(_) => StatusCode::UNPROCESSABLE_ENTITY,
            Self::Malformed(_) => StatusCode::BAD_REQUEST,
            Self::QueueFull { .. } => StatusCode::TOO_MANY_REQUESTS,
            Self::DeadlineExceeded { .. } => StatusCode::GATEWAY_TIMEOUT,
            Self::UnknownMap(_) => StatusCode::NOT_FOUND,
            Self::Internal(_) => StatusCode::INTERNAL_SERVER_ERROR,
            Self::Unavailable(_) => StatusCode::SERVICE_UNAVAILABLE,
        }
    }

    /// The offending field, for validation errors.
    pub fn field(&self) -> Option<&str> {
        match self {
            Self::Invalid(e) => Some(&e.field),
            _ => None,
        }
    }

    /// Seconds a client should wait before retrying, where that is known.
    pub fn retry_after(&self) -> Option<u64> {
        match self {
            Self::QueueFull { retry_after_s, .. } => Some(*retry_after_s),
            _ => None,
        }
    }

    /// A short outcome label for metrics.
    pub fn outcome(&self) -> &'static str {
        match self {
            Self::Invalid(_) | Self::Malformed(_) => "invalid",
            Self::QueueFull { .. } => "queue_full",
            Self::DeadlineExceeded { .. } => "deadline",
            Self::UnknownMap(_) => "unknown_map",
            Self::Internal(_) => "internal",
            Self::Unavailable(_) => "unavailable",
        }
    }
}

impl From<SceneError> for ServeError {
    fn from(error: SceneError) -> Self {
        Self::Invalid(error)
    }
}

impl From<ServeError> for tonic::Status {
    fn from(error: ServeError) -> Self {
        let mut status = tonic::Status::new(error.grpc_code(), error.to_string());
        if let Some(seconds) = error.retry_after() {
            status
                .metadata_mut()
                .insert("retry-after", tonic::metadata::MetadataValue::from(seconds));
        }
        status
    }
}

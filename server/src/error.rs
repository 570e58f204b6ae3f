//! The one error of the serving layer, free of any protocol. Each front end spells an
//! [`ErrorKind`] in its own file: the gRPC code in `api/grpc.rs`, the HTTP status in
//! `api/http_error.rs` (which the OpenAPI document is generated from).

use amp_scene::SceneError;

/// Why a request did not get its prediction.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ServeError {
    /// The request breaks a validation rule; nothing was queued.
    #[error("{0}")]
    Invalid(SceneError),
    /// The body is not a message of the expected type.
    #[error("malformed request: {0}")]
    Malformed(String),
    /// A JSON value does not fit its field (wrong type, or out of the type's range).
    #[error("malformed request: {}: {}", .0.field, .0.problem)]
    Mistyped(SceneError),
    /// The body is neither JSON nor protobuf (by its Content-Type).
    #[error("unsupported content-type {0:?}: send application/json or application/x-protobuf")]
    UnsupportedMediaType(String),
    /// The body or message is larger than the server takes.
    #[error("request too large: the limit is {limit} bytes (--max-request-bytes)")]
    TooLarge {
        /// The limit, bytes.
        limit: usize,
    },
    /// The queue is at capacity; try again after `retry_after_s`.
    #[error("queue full: {capacity} requests already waiting; retry after {retry_after_s} s")]
    QueueFull {
        /// The queue bound.
        capacity: usize,
        /// Suggested wait, seconds.
        retry_after_s: u64,
    },
    /// The request's deadline passed before its prediction was complete.
    #[error(
        "deadline of {deadline_ms} ms exceeded (X-Timeout-Ms or grpc-timeout, else the server's --default-timeout-ms)"
    )]
    DeadlineExceeded {
        /// The deadline, milliseconds after the request arrived.
        deadline_ms: u64,
    },
    /// The scene names a map that was never uploaded or was evicted.
    #[error("unknown map {0:?}: upload it with PutMap (PUT /v1/maps/{{id}}) first")]
    UnknownMap(String),
    /// The session id is not open for this caller: never opened, closed, expired, or
    /// another tenant's.
    #[error(
        "unknown session {0:?}: never opened, closed, or idle past the server's --session-idle-timeout-s"
    )]
    UnknownSession(String),
    /// The session is busy with another call (a tick, or its opening).
    #[error("session {0:?} is busy with another call: send its ticks one at a time")]
    SessionBusy(String),
    /// The server keeps no more sessions now.
    #[error("no room for another session: {0}")]
    SessionLimit(String),
    /// The model failed on this request's batch.
    #[error("model failure: {0}")]
    Internal(String),
    /// The server is draining for shutdown, or not ready yet.
    #[error("{0}")]
    Unavailable(&'static str),
    /// No valid bearer token (the server was started with `--api-keys`).
    #[error("a valid bearer token is required (Authorization: Bearer <token>)")]
    Unauthenticated,
}

impl ServeError {
    /// What kind of failure it is, for the front ends to map.
    pub fn kind(&self) -> ErrorKind {
        match self {
            Self::Invalid(_) => ErrorKind::Invalid,
            Self::Malformed(_) | Self::Mistyped(_) => ErrorKind::Malformed,
            Self::TooLarge { .. } => ErrorKind::TooLarge,
            Self::UnsupportedMediaType(_) => ErrorKind::UnsupportedMediaType,
            Self::QueueFull { .. } => ErrorKind::QueueFull,
            Self::DeadlineExceeded { .. } => ErrorKind::DeadlineExceeded,
            Self::UnknownMap(_) => ErrorKind::UnknownMap,
            Self::UnknownSession(_) => ErrorKind::UnknownSession,
            Self::SessionBusy(_) => ErrorKind::SessionBusy,
            Self::SessionLimit(_) => ErrorKind::SessionLimit,
            Self::Internal(_) => ErrorKind::Internal,
            Self::Unavailable(_) => ErrorKind::Unavailable,
            Self::Unauthenticated => ErrorKind::Unauthenticated,
        }
    }

    /// The offending field, for validation errors.
    pub fn field(&self) -> Option<&str> {
        match self {
            Self::Invalid(e) | Self::Mistyped(e) => Some(&e.field),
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
}

/// The kinds of [`ServeError`], without their details: what the protocols map.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ErrorKind {
    /// A validation rule is broken.
    Invalid,
    /// The body is not a message of the expected type.
    Malformed,
    /// The body is over the size limit.
    TooLarge,
    /// The body's content type is not one the server reads.
    UnsupportedMediaType,
    /// The queue is full.
    QueueFull,
    /// The deadline passed.
    DeadlineExceeded,
    /// The map id is not stored.
    UnknownMap,
    /// The session is not open for this caller.
    UnknownSession,
    /// The session is busy with another call.
    SessionBusy,
    /// No room for another session.
    SessionLimit,
    /// The model failed.
    Internal,
    /// Not ready, or draining.
    Unavailable,
    /// No valid token.
    Unauthenticated,
}

impl ErrorKind {
    /// Every kind, for documents generated from the mappings.
    pub const ALL: [Self; 13] = [
        Self::Invalid,
        Self::Malformed,
        Self::TooLarge,
        Self::UnsupportedMediaType,
        Self::QueueFull,
        Self::DeadlineExceeded,
        Self::UnknownMap,
        Self::UnknownSession,
        Self::SessionBusy,
        Self::SessionLimit,
        Self::Internal,
        Self::Unavailable,
        Self::Unauthenticated,
    ];

    /// The canonical error code's name (the `google.rpc.Code` names gRPC uses), which HTTP
    /// error bodies carry as well so that clients of both protocols branch on one value.
    pub fn code_name(self) -> &'static str {
        match self {
            Self::Invalid | Self::Malformed | Self::UnsupportedMediaType => "INVALID_ARGUMENT",
            Self::TooLarge | Self::QueueFull | Self::SessionLimit => "RESOURCE_EXHAUSTED",
            Self::DeadlineExceeded => "DEADLINE_EXCEEDED",
            Self::UnknownMap | Self::UnknownSession => "NOT_FOUND",
            Self::SessionBusy => "ABORTED",
            Self::Internal => "INTERNAL",
            Self::Unavailable => "UNAVAILABLE",
            Self::Unauthenticated => "UNAUTHENTICATED",
        }
    }

    /// A short outcome label for metrics.
    pub fn outcome(self) -> &'static str {
        match self {
            Self::Invalid | Self::Malformed | Self::TooLarge | Self::UnsupportedMediaType => {
                "invalid"
            }
            Self::QueueFull => "queue_full",
            Self::DeadlineExceeded => "deadline",
            Self::UnknownMap => "unknown_map",
            Self::UnknownSession => "unknown_session",
            Self::SessionBusy => "session_busy",
            Self::SessionLimit => "session_limit",
            Self::Internal => "internal",
            Self::Unavailable => "unavailable",
            Self::Unauthenticated => "unauthenticated",
        }
    }
}

impl From<SceneError> for ServeError {
    fn from(error: SceneError) -> Self {
        Self::Invalid(error)
    }
}

//! The one error of the client library.

/// Why a call failed.
#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    /// The configuration names no endpoint.
    #[error("no endpoint configured: give at least one http://host:port")]
    NoEndpoint,
    /// The configuration asks for no connection to each endpoint.
    #[error("connections per endpoint: 0; give at least 1")]
    NoConnection,
    /// An endpoint is not a valid URI.
    #[error("endpoint {endpoint:?}: {source}")]
    Endpoint {
        /// The endpoint as given.
        endpoint: String,
        /// What is wrong with it.
        source: tonic::transport::Error,
    },
    /// The token cannot be sent as a header.
    #[error("the token is not a valid header value (printable ASCII only)")]
    Token,
    /// The server answered with an error status (after any retries).
    #[error("{endpoint}: {:?}: {}", .status.code(), .status.message())]
    Status {
        /// The endpoint that gave the final answer.
        endpoint: String,
        /// The status, with its metadata.
        status: Box<tonic::Status>,
    },
    /// A stream ended without its final prediction.
    #[error("{endpoint}: the stream ended before the final prediction")]
    Truncated {
        /// The endpoint streaming it.
        endpoint: String,
    },
    /// A request's scene breaks a rule the client checks itself.
    #[error("{0}")]
    Scene(#[from] amp_scene::SceneError),
    /// A scenario could not be read or turned into a request.
    #[error(transparent)]
    Scenario(#[from] amp_womd::WomdError),
}

impl ClientError {
    /// Whether the same call may succeed if made again: the server was unreachable, draining
    /// or full, or the connection broke mid-call (a stream ended early is one). The client
    /// retries these itself while its attempts last.
    pub fn is_transient(&self) -> bool {
        match self {
            Self::Status { status, .. } => crate::retry::retryable(status),
            Self::Truncated { .. } => true,
            _ => false,
        }
    }

    /// The gRPC code of a status error; `None` for errors that never reached a server.
    pub fn code(&self) -> Option<tonic::Code> {
        match self {
            Self::Status { status, .. } => Some(status.code()),
            Self::Truncated { .. } => Some(tonic::Code::Unavailable),
            _ => None,
        }
    }
}

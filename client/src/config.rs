//! How a [`crate::Client`] connects and when it tries again.

use std::time::Duration;

/// Where the servers are and how patient to be with them.
#[derive(Clone, Debug, PartialEq)]
pub struct ClientConfig {
    /// gRPC endpoints (`http://host:port`); calls go round-robin over them.
    pub endpoints: Vec<String>,
    /// Connections to each endpoint; calls go round-robin over them too. One HTTP/2
    /// connection carries any number of calls, but they then share its single reader and
    /// writer at both ends: a load test standing in for many simulators opens many.
    pub connections: usize,
    /// Limit on opening one connection.
    pub connect_timeout: Duration,
    /// Deadline of one attempt, sent to the server as `grpc-timeout` (for a stream: until its
    /// last message). `None` waits as long as the server takes.
    pub request_timeout: Option<Duration>,
    /// Retries on UNAVAILABLE and RESOURCE_EXHAUSTED.
    pub retry: RetryPolicy,
    /// Bearer token sent with every call, for a server started with `--api-keys`.
    pub token: Option<String>,
    /// For `https://` endpoints: a CA certificate (PEM) to trust besides the public roots, such
    /// as the one that signed a private server's certificate.
    pub ca_certificate: Option<Vec<u8>>,
}

impl ClientConfig {
    /// Defaults for `endpoints`: one connection to each, 2 s to connect, 30 s per attempt, [`RetryPolicy::default`].
    pub fn new<S: Into<String>>(endpoints: impl IntoIterator<Item = S>) -> Self {
        Self {
            endpoints: endpoints.into_iter().map(Into::into).collect(),
            connections: 1,
            connect_timeout: Duration::from_secs(2),
            request_timeout: Some(Duration::from_secs(30)),
            retry: RetryPolicy::default(),
            token: None,
            ca_certificate: None,
        }
    }
}

/// Exponential backoff with jitter. A server that answers RESOURCE_EXHAUSTED with a
/// `retry-after` is honoured (up to `max_backoff`) instead of the backoff.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RetryPolicy {
    /// Attempts in all, the first included; 1 never retries.
    pub max_attempts: u32,
    /// Wait before the first retry; doubled per retry.
    pub initial_backoff: Duration,
    /// Longest wait between attempts.
    pub max_backoff: Duration,
}

impl Default for RetryPolicy {
    /// 5 attempts, 50 ms doubling up to 2 s.
    fn default() -> Self {
        Self {
            max_attempts: 5,
            initial_backoff: Duration::from_millis(50),
            max_backoff: Duration::from_secs(2),
        }
    }
}

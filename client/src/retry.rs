//! When a failed attempt is worth another, and how long to wait before it.

use std::time::{Duration, SystemTime};

use amp_support::seeded::{Uniform, mix};
use tonic::{Code, Status};

use crate::config::RetryPolicy;

/// Whether a status is worth retrying: the server was unreachable, draining, or full, or the
/// connection broke before the answer (a server killed mid-call). Every other code is an
/// answer: a bad request stays bad, a deadline is spent. Predictions change nothing on the
/// server, so sending one again is safe.
pub(crate) fn retryable(status: &Status) -> bool {
    matches!(status.code(), Code::Unavailable | Code::ResourceExhausted) || broken(status)
}

/// A status this client made from a broken connection: tonic keeps the transport error as
/// its source (a server's status, read from its trailers, has none); its code is whatever the
/// HTTP/2 reset said (`Unknown`, `Cancelled`, `Internal`). The client's own timeout is also a
/// local `Cancelled`, and is not one.
fn broken(status: &Status) -> bool {
    let Some(source) = std::error::Error::source(status) else {
        return false;
    };
    let timed_out = std::iter::successors(Some(source), |e| e.source())
        .any(|e| e.is::<tonic::TimeoutExpired>());
    matches!(
        status.code(),
        Code::Unknown | Code::Cancelled | Code::Internal
    ) && !timed_out
}

/// The server's `retry-after` (whole seconds), where it sent one.
fn retry_after(status: &Status) -> Option<Duration> {
    let value = status.metadata().get("retry-after")?.to_str().ok()?;
    value.trim().parse::<u64>().ok().map(Duration::from_secs)
}

impl RetryPolicy {
    /// The wait before retry number `retry` (0 = the first) after `status`: the server's
    /// `retry-after` when given, else the exponential backoff, at most `max_backoff`, with
    /// jitter (between half and all of it) so that clients refused together do not return
    /// together.
    pub(crate) fn wait(&self, retry: u32, status: &Status) -> Duration {
        if let Some(after) = retry_after(status) {
            return after.min(self.max_backoff);
        }
        let backoff = self
            .initial_backoff
            .saturating_mul(1u32 << retry.min(16))
            .min(self.max_backoff);
        let nanos = SystemTime::now()
            .duration_since(SystemTime::UNIX_EPOCH)
            .map_or(0, |d| d.subsec_nanos());
        let jitter = 0.5 + 0.5 * Uniform::new(mix(u64::from(nanos) ^ u64::from(retry))).next_f64();
        backoff.mul_f64(jitter)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tonic::metadata::MetadataValue;

    #[test]
    fn backoff_doubles_with_jitter_and_is_capped() {
        let policy = RetryPolicy {
            max_attempts: 10,
            initial_backoff: Duration::from_millis(100),
            max_backoff: Duration::from_secs(1),
        };
        let status = Status::unavailable("down");
        for (retry, full) in [(0, 100), (1, 200), (2, 400), (3, 800), (4, 1000), (9, 1000)] {
            let wait = policy.wait(retry, &status).as_secs_f64() * 1e3;
            assert!(
                wait >= f64::from(full) / 2.0 - 1e-6 && wait <= f64::from(full) + 1e-6,
                "retry {retry}: {wait} ms outside [{}, {full}]",
                full / 2
            );
        }
    }

    #[test]
    fn retry_after_is_honoured_up_to_the_cap() {
        let policy = RetryPolicy::default();
        let mut status = Status::resource_exhausted("queue full");
        status
            .metadata_mut()
            .insert("retry-after", MetadataValue::from_static("1"));
        assert_eq!(policy.wait(0, &status), Duration::from_secs(1));
        status
            .metadata_mut()
            .insert("retry-after", MetadataValue::from_static("3600"));
        assert_eq!(policy.wait(0, &status), policy.max_backoff);
    }

    #[test]
    fn a_broken_connection_is_retried_but_not_a_timeout_or_a_server_status() {
        let reset = Status::from_error(Box::new(std::io::Error::other("connection reset")));
        assert_eq!(reset.code(), Code::Unknown);
        assert!(retryable(&reset));
        let timeout = Status::from_error(Box::new(tonic::TimeoutExpired(())));
        assert!(!retryable(&timeout), "{timeout:?}");
        assert!(!retryable(&Status::unknown("a server's own UNKNOWN")));
        assert!(!retryable(&Status::internal("model failure")));
    }

    #[test]
    fn only_unavailable_and_resource_exhausted_are_retried() {
        assert!(retryable(&Status::unavailable("")));
        assert!(retryable(&Status::resource_exhausted("")));
        for status in [
            Status::invalid_argument(""),
            Status::deadline_exceeded(""),
            Status::not_found(""),
            Status::internal(""),
        ] {
            assert!(!retryable(&status), "{:?}", status.code());
        }
    }
}

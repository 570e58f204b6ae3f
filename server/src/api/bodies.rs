//! HTTP request bodies, read under a byte budget: at most the budget's worth of bodies is held
//! at once (as each declares by `Content-Length`, or the largest allowed when it does not say),
//! until each is decoded. Without it many maximal bodies at once take that many times the
//! memory of one, enough to end a pod (docs/deployment.md, "Reliability").

use std::sync::Arc;

use axum::{
    body::Bytes,
    http::{HeaderMap, header},
};
use tokio::sync::{OwnedSemaphorePermit, Semaphore};

use crate::error::ServeError;

/// The budget is counted in KiB (a semaphore's permits are `u32`).
const UNIT: usize = 1024;

/// The HTTP port's body budget.
#[derive(Debug)]
pub(crate) struct Bodies {
    budget: Arc<Semaphore>,
    budget_units: u32,
    max_bytes: usize,
}

/// A body read whole, holding its share of the budget until dropped.
#[derive(Debug)]
pub(crate) struct Body {
    /// The bytes.
    pub(crate) bytes: Bytes,
    _budget: OwnedSemaphorePermit,
}

impl Bodies {
    /// Bodies of at most `max_bytes` each and `budget_bytes` together.
    pub(crate) fn new(budget_bytes: usize, max_bytes: usize) -> Self {
        let budget_units = u32::try_from(budget_bytes.div_ceil(UNIT))
            .unwrap_or(u32::MAX)
            .min(Semaphore::MAX_PERMITS as u32)
            .max(1);
        Self {
            budget: Arc::new(Semaphore::new(budget_units as usize)),
            budget_units,
            max_bytes,
        }
    }

    /// Waits for budget for the body `headers` announce, then reads it whole.
    pub(crate) async fn read(
        &self,
        headers: &HeaderMap,
        body: axum::body::Body,
    ) -> Result<Body, ServeError> {
        let too_large = || ServeError::TooLarge {
            limit: self.max_bytes,
        };
        let declared = match headers.get(header::CONTENT_LENGTH) {
            None => self.max_bytes,
            Some(value) => value
                .to_str()
                .ok()
                .and_then(|v| v.parse::<usize>().ok())
                .ok_or_else(|| ServeError::Malformed("Content-Length is not a number".into()))?,
        };
        if declared > self.max_bytes {
            return Err(too_large());
        }
        let units = u32::try_from(declared.div_ceil(UNIT))
            .unwrap_or(u32::MAX)
            .clamp(1, self.budget_units);
        let budget = self
            .budget
            .clone()
            .acquire_many_owned(units)
            .await
            .map_err(|_| ServeError::Unavailable("shutting down"))?;
        let bytes = axum::body::to_bytes(body, self.max_bytes)
            .await
            .map_err(|e| {
                let over = std::error::Error::source(&e)
                    .is_some_and(|s| s.is::<http_body_util::LengthLimitError>());
                if over {
                    too_large()
                } else {
                    ServeError::Malformed(format!("request body: {e}"))
                }
            })?;
        Ok(Body {
            bytes,
            _budget: budget,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn headers(length: usize) -> HeaderMap {
        let mut headers = HeaderMap::new();
        headers.insert(header::CONTENT_LENGTH, length.into());
        headers
    }

    #[tokio::test]
    async fn bodies_beyond_the_budget_wait_until_one_is_dropped() {
        let bodies = Bodies::new(10 * UNIT, 8 * UNIT);
        let first = bodies
            .read(&headers(6 * UNIT), vec![1u8; 6 * UNIT].into())
            .await
            .unwrap();
        assert_eq!(first.bytes.len(), 6 * UNIT);
        let announced = headers(6 * UNIT);
        let second = bodies.read(&announced, vec![2u8; 6 * UNIT].into());
        tokio::pin!(second);
        let waited = tokio::time::timeout(std::time::Duration::from_millis(50), &mut second).await;
        assert!(waited.is_err(), "12 KiB held with a budget of 10 KiB");
        drop(first);
        let second = second.await.unwrap();
        assert_eq!(second.bytes[0], 2);
    }

    #[tokio::test]
    async fn oversized_and_lying_bodies_are_refused() {
        let bodies = Bodies::new(100 * UNIT, 8 * UNIT);
        let declared = bodies
            .read(&headers(9 * UNIT), vec![0u8; 10].into())
            .await
            .unwrap_err();
        assert_eq!(declared, ServeError::TooLarge { limit: 8 * UNIT });
        let unannounced = bodies
            .read(&HeaderMap::new(), vec![0u8; 9 * UNIT].into())
            .await
            .unwrap_err();
        assert_eq!(unannounced, ServeError::TooLarge { limit: 8 * UNIT });
        let mut bad = HeaderMap::new();
        bad.insert(header::CONTENT_LENGTH, "lots".parse().unwrap());
        let bad = bodies.read(&bad, Vec::new().into()).await.unwrap_err();
        assert!(matches!(bad, ServeError::Malformed(_)), "{bad}");
    }
}

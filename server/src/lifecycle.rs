//! The server's one lifecycle value. Readiness (`/ready`, gRPC health), whether submissions are
//! taken, when the inference thread may exit and when the listeners close are all read from it,
//! so they cannot disagree.

use std::sync::Arc;

use tokio::sync::watch;

/// Where the server is in its life; phases only move forward.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub(crate) enum Phase {
    /// Loading and warming up: only the warm-up prediction is queued.
    Starting,
    /// Serving.
    Ready,
    /// Refusing new work while admitted and queued requests finish.
    Draining,
    /// Done: the listeners close.
    Stopped,
}

/// A shared handle on the phase (cheap to clone).
#[derive(Debug, Clone)]
pub(crate) struct Lifecycle {
    phase: Arc<watch::Sender<Phase>>,
}

impl Default for Lifecycle {
    fn default() -> Self {
        Self {
            phase: Arc::new(watch::Sender::new(Phase::Starting)),
        }
    }
}

impl Lifecycle {
    /// The current phase.
    pub(crate) fn phase(&self) -> Phase {
        *self.phase.borrow()
    }

    /// Whether new requests are taken.
    pub(crate) fn is_ready(&self) -> bool {
        self.phase() == Phase::Ready
    }

    /// Moves on to `phase`; a phase already passed is kept (phases never go back).
    pub(crate) fn advance(&self, phase: Phase) {
        self.phase.send_if_modified(|current| {
            let moved = phase > *current;
            if moved {
                *current = phase;
            }
            moved
        });
    }

    /// Waits until the server has reached `phase` (at once if it has).
    pub(crate) async fn reached(&self, phase: Phase) {
        let mut receiver = self.phase.subscribe();
        let _ = receiver.wait_for(|current| *current >= phase).await;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn phases_only_move_forward() {
        let lifecycle = Lifecycle::default();
        assert_eq!(lifecycle.phase(), Phase::Starting);
        assert!(!lifecycle.is_ready());
        lifecycle.advance(Phase::Ready);
        assert!(lifecycle.is_ready());
        lifecycle.advance(Phase::Draining);
        lifecycle.advance(Phase::Ready);
        assert_eq!(
            lifecycle.phase(),
            Phase::Draining,
            "draining is never undone"
        );
        assert!(!lifecycle.clone().is_ready(), "clones share the phase");
    }

    #[tokio::test]
    async fn waiters_wake_when_the_phase_is_reached() {
        let lifecycle = Lifecycle::default();
        let waiter = tokio::spawn({
            let lifecycle = lifecycle.clone();
            async move { lifecycle.reached(Phase::Stopped).await }
        });
        lifecycle.advance(Phase::Ready);
        tokio::task::yield_now().await;
        assert!(!waiter.is_finished());
        lifecycle.advance(Phase::Stopped);
        tokio::time::timeout(std::time::Duration::from_secs(5), waiter)
            .await
            .expect("woken at Stopped")
            .expect("the waiter did not panic");
    }
}

//! The table of open sessions: who owns each, which are busy with a tick, and the limits
//! (how many, how many bytes, how long idle). Generic over what a session holds, so the rules
//! are tested without a model.

use std::{
    collections::HashMap,
    sync::{Mutex, MutexGuard},
    time::{Duration, Instant},
};

use crate::{auth::Tenant, error::ServeError, observability};

/// The limits of the table, from the server's flags.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct SessionLimits {
    /// Sessions open at once at most (`--max-sessions`).
    pub max_sessions: usize,
    /// Bytes the sessions' model states may hold together (`--session-memory-mib`): a new
    /// session is refused while they hold this much.
    pub memory_bytes: usize,
    /// A session without a call for this long is closed (`--session-idle-timeout-s`).
    pub idle_timeout: Duration,
}

/// Why a session left the table, the `reason` label of `amp_session_evictions_total`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Closed {
    /// The caller closed it.
    ByCaller,
    /// It went unused past the idle timeout.
    Idle,
    /// The model failed on its tick.
    Failed,
    /// The server shut down.
    Drained,
}

impl Closed {
    fn label(self) -> &'static str {
        match self {
            Self::ByCaller => "closed",
            Self::Idle => "idle",
            Self::Failed => "failed",
            Self::Drained => "drained",
        }
    }
}

#[derive(Debug)]
struct Slot<S> {
    tenant: Tenant,
    last_used: Instant,
    /// None while a call has it out (opening, or ticking).
    session: Option<S>,
    /// Bytes its model state held when it was last put back.
    bytes: usize,
}

/// Whether reading a session keeps it from its idle timeout.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Use {
    /// A caller's call: the session is in use.
    Call,
    /// An onlooker (a viewer following the session): a session nobody calls still expires.
    Watch,
}

/// The open sessions, by id.
#[derive(Debug)]
pub(crate) struct SessionStore<S> {
    limits: SessionLimits,
    slots: Mutex<HashMap<String, Slot<S>>>,
}

impl<S> SessionStore<S> {
    /// An empty table with `limits`.
    pub(crate) fn new(limits: SessionLimits) -> Self {
        Self {
            limits,
            slots: Mutex::new(HashMap::new()),
        }
    }

    /// Its limits.
    pub(crate) fn limits(&self) -> SessionLimits {
        self.limits
    }

    fn lock(&self) -> MutexGuard<'_, HashMap<String, Slot<S>>> {
        // A panic while holding the lock leaves a map that is still consistent.
        self.slots.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Reserves `id` for a session `tenant` is opening (busy until [`Self::put`]), or refuses
    /// when the table is at its limits. Idle sessions are closed first.
    pub(crate) fn reserve(
        &self,
        tenant: &Tenant,
        id: &str,
        now: Instant,
    ) -> Result<(), ServeError> {
        let mut slots = self.lock();
        self.sweep_locked(&mut slots, now);
        if slots.len() >= self.limits.max_sessions {
            return Err(ServeError::SessionLimit(format!(
                "{} sessions are open, the most the server keeps (--max-sessions)",
                slots.len()
            )));
        }
        let bytes: usize = slots.values().map(|s| s.bytes).sum();
        if bytes >= self.limits.memory_bytes {
            return Err(ServeError::SessionLimit(format!(
                "the open sessions hold {bytes} bytes, at least the server's budget of {} \
                 (--session-memory-mib)",
                self.limits.memory_bytes
            )));
        }
        slots.insert(
            id.to_owned(),
            Slot {
                tenant: tenant.clone(),
                last_used: now,
                session: None,
                bytes: 0,
            },
        );
        report(&slots);
        Ok(())
    }

    /// Takes session `id` of `tenant` out for a call; another tenant's session is as unknown
    /// as one never opened, and one out for another call is busy.
    pub(crate) fn take(&self, tenant: &Tenant, id: &str, now: Instant) -> Result<S, ServeError> {
        let mut slots = self.lock();
        let slot = owned(&mut slots, tenant, id)?;
        slot.last_used = now;
        slot.session
            .take()
            .ok_or_else(|| ServeError::SessionBusy(id.to_owned()))
    }

    /// Reads session `id` of `tenant` in place, without taking it out (`None` while a call
    /// has it out); a [`Use::Call`] counts as the session being used (its idle timeout starts
    /// again), a [`Use::Watch`] does not.
    pub(crate) fn inspect<T>(
        &self,
        tenant: &Tenant,
        id: &str,
        use_: Use,
        read: impl FnOnce(Option<&S>) -> T,
    ) -> Result<T, ServeError> {
        let mut slots = self.lock();
        let slot = owned(&mut slots, tenant, id)?;
        if use_ == Use::Call {
            slot.last_used = Instant::now();
        }
        Ok(read(slot.session.as_ref()))
    }

    /// Puts a session taken out (or reserved) back, holding `bytes`; a session whose slot is
    /// gone meanwhile (the server drained) is dropped.
    pub(crate) fn put(&self, id: &str, session: S, bytes: usize, now: Instant) {
        let mut slots = self.lock();
        if let Some(slot) = slots.get_mut(id) {
            slot.session = Some(session);
            slot.bytes = bytes;
            slot.last_used = now;
        }
        report(&slots);
    }

    /// Removes session `id` of `tenant`: closed by its caller, or (from a call that had it
    /// out) failed. A session out for another call is busy, and stays.
    pub(crate) fn remove(
        &self,
        tenant: &Tenant,
        id: &str,
        why: Closed,
    ) -> Result<Option<S>, ServeError> {
        let mut slots = self.lock();
        let slot = owned(&mut slots, tenant, id)?;
        if slot.session.is_none() && why == Closed::ByCaller {
            return Err(ServeError::SessionBusy(id.to_owned()));
        }
        let slot = slots.remove(id).and_then(|s| s.session);
        observability::session_evicted(why.label(), 1);
        report(&slots);
        Ok(slot)
    }

    /// Closes the sessions idle past the timeout; returns how many.
    pub(crate) fn sweep(&self, now: Instant) -> usize {
        let mut slots = self.lock();
        self.sweep_locked(&mut slots, now)
    }

    fn sweep_locked(&self, slots: &mut HashMap<String, Slot<S>>, now: Instant) -> usize {
        let before = slots.len();
        let timeout = self.limits.idle_timeout;
        slots.retain(|_, s| s.session.is_none() || now.duration_since(s.last_used) < timeout);
        let evicted = before - slots.len();
        if evicted > 0 {
            observability::session_evicted(Closed::Idle.label(), evicted);
            report(slots);
        }
        evicted
    }

    /// Closes every session (the server is shutting down: no tick will be taken any more); one
    /// out for a tick is dropped when that tick puts it back. Returns how many.
    pub(crate) fn drain(&self) -> usize {
        let mut slots = self.lock();
        let drained = slots.len();
        slots.clear();
        observability::session_evicted(Closed::Drained.label(), drained);
        report(&slots);
        drained
    }

    /// Sessions open (busy ones included).
    #[cfg(test)]
    pub(crate) fn len(&self) -> usize {
        self.lock().len()
    }
}

/// Session `id` if `tenant` owns it.
fn owned<'a, S>(
    slots: &'a mut HashMap<String, Slot<S>>,
    tenant: &Tenant,
    id: &str,
) -> Result<&'a mut Slot<S>, ServeError> {
    slots
        .get_mut(id)
        .filter(|s| &s.tenant == tenant)
        .ok_or_else(|| ServeError::UnknownSession(id.to_owned()))
}

fn report<S>(slots: &HashMap<String, Slot<S>>) {
    observability::sessions(slots.len(), slots.values().map(|s| s.bytes).sum());
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::error::ErrorKind;

    const LIMITS: SessionLimits = SessionLimits {
        max_sessions: 2,
        memory_bytes: 1000,
        idle_timeout: Duration::from_secs(10),
    };

    fn opened(store: &SessionStore<u32>, tenant: &Tenant, id: &str, bytes: usize, now: Instant) {
        store.reserve(tenant, id, now).unwrap();
        store.put(id, 7, bytes, now);
    }

    #[test]
    fn a_session_is_its_tenants_alone_and_busy_while_out() {
        let (a, b) = (Tenant::named("a"), Tenant::named("b"));
        let store = SessionStore::new(LIMITS);
        let now = Instant::now();
        opened(&store, &a, "s1", 10, now);
        let kind = |r: Result<u32, ServeError>| r.unwrap_err().kind();
        assert_eq!(kind(store.take(&b, "s1", now)), ErrorKind::UnknownSession);
        assert_eq!(kind(store.take(&a, "nope", now)), ErrorKind::UnknownSession);
        assert_eq!(store.take(&a, "s1", now).unwrap(), 7);
        assert_eq!(kind(store.take(&a, "s1", now)), ErrorKind::SessionBusy);
        assert_eq!(
            store.remove(&a, "s1", Closed::ByCaller).unwrap_err().kind(),
            ErrorKind::SessionBusy
        );
        assert_eq!(
            store.inspect(&a, "s1", Use::Call, |s| s.copied()).unwrap(),
            None
        );
        store.put("s1", 8, 10, now);
        assert_eq!(
            store.inspect(&a, "s1", Use::Call, |s| s.copied()).unwrap(),
            Some(8)
        );
        assert_eq!(
            store.remove(&b, "s1", Closed::ByCaller).unwrap_err().kind(),
            ErrorKind::UnknownSession
        );
        assert_eq!(store.remove(&a, "s1", Closed::ByCaller).unwrap(), Some(8));
        assert_eq!(store.len(), 0);
    }

    #[test]
    fn a_watcher_does_not_keep_a_session_from_its_idle_timeout_a_call_does() {
        let tenant = Tenant::anonymous();
        let store = SessionStore::new(LIMITS);
        let long_ago = Instant::now().checked_sub(Duration::from_secs(20)).unwrap();
        opened(&store, &tenant, "watched", 10, long_ago);
        opened(&store, &tenant, "called", 10, long_ago);
        let read = |id: &str, use_| store.inspect(&tenant, id, use_, |s| s.copied()).unwrap();
        assert_eq!(read("watched", Use::Watch), Some(7));
        assert_eq!(read("called", Use::Call), Some(7));
        assert_eq!(store.sweep(Instant::now()), 1, "the watched one only");
        assert_eq!(read("called", Use::Watch), Some(7));
    }

    #[test]
    fn the_limits_refuse_new_sessions_and_idle_ones_close() {
        let tenant = Tenant::anonymous();
        let store = SessionStore::new(LIMITS);
        let start = Instant::now();
        opened(&store, &tenant, "s1", 10, start);
        opened(&store, &tenant, "s2", 10, start);
        let full = store.reserve(&tenant, "s3", start).unwrap_err();
        assert_eq!(full.kind(), ErrorKind::SessionLimit);
        assert!(full.to_string().contains("--max-sessions"), "{full}");
        let later = start + Duration::from_secs(5);
        store.take(&tenant, "s2", later).unwrap();
        store.put("s2", 7, 10, later);
        assert_eq!(store.sweep(start + Duration::from_secs(11)), 1, "s1 only");
        assert_eq!(
            store.take(&tenant, "s1", later).unwrap_err().kind(),
            ErrorKind::UnknownSession
        );
        store.reserve(&tenant, "s4", later).unwrap();
        let busy = start + Duration::from_secs(60);
        assert_eq!(store.sweep(busy), 1, "s2 is idle; s4, being opened, is not");
        assert_eq!(store.len(), 1);

        let heavy = SessionStore::new(LIMITS);
        opened(&heavy, &tenant, "big", 1000, start);
        let over = heavy.reserve(&tenant, "next", start).unwrap_err();
        assert!(over.to_string().contains("--session-memory-mib"), "{over}");
        assert_eq!(heavy.drain(), 1);
        assert_eq!(heavy.len(), 0);
    }
}

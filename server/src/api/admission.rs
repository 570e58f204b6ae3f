//! Refusal from the headers: a prediction call that arrives while the server is unready or its
//! queue is full is answered before its body is read. Under overload most calls are refused,
//! and each would otherwise cost the upload of its scene (up to `--max-request-mib`) and, on
//! gRPC, its decoding on an async worker: work that delays the refusals themselves and every
//! probe sharing the workers. The service checks again once the body is in (the queue may
//! have filled meanwhile), so this layer only saves work; it never admits anything.

use std::{
    future::{Future, Ready, ready},
    sync::Arc,
    task::{Context, Poll},
};

use futures::future::Either;

use crate::{error::ServeError, observability::Protocol, service::Service};

/// A port's service with its prediction paths (`paths`) gated by [`Service::admit`]; a
/// refused call gets `refuse(error)`, the protocol's own answer.
#[derive(Debug)]
pub(crate) struct Admitted<S, R> {
    inner: S,
    service: Arc<Service>,
    protocol: Protocol,
    paths: &'static [&'static str],
    refuse: fn(ServeError) -> R,
}

// By hand: a derive would require `R: Clone`, and responses are not.
impl<S: Clone, R> Clone for Admitted<S, R> {
    fn clone(&self) -> Self {
        Self {
            inner: self.inner.clone(),
            service: self.service.clone(),
            protocol: self.protocol,
            paths: self.paths,
            refuse: self.refuse,
        }
    }
}

impl<S, R> Admitted<S, R> {
    /// `inner`, whose calls to `paths` over `protocol` are admitted by `service` first.
    pub(crate) fn new(
        inner: S,
        service: Arc<Service>,
        protocol: Protocol,
        paths: &'static [&'static str],
        refuse: fn(ServeError) -> R,
    ) -> Self {
        Self {
            inner,
            service,
            protocol,
            paths,
            refuse,
        }
    }
}

impl<S, B, R> tower_service::Service<http::Request<B>> for Admitted<S, R>
where
    S: tower_service::Service<http::Request<B>, Response = R>,
    S::Future: Future<Output = Result<R, S::Error>>,
{
    type Response = R;
    type Error = S::Error;
    type Future = Either<S::Future, Ready<Result<R, S::Error>>>;

    fn poll_ready(&mut self, cx: &mut Context<'_>) -> Poll<Result<(), S::Error>> {
        self.inner.poll_ready(cx)
    }

    fn call(&mut self, request: http::Request<B>) -> Self::Future {
        if self.paths.contains(&request.uri().path())
            && let Err(refused) = self.service.admit(self.protocol)
        {
            return Either::Right(ready(Ok((self.refuse)(refused))));
        }
        Either::Left(self.inner.call(request))
    }
}

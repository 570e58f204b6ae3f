//! Bearer-token authentication: one layer in front of both ports, off unless `--api-keys` names
//! a key file. Each key belongs to a tenant; the tenant travels with the request (an extension)
//! so that uploaded maps are the tenant's own. The file holds SHA-256 digests of the tokens,
//! never the tokens, and a presented token is compared with every digest in constant time.
//!
//! Key file: one `tenant sha256-hex-of-token` per line; `#` starts a comment. Make a line with
//! `printf %s "$TOKEN" | sha256sum`.

use std::{
    future::Future,
    path::Path,
    pin::Pin,
    sync::Arc,
    task::{Context, Poll},
};

use sha2::{Digest, Sha256};
use subtle::ConstantTimeEq;

use crate::error::ServeError;

/// Who a request is from: the tenant of its token, or [`Tenant::anonymous`] when
/// authentication is off.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub(crate) struct Tenant(Arc<str>);

impl Tenant {
    /// The one tenant of a server without keys.
    pub(crate) fn anonymous() -> Self {
        Self(Arc::from(""))
    }

    /// The tenant called `name` in a key file.
    pub(crate) fn named(name: &str) -> Self {
        Self(Arc::from(name))
    }

    /// The tenant the token layer put in a request's extensions; none only if the layer was
    /// bypassed, which is refused.
    pub(crate) fn required(found: Option<&Tenant>) -> Result<Self, ServeError> {
        found.cloned().ok_or(ServeError::Unauthenticated)
    }
}

/// The keys of `--api-keys`.
#[derive(Debug)]
pub(crate) struct ApiKeys {
    keys: Vec<(Tenant, [u8; 32])>,
}

impl ApiKeys {
    /// Reads a key file; the error names the line.
    pub(crate) fn load(path: &Path) -> Result<Self, String> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| format!("--api-keys {}: {e}", path.display()))?;
        let mut keys = Vec::new();
        for (n, line) in text.lines().enumerate() {
            let line = line.split('#').next().unwrap_or_default().trim();
            if line.is_empty() {
                continue;
            }
            let bad = |why: &str| format!("--api-keys {} line {}: {why}", path.display(), n + 1);
            let (tenant, digest) = line
                .split_once(char::is_whitespace)
                .ok_or_else(|| bad("expected `tenant sha256-hex`"))?;
            let mut hash = [0u8; 32];
            hex::decode_to_slice(digest.trim(), &mut hash)
                .map_err(|_| bad("the digest must be 64 hex digits (sha256sum of the token)"))?;
            keys.push((Tenant::named(tenant), hash));
        }
        if keys.is_empty() {
            return Err(format!("--api-keys {}: no keys", path.display()));
        }
        Ok(Self { keys })
    }

    /// The tenant whose key `token` is. Every digest is compared, in constant time.
    fn tenant(&self, token: &str) -> Option<Tenant> {
        let presented: [u8; 32] = Sha256::digest(token.as_bytes()).into();
        let mut found = None;
        for (tenant, digest) in &self.keys {
            if bool::from(presented.ct_eq(digest)) {
                found = Some(tenant.clone());
            }
        }
        found
    }
}

/// Paths open without a token: the probes, and the viewer's page (static: everything it
/// shows comes from calls that need the token).
const OPEN: [&str; 5] = [
    "/health",
    "/ready",
    "/grpc.health.v1.Health/Check",
    "/grpc.health.v1.Health/Watch",
    "/",
];

/// A port's service behind the token check. Requests that pass carry their [`Tenant`];
/// the others get `refuse()`, the protocol's own UNAUTHENTICATED answer.
#[derive(Debug)]
pub(crate) struct Authenticated<S, R> {
    inner: S,
    keys: Option<Arc<ApiKeys>>,
    refuse: fn() -> R,
}

// By hand: a derive would require `R: Clone`, and responses are not.
impl<S: Clone, R> Clone for Authenticated<S, R> {
    fn clone(&self) -> Self {
        Self {
            inner: self.inner.clone(),
            keys: self.keys.clone(),
            refuse: self.refuse,
        }
    }
}

impl<S, R> Authenticated<S, R> {
    /// `inner`, checked against `keys` (none: every request is the anonymous tenant's).
    pub(crate) fn new(inner: S, keys: Option<Arc<ApiKeys>>, refuse: fn() -> R) -> Self {
        Self {
            inner,
            keys,
            refuse,
        }
    }
}

impl<S, B, R> tower_service::Service<http::Request<B>> for Authenticated<S, R>
where
    S: tower_service::Service<http::Request<B>, Response = R>,
    S::Future: Send + 'static,
    R: Send + 'static,
{
    type Response = R;
    type Error = S::Error;
    type Future = Pin<Box<dyn Future<Output = Result<R, S::Error>> + Send>>;

    fn poll_ready(&mut self, cx: &mut Context<'_>) -> Poll<Result<(), S::Error>> {
        self.inner.poll_ready(cx)
    }

    fn call(&mut self, mut request: http::Request<B>) -> Self::Future {
        let open = OPEN.contains(&request.uri().path());
        let tenant = match &self.keys {
            None => Some(Tenant::anonymous()),
            Some(keys) => bearer(request.headers()).and_then(|token| keys.tenant(token)),
        };
        match tenant {
            Some(tenant) => {
                request.extensions_mut().insert(tenant);
            }
            None if open => {}
            None => {
                crate::observability::unauthenticated();
                let refused = (self.refuse)();
                return Box::pin(async move { Ok(refused) });
            }
        }
        Box::pin(self.inner.call(request))
    }
}

/// The token of an `Authorization: Bearer ...` header.
fn bearer(headers: &http::HeaderMap) -> Option<&str> {
    let value = headers.get(http::header::AUTHORIZATION)?.to_str().ok()?;
    let (scheme, token) = value.split_once(' ')?;
    scheme.eq_ignore_ascii_case("bearer").then(|| token.trim())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn keys(text: &str) -> Result<ApiKeys, String> {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("keys");
        std::fs::write(&path, text).unwrap();
        ApiKeys::load(&path)
    }

    fn digest(token: &str) -> String {
        hex::encode(Sha256::digest(token.as_bytes()))
    }

    #[test]
    fn tokens_map_to_their_tenants() {
        let keys = keys(&format!(
            "# tenants\nalpha {}\n\nbeta {}  # second\n",
            digest("a-token"),
            digest("b-token")
        ))
        .unwrap();
        assert_eq!(keys.tenant("a-token"), Some(Tenant::named("alpha")));
        assert_eq!(keys.tenant("b-token"), Some(Tenant::named("beta")));
        assert!(keys.tenant("a-token ").is_none());
        assert!(keys.tenant("").is_none());
    }

    #[test]
    fn bad_key_files_name_the_line() {
        let err = keys("alpha nothex\n").unwrap_err();
        assert!(
            err.contains("line 1") && err.contains("64 hex digits"),
            "{err}"
        );
        let err = keys(&format!("# c\nalpha {}\nlonely\n", digest("x"))).unwrap_err();
        assert!(err.contains("line 3"), "{err}");
        assert!(keys("# only comments\n").unwrap_err().contains("no keys"));
    }

    #[test]
    fn only_bearer_headers_carry_tokens() {
        let mut headers = http::HeaderMap::new();
        assert_eq!(bearer(&headers), None);
        headers.insert(http::header::AUTHORIZATION, "Basic abc".parse().unwrap());
        assert_eq!(bearer(&headers), None);
        headers.insert(http::header::AUTHORIZATION, "bearer tok".parse().unwrap());
        assert_eq!(bearer(&headers), Some("tok"));
    }
}

//! TLS on both ports (rustls with the ring provider), off unless `--tls-cert` and `--tls-key`
//! name PEM files. The certificate is read once at start; a bad file stops the start with the
//! file named.

use std::{path::Path, sync::Arc};

use rustls::pki_types::{CertificateDer, PrivateKeyDer, pem::PemObject};
use tokio_rustls::TlsAcceptor;

use crate::connections::Protocols;

/// A certificate chain and its private key, read once for every port.
#[derive(Debug)]
pub(crate) struct Identity {
    chain: Vec<CertificateDer<'static>>,
    key: PrivateKeyDer<'static>,
}

impl Identity {
    /// Reads the chain in `cert` and its private key in `key`; the error names the flag.
    pub(crate) fn load(cert: &Path, key: &Path) -> Result<Self, String> {
        let chain = CertificateDer::pem_file_iter(cert)
            .and_then(Iterator::collect::<Result<Vec<_>, _>>)
            .map_err(|e| format!("--tls-cert {}: {e}", cert.display()))?;
        if chain.is_empty() {
            return Err(format!("--tls-cert {}: no certificate", cert.display()));
        }
        let key = PrivateKeyDer::from_pem_file(key)
            .map_err(|e| format!("--tls-key {}: {e}", key.display()))?;
        Ok(Self { chain, key })
    }

    /// An acceptor for a port speaking `protocols` (announced by ALPN).
    pub(crate) fn acceptor(&self, protocols: Protocols) -> Result<TlsAcceptor, String> {
        // ring builds with nothing but a C compiler (aws-lc-rs wants more of a fresh machine);
        // it lacks only the post-quantum key exchange, hence the deprecation.
        #[allow(deprecated)]
        let provider = Arc::new(rustls::crypto::ring::default_provider());
        let mut config = rustls::ServerConfig::builder_with_provider(provider)
            .with_safe_default_protocol_versions()
            .map_err(|e| format!("TLS: {e}"))?
            .with_no_client_auth()
            .with_single_cert(self.chain.clone(), self.key.clone_key())
            .map_err(|e| format!("--tls-cert and --tls-key do not make a certificate: {e}"))?;
        config.alpn_protocols = match protocols {
            Protocols::Http2 => vec![b"h2".to_vec()],
            Protocols::Any => vec![b"h2".to_vec(), b"http/1.1".to_vec()],
        };
        Ok(TlsAcceptor::from(Arc::new(config)))
    }
}

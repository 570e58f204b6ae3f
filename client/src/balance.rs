//! Client-side balancing: one lazily connected channel per endpoint, calls taken round-robin.
//! A retry goes to the next endpoint, so a server that is down costs an attempt, not the call.
//! Lazy channels reconnect by themselves, so a restarted server is used again without help.
//! `https://` endpoints speak TLS, trusting the public roots and the configured CA.

use std::sync::atomic::{AtomicUsize, Ordering};

use amp_proto::amp::v1::motion_predictor_client::MotionPredictorClient;
use tonic::transport::{Certificate, Channel, ClientTlsConfig, Endpoint};

use crate::{config::ClientConfig, error::ClientError};

/// The configured servers.
#[derive(Debug)]
pub(crate) struct Endpoints {
    channels: Vec<(String, Channel)>,
    next: AtomicUsize,
}

impl Endpoints {
    /// One lazy channel per endpoint (needs a Tokio runtime: the channel's worker is spawned).
    pub(crate) fn new(config: &ClientConfig) -> Result<Self, ClientError> {
        if config.endpoints.is_empty() {
            return Err(ClientError::NoEndpoint);
        }
        let channels = config
            .endpoints
            .iter()
            .map(|name| {
                let invalid = |source| ClientError::Endpoint {
                    endpoint: name.clone(),
                    source,
                };
                let mut endpoint = Endpoint::from_shared(name.clone())
                    .map_err(invalid)?
                    .connect_timeout(config.connect_timeout)
                    .tcp_nodelay(true);
                if name.starts_with("https://") {
                    let mut tls = ClientTlsConfig::new().with_webpki_roots();
                    if let Some(pem) = &config.ca_certificate {
                        tls = tls.ca_certificate(Certificate::from_pem(pem));
                    }
                    endpoint = endpoint.tls_config(tls).map_err(invalid)?;
                }
                Ok((name.clone(), endpoint.connect_lazy()))
            })
            .collect::<Result<_, ClientError>>()?;
        Ok(Self {
            channels,
            next: AtomicUsize::new(0),
        })
    }

    /// How many endpoints there are.
    pub(crate) fn len(&self) -> usize {
        self.channels.len()
    }

    /// The endpoint a new call starts on.
    pub(crate) fn start(&self) -> usize {
        self.next.fetch_add(1, Ordering::Relaxed) % self.channels.len()
    }

    /// Endpoint `index` (modulo their number): its name and a client on its channel.
    pub(crate) fn get(&self, index: usize) -> (&str, MotionPredictorClient<Channel>) {
        let (name, channel) = &self.channels[index % self.channels.len()];
        let client = MotionPredictorClient::new(channel.clone())
            .max_decoding_message_size(usize::MAX)
            .max_encoding_message_size(usize::MAX);
        (name, client)
    }
}

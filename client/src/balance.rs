//! Client-side balancing: lazily connected channels to each endpoint (`connections` of them),
//! calls taken round-robin over endpoints and, within each, over its channels. A retry goes to
//! the next endpoint, so a server that is down costs an attempt, not the call.
//! Lazy channels reconnect by themselves, so a restarted server is used again without help.
//! `https://` endpoints speak TLS, trusting the public roots and the configured CA.

use std::sync::atomic::{AtomicUsize, Ordering};

use amp_proto::amp::v1::motion_predictor_client::MotionPredictorClient;
use tonic::transport::{Certificate, Channel, ClientTlsConfig, Endpoint};

use crate::{config::ClientConfig, error::ClientError};

/// The configured servers, each with its channels.
#[derive(Debug)]
pub(crate) struct Endpoints {
    channels: Vec<(String, Vec<Channel>)>,
    next: AtomicUsize,
}

impl Endpoints {
    /// `config.connections` lazy channels per endpoint (needs a Tokio runtime: each channel's
    /// worker is spawned).
    pub(crate) fn new(config: &ClientConfig) -> Result<Self, ClientError> {
        if config.endpoints.is_empty() {
            return Err(ClientError::NoEndpoint);
        }
        if config.connections == 0 {
            return Err(ClientError::NoConnection);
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
                // A lazy channel is one connection: each clone of the endpoint opens its own.
                let channels = (0..config.connections)
                    .map(|_| endpoint.clone().connect_lazy())
                    .collect();
                Ok((name.clone(), channels))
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

    /// Where a new call starts: an index for [`Self::get`] that counts up call by call.
    pub(crate) fn start(&self) -> usize {
        self.next.fetch_add(1, Ordering::Relaxed)
    }

    /// Endpoint `index` modulo their number, its name and one of its channels: consecutive
    /// indices take every endpoint in turn, then their next channels, so indices below
    /// [`Self::len`] are the endpoints' first channels.
    pub(crate) fn get(&self, index: usize) -> (&str, Channel) {
        let (name, channels) = &self.channels[index % self.channels.len()];
        let channel = &channels[(index / self.channels.len()) % channels.len()];
        (name, channel.clone())
    }
}

/// The generated client on `channel`, without message size limits: the server sets them.
pub(crate) fn predictor(channel: Channel) -> MotionPredictorClient<Channel> {
    MotionPredictorClient::new(channel)
        .max_decoding_message_size(usize::MAX)
        .max_encoding_message_size(usize::MAX)
}

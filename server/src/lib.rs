//! The AMP prediction server.
//!
//! - [`config`]: flags and environment, checked against the model.
//! - `scheduler`: the bounded queue and the inference thread (continuous batching).
//! - `service`: what every protocol does with a request.
//! - `api`: gRPC (tonic, health, reflection) and HTTP (axum, SSE, OpenAPI).
//! - `auth`: bearer tokens and the tenant each belongs to.
//! - `connections`: each port's accept loop and connections, under timeouts and a cap.
//! - `maps`: uploaded maps, pre-encoded, in an LRU.
//! - `convert`: engine outputs as `amp.v1` messages.
//! - `error`: the serving error, free of protocols (each front end maps its kind).
//! - `lifecycle`: the one phase value readiness, admission and shutdown read.
//! - `observability`: Prometheus metrics and logs.
//! - `tls`: the optional TLS of both ports.
//!
//! [`start`] brings a server up (model loaded, warm-up prediction run, both ports bound) and
//! [`RunningServer::shutdown`] drains it: unready, new work refused, in-flight requests
//! finished within the drain timeout. Only what the binary, the tests and the fuzz targets use
//! is public: the configuration, the lifecycle, logging, and the HTTP body decoder.

mod api;
mod auth;
pub mod config;
mod connections;
mod convert;
mod error;
mod events;
mod lifecycle;
mod maps;
mod observability;
mod priority;
mod scheduler;
mod service;
mod sessions;
mod tls;

pub use api::formats::{Format, decode};
pub use error::ServeError;
pub use observability::init_logging;

use std::{net::SocketAddr, sync::Arc, time::Duration};

use amp_proto::amp::v1::motion_predictor_server::MotionPredictorServer;
use anyhow::Context;
use burn::module::Module;
use tokio::{net::TcpListener, task::JoinHandle};
use tower_layer::Layer;

use api::admission::Admitted;
use auth::Authenticated;
use config::ServerConfig;
use connections::Protocols;
use lifecycle::{Lifecycle, Phase};
use observability::Protocol;
use scheduler::{Scheduler, SchedulerConfig};
use service::{Service, ServiceConfig};

/// A server that is up and ready.
#[derive(Debug)]
pub struct RunningServer {
    /// Where gRPC listens.
    pub grpc_addr: SocketAddr,
    /// Where HTTP listens.
    pub http_addr: SocketAddr,
    /// Where the admin port listens, if it does.
    pub admin_addr: Option<SocketAddr>,
    service: Arc<Service>,
    lifecycle: Lifecycle,
    servers: Vec<JoinHandle<()>>,
    health: tonic_health::server::HealthReporter,
    drain_timeout: Duration,
}

/// Loads the model, starts the scheduler, binds both ports, runs the warm-up prediction and
/// marks the server ready.
pub async fn start(config: ServerConfig) -> anyhow::Result<RunningServer> {
    // Before the model is loaded: loading runs on rayon's pool, which starts then.
    priority::lower_compute_pool(config.compute_priority());
    let device = config
        .float
        .device(config.device)
        .map_err(|e| anyhow::anyhow!("--device / --float: {e}"))?;
    let (network, model_name) = config.load_model(&device)?;
    let model = network.config().clone();
    config.validate(&model).map_err(anyhow::Error::msg)?;
    let parameters = network.num_params() as u64;
    let lifecycle = Lifecycle::default();
    let scheduler = Scheduler::start(
        network,
        device,
        SchedulerConfig {
            queue_capacity: config.queue_capacity,
            max_active_sequences: config.max_active_sequences,
            max_prefill_scenes: config.max_prefill_scenes,
            map_token_cache: config.map_token_cache,
            retry_after_s: config.retry_after_s,
            compute_priority: config.compute_priority(),
        },
        lifecycle.clone(),
    )?;
    let service = Arc::new(Service::new(
        scheduler,
        lifecycle.clone(),
        ServiceConfig {
            map_cache_bytes: config.map_cache_mib * 1024 * 1024,
            default_timeout: config.default_timeout_ms.map(Duration::from_millis),
            decode_modes: config.decode_modes(&model),
            decode_workers: config.decode_workers(),
            compute_priority: config.compute_priority(),
            max_active_sequences: config.max_active_sequences,
            sessions: config.session_limits(),
        },
        model,
        parameters,
    ));
    let metrics = observability::metrics_handle();
    let grpc = TcpListener::bind(config.grpc_addr)
        .await
        .with_context(|| format!("binding gRPC on {}", config.grpc_addr))?;
    let http = TcpListener::bind(config.http_addr)
        .await
        .with_context(|| format!("binding HTTP on {}", config.http_addr))?;
    let (grpc_addr, http_addr) = (grpc.local_addr()?, http.local_addr()?);
    let (health, health_service) = tonic_health::server::health_reporter();
    // Both reflection versions describe the health service too, so grpcurl can call it.
    let reflection = || {
        tonic_reflection::server::Builder::configure()
            .register_encoded_file_descriptor_set(amp_proto::FILE_DESCRIPTOR_SET)
            .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
    };
    let reflection_v1 = reflection().build_v1()?;
    let reflection_v1alpha = reflection().build_v1alpha()?;
    let predictor = MotionPredictorServer::new(api::grpc::GrpcApi::new(service.clone()))
        .max_decoding_message_size(config.max_request_bytes)
        .max_encoding_message_size(usize::MAX);
    let keys = config
        .api_keys
        .as_deref()
        .map(auth::ApiKeys::load)
        .transpose()
        .map_err(anyhow::Error::msg)?
        .map(Arc::new);
    let identity = match (&config.tls_cert, &config.tls_key) {
        (Some(cert), Some(key)) => {
            Some(tls::Identity::load(cert, key).map_err(anyhow::Error::msg)?)
        }
        _ => None,
    };
    let acceptor = |protocols| {
        identity
            .as_ref()
            .map(|identity| identity.acceptor(protocols))
            .transpose()
            .map_err(anyhow::Error::msg)
    };
    let grpc_tls = acceptor(Protocols::Http2)?;
    let http_tls = acceptor(Protocols::Any)?;
    let grpc_routes = api::grpc::ClientErrors(Admitted::new(
        tonic::service::Routes::new(health_service)
            .add_service(reflection_v1)
            .add_service(reflection_v1alpha)
            .add_service(predictor)
            .prepare(),
        service.clone(),
        Protocol::Grpc,
        api::grpc::PREDICTIONS,
        api::grpc::refused,
    ));
    let limits = config.connection_limits();
    let stopped = |lifecycle: Lifecycle| async move { lifecycle.reached(Phase::Stopped).await };
    let grpc_server = tokio::spawn(connections::serve(
        grpc,
        Authenticated::new(grpc_routes, keys.clone(), api::grpc::unauthenticated),
        limits,
        Protocols::Http2,
        grpc_tls,
        stopped(lifecycle.clone()),
    ));
    let admin = match config.admin_addr {
        Some(addr) => Some(
            TcpListener::bind(addr)
                .await
                .with_context(|| format!("binding the admin port on {addr}"))?,
        ),
        None => None,
    };
    let admin_addr = admin.as_ref().map(TcpListener::local_addr).transpose()?;
    let mut servers = Vec::new();
    if let Some(handle) = metrics.clone() {
        let stopped = stopped(lifecycle.clone());
        servers.push(tokio::spawn(observability::upkeep(handle, stopped)));
    }
    servers.push(tokio::spawn(sessions::sweep(
        service.clone(),
        stopped(lifecycle.clone()),
    )));
    let api_metrics = match admin {
        Some(admin) => {
            servers.push(tokio::spawn(connections::serve(
                admin,
                api::http::admin_router(metrics),
                limits,
                Protocols::Any,
                None,
                stopped(lifecycle.clone()),
            )));
            None
        }
        None => metrics,
    };
    let router = api::http::router(
        service.clone(),
        api_metrics,
        config.max_request_bytes,
        config.body_budget_mib * 1024 * 1024,
    );
    let http_server = tokio::spawn(connections::serve(
        http,
        api::http::cors(&config.cors_origins).layer(Authenticated::new(
            Admitted::new(
                router,
                service.clone(),
                Protocol::Http,
                api::http::PREDICTIONS,
                api::http::before_the_body,
            ),
            keys,
            api::http::unauthenticated,
        )),
        limits,
        Protocols::Any,
        http_tls,
        stopped(lifecycle.clone()),
    ));
    servers.extend([grpc_server, http_server]);
    service.warm_up().await.context("the warm-up prediction")?;
    lifecycle.advance(Phase::Ready);
    health
        .set_serving::<MotionPredictorServer<api::grpc::GrpcApi>>()
        .await;
    tracing::info!(%grpc_addr, %http_addr, model = %model_name, "ready");
    Ok(RunningServer {
        grpc_addr,
        http_addr,
        service,
        lifecycle,
        admin_addr,
        servers,
        health,
        drain_timeout: Duration::from_secs_f64(config.drain_timeout_s),
    })
}

impl RunningServer {
    /// Drains: unready and refusing new work at once, in-flight requests finished (within the
    /// drain timeout), then both listeners closed.
    pub async fn shutdown(self) -> anyhow::Result<()> {
        tracing::info!("draining");
        self.lifecycle.advance(Phase::Draining);
        self.health
            .set_not_serving::<MotionPredictorServer<api::grpc::GrpcApi>>()
            .await;
        let service = self.service.clone();
        let drained = tokio::task::spawn_blocking(move || service.join());
        // Sessions get no tick any more; those not mid-tick close now, those mid-tick when
        // their tick is answered (it finds its slot gone).
        let closed = self.service.sessions().drain();
        if closed > 0 {
            tracing::info!(sessions = closed, "sessions closed");
        }
        if tokio::time::timeout(self.drain_timeout, drained)
            .await
            .is_err()
        {
            tracing::warn!("drain timeout: requests still in flight are cut off");
        }
        self.lifecycle.advance(Phase::Stopped);
        // What is still in flight was cut off by the drain timeout: a connection it holds may
        // never finish, so the listeners get a moment to close, not forever.
        for server in self.servers {
            match tokio::time::timeout(Duration::from_secs(5), server).await {
                Ok(Ok(())) => {}
                Ok(Err(join)) => return Err(join.into()),
                Err(_) => tracing::warn!("a port still had connections open after 5 s"),
            }
        }
        tracing::info!("stopped");
        Ok(())
    }
}

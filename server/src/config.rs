//! The server's configuration: every flag also an environment variable, checked for
//! consistency (with the loaded model) before anything starts.

use std::{net::SocketAddr, path::PathBuf, time::Duration};

use amp_network::{
    AmpNetwork,
    devices::{DeviceChoice, Precision},
    weights,
};
use amp_scene::{MAX_FOCAL_AGENTS, MAX_TRAJECTORIES, SceneError, config::AmpConfig};
use anyhow::Context;
use burn::prelude::Device;

use crate::{connections::ConnectionLimits, priority::ComputePriority, sessions::SessionLimits};

/// The shortest connection timeout a flag may set, seconds (below it a slow but honest client
/// on a loaded machine would be cut off).
const MIN_TIMEOUT_S: f64 = 0.01;
/// The longest, seconds (a day).
const MAX_TIMEOUT_S: f64 = 86_400.0;

/// The model the repository ships (`model/weights/small.ampw`, trained on SUMO data: see
/// docs/model.md), built into the binary: a server runs without `--model` wherever its binary
/// was copied, whatever the directory it starts in.
const SHIPPED_MODEL: &[u8] = include_bytes!("../../model/weights/small.ampw");

/// What the shipped model is called in logs and errors.
const SHIPPED_MODEL_NAME: &str = "the shipped model (model/weights/small.ampw, built in)";

/// Log line format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum LogFormat {
    /// Human-readable lines.
    Text,
    /// One JSON object per line, with the request's span fields.
    Json,
}

/// Goal modes decoded when neither the request nor `--decode-modes` says.
pub const DEFAULT_DECODE_MODES: usize = 32;

/// How many goal modes each request decodes per focal agent.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DecodeModes {
    /// For requests that do not say.
    pub default: usize,
    /// The most a request may ask for.
    pub max: usize,
}

impl DecodeModes {
    /// The goal modes a request decodes: what it asks for (`requested`, already checked
    /// against the request's own `num_trajectories`), within the server's cap, or the
    /// server's default; never fewer than `num_trajectories`.
    pub fn resolve(
        &self,
        requested: Option<usize>,
        num_trajectories: usize,
    ) -> Result<usize, SceneError> {
        let modes = requested.unwrap_or(self.default);
        if modes > self.max {
            return Err(SceneError::new(
                "options.decode_modes",
                format!(
                    "must be at most {} (the server's --max-decode-modes), got {modes}",
                    self.max
                ),
            ));
        }
        Ok(modes.max(num_trajectories))
    }
}

/// `amp-server`: serves an AMP model over gRPC and HTTP with continuous batching.
#[derive(Debug, Clone, clap::Parser)]
#[command(name = "amp-server", version, about)]
pub struct ServerConfig {
    /// Weights file to serve [default: the shipped model, model/weights/small.ampw, which
    /// the binary carries].
    #[arg(long, env = "AMP_MODEL")]
    pub model: Option<PathBuf>,
    /// gRPC listen address (port 0 picks a free port).
    #[arg(long, env = "AMP_GRPC_ADDR", default_value = "0.0.0.0:50051")]
    pub grpc_addr: SocketAddr,
    /// HTTP listen address (port 0 picks a free port).
    #[arg(long, env = "AMP_HTTP_ADDR", default_value = "0.0.0.0:8080")]
    pub http_addr: SocketAddr,
    /// Admin listen address: `/metrics` (and `/health`) there, without a token, and no
    /// longer on the HTTP port [default: none: `/metrics` is on the HTTP port].
    #[arg(long, env = "AMP_ADMIN_ADDR")]
    pub admin_addr: Option<SocketAddr>,
    /// Device of the model: flex or ndarray (CPU), and wgpu or cuda in a build with
    /// `--features wgpu` or `--features cuda`.
    #[arg(long, env = "AMP_DEVICE", value_parser = DeviceChoice::parse, default_value = "flex")]
    pub device: DeviceChoice,
    /// Float type the device computes in: f32, or f16 / bf16 (half precision, where the
    /// device supports it: flex, cuda, wgpu with shader-f16; docs/gpus.md gives its accuracy
    /// cost).
    #[arg(long, env = "AMP_FLOAT", value_parser = Precision::parse, default_value = "f32")]
    pub float: Precision,
    /// Requests that may wait for admission; beyond it requests are refused at once (429 /
    /// RESOURCE_EXHAUSTED).
    #[arg(long, env = "AMP_QUEUE_CAPACITY", default_value_t = 64)]
    pub queue_capacity: usize,
    /// Sequences (focal agents x goal modes, or rollouts x simulated agents) decoded together
    /// at most, and the most one rollout call may ask; one scene of 8 focal
    /// agents is 8 x 64 = 512.
    #[arg(long, env = "AMP_MAX_ACTIVE_SEQUENCES", default_value_t = 4096)]
    pub max_active_sequences: usize,
    /// Scenes whose context is encoded (prefilled) per scheduler iteration at most: bounds how
    /// long active streams wait for newcomers.
    #[arg(long, env = "AMP_MAX_PREFILL_SCENES", default_value_t = 8)]
    pub max_prefill_scenes: usize,
    /// Goal modes decoded per focal agent when a request does not say: the highest-scoring
    /// at the first future token. Fewer is faster; at least 6 (the trajectories returned)
    /// [default: 32, or --max-decode-modes if lower: on the validation set 32 modes score as
    /// all 64 do (docs/results.md, "Decoded modes") at twice the speed].
    #[arg(long, env = "AMP_DECODE_MODES")]
    pub decode_modes: Option<usize>,
    /// The most goal modes a request may ask to decode (`options.decode_modes`)
    /// [default: all the model's modes].
    #[arg(long, env = "AMP_MAX_DECODE_MODES")]
    pub max_decode_modes: Option<usize>,
    /// TLS on both ports: the certificate chain, PEM (with --tls-key).
    #[arg(long, env = "AMP_TLS_CERT", requires = "tls_key")]
    pub tls_cert: Option<PathBuf>,
    /// TLS on both ports: the certificate's private key, PEM (with --tls-cert).
    #[arg(long, env = "AMP_TLS_KEY", requires = "tls_cert")]
    pub tls_key: Option<PathBuf>,
    /// Browser origins allowed to call the HTTP API cross-origin (CORS), comma-separated
    /// (`https://viewer.example:8443`); none by default, so browsers refuse cross-origin calls.
    #[arg(long, env = "AMP_CORS_ORIGINS", value_delimiter = ',')]
    pub cors_origins: Vec<String>,
    /// Bearer tokens required on both ports (except the health probes): a file of
    /// `tenant sha256-hex-of-token` lines. Each tenant's uploaded maps are its own. Off when
    /// absent (local use).
    #[arg(long, env = "AMP_API_KEYS")]
    pub api_keys: Option<PathBuf>,
    /// Simulator sessions open at once at most; a new one beyond is refused
    /// (RESOURCE_EXHAUSTED, HTTP 429).
    #[arg(long, env = "AMP_MAX_SESSIONS", default_value_t = 256)]
    pub max_sessions: usize,
    /// Memory the open sessions' model states may hold together, MiB: a new session is
    /// refused while they hold this much (a 32-agent session of the `small` model holds a few
    /// MiB; GET /v1/sessions/{id} reports each one's).
    #[arg(long, env = "AMP_SESSION_MEMORY_MIB", default_value_t = 2048)]
    pub session_memory_mib: usize,
    /// Seconds without a call after which a session is closed and its memory freed.
    #[arg(long, env = "AMP_SESSION_IDLE_TIMEOUT_S", default_value_t = 60.0)]
    pub session_idle_timeout_s: f64,
    /// Memory for each tenant's uploaded maps (pre-encoded, least recently used evicted), MiB.
    #[arg(long, env = "AMP_MAP_CACHE_MIB", default_value_t = 256)]
    pub map_cache_mib: usize,
    /// Map token encodings kept across requests, least recently used evicted (about 2.5 KiB
    /// each with the `small` model, 40 MiB for the default): a simulator that resends its roads every tick, or callers
    /// of one uploaded map, have each token encoded once. 0 keeps none.
    #[arg(long, env = "AMP_MAP_TOKEN_CACHE", default_value_t = 16384)]
    pub map_token_cache: usize,
    /// Largest request body or gRPC message, bytes.
    #[arg(long, env = "AMP_MAX_REQUEST_BYTES", default_value_t = 32 * 1024 * 1024)]
    pub max_request_bytes: usize,
    /// Bytes of HTTP request bodies held at once, MiB (as declared by Content-Length, or
    /// --max-request-bytes for a body that does not say); more wait their turn.
    #[arg(long, env = "AMP_BODY_BUDGET_MIB", default_value_t = 256)]
    pub body_budget_mib: usize,
    /// Requests decoded, validated and tokenized at once, each on a blocking thread
    /// [default: the number of cores].
    #[arg(long, env = "AMP_DECODE_WORKERS")]
    pub decode_workers: Option<usize>,
    /// Nice value (0 to 19) of the threads that compute: the model's and the request
    /// decoders'. Above 0, the async workers that answer probes, refusals and streamed steps
    /// get a core before them; 0 leaves every thread alike.
    #[arg(long, env = "AMP_COMPUTE_NICE", default_value_t = 10)]
    pub compute_nice: i32,
    /// Run the threads that compute under SCHED_IDLE instead of a nice value: a woken async
    /// worker then takes a core from them at once (refusals, probes and steps wait less).
    /// For a container, whose cgroup holds nothing else that computes; on a shared machine
    /// any other busy process starves the model.
    #[arg(long, env = "AMP_COMPUTE_IDLE", conflicts_with = "compute_nice")]
    pub compute_idle: bool,
    /// Deadline for requests that bring none, milliseconds (none by default).
    #[arg(long, env = "AMP_DEFAULT_TIMEOUT_MS")]
    pub default_timeout_ms: Option<u64>,
    /// Seconds a refused client is told to wait (`Retry-After`).
    #[arg(long, env = "AMP_RETRY_AFTER_S", default_value_t = 1)]
    pub retry_after_s: u64,
    /// On SIGTERM or Ctrl-C, how long in-flight requests may take to finish, seconds.
    #[arg(long, env = "AMP_DRAIN_TIMEOUT_S", default_value_t = 30.0)]
    pub drain_timeout_s: f64,
    /// Connections open at once on each port at most; more wait in the kernel's backlog.
    #[arg(long, env = "AMP_MAX_CONNECTIONS", default_value_t = 1024)]
    pub max_connections: usize,
    /// Seconds from accepting a connection to its first request's complete headers (and for
    /// each later HTTP/1 request head, so also how long an idle HTTP/1 connection stays open).
    #[arg(long, env = "AMP_HEADER_TIMEOUT_S", default_value_t = 10.0)]
    pub header_timeout_s: f64,
    /// Seconds a connection may go without a request in flight before it is closed.
    #[arg(long, env = "AMP_IDLE_TIMEOUT_S", default_value_t = 300.0)]
    pub idle_timeout_s: f64,
    /// Seconds from a request's headers to the end of its body.
    #[arg(long, env = "AMP_BODY_TIMEOUT_S", default_value_t = 30.0)]
    pub body_timeout_s: f64,
    /// HTTP/2 keep-alive: seconds of silence before a ping, and for the answer (a dead peer's
    /// connection is closed then).
    #[arg(long, env = "AMP_KEEPALIVE_S", default_value_t = 30.0)]
    pub keepalive_s: f64,
    /// Log format.
    #[arg(long, env = "AMP_LOG_FORMAT", value_enum, default_value_t = LogFormat::Text)]
    pub log_format: LogFormat,
}

impl ServerConfig {
    /// Loads the model to serve on `device`: `--model`, or the shipped one. Returns it with
    /// the name logs give it.
    pub fn load_model(&self, device: &Device) -> anyhow::Result<(AmpNetwork, String)> {
        match &self.model {
            Some(path) => {
                let name = path.display().to_string();
                let network = weights::load(path, device)
                    .with_context(|| format!("loading the model {name} (--model)"))?;
                Ok((network, name))
            }
            None => {
                let network = weights::from_bytes(SHIPPED_MODEL, "small.ampw", device)
                    .with_context(|| format!("loading {SHIPPED_MODEL_NAME}"))?;
                Ok((network, SHIPPED_MODEL_NAME.to_owned()))
            }
        }
    }

    /// The goal modes requests decode, with the defaults filled in from `model`.
    pub fn decode_modes(&self, model: &AmpConfig) -> DecodeModes {
        let max = self.max_decode_modes.unwrap_or(model.modes);
        DecodeModes {
            default: self
                .decode_modes
                .unwrap_or_else(|| DEFAULT_DECODE_MODES.min(max)),
            max,
        }
    }

    /// The limits of simulator sessions.
    pub(crate) fn session_limits(&self) -> SessionLimits {
        SessionLimits {
            max_sessions: self.max_sessions,
            memory_bytes: self.session_memory_mib.saturating_mul(1024 * 1024),
            idle_timeout: Duration::from_secs_f64(self.session_idle_timeout_s.clamp(0.0, 1e9)),
        }
    }

    /// Checks the flags against each other and the model; the message names the flag.
    pub fn validate(&self, model: &AmpConfig) -> Result<(), String> {
        let scene = MAX_FOCAL_AGENTS * model.modes;
        if self.max_active_sequences < scene {
            return Err(format!(
                "--max-active-sequences must be at least {scene} (one scene of {MAX_FOCAL_AGENTS} focal agents x {} modes), got {}",
                model.modes, self.max_active_sequences
            ));
        }
        let modes = self.decode_modes(model);
        if !(MAX_TRAJECTORIES..=model.modes).contains(&modes.max) {
            return Err(format!(
                "--max-decode-modes must be in {MAX_TRAJECTORIES}..={} (the model's modes), got {}",
                model.modes, modes.max
            ));
        }
        if !(MAX_TRAJECTORIES..=modes.max).contains(&modes.default) {
            return Err(format!(
                "--decode-modes must be in {MAX_TRAJECTORIES}..={} (--max-decode-modes), got {}",
                modes.max, modes.default
            ));
        }
        for (flag, value) in [
            ("--max-connections", self.max_connections),
            ("--queue-capacity", self.queue_capacity),
            ("--max-prefill-scenes", self.max_prefill_scenes),
            ("--max-request-bytes", self.max_request_bytes),
            ("--decode-workers", self.decode_workers()),
        ] {
            if value == 0 {
                return Err(format!("{flag} must be positive"));
            }
        }
        if self.body_budget_mib.saturating_mul(1024 * 1024) < self.max_request_bytes {
            return Err(format!(
                "--body-budget-mib ({} MiB) must hold at least one body of --max-request-bytes ({} bytes)",
                self.body_budget_mib, self.max_request_bytes
            ));
        }
        if let Some(admin) = self.admin_addr
            && admin.port() != 0
            && (admin == self.grpc_addr || admin == self.http_addr)
        {
            return Err(format!(
                "--admin-addr {admin} is also the gRPC or HTTP address"
            ));
        }
        for origin in &self.cors_origins {
            let (scheme, rest) = origin.split_once("://").unwrap_or_default();
            let fine = matches!(scheme, "http" | "https")
                && !rest.is_empty()
                && !rest.contains('/')
                && origin.is_ascii();
            if !fine {
                return Err(format!(
                    "--cors-origins: {origin:?} is not an origin (scheme://host[:port], no path)"
                ));
            }
        }
        if self.grpc_addr == self.http_addr && self.grpc_addr.port() != 0 {
            return Err(format!(
                "--grpc-addr and --http-addr are both {}",
                self.grpc_addr
            ));
        }
        if !(0..=19).contains(&self.compute_nice) {
            return Err(format!(
                "--compute-nice must be in 0..=19, got {}",
                self.compute_nice
            ));
        }
        if !(self.drain_timeout_s.is_finite() && self.drain_timeout_s >= 0.0) {
            return Err(format!(
                "--drain-timeout-s must be a non-negative number, got {}",
                self.drain_timeout_s
            ));
        }
        for (flag, value) in [
            ("--header-timeout-s", self.header_timeout_s),
            ("--idle-timeout-s", self.idle_timeout_s),
            ("--body-timeout-s", self.body_timeout_s),
            ("--keepalive-s", self.keepalive_s),
            ("--session-idle-timeout-s", self.session_idle_timeout_s),
        ] {
            if !(value.is_finite() && (MIN_TIMEOUT_S..=MAX_TIMEOUT_S).contains(&value)) {
                return Err(format!(
                    "{flag} must be in {MIN_TIMEOUT_S}..={MAX_TIMEOUT_S} seconds, got {value}"
                ));
            }
        }
        Ok(())
    }

    /// Request decoding threads: `--decode-workers`, or one per core.
    pub fn decode_workers(&self) -> usize {
        self.decode_workers.unwrap_or_else(|| {
            std::thread::available_parallelism().map_or(2, std::num::NonZeroUsize::get)
        })
    }

    /// How the threads that compute stand back for the async workers.
    pub fn compute_priority(&self) -> ComputePriority {
        if self.compute_idle {
            ComputePriority::Idle
        } else {
            ComputePriority::Nice(self.compute_nice)
        }
    }

    /// The limits both ports hold their connections to (call after [`Self::validate`]).
    pub fn connection_limits(&self) -> ConnectionLimits {
        ConnectionLimits {
            max_connections: self.max_connections,
            header_timeout: Duration::from_secs_f64(self.header_timeout_s),
            idle_timeout: Duration::from_secs_f64(self.idle_timeout_s),
            body_timeout: Duration::from_secs_f64(self.body_timeout_s),
            keepalive: Duration::from_secs_f64(self.keepalive_s),
        }
    }
}

#[cfg(test)]
mod tests {
    use clap::Parser;

    use super::*;

    #[test]
    fn the_device_is_one_this_build_has() {
        let config = ServerConfig::try_parse_from(["amp-server", "--device=ndarray"]).unwrap();
        assert_eq!(config.device, DeviceChoice::Ndarray);
        let default = ServerConfig::try_parse_from(["amp-server"]).unwrap();
        assert_eq!(default.device, DeviceChoice::Flex);
        let err = ServerConfig::try_parse_from(["amp-server", "--device=tpu"])
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("unknown device \"tpu\"") && err.contains("--features cuda"),
            "{err}"
        );
        assert_eq!(default.float, Precision::F32);
        let half = ServerConfig::try_parse_from(["amp-server", "--float=bf16"]).unwrap();
        assert_eq!(half.float, Precision::Bf16);
        let err = ServerConfig::try_parse_from(["amp-server", "--float=f8"])
            .unwrap_err()
            .to_string();
        assert!(err.contains("f32, f16 or bf16"), "{err}");
    }

    #[test]
    fn a_request_decodes_what_it_asks_within_the_cap_or_the_default() {
        let modes = DecodeModes {
            default: 32,
            max: 48,
        };
        assert_eq!(modes.resolve(None, 6), Ok(32));
        assert_eq!(modes.resolve(Some(48), 6), Ok(48));
        assert_eq!(modes.resolve(Some(7), 6), Ok(7));
        let small_default = DecodeModes {
            default: 6,
            max: 48,
        };
        assert_eq!(small_default.resolve(None, 6), Ok(6));
        let err = modes.resolve(Some(49), 6).unwrap_err();
        assert_eq!(err.field, "options.decode_modes");
        assert!(err.problem.contains("at most 48"), "{err}");
    }

    #[test]
    fn the_shipped_model_is_in_the_binary() {
        let config = ServerConfig::try_parse_from(["amp-server"]).unwrap();
        let (network, name) = config.load_model(&Device::flex()).unwrap();
        assert_eq!(network.config().name, "small");
        assert!(name.contains("built in"), "{name}");
        let missing = ServerConfig::try_parse_from(["amp-server", "--model=nowhere.ampw"]).unwrap();
        let err = format!("{:#}", missing.load_model(&Device::flex()).unwrap_err());
        assert!(err.contains("nowhere.ampw (--model)"), "{err}");
    }
}

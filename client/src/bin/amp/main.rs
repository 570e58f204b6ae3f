//! `amp`: the command line of AMP Serve. Predictions, map uploads and model info for people;
//! `amp load` for operators measuring a server.

mod calls;
mod load;
mod out;
mod session;

use std::time::Duration;

use amp_client::{Client, ClientConfig, RetryPolicy};
use clap::{Parser, Subcommand};

#[derive(Debug, Parser)]
#[command(
    name = "amp",
    version,
    about = "Call an AMP Serve server: predict, roll out, run simulator sessions, upload maps, inspect the model, load-test"
)]
struct Cli {
    #[command(flatten)]
    connection: Connection,
    #[command(subcommand)]
    command: Command,
}

/// Where the servers are and how to talk to them (shared by every command).
#[derive(Debug, clap::Args)]
struct Connection {
    /// gRPC endpoints; several balance round-robin.
    #[arg(
        long = "endpoint",
        env = "AMP_ENDPOINTS",
        value_delimiter = ',',
        default_value = "http://localhost:50051",
        global = true
    )]
    endpoints: Vec<String>,
    /// Connections to each endpoint, calls taken round-robin over them: `amp load` standing
    /// in for many simulators opens many, as they would.
    #[arg(long, env = "AMP_CONNECTIONS", default_value_t = 1, global = true,
          value_parser = clap::value_parser!(u16).range(1..=1024))]
    connections: u16,
    /// Deadline per attempt, milliseconds (sent as grpc-timeout).
    #[arg(long, env = "AMP_TIMEOUT_MS", default_value_t = 30_000, global = true)]
    timeout_ms: u64,
    /// Limit on opening a connection, milliseconds.
    #[arg(
        long,
        env = "AMP_CONNECT_TIMEOUT_MS",
        default_value_t = 2_000,
        global = true
    )]
    connect_timeout_ms: u64,
    /// Retries on UNAVAILABLE / RESOURCE_EXHAUSTED (`amp load` defaults to none: it measures
    /// the server as it answers).
    #[arg(long, env = "AMP_RETRIES", global = true)]
    retries: Option<u32>,
    /// Bearer token, for a server started with --api-keys (prefer the environment variable:
    /// a flag shows in the process list).
    #[arg(long, env = "AMP_TOKEN", global = true, hide_env_values = true)]
    token: Option<String>,
    /// For https:// endpoints: a CA certificate (PEM) to trust besides the public roots.
    #[arg(long, env = "AMP_CA_CERT", global = true)]
    ca_cert: Option<std::path::PathBuf>,
}

impl Connection {
    async fn client(&self, retries: u32) -> anyhow::Result<Client> {
        let config = ClientConfig {
            endpoints: self.endpoints.clone(),
            connections: usize::from(self.connections),
            connect_timeout: Duration::from_millis(self.connect_timeout_ms),
            request_timeout: Some(Duration::from_millis(self.timeout_ms)),
            retry: RetryPolicy {
                max_attempts: retries.saturating_add(1),
                ..RetryPolicy::default()
            },
            token: self.token.clone(),
            ca_certificate: self
                .ca_cert
                .as_ref()
                .map(|path| {
                    std::fs::read(path)
                        .map_err(|e| anyhow::anyhow!("--ca-cert {}: {e}", path.display()))
                })
                .transpose()?,
        };
        Ok(Client::connect(config).await?)
    }
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Predict one scenario of a WOMD TFRecord file.
    Predict(calls::PredictArgs),
    /// Roll one scenario of a WOMD TFRecord file forward in closed loop, every agent driven.
    Rollout(calls::RolloutArgs),
    /// Upload a scenario's map under an id (to every endpoint).
    PutMap(calls::PutMapArgs),
    /// Print the served model and its request limits.
    Info(calls::InfoArgs),
    /// Load-test: open-loop Poisson arrivals or closed-loop concurrency, or a rate sweep.
    Load(load::LoadArgs),
    /// Run simulator sessions of one scenario tick by tick (the caller driving the SDC along
    /// its log, the model the rest) and report each tick's latency; or, with --stateless, the
    /// same loop resending the whole scene every tick.
    Session(session::SessionArgs),
}

#[tokio::main]
async fn main() -> std::process::ExitCode {
    match run(Cli::parse()).await {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(error) if error.is::<out::Closed>() => std::process::ExitCode::SUCCESS,
        Err(error) => {
            eprintln!("amp: {}", amp_support::report::one_line(error.as_ref()));
            std::process::ExitCode::FAILURE
        }
    }
}

async fn run(cli: Cli) -> anyhow::Result<()> {
    // A load test measures the server as it answers; people's calls ride out a restart.
    let default_retries = if matches!(cli.command, Command::Load(_)) {
        0
    } else {
        4
    };
    let retries = cli.connection.retries.unwrap_or(default_retries);
    let client = cli.connection.client(retries).await?;
    match &cli.command {
        Command::Predict(args) => calls::predict(&client, args).await,
        Command::Rollout(args) => calls::rollout(&client, args).await,
        Command::PutMap(args) => calls::put_map(&client, args).await,
        Command::Info(args) => calls::info(&client, args).await,
        Command::Load(args) => load::run(&client, args, retries).await,
        Command::Session(args) => session::run(&client, args).await,
    }
}

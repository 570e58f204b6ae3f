//! `amp-server`: see `amp-server --help`.

use std::process::ExitCode;

use amp_server::{config::ServerConfig, init_logging, start};
use amp_support::report::one_line;
use clap::Parser;

/// jemalloc (`amp-allocator`): the engine's large short-lived tensors are far cheaper than with
/// the system allocator (as mimalloc makes them in `amp-model`), and unlike mimalloc, jemalloc's
/// background threads return the pages of closed sessions to the system however idle the
/// threads that freed them are: after 1,000 abandoned sessions time out the server's objects are
/// back to a fresh server's size, and what RSS keeps above it is jemalloc's own bookkeeping
/// (`/metrics` has its figures; docs/results.md, Sessions, Memory).
#[global_allocator]
static ALLOCATOR: amp_allocator::Allocator = amp_allocator::Allocator;

#[tokio::main]
async fn main() -> ExitCode {
    let config = ServerConfig::parse();
    init_logging(config.log_format);
    let server = match start(config).await {
        Ok(server) => server,
        Err(error) => {
            eprintln!("amp-server: {}", one_line(error.as_ref()));
            return ExitCode::FAILURE;
        }
    };
    eprintln!(
        "amp-server: ready. gRPC on {}, HTTP on {} (Ctrl-C or SIGTERM drains and stops)",
        server.grpc_addr, server.http_addr
    );
    wait_for_signal().await;
    match server.shutdown().await {
        Ok(()) => ExitCode::SUCCESS,
        Err(error) => {
            eprintln!("amp-server: {}", one_line(error.as_ref()));
            ExitCode::FAILURE
        }
    }
}

async fn wait_for_signal() {
    let ctrl_c = tokio::signal::ctrl_c();
    #[cfg(unix)]
    {
        let mut term =
            match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
                Ok(term) => term,
                Err(_) => {
                    let _ = ctrl_c.await;
                    return;
                }
            };
        tokio::select! {
            _ = ctrl_c => {}
            _ = term.recv() => {}
        }
    }
    #[cfg(not(unix))]
    {
        let _ = ctrl_c.await;
    }
}

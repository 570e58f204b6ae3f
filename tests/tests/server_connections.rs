//! Connection hygiene on both ports, over raw sockets: connections that send nothing, half a
//! header or a slow body are closed within the configured timeouts, an idle keep-alive
//! connection too, the connection cap holds newcomers back until a slot frees, and shutdown does
//! not wait for idle connections.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test code: failing loudly is the point

use std::{
    net::SocketAddr,
    time::{Duration, Instant},
};

use amp_test_kit::server::server;
use tokio::{
    io::{AsyncReadExt, AsyncWriteExt},
    net::TcpStream,
};

/// How long a test waits for the server to act before it fails.
const PATIENCE: Duration = Duration::from_secs(20);

/// Reads until the server closes the connection; returns what it sent and when it closed
/// (counted from `since`).
async fn until_closed(stream: &mut TcpStream, since: Instant) -> (Vec<u8>, Duration) {
    let mut received = Vec::new();
    let mut buffer = [0u8; 4096];
    loop {
        match tokio::time::timeout(PATIENCE, stream.read(&mut buffer)).await {
            Err(_) => panic!(
                "the server kept the connection open for {PATIENCE:?} (received {:?})",
                String::from_utf8_lossy(&received)
            ),
            Ok(Ok(0) | Err(_)) => return (received, since.elapsed()),
            Ok(Ok(n)) => received.extend_from_slice(&buffer[..n]),
        }
    }
}

async fn connect(addr: SocketAddr) -> (TcpStream, Instant) {
    (TcpStream::connect(addr).await.unwrap(), Instant::now())
}

/// The HTTP/2 client preface and an empty SETTINGS frame: a client that then never asks.
const H2_PREFACE: &[u8] = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n\0\0\0\x04\0\0\0\0\0";

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn connections_that_never_finish_a_request_are_closed_after_the_header_timeout() {
    let (server, _dir) = server(&["--header-timeout-s=0.5", "--idle-timeout-s=60"]).await;
    // The server's timer starts when it accepts, a little before `connect` returns here: the
    // first 10 ms of that skew are not an early close.
    let timeout = Duration::from_millis(500 - 10);

    // Silent on both ports.
    for addr in [server.grpc_addr, server.http_addr] {
        let (mut silent, opened) = connect(addr).await;
        let (_, closed) = until_closed(&mut silent, opened).await;
        assert!(closed >= timeout, "{addr}: closed after {closed:?}");
    }
    // HTTP/2 preface, then nothing.
    let (mut h2, opened) = connect(server.grpc_addr).await;
    h2.write_all(H2_PREFACE).await.unwrap();
    let (_, closed) = until_closed(&mut h2, opened).await;
    assert!(closed >= timeout, "HTTP/2 without a request: {closed:?}");
    // Half an HTTP/1 header, a byte at a time, slower than the timeout allows in total.
    let (mut slow, opened) = connect(server.http_addr).await;
    let mut written = 0;
    for byte in b"GET /health HTTP/1.1\r\nHost: amp\r\nX-Slow: yes" {
        if slow.write_all(&[*byte]).await.is_err() {
            break;
        }
        written += 1;
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let (answer, closed) = until_closed(&mut slow, opened).await;
    assert!(
        written < 44,
        "the server read the whole slow header ({written} bytes)"
    );
    assert!(closed >= timeout, "slow header: {closed:?}");
    assert!(
        !answer.starts_with(b"HTTP/1.1 200"),
        "a request whose header never completed was answered: {:?}",
        String::from_utf8_lossy(&answer)
    );
    server.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_idle_keep_alive_connection_and_a_slow_body_are_cut_off() {
    let (server, _dir) = server(&["--header-timeout-s=0.5", "--body-timeout-s=0.5"]).await;

    // A complete request is answered; the connection then idles and is closed.
    let (mut idle, _) = connect(server.http_addr).await;
    idle.write_all(b"GET /health HTTP/1.1\r\nHost: amp\r\n\r\n")
        .await
        .unwrap();
    let sent = Instant::now();
    let (answer, closed) = until_closed(&mut idle, sent).await;
    assert!(
        answer.starts_with(b"HTTP/1.1 200"),
        "{:?}",
        String::from_utf8_lossy(&answer)
    );
    assert!(closed >= Duration::from_millis(500), "idle: {closed:?}");

    // A body announced as 1,000 bytes that stops after 10.
    let (mut slow, _) = connect(server.http_addr).await;
    slow.write_all(
        b"POST /v1/predict HTTP/1.1\r\nHost: amp\r\nContent-Type: application/json\r\nContent-Length: 1000\r\n\r\n{\"scene\": ",
    )
    .await
    .unwrap();
    let sent = Instant::now();
    let (answer, closed) = until_closed(&mut slow, sent).await;
    assert!(
        closed >= Duration::from_millis(500),
        "slow body: {closed:?}"
    );
    let answer = String::from_utf8_lossy(&answer);
    assert!(
        answer.is_empty() || answer.starts_with("HTTP/1.1 4"),
        "a body that never arrived was answered {answer:?}"
    );

    // The server is still well.
    let health = reqwest::get(format!("http://{}/health", server.http_addr))
        .await
        .unwrap();
    assert_eq!(health.status(), 200);
    server.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_connection_cap_holds_newcomers_until_a_slot_frees() {
    let (server, _dir) = server(&["--max-connections=3", "--header-timeout-s=1"]).await;
    let mut hogs = Vec::new();
    for _ in 0..3 {
        hogs.push(connect(server.http_addr).await.0);
    }
    // Let the server accept them all before the newcomer queues behind them.
    tokio::time::sleep(Duration::from_millis(200)).await;
    let asked = Instant::now();
    let health = tokio::time::timeout(
        PATIENCE,
        reqwest::get(format!("http://{}/health", server.http_addr)),
    )
    .await
    .expect("the newcomer was served once the hogs timed out")
    .unwrap();
    let waited = asked.elapsed();
    assert_eq!(health.status(), 200);
    assert!(
        waited >= Duration::from_millis(500),
        "served after {waited:?}: the cap of 3 did not hold it back"
    );
    drop(hogs);
    server.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn shutdown_does_not_wait_for_idle_connections() {
    let (server, _dir) = server(&["--header-timeout-s=120", "--idle-timeout-s=120"]).await;
    let mut held = Vec::new();
    for addr in [server.grpc_addr, server.http_addr] {
        for _ in 0..5 {
            held.push(connect(addr).await.0);
        }
    }
    // One keep-alive connection that has been served, and a gRPC client's open channel.
    let (mut served, _) = connect(server.http_addr).await;
    served
        .write_all(b"GET /health HTTP/1.1\r\nHost: amp\r\n\r\n")
        .await
        .unwrap();
    let mut head = [0u8; 12];
    served.read_exact(&mut head).await.unwrap();
    assert_eq!(&head, b"HTTP/1.1 200");
    let mut client = amp_test_kit::server::grpc(&server).await;
    client
        .get_model_info(amp_proto::amp::v1::GetModelInfoRequest {})
        .await
        .unwrap();
    let started = Instant::now();
    server.shutdown().await.unwrap();
    let took = started.elapsed();
    assert!(
        took < Duration::from_secs(3),
        "shutdown waited {took:?} for idle connections"
    );
    let (_, closed) = until_closed(&mut served, started).await;
    assert!(closed < Duration::from_secs(3), "{closed:?}");
}

//! TLS on both ports with a generated test certificate: an HTTPS round trip, HTTP/2 negotiated
//! by ALPN on the gRPC port, plaintext refused, and a missing certificate file stopping the
//! start with the flag named.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test code: failing loudly is the point

use std::{net::SocketAddr, sync::Arc};

use amp_test_kit::server::server;
use rustls::pki_types::{CertificateDer, ServerName};
use tokio::{
    io::{AsyncReadExt, AsyncWriteExt},
    net::TcpStream,
};
use tokio_rustls::{TlsConnector, client::TlsStream};

/// A self-signed certificate for `localhost`, written as PEM files in a temporary directory.
fn certificate() -> (tempfile::TempDir, CertificateDer<'static>) {
    let rcgen::CertifiedKey { cert, key_pair } =
        rcgen::generate_simple_self_signed(vec!["localhost".to_owned()]).unwrap();
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("cert.pem"), cert.pem()).unwrap();
    std::fs::write(dir.path().join("key.pem"), key_pair.serialize_pem()).unwrap();
    (dir, cert.der().clone())
}

async fn tls_server(dir: &tempfile::TempDir) -> (amp_server::RunningServer, tempfile::TempDir) {
    server(&[
        &format!("--tls-cert={}", dir.path().join("cert.pem").display()),
        &format!("--tls-key={}", dir.path().join("key.pem").display()),
    ])
    .await
}

async fn tls(
    addr: SocketAddr,
    root: &CertificateDer<'static>,
    alpn: &[u8],
) -> TlsStream<TcpStream> {
    let mut roots = rustls::RootCertStore::empty();
    roots.add(root.clone()).unwrap();
    #[allow(deprecated)] // the server's provider, for the same reason
    let provider = Arc::new(rustls::crypto::ring::default_provider());
    let mut config = rustls::ClientConfig::builder_with_provider(provider)
        .with_safe_default_protocol_versions()
        .unwrap()
        .with_root_certificates(roots)
        .with_no_client_auth();
    config.alpn_protocols = vec![alpn.to_vec()];
    let tcp = TcpStream::connect(addr).await.unwrap();
    TlsConnector::from(Arc::new(config))
        .connect(ServerName::try_from("localhost").unwrap(), tcp)
        .await
        .unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn both_ports_speak_tls_with_the_given_certificate() {
    let (dir, root) = certificate();
    let (server, _model) = tls_server(&dir).await;

    let mut https = tls(server.http_addr, &root, b"http/1.1").await;
    https
        .write_all(b"GET /health HTTP/1.1\r\nHost: localhost\r\nConnection: close\r\n\r\n")
        .await
        .unwrap();
    let mut answer = Vec::new();
    https.read_to_end(&mut answer).await.unwrap();
    assert!(
        answer.starts_with(b"HTTP/1.1 200"),
        "{}",
        String::from_utf8_lossy(&answer)
    );

    let mut grpc = tls(server.grpc_addr, &root, b"h2").await;
    assert_eq!(grpc.get_ref().1.alpn_protocol(), Some(&b"h2"[..]));
    grpc.write_all(b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n\0\0\0\x04\0\0\0\0\0")
        .await
        .unwrap();
    let mut frame = [0u8; 9];
    grpc.read_exact(&mut frame).await.unwrap();
    assert_eq!(
        frame[3], 4,
        "the server's first HTTP/2 frame is its SETTINGS"
    );

    let mut plain = TcpStream::connect(server.http_addr).await.unwrap();
    plain
        .write_all(b"GET /health HTTP/1.1\r\nHost: localhost\r\n\r\n")
        .await
        .unwrap();
    let mut answer = Vec::new();
    let _ = plain.read_to_end(&mut answer).await;
    assert!(
        !answer.starts_with(b"HTTP/1.1"),
        "plaintext was answered: {}",
        String::from_utf8_lossy(&answer)
    );
    server.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_missing_certificate_stops_the_start_with_the_flag_named() {
    let dir = tempfile::tempdir().unwrap();
    let error = amp_test_kit::server::start_error(&[
        &format!("--tls-cert={}", dir.path().join("none.pem").display()),
        &format!("--tls-key={}", dir.path().join("none.key").display()),
    ])
    .await;
    assert!(error.contains("--tls-cert"), "{error}");
    let alone = <amp_server::config::ServerConfig as clap::Parser>::try_parse_from([
        "amp-server",
        "--tls-cert=cert.pem",
    ]);
    assert!(alone.is_err(), "--tls-cert without --tls-key is refused");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_client_library_predicts_over_tls_trusting_the_given_ca() {
    let (dir, _) = certificate();
    let (server, _model) = tls_server(&dir).await;
    let endpoint = format!("https://localhost:{}", server.grpc_addr.port());
    let config = |ca: Option<Vec<u8>>| amp_client::ClientConfig {
        ca_certificate: ca,
        retry: amp_client::RetryPolicy {
            max_attempts: 1,
            ..amp_client::RetryPolicy::default()
        },
        ..amp_client::ClientConfig::new([endpoint.clone()])
    };
    let pem = std::fs::read(dir.path().join("cert.pem")).unwrap();
    let trusting = amp_client::Client::connect(config(Some(pem)))
        .await
        .unwrap();
    let prediction = trusting
        .predict(amp_test_kit::server::request(7, 1))
        .await
        .unwrap();
    assert_eq!(prediction.agents.len(), 1);
    let doubting = amp_client::Client::connect(config(None)).await.unwrap();
    assert!(
        doubting
            .predict(amp_test_kit::server::request(7, 1))
            .await
            .is_err(),
        "a certificate no trusted root signed was accepted"
    );
    server.shutdown().await.unwrap();
}

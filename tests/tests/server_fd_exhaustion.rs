//! A server out of file descriptors: accepting fails with EMFILE while connections that send
//! nothing hold every descriptor. The accept loop must back off instead of retrying at once
//! (one core spinning, as tonic's loop did), and the server must serve again once the idle
//! connections have timed out. Alone in its test binary: it lowers the whole process's
//! descriptor limit.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test code: failing loudly is the point

use std::{
    fs::File,
    io::{Read, Seek},
    time::Duration,
};

use amp_test_kit::server::server;
use rlimit::Resource;
use tokio::net::TcpStream;

/// CPU seconds this process has used, from a `/proc/self/stat` opened beforehand (no
/// descriptor is left to open it with when it is needed).
fn cpu_seconds(stat: &mut File) -> f64 {
    let mut text = String::new();
    stat.rewind().unwrap();
    stat.read_to_string(&mut text).unwrap();
    // Fields after the parenthesised command name; utime and stime are the 14th and 15th.
    let fields: Vec<&str> = text
        .rsplit_once(')')
        .unwrap()
        .1
        .split_whitespace()
        .collect();
    let ticks: f64 = fields[11].parse::<f64>().unwrap() + fields[12].parse::<f64>().unwrap();
    ticks / 100.0
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn descriptor_exhaustion_backs_off_and_recovers() {
    let (server, _dir) = server(&["--header-timeout-s=2", "--max-connections=100000"]).await;
    let mut stat = File::open("/proc/self/stat").unwrap();
    let (soft, hard) = Resource::NOFILE.get().unwrap();
    let open_now = std::fs::read_dir("/proc/self/fd").unwrap().count() as u64;
    Resource::NOFILE.set(open_now + 64, hard).unwrap();

    // Each connection costs two descriptors here (client and accepted side): open them until
    // the process has none left.
    let mut hogs = Vec::new();
    while hogs.len() < 200 {
        match TcpStream::connect(server.http_addr).await {
            Ok(stream) => hogs.push(stream),
            Err(_) => break,
        }
    }
    assert!(
        hogs.len() < 200,
        "descriptors never ran out: the limit did not take"
    );
    let window = Duration::from_millis(1500);
    let before = cpu_seconds(&mut stat);
    tokio::time::sleep(window).await;
    let used = cpu_seconds(&mut stat) - before;
    assert!(
        used < 0.5 * window.as_secs_f64(),
        "{used:.2} CPU seconds in {window:?} with descriptors exhausted: the accept loop spins"
    );

    drop(hogs);
    Resource::NOFILE.set(soft, hard).unwrap();
    let health = tokio::time::timeout(
        Duration::from_secs(20),
        reqwest::get(format!("http://{}/health", server.http_addr)),
    )
    .await
    .expect("served again after the exhaustion")
    .unwrap();
    assert_eq!(health.status(), 200);
    server.shutdown().await.unwrap();
}

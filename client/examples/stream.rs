//! Streams a prediction for every scenario of a TFRecord file and prints each step as it
//! arrives, then the most likely trajectory's end point per agent.
//!
//! ```sh
//! cargo run --release -p amp-server &      # the server with the shipped model
//! cargo run -p amp-client --example stream -- http://localhost:50051 \
//!     ../shared/data/womd/real6/scenarios.tfrecord
//! ```

use std::time::Instant;

use amp_client::{Client, ClientConfig, StreamEvent, requests_from_file};
use anyhow::Context;
use futures::StreamExt;

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let endpoint = args
        .next()
        .context("usage: stream ENDPOINT FILE.tfrecord")?;
    let file = args
        .next()
        .context("usage: stream ENDPOINT FILE.tfrecord")?;
    let client = Client::connect(ClientConfig::new([endpoint])).await?;
    for request in requests_from_file(file.as_ref(), None)? {
        let id = request
            .scene
            .as_ref()
            .map(|s| s.scene_id.clone())
            .unwrap_or_default();
        let start = Instant::now();
        let mut stream = client.predict_stream(request).await?;
        while let Some(event) = stream.next().await {
            match event? {
                StreamEvent::Step(step) => println!(
                    "{id}: token {:2} ({:.1}-{:.1} s) after {:4} ms",
                    step.token_index,
                    step.t_start,
                    step.t_end,
                    start.elapsed().as_millis()
                ),
                StreamEvent::Prediction(prediction) => {
                    for agent in &prediction.agents {
                        let Some(best) = agent.trajectories.first() else {
                            continue;
                        };
                        let end = best.states.last().map_or((0.0, 0.0), |p| (p.x, p.y));
                        println!(
                            "{id}: agent {} most likely (p={:.2}) ends at ({:.1}, {:.1})",
                            agent.agent_id, best.probability, end.0, end.1
                        );
                    }
                }
            }
        }
    }
    Ok(())
}

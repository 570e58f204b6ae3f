# AMP Serve: the server (with the shipped small model) and the `amp` CLI in one slim image.
# Build from the repository root:  docker build -f deploy/Dockerfile -t amp-serve .
FROM rust:1.95-bookworm AS build
WORKDIR /src
COPY . .
# The server and client, then amp-model for the rollout Jobs: the features are unified
# (workspace-hack/), so burn is compiled once for all three (~12 min on 2 cores, then ~3).
RUN cargo build --release --locked -p amp-server -p amp-client --bins \
    && cargo build --release --locked -p amp-train --bin amp-model

FROM debian:bookworm-slim
COPY --from=build /src/target/release/amp-server /src/target/release/amp /src/target/release/amp-model /usr/local/bin/
COPY --from=build /src/model/weights/small.ampw /opt/amp/small.ampw
ENV AMP_MODEL=/opt/amp/small.ampw \
    AMP_GRPC_ADDR=0.0.0.0:50051 \
    AMP_HTTP_ADDR=0.0.0.0:8080 \
    AMP_LOG_FORMAT=json
# Not root; the server writes nothing to disk.
USER 65532:65532
EXPOSE 50051 8080
ENTRYPOINT ["amp-server"]

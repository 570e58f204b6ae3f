//! The two front ends over [`crate::service::Service`]: gRPC (tonic, with health and
//! reflection) and HTTP (axum, JSON and SSE).

pub(crate) mod admission;
mod bodies;
pub(crate) mod formats;
pub(crate) mod grpc;
pub(crate) mod http;
mod http_error;
mod openapi;
mod schemas;
mod session_stream;
mod viewer;

//! The two front ends over [`crate::service::Service`]: gRPC (tonic, with health and
//! reflection) and HTTP (axum, JSON and SSE).

pub mod admission;
mod bodies;
pub mod formats;
pub mod grpc;
pub mod http;
mod openapi;
mod schemas;
mod viewer;

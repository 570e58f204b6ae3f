//! Prediction requests encoded once. A scene is hundreds of kilobytes of protobuf in thousands
//! of small vectors: cloning and encoding it again for every attempt, or for every time a load
//! test sends the same scene, was most of the client's CPU (about 0.4 ms a request, on the
//! cores a server on the same machine needs). The bytes go out as they are, through a codec
//! that only decodes.

use std::marker::PhantomData;

use amp_proto::amp::v1 as pb;
use prost::{
    Message,
    bytes::{BufMut, Bytes},
};
use tonic::{
    Status,
    client::Grpc,
    codec::{Codec, EncodeBuf, Encoder},
    codegen::http::uri::PathAndQuery,
    transport::Channel,
};
use tonic_prost::ProstDecoder;

/// A [`pb::PredictRequest`] encoded once, for [`crate::Client::predict_encoded`] and
/// [`crate::Client::predict_stream_encoded`]; cheap to clone (the bytes are shared).
#[derive(Clone, Debug, PartialEq)]
pub struct EncodedRequest {
    bytes: Bytes,
    map_id: Option<String>,
}

impl EncodedRequest {
    /// `request` encoded.
    pub fn new(request: &pb::PredictRequest) -> Self {
        Self {
            bytes: request.encode_to_vec().into(),
            map_id: crate::client::map_id(request.scene.as_ref()),
        }
    }

    /// The stored map the request names, if it names one.
    pub(crate) fn map_id(&self) -> Option<&str> {
        self.map_id.as_deref()
    }

    /// The encoded bytes, shared.
    pub(crate) fn bytes(&self) -> Bytes {
        self.bytes.clone()
    }
}

/// The unary prediction call with an encoded request.
pub(crate) async fn predict(
    channel: Channel,
    request: tonic::Request<Bytes>,
) -> Result<tonic::Response<pb::Prediction>, Status> {
    let mut grpc = ready(channel).await?;
    let path = PathAndQuery::from_static("/amp.v1.MotionPredictor/Predict");
    grpc.unary(request, path, PreEncoded::default()).await
}

/// The streamed prediction call with an encoded request.
pub(crate) async fn predict_stream(
    channel: Channel,
    request: tonic::Request<Bytes>,
) -> Result<tonic::Response<tonic::Streaming<pb::PredictStreamResponse>>, Status> {
    let mut grpc = ready(channel).await?;
    let path = PathAndQuery::from_static("/amp.v1.MotionPredictor/PredictStream");
    grpc.server_streaming(request, path, PreEncoded::default())
        .await
}

/// A gRPC client on `channel` once it can take a call, with no message size limits (the
/// server sets them); a channel that cannot connect fails as the generated client's does.
async fn ready(channel: Channel) -> Result<Grpc<Channel>, Status> {
    let mut grpc = Grpc::new(channel).max_decoding_message_size(usize::MAX);
    grpc.ready()
        .await
        .map_err(|e| Status::unknown(format!("Service was not ready: {e}")))?;
    Ok(grpc)
}

/// Sends [`Bytes`] as they are and decodes `U` with prost.
struct PreEncoded<U>(PhantomData<U>);

impl<U> Default for PreEncoded<U> {
    fn default() -> Self {
        Self(PhantomData)
    }
}

impl<U: Message + Default + Send + 'static> Codec for PreEncoded<U> {
    type Encode = Bytes;
    type Decode = U;
    type Encoder = AsIs;
    type Decoder = ProstDecoder<U>;

    fn encoder(&mut self) -> AsIs {
        AsIs
    }

    fn decoder(&mut self) -> ProstDecoder<U> {
        ProstDecoder::default()
    }
}

/// Writes encoded bytes into the frame unchanged.
struct AsIs;

impl Encoder for AsIs {
    type Item = Bytes;
    type Error = Status;

    fn encode(&mut self, item: Bytes, buf: &mut EncodeBuf<'_>) -> Result<(), Status> {
        buf.put(item);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_bytes_decode_to_the_request_and_keep_its_map_id() {
        let request = pb::PredictRequest {
            scene: Some(pb::Scene {
                map_source: Some(pb::scene::MapSource::MapId("city-7".into())),
                ..pb::Scene::default()
            }),
            ..pb::PredictRequest::default()
        };
        let encoded = EncodedRequest::new(&request);
        assert_eq!(
            pb::PredictRequest::decode(encoded.bytes.clone()).ok(),
            Some(request)
        );
        assert_eq!(encoded.map_id(), Some("city-7"));
        let inline = EncodedRequest::new(&pb::PredictRequest::default());
        assert_eq!(inline.map_id(), None);
    }
}

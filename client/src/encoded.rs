//! Prediction and rollout requests encoded once. A scene is hundreds of kilobytes of protobuf in thousands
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

/// A request message encoded once, for the `*_encoded` calls of [`crate::Client`]; cheap to
/// clone (the bytes are shared). The type parameter keeps a prediction's bytes out of a
/// rollout call and the other way round.
#[derive(Debug)]
pub struct Encoded<T> {
    bytes: Bytes,
    map_id: Option<String>,
    message: PhantomData<fn() -> T>,
}

/// A [`pb::PredictRequest`] encoded once, for [`crate::Client::predict_encoded`] and
/// [`crate::Client::predict_stream_encoded`].
pub type EncodedRequest = Encoded<pb::PredictRequest>;

/// A [`pb::RolloutRequest`] encoded once, for [`crate::Client::rollout_encoded`] and
/// [`crate::Client::rollout_stream_encoded`].
pub type EncodedRollout = Encoded<pb::RolloutRequest>;

/// A request whose scene may name a stored map.
pub trait SceneRequest: Message {
    /// Its scene.
    fn scene(&self) -> Option<&pb::Scene>;
}

impl SceneRequest for pb::PredictRequest {
    fn scene(&self) -> Option<&pb::Scene> {
        self.scene.as_ref()
    }
}

impl SceneRequest for pb::RolloutRequest {
    fn scene(&self) -> Option<&pb::Scene> {
        self.scene.as_ref()
    }
}

impl<T> Clone for Encoded<T> {
    fn clone(&self) -> Self {
        Self {
            bytes: self.bytes.clone(),
            map_id: self.map_id.clone(),
            message: PhantomData,
        }
    }
}

impl<T> PartialEq for Encoded<T> {
    fn eq(&self, other: &Self) -> bool {
        (&self.bytes, &self.map_id) == (&other.bytes, &other.map_id)
    }
}

impl<T: SceneRequest> Encoded<T> {
    /// `request` encoded.
    pub fn new(request: &T) -> Self {
        Self {
            bytes: request.encode_to_vec().into(),
            map_id: map_id(request.scene()),
            message: PhantomData,
        }
    }
}

impl<T> Encoded<T> {
    /// The stored map the request names, if it names one.
    pub(crate) fn map_id(&self) -> Option<&str> {
        self.map_id.as_deref()
    }

    /// The encoded bytes, shared.
    pub(crate) fn bytes(&self) -> Bytes {
        self.bytes.clone()
    }
}

/// The stored map a scene names, if it names one.
fn map_id(scene: Option<&pb::Scene>) -> Option<String> {
    match scene.and_then(|s| s.map_source.as_ref()) {
        Some(pb::scene::MapSource::MapId(id)) => Some(id.clone()),
        Some(pb::scene::MapSource::Map(_)) | None => None,
    }
}

/// A unary call of `path` (`/amp.v1.MotionPredictor/...`) with an encoded request.
pub(crate) async fn unary<U: Message + Default + Send + 'static>(
    channel: Channel,
    request: tonic::Request<Bytes>,
    path: &'static str,
) -> Result<tonic::Response<U>, Status> {
    let mut grpc = ready(channel).await?;
    grpc.unary(
        request,
        PathAndQuery::from_static(path),
        PreEncoded::default(),
    )
    .await
}

/// A server-streaming call of `path` with an encoded request.
pub(crate) async fn server_streaming<U: Message + Default + Send + 'static>(
    channel: Channel,
    request: tonic::Request<Bytes>,
    path: &'static str,
) -> Result<tonic::Response<tonic::Streaming<U>>, Status> {
    let mut grpc = ready(channel).await?;
    grpc.server_streaming(
        request,
        PathAndQuery::from_static(path),
        PreEncoded::default(),
    )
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

//! A simulator session on one bidirectional gRPC stream: the first message opens (or joins) a
//! session, each next one is a tick, answered in order through the same calls as the unary
//! rpcs. A refused tick is answered in the stream and the stream goes on, so a simulator's bad
//! frame costs it one answer, not its session; an error that ends the session ends the stream.

use std::sync::Arc;

use amp_proto::amp::v1::{
    self as pb, session_stream_request::Event as Incoming,
    session_stream_response::Event as Outgoing,
};
use amp_scene::SceneError;
use tokio::sync::mpsc;
use tonic::{Status, Streaming};

use crate::{auth::Tenant, error::ServeError, service::Service};

/// The answers' side of a session stream.
pub(crate) type Answers = mpsc::Receiver<Result<pb::SessionStreamResponse, Status>>;

/// Serves the stream `incoming` in a task of its own; its answers arrive on what it returns.
pub(crate) fn serve(
    service: Arc<Service>,
    tenant: Tenant,
    incoming: Streaming<pb::SessionStreamRequest>,
) -> Answers {
    // One tick in flight at a time, so one answer waiting to be read is enough.
    let (answers, receiver) = mpsc::channel(2);
    tokio::spawn(async move {
        let stream = SessionStream {
            service,
            tenant,
            answers,
        };
        stream.run(incoming).await;
    });
    receiver
}

struct SessionStream {
    service: Arc<Service>,
    tenant: Tenant,
    answers: mpsc::Sender<Result<pb::SessionStreamResponse, Status>>,
}

/// What the stream does with its session when it ends.
#[derive(Clone, Copy, PartialEq)]
enum Ownership {
    /// Opened by this stream: closed with it.
    Owned,
    /// Joined by id: left open.
    Joined,
}

impl SessionStream {
    async fn run(self, mut incoming: Streaming<pb::SessionStreamRequest>) {
        let Some((id, ownership)) = self.first(&mut incoming).await else {
            return;
        };
        loop {
            let message = tokio::select! {
                message = incoming.message() => message,
                () = self.answers.closed() => break,
                () = self.service.draining() => {
                    let drained = ServeError::Unavailable("the server is draining: sessions are closed");
                    self.send(Err(drained.into())).await;
                    break;
                }
            };
            let Ok(Some(message)) = message else { break };
            if !self.answer(&id, message).await {
                break;
            }
        }
        if ownership == Ownership::Owned {
            // Already gone if it failed, expired or was drained: nothing left to close.
            let _ = self.service.close_session(&self.tenant, &id);
        }
    }

    /// Opens or joins the stream's session from its first message, and answers with it.
    async fn first(
        &self,
        incoming: &mut Streaming<pb::SessionStreamRequest>,
    ) -> Option<(String, Ownership)> {
        let first = incoming.message().await.ok()??;
        let opened = match first.event {
            Some(Incoming::Open(request)) => self
                .service
                .open_session(self.tenant.clone(), move || Ok((request, None)))
                .await
                .map(|session| (session, Ownership::Owned)),
            Some(Incoming::Join(request)) => self
                .service
                .get_session(&self.tenant, &request.session_id)
                .map(|session| (session, Ownership::Joined)),
            Some(Incoming::Tick(_)) | None => Err(ServeError::Invalid(SceneError::new(
                "event",
                "the first message of a session stream must be `open` or `join`",
            ))),
        };
        match opened {
            Ok((session, ownership)) => {
                let id = session.session_id.clone();
                let sent = self.send(Ok(Outgoing::Session(session))).await;
                // A stream gone before its first answer still owns what it opened.
                if !sent && ownership == Ownership::Owned {
                    let _ = self.service.close_session(&self.tenant, &id);
                }
                sent.then_some((id, ownership))
            }
            Err(error) => {
                self.send(Err(error.into())).await;
                None
            }
        }
    }

    /// Answers one later message; false when the stream is over.
    async fn answer(&self, id: &str, message: pb::SessionStreamRequest) -> bool {
        let mut request = match message.event {
            Some(Incoming::Tick(request)) => request,
            Some(Incoming::Open(_) | Incoming::Join(_)) | None => {
                let refused = ServeError::Invalid(SceneError::new(
                    "event",
                    format!(
                        "after the first message every message of a session stream is a `tick` \
                         (this stream's session is `{id}`)"
                    ),
                ));
                return self.send(Ok(stream_error(0, refused))).await;
            }
        };
        if request.session_id.is_empty() {
            request.session_id = id.to_owned();
        } else if request.session_id != id {
            let refused = ServeError::Invalid(SceneError::new(
                "tick.session_id",
                format!(
                    "`{}` is not this stream's session `{id}`",
                    request.session_id
                ),
            ));
            return self.send(Ok(stream_error(request.tick, refused))).await;
        }
        let tick = request.tick;
        match self.service.tick(self.tenant.clone(), request).await {
            Ok(answer) => self.send(Ok(Outgoing::Tick(answer))).await,
            // Refused with the session as it was: the stream goes on.
            Err(error) if self.service.get_session(&self.tenant, id).is_ok() => {
                self.send(Ok(stream_error(tick, error))).await
            }
            Err(error) => {
                self.send(Err(error.into())).await;
                false
            }
        }
    }

    /// Sends one answer; false when the caller is gone.
    async fn send(&self, answer: Result<Outgoing, Status>) -> bool {
        let answer = answer.map(|event| pb::SessionStreamResponse { event: Some(event) });
        self.answers.send(answer).await.is_ok()
    }
}

/// A refusal as a message of the stream, with the code and text its unary call would get.
fn stream_error(tick: u32, error: ServeError) -> Outgoing {
    let status = Status::from(error);
    Outgoing::Error(pb::StreamError {
        tick,
        code: status.code() as i32,
        message: status.message().to_owned(),
    })
}

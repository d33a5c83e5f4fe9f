//! A session's gRPC calls on a replica that does not hold it are passed to
//! the holder's gRPC listener (a store replicas share), as HTTP's requests
//! are (`session::forward`, whose `locate` says where the session is and
//! waits while it changes hands): `GetSession`, and an `OpenSession` stream
//! that attaches, whose commands and replies then flow through this replica.

use super::pb::{self, planner_client::PlannerClient};
use super::status;
use crate::service::session::forward::{locate, patience, Located, FORWARDED_NAME};
use crate::service::state::AppState;
use futures_util::stream::{BoxStream, StreamExt};
use std::sync::Arc;
use std::time::{Duration, Instant};
use tonic::metadata::{MetadataMap, MetadataValue};
use tonic::transport::{Channel, Endpoint};
use tonic::Status;
use uuid::Uuid;

/// How often a call waiting for an unreachable holder tries again.
const RETRY: Duration = Duration::from_millis(200);

/// Whether the call was passed here by another replica (it is answered
/// here, never passed on again).
pub(super) fn was_forwarded(metadata: &MetadataMap) -> bool {
    metadata.contains_key(FORWARDED_NAME)
}

/// A client of the replica holding session `id`, when another one does;
/// None when this replica answers (it holds the session, or nobody does).
pub(super) async fn holder(state: &Arc<AppState>, id: Uuid) -> Result<Option<PlannerClient<Channel>>, Status> {
    let Some(writer) = state.sessions.writer() else { return Ok(None) };
    let store = writer.store().clone();
    let Some(patience) = patience(state, &*store) else { return Ok(None) };
    if state.sessions.get(&id).is_some() {
        return Ok(None);
    }
    let give_up = Instant::now() + patience;
    loop {
        let holder = match locate(state, &store, id, give_up).await {
            Ok(Located::At(holder)) => holder,
            Ok(Located::Here | Located::Unknown) => return Ok(None),
            Err(why) => return Err(status::to_status(&why.error(id))),
        };
        let Some(address) = holder.grpc_address else {
            return Err(Status::unavailable(format!("the replica holding session {id} runs no gRPC listener")));
        };
        let endpoint = Endpoint::from_shared(address)
            .map_err(|e| Status::internal(e.to_string()))?
            // A holder that hangs (it stalled) answers nobody: its successor will.
            .timeout(patience);
        match endpoint.connect_timeout(Duration::from_secs(2)).connect().await {
            Ok(channel) => return Ok(Some(PlannerClient::new(channel))),
            // Never reached it: the holder is gone, a takeover is due.
            Err(_) if !holder.ended && Instant::now() < give_up => tokio::time::sleep(RETRY).await,
            Err(e) => {
                return Err(Status::unavailable(format!("the replica holding session {id} did not answer: {e}")));
            }
        }
    }
}

/// `message` as a call to the holder: with the token every replica checks
/// (they share it) and the mark that stops it being passed on again.
pub(super) fn outgoing<T>(state: &AppState, message: T) -> tonic::Request<T> {
    let mut request = tonic::Request::new(message);
    let metadata = request.metadata_mut();
    metadata.insert(FORWARDED_NAME, MetadataValue::from_static("1"));
    let token = state.settings.server.auth_token.expose();
    if let Some(bearer) = (!token.is_empty()).then(|| MetadataValue::try_from(format!("Bearer {token}")).ok()).flatten()
    {
        metadata.insert("authorization", bearer);
    }
    request
}

/// An `OpenSession` stream attached through this replica: `first` and the
/// client's later commands go to the holder, its replies come back, until
/// either side ends or this server stops (its client then reattaches).
pub(super) async fn open_session(
    state: &Arc<AppState>,
    mut holder: PlannerClient<Channel>,
    first: pb::SessionCommand,
    commands: tonic::Streaming<pb::SessionCommand>,
) -> Result<BoxStream<'static, Result<pb::SessionReply, Status>>, Status> {
    // A client's stream that breaks ends what is sent on, as a close does.
    let rest = commands.take_while(|c| std::future::ready(c.is_ok())).filter_map(|c| std::future::ready(c.ok()));
    let sent = futures_util::stream::once(std::future::ready(first)).chain(rest);
    let replies = holder.open_session(outgoing(state, sent)).await?.into_inner();
    let shutdown = state.shutdown.clone();
    Ok(replies.take_until(Box::pin(async move { shutdown.begun().await })).boxed())
}

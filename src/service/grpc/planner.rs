//! `himap.v1.Planner`: each call converts its request to the HTTP API's
//! JSON body, calls what the HTTP route calls (`run::admit`,
//! `session::api`, the store), and converts the answer back; it plans
//! nothing itself.

use super::call::{parse_id, Call};
use super::convert::{self, from_json};
use super::pb::planner_server::Planner;
use super::{deadline, forward, pb, session_stream, status};
use crate::service::error::ApiError;
use crate::service::metrics::Transport;
use crate::service::plan::plan_sse::{self, Resume};
use crate::service::session::api;
use crate::service::state::AppState;
use futures_util::stream::{BoxStream, StreamExt};
use prost::Message;
use std::sync::Arc;
use tonic::metadata::MetadataValue;
use tonic::{Request, Response, Status, Streaming};

pub struct PlannerService {
    pub(super) state: Arc<AppState>,
}

#[tonic::async_trait]
impl Planner for PlannerService {
    type PlanStream = BoxStream<'static, Result<pb::PlanEvent, Status>>;
    type OpenSessionStream = BoxStream<'static, Result<pb::SessionReply, Status>>;

    async fn plan(&self, request: Request<pb::PlanRequest>) -> Result<Response<Self::PlanStream>, Status> {
        let call = Call::of(&request);
        let state = &self.state;
        crate::service::plan::run::refuse_if_draining(state).map_err(|r| call.refuse(state, r))?;
        let limit = state.settings.server.body_limit_bytes;
        if request.get_ref().encoded_len() > limit {
            return Err(call.refuse(state, ("too_large", ApiError::body_too_large(limit))));
        }
        let body = convert::body_bytes(&convert::plan_request(request.get_ref()));
        let watcher = crate::service::plan::run::admit(state, body.into(), Transport::Grpc, call.request_id.clone())
            .await
            .map_err(|r| call.refuse(state, r))?;
        let plan_id = watcher.entry.id.to_string();
        let events = plan_sse::events(watcher, Resume::FromStart).map(|e| convert::plan_event(&e));
        let mut response = Response::new(deadline::bounded(events, call.deadline));
        if let Ok(v) = MetadataValue::try_from(plan_id.as_str()) {
            response.metadata_mut().insert("x-plan-id", v);
        }
        Ok(response)
    }

    async fn get_plan(&self, request: Request<pb::GetPlanRequest>) -> Result<Response<pb::PlanDocument>, Status> {
        let id = parse_id(&request.get_ref().plan_id, "plan", "plan_id").map_err(|e| status::to_status(&e))?;
        let missing = |message: String| status::to_status(&ApiError::not_found(message).with_field("plan_id"));
        let entry = self
            .state
            .store
            .get(&id)
            .ok_or_else(|| missing(format!("no plan {id} (unknown, or past its retention time)")))?;
        let document = entry.document().ok_or_else(|| missing(format!("plan {id} has not started yet")))?;
        let json = serde_json::to_value(document).map_err(|e| Status::internal(e.to_string()))?;
        Ok(Response::new(from_json("himap.v1.PlanDocument", json)?))
    }

    async fn list_models(&self, _: Request<()>) -> Result<Response<pb::ModelList>, Status> {
        let json =
            serde_json::to_value(self.state.source.models().listing()).map_err(|e| Status::internal(e.to_string()))?;
        Ok(Response::new(from_json("himap.v1.ModelList", json)?))
    }

    async fn open_session(
        &self,
        request: Request<Streaming<pb::SessionCommand>>,
    ) -> Result<Response<Self::OpenSessionStream>, Status> {
        let call = Call::of(&request);
        let forwarded = forward::was_forwarded(request.metadata());
        let replies = session_stream::open(self.state.clone(), &call, forwarded, request.into_inner()).await?;
        Ok(Response::new(deadline::bounded(replies, call.deadline)))
    }

    async fn get_session(&self, request: Request<pb::GetSessionRequest>) -> Result<Response<pb::SessionState>, Status> {
        let id = parse_id(&request.get_ref().session_id, "session", "session_id").map_err(|e| status::to_status(&e))?;
        if !forward::was_forwarded(request.metadata()) {
            if let Some(mut holder) = forward::holder(&self.state, id).await? {
                let answer = holder.get_session(forward::outgoing(&self.state, request.into_inner())).await?;
                return Ok(Response::new(answer.into_inner()));
            }
        }
        let handle = api::find(&self.state, &id, "session_id").map_err(|e| status::to_status(&e))?;
        Ok(Response::new(from_json("himap.v1.SessionState", api::latest_state(&handle))?))
    }
}

//! gRPC against a real server on a loopback port, through the client tonic
//! generates from the one proto file: a plan streamed to its end and checked
//! by the validator, the same plan as the SSE stream gives, a session driven
//! over one bidirectional stream, each error class with its status code and
//! details, auth, overload, drain, deadline and cancellation, health and
//! reflection.

use crate::helpers::*;
use crate::plan::instance;
use himap::core::{validate, Coord, Solution};
use himap::service::grpc::pb::{self, plan_event, planner_client::PlannerClient, session_command, session_reply};
use himap::service::grpc::status::contract_of;
use prost_reflect::{DescriptorPool, DynamicMessage};
use serde_json::{json, Value};
use std::time::Duration;
use tonic::transport::Channel;
use tonic::{Code, Status};
use tonic_types::StatusExt;

pub async fn client(app: &TestApp) -> PlannerClient<Channel> {
    let addr = app.grpc_addr.expect("a gRPC listener");
    PlannerClient::connect(format!("http://{addr}")).await.expect("the gRPC client connects")
}

/// A request carrying the app's token, if it has one.
pub fn request<T>(app: &TestApp, message: T) -> tonic::Request<T> {
    let mut r = tonic::Request::new(message);
    if let Some(token) = &app.token {
        r.metadata_mut().insert("authorization", format!("Bearer {token}").parse().expect("ascii"));
    }
    r
}

/// The proto message for one of the tests' JSON bodies, by the proto3 JSON
/// mapping (so a test states its request once, as the HTTP tests do).
fn proto<M: prost::Message + Default>(name: &str, body: &Value) -> M {
    let pool = DescriptorPool::decode(pb::FILE_DESCRIPTOR_SET).expect("descriptors");
    let descriptor = pool.get_message_by_name(name).expect("a message of the proto");
    DynamicMessage::deserialize(descriptor, body.clone()).expect("the body fits the proto").transcode_to().expect("M")
}

pub fn plan_request(body: &Value) -> pb::PlanRequest {
    proto("himap.v1.PlanRequest", body)
}

/// Every event of a plan stream, until it ends (a status error panics).
async fn all_events(stream: &mut tonic::Streaming<pb::PlanEvent>) -> Vec<plan_event::Event> {
    let mut out = Vec::new();
    while let Some(e) = stream.message().await.expect("the stream ends cleanly") {
        out.push(e.event.expect("every message is an event"));
    }
    out
}

fn positions(step: &pb::Step) -> Vec<Coord> {
    step.positions.iter().map(|c| Coord::new(c.x, c.y)).collect()
}

/// The contract's code and field in a status's details.
fn contract(status: &Status) -> (String, Option<String>) {
    contract_of(status).unwrap_or_else(|| panic!("no ErrorInfo in {status:?}"))
}

#[tokio::test]
async fn a_plan_streams_to_its_end_valid_and_the_same_as_over_sse() {
    let app = spawn_greedy(|_| {}, Duration::ZERO).await;
    let body = plan_body(8, 64);
    let response = client(&app).await.plan(request(&app, plan_request(&body))).await.expect("accepted");
    let plan_id = response.metadata().get("x-plan-id").expect("x-plan-id").to_str().unwrap().to_owned();
    assert!(response.metadata().get("x-request-id").is_some());
    let events = all_events(&mut response.into_inner()).await;
    let plan_event::Event::Accepted(accepted) = &events[0] else { panic!("accepted first: {:?}", events[0]) };
    assert_eq!((accepted.plan_id.as_str(), accepted.agent_ids[3].as_str()), (plan_id.as_str(), "robot-3"));
    let steps: Vec<&pb::Step> =
        events.iter().filter_map(|e| if let plan_event::Event::Step(s) = e { Some(s) } else { None }).collect();
    for (t, s) in steps.iter().enumerate() {
        assert_eq!(s.step as usize, t);
        assert_eq!(s.at_goal.len(), 8);
    }
    let configs: Vec<Vec<Coord>> = steps.iter().map(|s| positions(s)).collect();
    validate(&instance(8), &Solution::from_configurations(&configs)).expect("the gRPC plan is valid");
    let Some(plan_event::Event::Done(summary)) = events.last() else { panic!("done last") };
    assert_eq!((summary.outcome.as_str(), summary.steps as usize), ("solved", configs.len() - 1));

    // The same request over SSE: the same steps and summary.
    let (_, _, mut sse) = app.post_sse(&body).await;
    let sse = collect_events(&mut sse).await;
    let sse_steps: Vec<Vec<Coord>> =
        sse.iter().filter(|e| e.event == "step").map(|e| coords(&data(e)["positions"])).collect();
    assert_eq!(sse_steps, configs);
    let done = data(sse.last().unwrap());
    assert_eq!(done["sum_of_costs"].as_u64(), Some(summary.sum_of_costs));
    // Each plan counted once, under the transport it came by.
    app.wait_for_metric(&plans_total("solved"), Duration::from_secs(5), |v| v == 1.0).await;
    assert_eq!(app.metric(&grpc_plans_total("solved")).await, 1.0);

    // GetPlan: the document as GET /plans/{id} gives it.
    let doc = client(&app).await.get_plan(request(&app, pb::GetPlanRequest { plan_id })).await.unwrap().into_inner();
    assert_eq!(doc.state, "done");
    assert_eq!(doc.steps.iter().map(positions).collect::<Vec<_>>(), configs);
}

#[tokio::test]
async fn the_real_engine_plans_the_same_over_grpc_and_sse_for_one_seed() {
    let app = crate::engine::spawn_engine(|_| {}).await;
    let mut body = plan_body(6, 40);
    body["options"]["seed"] = json!(11);
    let response = client(&app).await.plan(request(&app, plan_request(&body))).await.expect("accepted");
    let events = all_events(&mut response.into_inner()).await;
    let grpc: Vec<Vec<Coord>> = events
        .iter()
        .filter_map(|e| if let plan_event::Event::Step(s) = e { Some(positions(s)) } else { None })
        .collect();
    validate(&instance(6), &Solution::from_configurations(&grpc)).expect("valid");
    let (_, _, mut sse) = app.post_sse(&body).await;
    let sse: Vec<Vec<Coord>> = collect_events(&mut sse)
        .await
        .iter()
        .filter(|e| e.event == "step")
        .map(|e| coords(&data(e)["positions"]))
        .collect();
    assert_eq!(grpc, sse, "one seed, one plan, whichever transport");
}

#[tokio::test]
async fn each_error_class_has_its_status_code_and_the_contract_in_its_details() {
    let app = spawn_greedy(|_| {}, Duration::ZERO).await;
    let mut grpc = client(&app).await;

    // 422 over HTTP: INVALID_ARGUMENT, with the field.
    let mut body = plan_body(2, 50);
    body["agents"][1]["goal"] = json!({"x": 3, "y": 5});
    let status = grpc.plan(request(&app, plan_request(&body))).await.expect_err("a wall goal is refused");
    assert_eq!(status.code(), Code::InvalidArgument);
    let http = app.post_json(&body).await.json::<Value>().await.unwrap();
    assert_eq!(
        contract(&status),
        (http["code"].as_str().unwrap().to_owned(), http["field"].as_str().map(str::to_owned))
    );
    let violation = &status.get_details_bad_request().expect("a BadRequest").field_violations[0];
    assert_eq!(Some(violation.field.as_str()), http["field"].as_str());

    // A field the parser names as missing: the map left out.
    let status = grpc.plan(request(&app, pb::PlanRequest::default())).await.expect_err("no map");
    assert_eq!((status.code(), contract(&status).1.as_deref()), (Code::InvalidArgument, Some("map")));

    // The rotation model is not for one-shot plans.
    body = plan_body(2, 50);
    body["options"]["action_model"] = json!("rotation");
    let status = grpc.plan(request(&app, plan_request(&body))).await.expect_err("rotation");
    assert_eq!(contract(&status).0, "unsupported_action_model");

    // NOT_FOUND for an unknown plan or session, and for an id that is not one.
    for id in ["00000000-0000-0000-0000-000000000000", "not-a-uuid"] {
        let status = grpc.get_plan(request(&app, pb::GetPlanRequest { plan_id: id.into() })).await.unwrap_err();
        assert_eq!((status.code(), contract(&status)), (Code::NotFound, ("not_found".into(), Some("plan_id".into()))));
        let status =
            grpc.get_session(request(&app, pb::GetSessionRequest { session_id: id.into() })).await.unwrap_err();
        assert_eq!(status.code(), Code::NotFound);
    }

    // Over the body limit (64 KiB in the tests): INVALID_ARGUMENT body_too_large.
    let mut big = plan_body(2, 50);
    big["map"] = json!({"movingai": "x".repeat(70 * 1024)});
    let status = grpc.plan(request(&app, plan_request(&big))).await.unwrap_err();
    assert_eq!((status.code(), contract(&status).0.as_str()), (Code::InvalidArgument, "body_too_large"));
    assert!(app.metric(&rejected("invalid", "grpc")).await >= 3.0);
}

#[tokio::test]
async fn without_the_token_calls_are_unauthenticated_but_health_answers() {
    let app =
        spawn_greedy(|s| s.server.auth_token = himap::service::config::Secret::new("s3cret"), Duration::ZERO).await;
    let mut grpc = client(&app).await;
    let status = grpc.list_models(()).await.expect_err("no token");
    assert_eq!((status.code(), contract(&status).0.as_str()), (Code::Unauthenticated, "unauthorized"));
    let mut wrong = tonic::Request::new(());
    wrong.metadata_mut().insert("authorization", "Bearer nope".parse().unwrap());
    assert_eq!(grpc.list_models(wrong).await.unwrap_err().code(), Code::Unauthenticated);
    let models = grpc.list_models(request(&app, ())).await.expect("with the token").into_inner();
    assert_eq!((models.default.as_str(), models.models[0].model_id.as_str()), (GREEDY_MODEL, GREEDY_MODEL));
    assert!(app.metric(&rejected("unauthorized", "grpc")).await >= 2.0);
    assert_eq!(health(&app, "").await, tonic_health::pb::health_check_response::ServingStatus::Serving);
}

#[tokio::test]
async fn beyond_the_live_plan_bound_a_plan_is_resource_exhausted_with_retry_info() {
    let app = spawn_greedy(|s| s.limits.max_live_plans = 1, Duration::from_millis(20)).await;
    let mut grpc = client(&app).await;
    let live = grpc.plan(request(&app, plan_request(&never_finishing_body()))).await.expect("the first plan");
    let mut live = live.into_inner();
    live.message().await.unwrap().expect("accepted");
    let status = grpc.plan(request(&app, plan_request(&plan_body(2, 50)))).await.expect_err("over the bound");
    assert_eq!((status.code(), contract(&status).0.as_str()), (Code::ResourceExhausted, "overloaded"));
    let retry = status.get_details_retry_info().and_then(|r| r.retry_delay);
    assert_eq!(retry, Some(Duration::from_secs(1)));
    assert_eq!(app.metric(&rejected("overloaded", "grpc")).await, 1.0);

    // Cancelling the call (dropping its stream) cancels the plan, as an SSE disconnect does.
    drop(live);
    app.wait_for_metric(&grpc_plans_total("cancelled"), Duration::from_secs(30), |v| v == 1.0).await;
    assert_eq!(app.metric("himap_live_plans").await, 0.0);
}

/// A client's `grpc-timeout` ends its stream with DEADLINE_EXCEEDED and
/// cancels its plan.
async fn a_client_deadline_ends_the_stream_and_the_plan_on(s: Subject) {
    let app = &s.app;
    let mut call = request(app, plan_request(&s.live_body));
    call.set_timeout(Duration::from_millis(300));
    let mut stream = client(app).await.plan(call).await.expect("accepted").into_inner();
    let status = loop {
        match stream.message().await {
            Ok(Some(_)) => continue,
            Ok(None) => panic!("the stream ended without its deadline"),
            Err(status) => break status,
        }
    };
    assert_eq!(status.code(), Code::DeadlineExceeded);
    let cancelled = plans_series_over(&s.model_id, &s.mode, "cancelled", "grpc");
    app.wait_for_metric(&cancelled, Duration::from_secs(30), |v| v == 1.0).await;
    app.wait_for_metric("himap_searches_running", Duration::from_secs(30), |v| v == 0.0).await;
}

#[tokio::test]
async fn a_client_deadline_ends_the_stream_and_the_plan() {
    a_client_deadline_ends_the_stream_and_the_plan_on(greedy_subject(|_| {}, Duration::from_millis(20)).await).await;
}

#[tokio::test]
async fn a_client_deadline_ends_the_stream_and_the_plan_on_the_real_engine() {
    a_client_deadline_ends_the_stream_and_the_plan_on(crate::engine::engine_subject(|_| {}).await).await;
}

#[tokio::test]
async fn draining_refuses_new_calls_as_unavailable_and_health_turns_not_serving() {
    let mut app = spawn_greedy(|_| {}, Duration::from_millis(20)).await;
    let mut grpc = client(&app).await;
    // A live plan keeps the drain going.
    let mut live = grpc.plan(request(&app, plan_request(&never_finishing_body()))).await.unwrap().into_inner();
    live.message().await.unwrap().expect("accepted");
    app.trigger_stop();
    let deadline = tokio::time::Instant::now() + Duration::from_secs(5);
    loop {
        if health(&app, "himap.v1.Planner").await == tonic_health::pb::health_check_response::ServingStatus::NotServing
        {
            break;
        }
        assert!(tokio::time::Instant::now() < deadline, "health never turned not serving");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let status = grpc.plan(request(&app, plan_request(&plan_body(2, 50)))).await.expect_err("draining");
    assert_eq!((status.code(), contract(&status).0.as_str()), (Code::Unavailable, "shutting_down"));
    assert!(status.get_details_retry_info().is_some());
    let created = grpc
        .open_session(request(&app, futures_util::stream::iter([create_command(&session_body())])))
        .await
        .expect_err("no new session either");
    assert_eq!(created.code(), Code::Unavailable);
}

async fn health(app: &TestApp, service: &str) -> tonic_health::pb::health_check_response::ServingStatus {
    let channel = Channel::from_shared(format!("http://{}", app.grpc_addr.unwrap())).unwrap().connect().await.unwrap();
    let mut health = tonic_health::pb::health_client::HealthClient::new(channel);
    let answer = health.check(tonic_health::pb::HealthCheckRequest { service: service.into() }).await.unwrap();
    answer.into_inner().status()
}

#[tokio::test]
async fn reflection_lists_the_planner_for_grpcurl() {
    use tonic_reflection::pb::v1::server_reflection_client::ServerReflectionClient;
    use tonic_reflection::pb::v1::server_reflection_request::MessageRequest;
    use tonic_reflection::pb::v1::server_reflection_response::MessageResponse;
    use tonic_reflection::pb::v1::ServerReflectionRequest;
    let app = spawn_greedy(|_| {}, Duration::ZERO).await;
    let channel = Channel::from_shared(format!("http://{}", app.grpc_addr.unwrap())).unwrap().connect().await.unwrap();
    let mut reflection = ServerReflectionClient::new(channel);
    let ask = ServerReflectionRequest {
        host: String::new(),
        message_request: Some(MessageRequest::ListServices(String::new())),
    };
    let mut answers = reflection.server_reflection_info(futures_util::stream::iter([ask])).await.unwrap().into_inner();
    let Some(MessageResponse::ListServicesResponse(list)) = answers.message().await.unwrap().unwrap().message_response
    else {
        panic!("a service list")
    };
    let names: Vec<&str> = list.service.iter().map(|s| s.name.as_str()).collect();
    assert!(names.contains(&"himap.v1.Planner"), "{names:?}");
    assert!(names.contains(&"grpc.health.v1.Health"), "{names:?}");
}

/// Four robots and twelve tasks on the 10 x 10 map, fast steps.
fn session_body() -> Value {
    let robots: Vec<Value> = (0..4).map(|i| json!({"id": format!("r{i}"), "at": xy(i, 0)})).collect();
    let tasks: Vec<Value> = (0..12).map(|k| json!({"errands": [xy(k % 10, 9), xy((k * 3) % 10, 1)]})).collect();
    json!({"map": {"rows": rows_10()}, "robots": robots, "tasks": tasks,
        "options": {"clock": "fast", "horizon": 200, "seed": 2, "start_paused": true}})
}

fn create_command(body: &Value) -> pb::SessionCommand {
    command(session_command::Command::Create(proto("himap.v1.SessionRequest", body)))
}

pub fn command(c: session_command::Command) -> pb::SessionCommand {
    pb::SessionCommand { command: Some(c), idempotency_key: None }
}

/// Created paused; tasks posted, a bad goal refused in its reply (the
/// stream goes on), resumed; every step followed to the horizon, rebuilt
/// from its deltas and checked by the validator; the stream ends after
/// `ended`.
#[tokio::test]
async fn a_session_runs_over_one_bidirectional_stream() {
    let app = spawn_greedy(|s| s.sessions.event_window_steps = 1000, Duration::ZERO).await;
    let app = &app;
    use session_command::Command as C;
    use session_reply::Reply as R;
    let (tx, rx) = tokio::sync::mpsc::channel::<pb::SessionCommand>(8);
    tx.send(create_command(&session_body())).await.unwrap();
    let outgoing = tokio_stream_of(rx);
    let mut replies = client(app).await.open_session(request(app, outgoing)).await.expect("created").into_inner();

    let first = replies.message().await.unwrap().expect("the state first");
    assert_eq!(first.command, Some(0));
    let Some(R::State(state)) = first.reply else { panic!("state first: {first:?}") };
    assert_eq!((state.status.as_str(), state.t, state.robots.len()), ("paused", 0, 4));
    let grid = {
        let passable = rows_10().iter().flat_map(|r| r.chars().map(|c| c == '.')).collect();
        himap::core::Grid::new(10, 10, passable).unwrap()
    };
    let mut at: Vec<himap::core::grid::Cell> =
        state.robots.iter().map(|r| grid.cell(Coord::new(r.x, r.y)).unwrap()).collect();
    let ids: Vec<String> = state.robots.iter().map(|r| r.id.clone()).collect();

    tx.send(command(C::Tasks(pb::TasksRequest {
        tasks: vec![pb::TaskSpec { errands: vec![pb::Coord { x: 9, y: 9 }] }],
    })))
    .await
    .unwrap();
    tx.send(command(C::Goals(pb::GoalsRequest {
        goals: vec![pb::GoalSpec { robot: "nobody".into(), goal: Some(pb::Coord { x: 1, y: 1 }) }],
    })))
    .await
    .unwrap();
    tx.send(command(C::Resume(()))).await.unwrap();

    let mut checker = himap::core::validator::StepChecker::new(&grid);
    let (mut answers, mut steps, mut last_event, mut ended) = (Vec::new(), 0, 0u64, None);
    while let Some(reply) =
        tokio::time::timeout(Duration::from_secs(60), replies.message()).await.expect("in time").unwrap()
    {
        match reply.reply.expect("a reply") {
            R::Event(event) => {
                let id = reply.event_id.expect("events carry their number");
                assert!(id > last_event, "event numbers count up");
                last_event = id;
                match event.event.expect("an event") {
                    pb::session_event::Event::Step(step) => {
                        steps += 1;
                        let before = at.clone();
                        let moved = step.moved.expect("moved");
                        for (k, robot) in moved.robots.iter().enumerate() {
                            let r = ids.iter().position(|i| i == robot).expect("a known robot");
                            at[r] = grid.cell(Coord::new(moved.x[k], moved.y[k])).expect("on the map");
                        }
                        checker.check(&grid, steps, &before, &at).unwrap_or_else(|v| panic!("step {steps}: {v}"));
                    }
                    pb::session_event::Event::Ended(e) => ended = Some(e),
                    _ => {}
                }
            }
            other => answers.push((reply.command.expect("answers name their command"), other)),
        }
    }
    assert_eq!(answers.len(), 3, "{answers:?}");
    let (n, R::Tasks(tasks)) = &answers[0] else { panic!("tasks answered first: {answers:?}") };
    assert_eq!((*n, tasks.task_ids.as_slice()), (1, &[12u64][..]));
    let (n, R::Error(error)) = &answers[1] else { panic!("the bad goal answered second: {answers:?}") };
    assert_eq!((*n, error.code.as_str(), error.field.as_deref()), (2, "unknown_robot", Some("goals[0].robot")));
    let (n, R::State(resumed)) = &answers[2] else { panic!("resume answered third") };
    // The latest state, as over HTTP: on the fast clock the run may already be over.
    assert_eq!(*n, 3);
    assert!(["running", "ended"].contains(&resumed.status.as_str()), "{resumed:?}");
    let ended = ended.expect("the stream ends after `ended`");
    assert_eq!((ended.reason.as_str(), steps), ("horizon", 200));
    assert!(ended.tasks_done >= 12, "{ended:?}");
}

/// A stream of what is sent on `receiver`, for a client's side of a call.
fn tokio_stream_of<T: Send + 'static>(
    mut receiver: tokio::sync::mpsc::Receiver<T>,
) -> impl futures_util::Stream<Item = T> {
    futures_util::stream::poll_fn(move |cx| receiver.poll_recv(cx))
}

#[tokio::test]
async fn attaching_follows_a_running_session_and_leaving_does_not_end_it() {
    let app = spawn_greedy(|_| {}, Duration::ZERO).await;
    let created: Value = app
        .send_raw("POST", "/sessions", &[("content-type", "application/json")], session_body().to_string())
        .await
        .json()
        .await
        .unwrap();
    let id = created["id"].as_str().unwrap().to_owned();
    let attach = command(session_command::Command::Attach(pb::AttachSession { session_id: id.clone(), after: None }));
    let mut replies = client(&app)
        .await
        .open_session(request(&app, futures_util::stream::iter([attach])))
        .await
        .unwrap()
        .into_inner();
    let first = replies.message().await.unwrap().unwrap();
    assert!(matches!(first.reply, Some(session_reply::Reply::State(_))));
    // Without a position to resume from, the events start with a snapshot.
    let next = replies.message().await.unwrap().unwrap();
    let Some(session_reply::Reply::Event(event)) = next.reply else { panic!("an event") };
    assert!(matches!(event.event, Some(pb::session_event::Event::Snapshot(_))));
    drop(replies);
    let state: Value = app.get(&format!("/sessions/{id}")).await.json().await.unwrap();
    assert_eq!(state["status"], "paused", "the session runs on after its follower left");

    // A stream that starts with anything else is refused.
    let pause = command(session_command::Command::Pause(()));
    let status = client(&app).await.open_session(request(&app, futures_util::stream::iter([pause]))).await.unwrap_err();
    assert_eq!((status.code(), contract(&status).0.as_str()), (Code::InvalidArgument, "misplaced_command"));
}

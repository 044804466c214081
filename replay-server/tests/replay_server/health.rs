//! `grpc.health.v1` reports SERVING for the server and its services, reflection lists them and
//! nothing else.

use tokio_stream::StreamExt;
use tonic_health::pb::HealthCheckRequest;
use tonic_health::pb::health_check_response::ServingStatus;
use tonic_health::pb::health_client::HealthClient;
use tonic_reflection::pb::v1::ServerReflectionRequest;
use tonic_reflection::pb::v1::server_reflection_client::ServerReflectionClient;
use tonic_reflection::pb::v1::server_reflection_request::MessageRequest;
use tonic_reflection::pb::v1::server_reflection_response::MessageResponse;

use crate::common::*;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn health_is_serving() {
    let server = TestServer::start(config()).await;
    let channel = acrnav_replay_server::client::connect_with_backoff(
        &server.addr.to_string(),
        std::time::Duration::from_secs(20),
    )
    .await
    .unwrap();
    let mut health = HealthClient::new(channel);
    for service in ["", "acrnav.v1.Replay", "acrnav.v1.Monitor"] {
        let reply = health
            .check(HealthCheckRequest {
                service: service.into(),
            })
            .await
            .unwrap()
            .into_inner();
        assert_eq!(
            reply.status(),
            ServingStatus::Serving,
            "service `{service}`"
        );
    }
    let status = health
        .check(HealthCheckRequest {
            service: "acrnav.v1.Policy".into(),
        })
        .await
        .unwrap_err();
    assert_eq!(
        status.code(),
        tonic::Code::NotFound,
        "the replay server does not serve Policy"
    );
    server.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn reflection_lists_the_services() {
    let server = TestServer::start(config()).await;
    let channel = acrnav_replay_server::client::connect_with_backoff(
        &server.addr.to_string(),
        std::time::Duration::from_secs(20),
    )
    .await
    .unwrap();
    let mut reflection = ServerReflectionClient::new(channel);
    let request = ServerReflectionRequest {
        host: String::new(),
        message_request: Some(MessageRequest::ListServices(String::new())),
    };
    let mut replies = reflection
        .server_reflection_info(tokio_stream::once(request))
        .await
        .unwrap()
        .into_inner();
    let reply = replies.next().await.unwrap().unwrap();
    let Some(MessageResponse::ListServicesResponse(list)) = reply.message_response else {
        panic!("unexpected reply {reply:?}");
    };
    let mut names: Vec<&str> = list.service.iter().map(|s| s.name.as_str()).collect();
    names.sort_unstable();
    // Exactly what this server serves: not `acrnav.v1.Policy`, which is in the same descriptor
    // set but served by the learner (a stock client would otherwise be offered it and get
    // UNIMPLEMENTED).
    assert_eq!(
        names,
        [
            "acrnav.v1.Monitor",
            "acrnav.v1.Replay",
            "grpc.health.v1.Health",
            "grpc.reflection.v1.ServerReflection",
        ]
    );
    drop(replies);
    server.stop().await.unwrap();
}

//! What the server's WebSocket tests share: opening a `foxglove.websocket.v1` connection and
//! framing a service call.

#![allow(
    dead_code,
    clippy::unwrap_used,
    reason = "test helpers: each test file uses some; a panic is the failure report"
)]

use serde_json::Value;
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;

/// A client connection.
pub type Socket =
    tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

/// Opens `ws://ADDR/ws{query}` asking for `foxglove.websocket.v1`, and checks the server
/// chose it.
pub async fn open(addr: std::net::SocketAddr, query: &str) -> Socket {
    let mut request = format!("ws://{addr}/ws{query}")
        .into_client_request()
        .unwrap();
    request.headers_mut().insert(
        "Sec-WebSocket-Protocol",
        "foxglove.websocket.v1".parse().unwrap(),
    );
    let (socket, response) = tokio_tungstenite::connect_async(request).await.unwrap();
    assert_eq!(
        response.headers()["sec-websocket-protocol"],
        "foxglove.websocket.v1"
    );
    socket
}

/// A binary `serviceCall` (op 2) with a JSON request.
pub fn service_call(service: u32, call: u32, body: &Value) -> Message {
    let mut m = vec![2u8];
    m.extend_from_slice(&service.to_le_bytes());
    m.extend_from_slice(&call.to_le_bytes());
    m.extend_from_slice(&4u32.to_le_bytes());
    m.extend_from_slice(b"json");
    m.extend_from_slice(body.to_string().as_bytes());
    Message::Binary(m.into())
}

//! Streaming to browsers and Foxglove: the `foxglove.websocket.v1` protocol.

pub mod foxglove;

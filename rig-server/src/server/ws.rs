//! `GET /api/live`: every live message as a WebSocket text frame. A viewer that falls behind
//! skips what it missed (told by a `lagged` message); it never slows the trial.

use axum::extract::State;
use axum::extract::ws::{Message, Utf8Bytes, WebSocket, WebSocketUpgrade};
use axum::response::Response;
use tokio::sync::broadcast::error::RecvError;

use super::error::ErrorBody;
use super::state::LiveHub;

/// Upgrade and stream.
#[utoipa::path(get, path = "/api/live", tag = "rig",
    description = "WebSocket (upgrade): the live feed of the running trial, one JSON message per sample and per event.",
    responses(
        (status = 101, description = "Upgraded"),
        (status = 400, description = "Not a WebSocket upgrade", body = ErrorBody),
        (status = 403, description = "Another origin", body = ErrorBody),
    ))]
pub async fn live(
    State(live): State<std::sync::Arc<LiveHub>>,
    held: Option<axum::Extension<super::door::Held>>,
    upgrade: WebSocketUpgrade,
) -> Response {
    let rx = live.subscribe();
    upgrade
        .max_message_size(4096)
        .on_upgrade(move |socket| async move {
            // The front door's slot stays taken while the viewer is connected.
            let _held = held;
            stream(socket, rx).await;
        })
}

async fn stream(mut socket: WebSocket, mut rx: tokio::sync::broadcast::Receiver<Utf8Bytes>) {
    let hello = Utf8Bytes::from_static(r#"{"type":"hello"}"#);
    if socket.send(Message::Text(hello)).await.is_err() {
        return;
    }
    loop {
        tokio::select! {
            msg = rx.recv() => match msg {
                Ok(text) => {
                    if socket.send(Message::Text(text)).await.is_err() {
                        return;
                    }
                }
                Err(RecvError::Lagged(n)) => {
                    let note = format!(r#"{{"type":"lagged","skipped":{n}}}"#);
                    if socket.send(Message::Text(note.into())).await.is_err() {
                        return;
                    }
                }
                Err(RecvError::Closed) => return,
            },
            incoming = socket.recv() => match incoming {
                // Viewers only listen; anything but a close is ignored.
                Some(Ok(Message::Close(_))) | None | Some(Err(_)) => return,
                Some(Ok(_)) => {}
            },
        }
    }
}

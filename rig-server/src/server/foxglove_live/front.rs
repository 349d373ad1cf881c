//! The door in front of the Foxglove server: it answers both names of the Foxglove WebSocket
//! protocol.
//!
//! The `foxglove` crate's server negotiates only `foxglove.sdk.v1` (and `foxglove.sdk.v1.1`); the
//! `@foxglove/ws-protocol` client library, Lichtblick and Foxglove Studio 1.x ask for
//! `foxglove.websocket.v1`, the same protocol under its earlier name (`serverInfo`, `advertise`,
//! `subscribe` and the binary `messageData` are the same messages). So the crate's server listens
//! on a loopback port of its own, and this door, on the operator's address, reads each request's
//! head (at most [`MAX_HEAD`] bytes within [`HEAD_TIMEOUT`]):
//!
//! - offered `foxglove.sdk.v1` or `foxglove.sdk.v1.1`: the head goes in unchanged;
//! - offered only `foxglove.websocket.v1` (of the names the server knows): the head goes in
//!   offering `foxglove.sdk.v1`, and the server's `101` goes back naming `foxglove.websocket.v1`;
//! - anything else: `400` saying which subprotocols it speaks, without reaching the server.
//!
//! Then it copies bytes both ways until either side closes. At most [`MAX_CLIENTS`] connections
//! at once; one more is answered `503` and closed. An answer of the door's own is written within
//! a second, and the connection closed.

use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use tokio::io::{AsyncRead, AsyncReadExt as _, AsyncWriteExt as _};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::Semaphore;

/// The protocol's earlier name, which older clients ask for.
pub const LEGACY: &str = "foxglove.websocket.v1";
/// The name the crate's server answers to, that [`LEGACY`] requests are passed on as.
const SDK_V1: &str = "foxglove.sdk.v1";
/// The names the crate's server negotiates itself.
const SDK: [&str; 2] = [SDK_V1, "foxglove.sdk.v1.1"];
/// Connections at once (each one a Foxglove client, for as long as it stays).
pub const MAX_CLIENTS: usize = 32;
/// The longest request (and answer) head, bytes.
pub const MAX_HEAD: usize = 8 * 1024;
/// The time a client has to send its head (and the server to answer it).
pub const HEAD_TIMEOUT: Duration = Duration::from_secs(5);
/// Headers in a head.
const MAX_HEADERS: usize = 64;
const HEADER: &str = "sec-websocket-protocol";

/// Accept on `listener` for ever, passing each connection on to the server at `inner`.
pub async fn run(listener: TcpListener, inner: SocketAddr) {
    let slots = Arc::new(Semaphore::new(MAX_CLIENTS));
    // Connections being told there is no room, at once.
    let refusing = Arc::new(Semaphore::new(MAX_CLIENTS));
    loop {
        let client = match listener.accept().await {
            Ok((client, _)) => client,
            Err(e) => {
                // Out of file descriptors, most likely: let some close.
                tracing::warn!("Foxglove: accept failed: {e}");
                tokio::time::sleep(Duration::from_millis(50)).await;
                continue;
            }
        };
        let Ok(slot) = Arc::clone(&slots).try_acquire_owned() else {
            let answer = refusal(
                503,
                "Service Unavailable",
                &format!("{MAX_CLIENTS} Foxglove clients are connected already\n"),
            );
            match Arc::clone(&refusing).try_acquire_owned() {
                Ok(slot) => {
                    tokio::spawn(async move {
                        close_after(client, &answer).await;
                        drop(slot);
                    });
                }
                // Best effort, never waiting on a client that does not read.
                Err(_) => drop(client.try_write(&answer)),
            }
            continue;
        };
        tokio::spawn(async move {
            if let Err(e) = pass_on(client, inner).await {
                tracing::debug!("Foxglove client: {e}");
            }
            drop(slot);
        });
    }
}

/// One connection: its head checked (and renamed), then the bytes both ways.
async fn pass_on(mut client: TcpStream, inner: SocketAddr) -> std::io::Result<()> {
    client.set_nodelay(true)?;
    let mut buf = Vec::with_capacity(1024);
    let checked = match read_head(&mut client, &mut buf, Side::Request).await {
        Ok(n) => plan(&buf[..n]).map(|p| (p, n)),
        Err(refused) => Err(refused),
    };
    let (plan, n) = match checked {
        Ok(p) => p,
        Err(r) => {
            close_after(client, &refusal(r.status, r.reason, &r.text)).await;
            return Ok(());
        }
    };
    let mut server = TcpStream::connect(inner).await?;
    server.set_nodelay(true)?;
    server.write_all(&plan.head).await?;
    server.write_all(&buf[n..]).await?;
    buf.clear();
    let n = read_head(&mut server, &mut buf, Side::Answer)
        .await
        .map_err(|r| std::io::Error::other(r.text))?;
    let answer = if plan.legacy {
        rename_answer(&buf[..n]).unwrap_or_else(|| buf[..n].to_vec())
    } else {
        buf[..n].to_vec()
    };
    client.write_all(&answer).await?;
    client.write_all(&buf[n..]).await?;
    tokio::io::copy_bidirectional(&mut client, &mut server).await?;
    Ok(())
}

/// Send `answer` and close, reading what the client still sends for a moment (at most
/// [`MAX_HEAD`] bytes): closed with bytes unread, the connection would be reset, and the client
/// might lose the answer.
async fn close_after(mut client: TcpStream, answer: &[u8]) {
    let bounded = async {
        client.write_all(answer).await?;
        client.shutdown().await?;
        let mut rest = [0u8; 2048];
        let mut left = MAX_HEAD;
        while left > 0 {
            match client.read(&mut rest).await? {
                0 => break,
                n => left = left.saturating_sub(n),
            }
        }
        std::io::Result::Ok(())
    };
    let _ = tokio::time::timeout(Duration::from_secs(1), bounded).await;
}

/// What goes to the server: the head, and whether its answer is to be renamed.
#[derive(Debug, PartialEq, Eq)]
pub struct Plan {
    /// The request head as the server gets it.
    pub head: Vec<u8>,
    /// The client asked for [`LEGACY`]: the answer names it.
    pub legacy: bool,
}

/// A request answered here.
#[derive(Debug, PartialEq, Eq)]
pub struct Refused {
    /// HTTP status.
    pub status: u16,
    /// Its reason phrase.
    pub reason: &'static str,
    /// The body: what was wrong.
    pub text: String,
}

#[derive(Clone, Copy)]
enum Side {
    Request,
    Answer,
}

/// Read until a whole head is in `buf` (and maybe more); its length.
async fn read_head(
    stream: &mut (impl AsyncRead + Unpin),
    buf: &mut Vec<u8>,
    side: Side,
) -> Result<usize, Refused> {
    let read = async {
        loop {
            if let Some(n) = head_len(buf, side)? {
                return Ok(n);
            }
            if buf.len() >= MAX_HEAD {
                return Err(too_large());
            }
            let mut chunk = [0u8; 2048];
            let want = chunk.len().min(MAX_HEAD - buf.len());
            let got = stream
                .read(&mut chunk[..want])
                .await
                .map_err(|e| bad(format!("reading the head: {e}")))?;
            if got == 0 {
                return Err(bad("the connection closed before the head ended".into()));
            }
            buf.extend_from_slice(&chunk[..got]);
        }
    };
    tokio::time::timeout(HEAD_TIMEOUT, read)
        .await
        .unwrap_or_else(|_| {
            Err(Refused {
                status: 408,
                reason: "Request Timeout",
                text: format!("no whole head within {} s\n", HEAD_TIMEOUT.as_secs()),
            })
        })
}

/// The head's length once `buf` holds all of it.
fn head_len(buf: &[u8], side: Side) -> Result<Option<usize>, Refused> {
    let mut headers = [httparse::EMPTY_HEADER; MAX_HEADERS];
    let status = match side {
        Side::Request => httparse::Request::new(&mut headers).parse(buf),
        Side::Answer => httparse::Response::new(&mut headers).parse(buf),
    };
    match status {
        Ok(httparse::Status::Complete(n)) => Ok(Some(n)),
        Ok(httparse::Status::Partial) => Ok(None),
        Err(httparse::Error::TooManyHeaders) => Err(too_large()),
        Err(e) => Err(bad(format!("not an HTTP head: {e}"))),
    }
}

/// What to do with a whole request head.
pub fn plan(head: &[u8]) -> Result<Plan, Refused> {
    let mut headers = [httparse::EMPTY_HEADER; MAX_HEADERS];
    let mut req = httparse::Request::new(&mut headers);
    match req.parse(head) {
        Ok(httparse::Status::Complete(_)) => {}
        Ok(httparse::Status::Partial) => return Err(bad("the head is not complete".into())),
        Err(httparse::Error::TooManyHeaders) => return Err(too_large()),
        Err(e) => return Err(bad(format!("not an HTTP head: {e}"))),
    }
    let offered: Vec<String> = req
        .headers
        .iter()
        .filter(|h| h.name.eq_ignore_ascii_case(HEADER))
        .flat_map(|h| {
            String::from_utf8_lossy(h.value)
                .split(',')
                .map(|s| s.trim().to_owned())
                .collect::<Vec<_>>()
        })
        .filter(|s| !s.is_empty())
        .collect();
    if offered.iter().any(|p| SDK.contains(&p.as_str())) {
        return Ok(Plan {
            head: head.to_vec(),
            legacy: false,
        });
    }
    if !offered.iter().any(|p| p == LEGACY) {
        let said = if offered.is_empty() {
            "none".to_owned()
        } else {
            printable(&offered.join(", "))
        };
        return Err(bad(format!(
            "this Foxglove server speaks the WebSocket subprotocols {LEGACY}, {} and {}; \
             the request offered {said}\n",
            SDK[0], SDK[1]
        )));
    }
    let mut out = format!(
        "{} {} HTTP/1.{}\r\n",
        req.method.unwrap_or("GET"),
        req.path.unwrap_or("/"),
        req.version.unwrap_or(1)
    )
    .into_bytes();
    for h in req.headers.iter() {
        if !h.name.eq_ignore_ascii_case(HEADER) {
            push_header(&mut out, h.name, h.value);
        }
    }
    push_header(&mut out, "Sec-WebSocket-Protocol", SDK_V1.as_bytes());
    out.extend_from_slice(b"\r\n");
    Ok(Plan {
        head: out,
        legacy: true,
    })
}

/// The server's `101` naming [`LEGACY`] instead of `foxglove.sdk.v1`; `None` for any other answer
/// (passed on as it is).
pub fn rename_answer(head: &[u8]) -> Option<Vec<u8>> {
    let mut headers = [httparse::EMPTY_HEADER; MAX_HEADERS];
    let mut res = httparse::Response::new(&mut headers);
    if !matches!(res.parse(head), Ok(httparse::Status::Complete(_))) || res.code != Some(101) {
        return None;
    }
    let mut out = format!(
        "HTTP/1.{} 101 {}\r\n",
        res.version.unwrap_or(1),
        res.reason.unwrap_or("Switching Protocols")
    )
    .into_bytes();
    for h in res.headers.iter() {
        if h.name.eq_ignore_ascii_case(HEADER) {
            if h.value != SDK_V1.as_bytes() {
                return None;
            }
            push_header(&mut out, h.name, LEGACY.as_bytes());
        } else {
            push_header(&mut out, h.name, h.value);
        }
    }
    out.extend_from_slice(b"\r\n");
    Some(out)
}

fn push_header(out: &mut Vec<u8>, name: &str, value: &[u8]) {
    out.extend_from_slice(name.as_bytes());
    out.extend_from_slice(b": ");
    out.extend_from_slice(value);
    out.extend_from_slice(b"\r\n");
}

/// At most 200 characters, printable ASCII only (the body repeats what the client sent).
fn printable(s: &str) -> String {
    s.chars()
        .map(|c| {
            if c.is_ascii_graphic() || c == ' ' {
                c
            } else {
                '?'
            }
        })
        .take(200)
        .collect()
}

fn bad(text: String) -> Refused {
    Refused {
        status: 400,
        reason: "Bad Request",
        text,
    }
}

fn too_large() -> Refused {
    Refused {
        status: 431,
        reason: "Request Header Fields Too Large",
        text: format!("the head is over {MAX_HEAD} bytes or {MAX_HEADERS} headers\n"),
    }
}

/// A whole answer from the door itself; the connection closes after it.
fn refusal(status: u16, reason: &str, text: &str) -> Vec<u8> {
    format!(
        "HTTP/1.1 {status} {reason}\r\nContent-Type: text/plain; charset=utf-8\r\n\
         X-Content-Type-Options: nosniff\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{text}",
        text.len()
    )
    .into_bytes()
}

#[cfg(test)]
mod tests {
    use super::*;

    const KEY: &str = "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n";

    fn request(protocols: &str) -> Vec<u8> {
        format!(
            "GET / HTTP/1.1\r\nHost: 127.0.0.1\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n\
             {KEY}Sec-WebSocket-Version: 13\r\n{protocols}\r\n"
        )
        .into_bytes()
    }

    #[test]
    fn an_sdk_request_goes_in_unchanged() {
        for offered in [
            "Sec-WebSocket-Protocol: foxglove.sdk.v1\r\n",
            "Sec-WebSocket-Protocol: foxglove.websocket.v1, foxglove.sdk.v1.1\r\n",
            "sec-websocket-protocol: x\r\nsec-websocket-protocol: foxglove.sdk.v1\r\n",
        ] {
            let head = request(offered);
            assert_eq!(
                plan(&head).unwrap(),
                Plan {
                    head: head.clone(),
                    legacy: false
                },
                "{offered}"
            );
        }
    }

    #[test]
    fn a_legacy_request_is_renamed_and_so_is_its_answer() {
        let p = plan(&request(
            "Sec-WebSocket-Protocol: other, foxglove.websocket.v1\r\n",
        ))
        .unwrap();
        assert!(p.legacy);
        let head = String::from_utf8(p.head).unwrap();
        assert!(
            head.starts_with("GET / HTTP/1.1\r\nHost: 127.0.0.1\r\n"),
            "{head}"
        );
        assert!(head.contains(KEY), "{head}");
        assert!(
            head.ends_with("Sec-WebSocket-Protocol: foxglove.sdk.v1\r\n\r\n"),
            "{head}"
        );
        assert_eq!(head.matches("Sec-WebSocket-Protocol").count(), 1, "{head}");

        let answer = b"HTTP/1.1 101 Switching Protocols\r\nconnection: Upgrade\r\n\
            sec-websocket-protocol: foxglove.sdk.v1\r\nsec-websocket-accept: abc\r\n\r\n";
        let renamed = String::from_utf8(rename_answer(answer).unwrap()).unwrap();
        assert_eq!(
            renamed,
            "HTTP/1.1 101 Switching Protocols\r\nconnection: Upgrade\r\n\
             sec-websocket-protocol: foxglove.websocket.v1\r\nsec-websocket-accept: abc\r\n\r\n"
        );
        assert_eq!(rename_answer(b"HTTP/1.1 400 Bad Request\r\n\r\n"), None);
    }

    #[test]
    fn other_requests_are_refused_saying_what_is_spoken() {
        for offered in ["", "Sec-WebSocket-Protocol: foxglove.websocket.v2\r\n"] {
            let r = plan(&request(offered)).unwrap_err();
            assert_eq!(r.status, 400);
            assert!(
                r.text.contains("foxglove.websocket.v1, foxglove.sdk.v1"),
                "{}",
                r.text
            );
        }
        assert_eq!(plan(b"\x16\x03\x01 hello\r\n\r\n").unwrap_err().status, 400);
        let many: String = (0..MAX_HEADERS + 1)
            .map(|i| format!("X-{i}: y\r\n"))
            .collect();
        assert_eq!(plan(&request(&many)).unwrap_err().status, 431);
    }
}

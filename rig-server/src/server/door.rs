//! The front door: the dashboard's port, accepted and read on a thread of its own.
//!
//! Every connection's request head is read here, with `poll(2)`, before anything else sees it:
//! - `POST /api/estop` is answered on this thread, after the token and origin rules every API
//!   call obeys, by `estop::press`: never queued behind the async runtime, the
//!   catalog or another request.
//! - Anything else goes to the router on the async runtime, one request per connection (HTTP/1.1
//!   without keep-alive), so the next request's head passes through here too.
//! - At most [`DoorLimits::pending`] connections may be sending their head at once; a newer
//!   one pushes out the oldest, so idle sockets cannot keep a press out. A head must be whole
//!   within [`HEAD_TIMEOUT`] and [`MAX_HEAD`] bytes.
//! - At most [`DoorLimits::cap`] connections are with the router at once; beyond, `503` with
//!   `Retry-After`. The e-stop is never counted against the cap.
//! - Out of file descriptors, a descriptor kept in reserve is let go, the waiting connection is
//!   accepted and closed, and the reserve taken again: accept never spins nor stops.
//! - The open-files limit is raised to its hard limit at start; the cap and the pending
//!   bound are set from what it allows.

use std::collections::VecDeque;
use std::io::{Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::os::fd::AsFd;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use axum::Router;
use axum::http::{HeaderMap, HeaderName, HeaderValue, Method, StatusCode};
use nix::poll::{PollFd, PollFlags, PollTimeout, poll};
use tower::ServiceExt;

use super::state::Shared;

mod rewind;
use rewind::Rewind;

/// The door's nice value (lower runs first).
pub const DOOR_NICE: i32 = -10;

/// Longest a client may take to send its whole request head.
pub const HEAD_TIMEOUT: Duration = Duration::from_secs(10);

/// Largest request head read.
pub const MAX_HEAD: usize = 16 << 10;

/// Longest one request may take on the router, its answer included (an upgraded WebSocket is
/// out of its hands by then).
pub const REQUEST_MAX: Duration = Duration::from_secs(300);

/// Longest a request body may take to arrive.
pub const BODY_TIMEOUT: Duration = Duration::from_secs(30);

/// How many connections the door lets in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DoorLimits {
    /// Connections with the router at once.
    pub cap: usize,
    /// Connections still sending their head at once.
    pub pending: usize,
}

impl DoorLimits {
    /// The limits an open-files limit of `nofile` leaves room for: a quarter for heads being
    /// read, half for the router (at most 256 and 512), the rest for the trial, the catalog,
    /// archives and the reserve.
    pub fn for_nofile(nofile: u64) -> Self {
        let room = nofile.saturating_sub(64) as usize;
        Self {
            cap: (room / 2).clamp(8, 512),
            pending: (room / 4).clamp(8, 256),
        }
    }
}

/// Raise this process's soft open-files limit to its hard limit; the soft limit after.
pub fn raise_nofile() -> u64 {
    let mut lim = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: getrlimit writes one rlimit into the struct we own.
    if unsafe { libc::getrlimit(libc::RLIMIT_NOFILE, &mut lim) } != 0 {
        return 1024;
    }
    if lim.rlim_cur < lim.rlim_max {
        let raised = libc::rlimit {
            rlim_cur: lim.rlim_max,
            rlim_max: lim.rlim_max,
        };
        // SAFETY: setrlimit reads the struct we pass; raising soft to hard needs no privilege.
        if unsafe { libc::setrlimit(libc::RLIMIT_NOFILE, &raised) } == 0 {
            lim = raised;
        }
    }
    lim.rlim_cur
}

/// The running door: its address, how many connections the router holds, and how to close it.
pub struct Door {
    addr: SocketAddr,
    active: Arc<AtomicUsize>,
    closed: Arc<AtomicBool>,
    limits: DoorLimits,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Door {
    /// Bind `addr` (a backlog of 1024, so a burst of connections is queued, not refused).
    pub fn bind(addr: SocketAddr) -> std::io::Result<TcpListener> {
        use std::os::fd::AsRawFd;
        let listener = TcpListener::bind(addr)?;
        // SAFETY: listen(2) on the descriptor `listener` owns; again on a listening socket it
        // only sets the backlog.
        unsafe { libc::listen(listener.as_raw_fd(), 1024) };
        Ok(listener)
    }

    /// Serve `listener`: heads read on a thread of its own, the router's requests on `rt`.
    pub fn start(
        listener: TcpListener,
        shared: Arc<Shared>,
        router: Router,
        rt: tokio::runtime::Handle,
        limits: DoorLimits,
    ) -> std::io::Result<Self> {
        let addr = listener.local_addr()?;
        listener.set_nonblocking(true)?;
        let active = Arc::new(AtomicUsize::new(0));
        let closed = Arc::new(AtomicBool::new(false));
        let mut front = Front {
            listener,
            shared,
            router,
            rt,
            limits,
            active: Arc::clone(&active),
            closed: Arc::clone(&closed),
            pending: VecDeque::new(),
            reserve: std::fs::File::open("/dev/null").ok(),
            last_fd_warning: None,
        };
        let thread = std::thread::Builder::new()
            .name("front-door".into())
            .spawn(move || {
                // Ahead of the server's other threads (the runtime runs at nice 10): where the
                // rig may raise it (root, CAP_SYS_NICE), a flood of connections or a busy
                // machine delays a press less. Elsewhere it stays at the process's own.
                rig_host::pacing::set_nice(DOOR_NICE);
                front.run();
            })?;
        Ok(Self {
            addr,
            active,
            closed,
            limits,
            thread: Some(thread),
        })
    }

    /// Where it listens.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// Its limits.
    pub fn limits(&self) -> DoorLimits {
        self.limits
    }

    /// Connections with the router now.
    pub fn active(&self) -> usize {
        self.active.load(Ordering::SeqCst)
    }

    /// Stop accepting; connections with the router finish on their own.
    pub fn close(&mut self) {
        self.closed.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for Door {
    fn drop(&mut self) {
        self.close();
    }
}

/// A connection still sending its head.
struct Pending {
    stream: TcpStream,
    head: Vec<u8>,
    since: Instant,
}

/// The door's thread.
struct Front {
    listener: TcpListener,
    shared: Arc<Shared>,
    router: Router,
    rt: tokio::runtime::Handle,
    limits: DoorLimits,
    active: Arc<AtomicUsize>,
    closed: Arc<AtomicBool>,
    /// Oldest first.
    pending: VecDeque<Pending>,
    /// A descriptor let go when accept runs out of them.
    reserve: Option<std::fs::File>,
    last_fd_warning: Option<Instant>,
}

/// What a whole head asks for.
enum Head {
    /// `POST /api/estop`, with its headers.
    Estop(HeaderMap),
    /// Anything else, for the router.
    Router,
    /// Not HTTP the door can read.
    Bad(&'static str),
}

impl Front {
    fn run(&mut self) {
        while !self.closed.load(Ordering::SeqCst) {
            let ready = match self.wait() {
                Ok(r) => r,
                Err(e) => {
                    tracing::error!("the front door's poll failed: {e}");
                    std::thread::sleep(Duration::from_millis(10));
                    continue;
                }
            };
            // Heads first: a press already in is answered before new sockets are taken in.
            let mut ready = ready.into_iter();
            let listener_ready = ready.next().unwrap_or(false);
            let mut keep = VecDeque::with_capacity(self.pending.len());
            for (p, readable) in std::mem::take(&mut self.pending).into_iter().zip(ready) {
                let kept = if readable { self.read(p) } else { Some(p) };
                keep.extend(kept);
            }
            self.pending = keep;
            if listener_ready {
                self.accept();
            }
            self.expire();
        }
    }

    /// Poll the listener and every pending head for up to 100 ms; which are readable.
    fn wait(&self) -> nix::Result<Vec<bool>> {
        let mut fds = Vec::with_capacity(self.pending.len() + 1);
        fds.push(PollFd::new(self.listener.as_fd(), PollFlags::POLLIN));
        for p in &self.pending {
            fds.push(PollFd::new(p.stream.as_fd(), PollFlags::POLLIN));
        }
        match poll(&mut fds, PollTimeout::from(100u16)) {
            Ok(_) | Err(nix::errno::Errno::EINTR) => {}
            Err(e) => return Err(e),
        }
        Ok(fds
            .iter()
            .map(|f| f.revents().is_some_and(|r| !r.is_empty()))
            .collect())
    }

    /// Take in every waiting connection.
    fn accept(&mut self) {
        loop {
            match self.listener.accept() {
                Ok((stream, _)) => {
                    if stream.set_nonblocking(true).is_err() {
                        continue;
                    }
                    if self.pending.len() >= self.limits.pending {
                        self.make_room();
                    }
                    self.pending.push_back(Pending {
                        stream,
                        head: Vec::new(),
                        since: Instant::now(),
                    });
                }
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => return,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) if matches!(e.raw_os_error(), Some(libc::EMFILE | libc::ENFILE)) => {
                    self.out_of_descriptors();
                    return;
                }
                Err(e) => {
                    tracing::warn!("accept: {e}");
                    return;
                }
            }
        }
    }

    /// One pending head fewer: the oldest that has sent nothing is closed. Each one looked at
    /// is read first, so a head that arrived with a burst of new sockets is served, not
    /// pushed out; one that has sent part of its head goes to the back. With every one
    /// sending, the oldest is closed.
    fn make_room(&mut self) {
        for _ in 0..self.pending.len() {
            let Some(p) = self.pending.pop_front() else {
                return;
            };
            match self.read(p) {
                // Served or gone: room made.
                None => return,
                Some(p) if p.head.is_empty() => {
                    refuse(
                        p.stream,
                        StatusCode::REQUEST_TIMEOUT,
                        "too many connections are sending nothing; closed to make room",
                    );
                    return;
                }
                Some(p) => self.pending.push_back(p),
            }
        }
        if let Some(p) = self.pending.pop_front() {
            refuse(
                p.stream,
                StatusCode::REQUEST_TIMEOUT,
                "too many connections are sending their request slowly; closed to make room",
            );
        }
    }

    /// Let the reserve go, take the waiting connection and close it, take the reserve again.
    fn out_of_descriptors(&mut self) {
        self.reserve = None;
        if let Ok((s, _)) = self.listener.accept() {
            refuse(
                s,
                StatusCode::SERVICE_UNAVAILABLE,
                "this rig is out of file descriptors; try again",
            );
        }
        self.reserve = std::fs::File::open("/dev/null").ok();
        let now = Instant::now();
        if self
            .last_fd_warning
            .is_none_or(|t| now - t > Duration::from_secs(5))
        {
            self.last_fd_warning = Some(now);
            tracing::warn!(
                "out of file descriptors: connections are closed as they come ({} with the \
                 router, {} sending heads)",
                self.active.load(Ordering::SeqCst),
                self.pending.len()
            );
        }
    }

    /// Read what `p` sent; it is kept while its head is incomplete.
    fn read(&mut self, mut p: Pending) -> Option<Pending> {
        let mut chunk = [0u8; 4096];
        loop {
            match p.stream.read(&mut chunk) {
                Ok(0) => return None,
                Ok(n) => {
                    let from = p.head.len().saturating_sub(3);
                    p.head.extend_from_slice(&chunk[..n]);
                    let end = find_end(&p.head[from..]).map(|e| e + from);
                    if let Some(end) = end.filter(|e| *e <= MAX_HEAD) {
                        self.dispatch(p, end);
                        return None;
                    }
                    if p.head.len() > MAX_HEAD {
                        refuse(
                            p.stream,
                            StatusCode::REQUEST_HEADER_FIELDS_TOO_LARGE,
                            "the request head is over 16 KiB",
                        );
                        return None;
                    }
                }
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => return Some(p),
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(_) => return None,
            }
        }
    }

    /// Close heads older than [`HEAD_TIMEOUT`].
    fn expire(&mut self) {
        let now = Instant::now();
        while self
            .pending
            .front()
            .is_some_and(|p| now - p.since > HEAD_TIMEOUT)
        {
            if let Some(p) = self.pending.pop_front() {
                refuse(
                    p.stream,
                    StatusCode::REQUEST_TIMEOUT,
                    "the request head did not arrive within 10 s",
                );
            }
        }
    }

    /// A whole head (ending at `end`, its blank line included): the e-stop here, the rest to
    /// the router.
    fn dispatch(&mut self, p: Pending, end: usize) {
        match parse(&p.head[..end]) {
            Head::Bad(why) => refuse(p.stream, StatusCode::BAD_REQUEST, why),
            Head::Estop(headers) => self.estop(p.stream, &headers),
            Head::Router => {
                if self.active.load(Ordering::SeqCst) >= self.limits.cap {
                    refuse(
                        p.stream,
                        StatusCode::SERVICE_UNAVAILABLE,
                        "this rig is serving as many connections as it takes; try again \
                         (the emergency stop is always answered)",
                    );
                    return;
                }
                self.active.fetch_add(1, Ordering::SeqCst);
                let slot = Slot(Arc::clone(&self.active));
                let router = self.router.clone();
                self.rt.spawn(serve_one(p.stream, p.head, router, slot));
            }
        }
    }

    /// `POST /api/estop`: the rules of every API call, then the press, answered here.
    fn estop(&self, stream: TcpStream, headers: &HeaderMap) {
        if let Err(e) =
            super::auth::admit(self.shared.access.token.as_deref(), &Method::POST, headers)
        {
            let body = serde_json::json!({ "error": e.message, "fields": [] });
            answer(stream, e.status, &body);
            return;
        }
        let result = super::estop::press(&self.shared, "api", "emergency stop from the dashboard");
        answer(
            stream,
            StatusCode::OK,
            &serde_json::to_value(result).unwrap_or_default(),
        );
    }
}

/// Where the head's blank line ends in `buf`, if it has one.
fn find_end(buf: &[u8]) -> Option<usize> {
    buf.windows(4).position(|w| w == b"\r\n\r\n").map(|i| i + 4)
}

/// What a head asks for.
fn parse(head: &[u8]) -> Head {
    let mut raw = [httparse::EMPTY_HEADER; 64];
    let mut req = httparse::Request::new(&mut raw);
    match req.parse(head) {
        Ok(httparse::Status::Complete(_)) => {}
        Ok(httparse::Status::Partial) => return Head::Bad("the request head is cut short"),
        Err(httparse::Error::TooManyHeaders) => return Head::Bad("more than 64 header fields"),
        Err(_) => return Head::Bad("not an HTTP/1.1 request"),
    }
    let path = req.path.unwrap_or("");
    let path = path.split_once('?').map_or(path, |(p, _)| p);
    if req.method != Some("POST") || path != "/api/estop" {
        return Head::Router;
    }
    let mut headers = HeaderMap::new();
    for h in req.headers.iter() {
        if let (Ok(name), Ok(value)) = (
            HeaderName::from_bytes(h.name.as_bytes()),
            HeaderValue::from_bytes(h.value),
        ) {
            headers.append(name, value);
        }
    }
    Head::Estop(headers)
}

/// Answer `body` as JSON and close, without waiting on the client: a silent or hostile one
/// costs the door one write.
fn answer(mut stream: TcpStream, status: StatusCode, body: &serde_json::Value) {
    let body = body.to_string();
    let retry = if status == StatusCode::SERVICE_UNAVAILABLE {
        "Retry-After: 1\r\n"
    } else {
        ""
    };
    let text = format!(
        "HTTP/1.1 {} {}\r\ncontent-type: application/json\r\ncontent-length: {}\r\n\
         cache-control: no-store\r\nx-content-type-options: nosniff\r\n{retry}\
         connection: close\r\n\r\n{body}",
        status.as_u16(),
        status.canonical_reason().unwrap_or(""),
        body.len(),
    );
    // A fresh socket's send buffer takes a short answer whole; a client that has stopped
    // reading loses it rather than hold the door.
    let _ = stream.write(text.as_bytes());
    let _ = stream.shutdown(std::net::Shutdown::Write);
    // What the client sent beyond the head (a body the e-stop does not read) is taken, so
    // closing does not reset the connection before the client has read the answer.
    let mut sink = [0u8; 4096];
    while let Ok(n) = stream.read(&mut sink) {
        if n == 0 {
            break;
        }
    }
}

/// Refuse with the API's JSON error.
fn refuse(stream: TcpStream, status: StatusCode, why: &str) {
    answer(
        stream,
        status,
        &serde_json::json!({ "error": why, "fields": [] }),
    );
}

/// One router slot, given back when the connection ends.
struct Slot(Arc<AtomicUsize>);

/// A connection's slot, in its request's extensions: a handler that keeps the connection past
/// its answer (the live WebSocket) keeps this, so the slot is given back only when the socket
/// closes.
#[derive(Clone)]
pub struct Held {
    _slot: Arc<Slot>,
}

impl Drop for Slot {
    fn drop(&mut self) {
        self.0.fetch_sub(1, Ordering::SeqCst);
    }
}

/// One request on the router: the head the door read is replayed to hyper first.
async fn serve_one(stream: TcpStream, head: Vec<u8>, router: Router, slot: Slot) {
    let held = Held {
        _slot: Arc::new(slot),
    };
    let Ok(stream) = tokio::net::TcpStream::from_std(stream) else {
        return;
    };
    let io = hyper_util::rt::TokioIo::new(Rewind {
        head,
        at: 0,
        inner: stream,
    });
    let service = hyper_util::service::TowerToHyperService::new(router.map_request(
        move |r: axum::http::Request<hyper::body::Incoming>| {
            let mut r = r.map(axum::body::Body::new);
            r.extensions_mut().insert(held.clone());
            r
        },
    ));
    let conn = hyper::server::conn::http1::Builder::new()
        .keep_alive(false)
        .timer(hyper_util::rt::TokioTimer::new())
        .header_read_timeout(HEAD_TIMEOUT)
        .serve_connection(io, service)
        .with_upgrades();
    match tokio::time::timeout(REQUEST_MAX, conn).await {
        Ok(Ok(())) => {}
        Ok(Err(e)) => tracing::debug!("a connection ended: {e}"),
        Err(_) => tracing::debug!(
            "a request took over {} s with its answer; closed",
            REQUEST_MAX.as_secs()
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn limits_leave_room_for_the_rest_of_the_process() {
        let l = DoorLimits::for_nofile(1024);
        assert_eq!(
            l,
            DoorLimits {
                cap: 480,
                pending: 240
            }
        );
        assert!(l.cap + l.pending + 64 <= 1024);
        let big = DoorLimits::for_nofile(1 << 20);
        assert_eq!(
            big,
            DoorLimits {
                cap: 512,
                pending: 256
            }
        );
        let tiny = DoorLimits::for_nofile(10);
        assert_eq!(tiny, DoorLimits { cap: 8, pending: 8 });
    }

    #[test]
    fn only_a_post_to_the_estop_path_is_answered_at_the_door() {
        let estop = b"POST /api/estop HTTP/1.1\r\nHost: 127.0.0.1:8080\r\nOrigin: http://127.0.0.1:8080\r\n\r\n";
        match parse(estop) {
            Head::Estop(h) => assert_eq!(h.get("origin").unwrap(), "http://127.0.0.1:8080"),
            _ => panic!("the e-stop was not recognised"),
        }
        assert!(matches!(
            parse(b"POST /api/estop?x=1 HTTP/1.1\r\n\r\n"),
            Head::Estop(_)
        ));
        for other in [
            &b"GET /api/estop HTTP/1.1\r\n\r\n"[..],
            b"POST /api/estop/release HTTP/1.1\r\n\r\n",
            b"POST /api/estopx HTTP/1.1\r\n\r\n",
            b"GET / HTTP/1.1\r\n\r\n",
        ] {
            assert!(matches!(parse(other), Head::Router), "{other:?}");
        }
        assert!(matches!(
            parse(b"\x16\x03\x01garbage\r\n\r\n"),
            Head::Bad(_)
        ));
        // HTTP/2 with prior knowledge (h2c) is not spoken: its `:authority` never meets the
        // Host rule because no HTTP/2 request is read at all.
        assert!(matches!(
            parse(b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n"),
            Head::Bad(_)
        ));
        assert_eq!(find_end(b"GET / HTTP/1.1\r\nA: b\r\n\r\nbody"), Some(24));
        assert_eq!(find_end(b"GET / HTTP/1.1\r\nA: b\r\n"), None);
    }
}

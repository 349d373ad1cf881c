//! The virtual board: `firmware-core` speaking the hilrig protocol over stdio, a
//! pseudo-terminal or TCP. `rig-server` runs it when no board is named — through its own
//! binary (`rig-server board-virtual`), so the rig never depends on a second build artefact.

#![forbid(unsafe_code)]

pub mod error;
mod link;
pub mod pipe;
pub mod pty;

use std::io::{self, Write};
use std::net::{SocketAddr, TcpListener};
use std::os::fd::AsFd;
use std::time::Duration;

use crate::error::{Context, Result};
use clap::Parser;

use firmware_core::{Board, BoardInfo, Controller, NoController};
pub use link::{serve, serve_board};
use protocol::BoardKind;

/// hilrig virtual board: the flight-control core behind a byte link.
///
/// Without `--pty` or `--tcp` the link is stdin/stdout (how the rig runs it: a board program on
/// a pseudo-terminal, like any `--board exec:` one). The board exits with status 0 when its
/// link closes (EOF, hangup, peer gone).
#[derive(Debug, Clone, Parser)]
#[command(version, about)]
pub struct Args {
    /// Serve on a new pseudo-terminal; prints one line `PTY /dev/pts/N` on stdout.
    #[arg(long, env = "HILRIG_VIRTUAL_PTY", conflicts_with = "tcp")]
    pub pty: bool,

    /// Serve one TCP connection on this address (port 0 picks one); prints one line
    /// `TCP 127.0.0.1:PORT` on stdout.
    #[arg(long, env = "HILRIG_VIRTUAL_TCP", value_name = "ADDR")]
    pub tcp: Option<SocketAddr>,

    /// With `--pty`: how long to wait for the peer to open the device before a hangup counts
    /// as the link closing, ms. The wait ends early at the first byte from the peer.
    #[arg(long, env = "HILRIG_VIRTUAL_PTY_OPEN_MS", default_value_t = 10_000)]
    pub pty_open_ms: u64,

    /// On stdin/stdout pipes: how long each wait for the host's bytes reads without blocking
    /// (yielding the CPU between tries) before it sleeps, µs. The rig sets it for lockstep
    /// trials, where the next frame follows the reply within microseconds; 0 sleeps at once.
    #[arg(long, env = SPIN_ENV, default_value_t = 0, value_parser = clap::value_parser!(u64).range(0..=1_000_000))]
    pub spin_us: u64,
}

/// The environment variable the rig sets to [`Args::spin_us`] when it starts the virtual board.
pub const SPIN_ENV: &str = "HILRIG_VIRTUAL_SPIN_US";

/// What this board says in its `Hello`.
pub fn info() -> BoardInfo {
    let build_hash = option_env!("HILRIG_BUILD_HASH")
        .and_then(|h| h.get(..8))
        .and_then(|h| u32::from_str_radix(h, 16).ok())
        .unwrap_or(0);
    BoardInfo {
        kind: BoardKind::Virtual,
        firmware_version: firmware_core::FIRMWARE_VERSION,
        build_hash,
    }
}

/// Print the one line a parent process waits for.
fn announce(line: &str) -> Result<()> {
    let mut out = io::stdout().lock();
    writeln!(out, "{line}").context("writing the announcement to stdout")?;
    out.flush().context("flushing stdout")
}

/// Serve the board on the link `cli` names until it closes.
pub fn run(cli: Args) -> Result<()> {
    run_with(cli, NoController)
}

/// [`run`] with `controller` as the board's own law (`--controller board`): how a user's
/// controller crate becomes a board program (`firmware/examples/controller-template`).
pub fn run_with<U: Controller<f32> + Send>(cli: Args, controller: U) -> Result<()> {
    let board = Board::with_controller(info(), controller);
    if cli.pty {
        let pty = pty::Pty::open().context("opening a pseudo-terminal")?;
        announce(&format!("PTY {}", pty.slave_path().display()))?;
        let (reader, writer, keepalive) = pty.into_parts().context("splitting the pty")?;
        let grace = Duration::from_millis(cli.pty_open_ms);
        link::serve_board(board, reader, writer, Some((keepalive, grace)))
    } else if let Some(addr) = cli.tcp {
        let listener = TcpListener::bind(addr).with_context(|| format!("binding {addr}"))?;
        let local = listener.local_addr().context("reading the bound address")?;
        announce(&format!("TCP {local}"))?;
        let (stream, peer) = listener.accept().context("accepting the host")?;
        eprintln!("firmware-virtual: host connected from {peer}");
        // Small frames, one per period: never wait to coalesce them.
        stream.set_nodelay(true).context("setting TCP_NODELAY")?;
        let reader = stream.try_clone().context("cloning the TCP stream")?;
        link::serve_board(board, reader, stream, None)
    } else {
        // The descriptors themselves, not Rust's buffered handles: stdout's line buffering
        // would hold every frame (frames have no newline) until the next flush.
        let input = std::fs::File::from(
            io::stdin()
                .as_fd()
                .try_clone_to_owned()
                .context("duplicating standard input")?,
        );
        let spin = Duration::from_micros(cli.spin_us);
        let is_pipe = input
            .metadata()
            .is_ok_and(|m| std::os::unix::fs::FileTypeExt::is_fifo(&m.file_type()));
        let output = std::fs::File::from(
            io::stdout()
                .as_fd()
                .try_clone_to_owned()
                .context("duplicating standard output")?,
        );
        if is_pipe && !spin.is_zero() {
            let input =
                link::Spinning::new(input, spin).context("making standard input non-blocking")?;
            link::serve_board(board, input, output, None)
        } else {
            link::serve_board(board, input, output, None)
        }
    }
}

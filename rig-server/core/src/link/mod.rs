//! The byte link between the rig and a board, as the trial engine sees it ([`Link`]), and the
//! in-process link that batches use: `firmware_core`'s board behind the same bytes a serial link
//! would carry. The links to boards outside this process (serial, TCP, pipes) are
//! `crate::link`'s.

use std::collections::VecDeque;
use std::io;
use std::time::Instant;

use firmware_core::{Board, BoardInfo, BoardIo};

pub mod scripted;
/// A byte link to a board.
pub trait Link: Send {
    /// Write all of `bytes`.
    fn send(&mut self, bytes: &[u8]) -> io::Result<()>;
    /// Read what is available into `buf`, waiting at most until `deadline`. `Ok(0)` means the
    /// deadline passed with nothing heard; an error means the link is gone.
    fn recv(&mut self, buf: &mut [u8], deadline: Instant) -> io::Result<usize>;
    /// What this link is, for error messages ("serial /dev/pts/3 @ 921600").
    fn describe(&self) -> String;
    /// Lockstep: the simulation time of the period about to be sent. A board in this process
    /// runs its clock (the failsafe timeout) on it, so a descheduled host thread cannot trip
    /// the failsafe and a seed always gives the same trial. Boards with clocks of their own
    /// ignore it.
    fn set_sim_time_us(&mut self, _t_us: u64) {}
}

/// The info an in-process board reports.
pub fn in_process_info() -> BoardInfo {
    BoardInfo {
        kind: protocol::BoardKind::Virtual,
        firmware_version: firmware_core::FIRMWARE_VERSION,
        build_hash: 0,
    }
}

/// The board's side of the in-process link: collects what it sends, keeps what it drives.
struct LoopbackIo {
    to_host: VecDeque<u8>,
    started: Instant,
    /// Simulation time, once the host has given one; wall time since creation before that.
    sim_us: Option<u64>,
    /// Wall time when the simulation clock took over, so the clock never runs backwards.
    sim_offset_us: u64,
}

impl BoardIo for LoopbackIo {
    fn send(&mut self, bytes: &[u8]) {
        self.to_host.extend(bytes);
    }
    fn set_pwm(&mut self, _pwm: [u16; 4]) {}
    fn now_us(&self) -> u64 {
        match self.sim_us {
            Some(t) => self.sim_offset_us.saturating_add(t),
            None => u64::try_from(self.started.elapsed().as_micros()).unwrap_or(u64::MAX),
        }
    }
}

/// `firmware/core` in this process behind the same bytes a serial link would carry — no pty, no
/// thread switch. This is the path batches use.
pub struct InProcessLink {
    board: Board,
    io: LoopbackIo,
}

impl InProcessLink {
    /// A freshly booted virtual board (its `Hello` is waiting to be read).
    pub fn new(info: BoardInfo) -> Self {
        let mut io = LoopbackIo {
            to_host: VecDeque::with_capacity(256),
            started: Instant::now(),
            sim_us: None,
            sim_offset_us: 0,
        };
        let mut board = Board::new(info);
        board.boot(&mut io);
        Self { board, io }
    }

    /// The board, for inspection (its own link counters, its state).
    pub fn board(&self) -> &Board {
        &self.board
    }
}

impl Link for InProcessLink {
    fn send(&mut self, bytes: &[u8]) -> io::Result<()> {
        self.board.on_bytes(bytes, &mut self.io);
        self.board.poll(&mut self.io);
        Ok(())
    }

    fn recv(&mut self, buf: &mut [u8], _deadline: Instant) -> io::Result<usize> {
        // Everything the board will say in answer was said during `send`: never wait.
        let n = buf.len().min(self.io.to_host.len());
        for (slot, byte) in buf.iter_mut().zip(self.io.to_host.drain(..n)) {
            *slot = byte;
        }
        Ok(n)
    }

    fn describe(&self) -> String {
        "in-process virtual board".into()
    }

    fn set_sim_time_us(&mut self, t_us: u64) {
        if self.io.sim_us.is_none() {
            // Commands before the first period ran on wall time; continue from there.
            self.io.sim_offset_us = self.io.now_us();
        }
        self.io.sim_us = Some(t_us);
    }
}

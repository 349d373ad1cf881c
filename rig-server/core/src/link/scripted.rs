//! A scripted link for tests of the engine: `firmware_core`'s board in this process, as
//! [`InProcessLink`] runs it, with each period's answer delayed, lost or garbled as a script
//! says, on a [`ManualClock`] that the link moves — so real-time misses, late replies and
//! silence are tested deterministically, without processes or sleeping.

use std::collections::VecDeque;
use std::io;
use std::sync::Arc;
use std::time::{Duration, Instant};

use protocol::{Decoder, HostFrame};

use super::{InProcessLink, Link, in_process_info};
use crate::clock::{Clock, ManualClock};

/// What happens to the board's answer to one period's sensor frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Answer {
    /// It arrives this long after the frame was sent.
    After(Duration),
    /// The board gets the frame, its answer is lost.
    Lost,
    /// It arrives after this long with one byte flipped (the host must drop it).
    Garbled(Duration),
}

/// The script: the answer to the sensor frame with sequence number `seq`, the `n`-th sent
/// (0-based; `seq` wraps at 65 536, `n` does not).
pub type Script = Box<dyn FnMut(u16, u64) -> Answer + Send>;

/// The in-process board behind a script. Commands (arm, configure, e-stop) are answered at
/// once; sensor frames as the script says.
pub struct ScriptedLink {
    inner: InProcessLink,
    clock: Arc<ManualClock>,
    script: Script,
    decoder: Decoder<HostFrame>,
    /// Bytes the rig may read now.
    ready: VecDeque<u8>,
    /// An answer on its way: its bytes and when they arrive.
    in_flight: Option<(Vec<u8>, Instant)>,
    sensor_frames: u64,
}

impl ScriptedLink {
    /// A freshly booted board (its `Hello` waiting) behind `script`, on `clock`.
    pub fn new(clock: Arc<ManualClock>, script: Script) -> Self {
        Self {
            inner: InProcessLink::new(in_process_info()),
            clock,
            script,
            decoder: Decoder::default(),
            ready: VecDeque::new(),
            in_flight: None,
            sensor_frames: 0,
        }
    }

    /// The board, for inspection (its state, its own link counters).
    pub fn board(&self) -> &firmware_core::Board {
        self.inner.board()
    }

    /// Sensor frames the board was sent that decoded.
    pub fn sensor_frames(&self) -> u64 {
        self.sensor_frames
    }

    fn board_output(&mut self) -> Vec<u8> {
        let mut out = Vec::new();
        let mut buf = [0u8; 256];
        while let Ok(n @ 1..) = self.inner.recv(&mut buf, self.clock.now()) {
            out.extend_from_slice(&buf[..n]);
        }
        out
    }
}

impl Link for ScriptedLink {
    fn send(&mut self, bytes: &[u8]) -> io::Result<()> {
        let mut sensor = None;
        self.decoder.feed(bytes, |f| {
            if let Ok(HostFrame::Imu(i)) = &f {
                sensor = Some(i.seq);
            } else if let Ok(HostFrame::State(s)) = &f {
                sensor = Some(s.seq);
            }
        });
        self.inner.send(bytes)?;
        let out = self.board_output();
        let Some(seq) = sensor else {
            // A command, or a frame that did not decode (the board counts it): at once.
            self.ready.extend(out);
            return Ok(());
        };
        let n = self.sensor_frames;
        self.sensor_frames += 1;
        match (self.script)(seq, n) {
            Answer::After(d) => self.in_flight = Some((out, self.clock.now() + d)),
            Answer::Lost => self.in_flight = None,
            Answer::Garbled(d) => {
                let mut out = out;
                if let Some(b) = out.get_mut(3) {
                    *b ^= 0x5a;
                }
                self.in_flight = Some((out, self.clock.now() + d));
            }
        }
        Ok(())
    }

    fn recv(&mut self, buf: &mut [u8], deadline: Instant) -> io::Result<usize> {
        if self.ready.is_empty()
            && let Some((_, due)) = &self.in_flight
            && *due <= deadline
        {
            let due = *due;
            self.clock.wait_until(due);
            if let Some((bytes, _)) = self.in_flight.take() {
                self.ready.extend(bytes);
            }
        }
        if self.ready.is_empty() {
            self.clock.wait_until(deadline);
            return Ok(0);
        }
        let n = buf.len().min(self.ready.len());
        for (slot, byte) in buf.iter_mut().zip(self.ready.drain(..n)) {
            *slot = byte;
        }
        Ok(n)
    }

    fn describe(&self) -> String {
        "scripted in-process board".into()
    }

    fn set_sim_time_us(&mut self, t_us: u64) {
        self.inner.set_sim_time_us(t_us);
    }
}

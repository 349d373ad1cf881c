//! The part of MultiWii Serial Protocol (v1) the bridge speaks to SITL's first UART (TCP 5761):
//! requests without payload, and the answers to `MSP_STATUS` and `MSP_ATTITUDE`.
//!
//! A request is `$M<`, a payload size (0), the command, and a checksum (XOR of size, command
//! and payload). An answer is `$M>` (or `$M!` for an error), size, command, payload, checksum.

/// `MSP_STATUS`: cycle time, sensors, flight-mode flags, arming-disable flags.
pub const MSP_STATUS: u8 = 101;
/// `MSP_ATTITUDE`: roll and pitch in 0.1°, heading in °.
pub const MSP_ATTITUDE: u8 = 108;

/// The bytes of a request for `command`, without payload.
pub fn request(command: u8) -> [u8; 6] {
    [b'$', b'M', b'<', 0, command, command]
}

/// Betaflight's names of its arming-disable flags, bit 0 first.
pub const ARMING_DISABLE_NAMES: [&str; 30] = [
    "NOGYRO",
    "FAILSAFE",
    "RXLOSS",
    "NOT_DISARMED",
    "BOXFAILSAFE",
    "RUNAWAY",
    "CRASH",
    "THROTTLE",
    "ANGLE",
    "BOOTGRACE",
    "NOPREARM",
    "LOAD",
    "CALIB",
    "CLI",
    "CMS",
    "BST",
    "MSP",
    "PARALYZE",
    "GPS",
    "RESCUE_SW",
    "DSHOT_TELEM",
    "REBOOT_REQD",
    "DSHOT_BBANG",
    "NO_ACC_CAL",
    "MOTOR_PROTO",
    "FLIP_SWITCH",
    "ALT_HOLD_SW",
    "POS_HOLD_SW",
    "AUTOPILOT_SW",
    "ARM_SWITCH",
];

/// The names of the flags set in `flags` ("bit N" for one Betaflight has added since).
pub fn flag_names(flags: u32) -> Vec<String> {
    (0..32)
        .filter(|b| flags & (1 << b) != 0)
        .map(|b| {
            ARMING_DISABLE_NAMES
                .get(b)
                .map_or_else(|| format!("bit {b}"), |n| (*n).to_string())
        })
        .collect()
}

/// What `MSP_STATUS` says.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Status {
    /// How long its PID loop took between its last two runs, µs (the first field).
    pub pid_period_us: u16,
    /// Armed (the first flight-mode flag, Betaflight's ARM box).
    pub armed: bool,
    /// The second flight-mode flag: the first mode box after ARM (ANGLE, as the bridge sets
    /// the modes up).
    pub mode_flags: u32,
    /// Why it would refuse to arm now; 0 when it would not.
    pub arming_disable: u32,
}

impl Status {
    /// Parse an `MSP_STATUS` payload.
    pub fn parse(p: &[u8]) -> Option<Self> {
        // u16 cycle time, u16 I²C errors, u16 sensors, u32 flight-mode flags, u8 profile,
        // u16 load, u16 gyro cycle time, u8 n, n bytes more mode flags, u8 flag count,
        // u32 arming-disable flags, ...
        let mode_flags = u32::from_le_bytes(p.get(6..10)?.try_into().ok()?);
        let extra = usize::from(*p.get(15)?);
        let at = 16 + extra + 1;
        let arming_disable = u32::from_le_bytes(p.get(at..at + 4)?.try_into().ok()?);
        Some(Self {
            pid_period_us: u16::from_le_bytes(p.get(0..2)?.try_into().ok()?),
            armed: mode_flags & 1 != 0,
            mode_flags,
            arming_disable,
        })
    }
}

/// What `MSP_ATTITUDE` says: Betaflight's own estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Attitude {
    /// Roll, degrees, right wing down positive.
    pub roll_deg: f64,
    /// Pitch, degrees, nose down positive.
    pub pitch_deg: f64,
    /// Heading, degrees clockwise from north.
    pub heading_deg: f64,
}

impl Attitude {
    /// Parse an `MSP_ATTITUDE` payload.
    pub fn parse(p: &[u8]) -> Option<Self> {
        let at = |i: usize| -> Option<f64> {
            Some(f64::from(i16::from_le_bytes(
                p.get(i..i + 2)?.try_into().ok()?,
            )))
        };
        Some(Self {
            roll_deg: at(0)? / 10.0,
            pitch_deg: at(2)? / 10.0,
            heading_deg: at(4)?,
        })
    }
}

/// One answer: command and payload.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Reply {
    /// The command answered.
    pub command: u8,
    /// Its payload.
    pub payload: Vec<u8>,
    /// `$M!`: Betaflight does not know the command.
    pub error: bool,
}

/// Splits a byte stream into answers; bytes that do not frame are skipped (counted).
#[derive(Debug, Default)]
pub struct Parser {
    buf: Vec<u8>,
    /// Bytes skipped, and answers whose checksum failed.
    pub skipped: u64,
}

impl Parser {
    /// Feed bytes; return the answers they complete.
    pub fn feed(&mut self, bytes: &[u8]) -> Vec<Reply> {
        self.buf.extend_from_slice(bytes);
        let mut out = Vec::new();
        loop {
            let Some(start) = self.buf.iter().position(|&b| b == b'$') else {
                self.skipped += self.buf.len() as u64;
                self.buf.clear();
                break;
            };
            if start > 0 {
                self.skipped += start as u64;
                self.buf.drain(..start);
            }
            if self.buf.len() < 5 {
                break;
            }
            if self.buf[1] != b'M' || !matches!(self.buf[2], b'>' | b'!') {
                self.skipped += 1;
                self.buf.drain(..1);
                continue;
            }
            let size = usize::from(self.buf[3]);
            if self.buf.len() < 6 + size {
                break;
            }
            let command = self.buf[4];
            let payload = self.buf[5..5 + size].to_vec();
            let sum = self.buf[3..5 + size].iter().fold(0u8, |a, b| a ^ b);
            let ok = sum == self.buf[5 + size];
            let error = self.buf[2] == b'!';
            self.buf.drain(..6 + size);
            if ok {
                out.push(Reply {
                    command,
                    payload,
                    error,
                });
            } else {
                self.skipped += (6 + size) as u64;
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn answer(command: u8, payload: &[u8]) -> Vec<u8> {
        let mut v = vec![b'$', b'M', b'>', payload.len() as u8, command];
        v.extend_from_slice(payload);
        let sum = v[3..].iter().fold(0u8, |a, b| a ^ b);
        v.push(sum);
        v
    }

    fn status_payload(mode: u32, extra: &[u8], flags: u32) -> Vec<u8> {
        let mut p = vec![0xe8, 0x03, 0, 0, 0x21, 0];
        p.extend_from_slice(&mode.to_le_bytes());
        p.push(0); // profile
        p.extend_from_slice(&[5, 0]); // load
        p.extend_from_slice(&[0, 0]); // gyro cycle time
        p.push(extra.len() as u8);
        p.extend_from_slice(extra);
        p.push(30);
        p.extend_from_slice(&flags.to_le_bytes());
        p.extend_from_slice(&[0, 0, 0, 1, 1, 0]);
        p
    }

    #[test]
    fn a_request_carries_its_checksum() {
        assert_eq!(request(MSP_STATUS), [b'$', b'M', b'<', 0, 101, 101]);
    }

    #[test]
    fn status_reads_armed_and_the_flags_past_extra_mode_bytes() {
        let mut parser = Parser::default();
        let flags = (1 << 2) | (1 << 9);
        let mut stream = b"noise".to_vec();
        stream.extend(answer(MSP_STATUS, &status_payload(1, &[0xff], flags)));
        // Split mid-frame: nothing until the rest comes.
        let (a, b) = stream.split_at(12);
        assert!(parser.feed(a).is_empty());
        let replies = parser.feed(b);
        assert_eq!(replies.len(), 1);
        assert_eq!(parser.skipped, 5);
        let s = Status::parse(&replies[0].payload).unwrap();
        assert!(s.armed);
        assert_eq!(s.pid_period_us, 1000);
        assert_eq!(s.arming_disable, flags);
        assert_eq!(flag_names(s.arming_disable), ["RXLOSS", "BOOTGRACE"]);
        assert_eq!(flag_names(1 << 31), ["bit 31"]);
        assert!(Status::parse(&replies[0].payload[..18]).is_none());
    }

    #[test]
    fn a_bad_checksum_is_skipped_and_the_next_answer_read() {
        let mut parser = Parser::default();
        let mut bad = answer(MSP_ATTITUDE, &[1, 0, 2, 0, 3, 0]);
        *bad.last_mut().unwrap() ^= 0x55;
        let mut stream = bad;
        stream.extend(answer(MSP_ATTITUDE, &[0x9c, 0xff, 0x64, 0, 0x5a, 0]));
        let replies = parser.feed(&stream);
        assert_eq!(replies.len(), 1);
        let a = Attitude::parse(&replies[0].payload).unwrap();
        assert_eq!(
            (a.roll_deg, a.pitch_deg, a.heading_deg),
            (-10.0, 10.0, 90.0)
        );
    }
}

//! The virtual board as a parent process sees it: spawned, announced, spoken to over stdio, a
//! pty and TCP, and gone when its link closes.

// Test helpers outside `#[test]` functions: a failed unwrap is a failed test here.
#![allow(clippy::unwrap_used)]

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::os::unix::fs::OpenOptionsExt;
use std::process::{Child, ChildStdout, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, mpsc};
use std::thread;
use std::time::{Duration, Instant};

use protocol::{BoardFrame, CommandFrame, Decoder, HostFrame, Imu, MAX_WIRE, encode};

const BIN: &str = env!("CARGO_BIN_EXE_firmware-virtual");
const TIMEOUT: Duration = Duration::from_secs(10);

fn spawn(args: &[&str]) -> Child {
    Command::new(BIN)
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("spawning firmware-virtual")
}

fn wire(frame: &HostFrame) -> Vec<u8> {
    let mut buf = [0u8; MAX_WIRE];
    let n = encode(frame, &mut buf).unwrap();
    buf[..n].to_vec()
}

fn ping(id: u16) -> Vec<u8> {
    wire(&HostFrame::Command(CommandFrame {
        id,
        command: protocol::Command::Ping,
    }))
}

/// An Imu frame full of the bytes a cooked tty would translate (0x0A, 0x0D).
fn nasty_imu() -> (u16, Vec<u8>) {
    let seq = 0x0d0a;
    let f = HostFrame::Imu(Imu {
        seq,
        t_us: 0x0a0d_0a0d,
        gyro: [0x0a0d, 0x0d0a, 0x0a0a],
        accel: [0x0d0d, 0x0a00, 0x0800],
    });
    let bytes = wire(&f);
    assert!(bytes.contains(&0x0a) && bytes.contains(&0x0d));
    (seq, bytes)
}

/// Decode frames from `reader` on a thread.
fn frames(mut reader: impl Read + Send + 'static) -> mpsc::Receiver<BoardFrame> {
    let (tx, rx) = mpsc::channel();
    thread::spawn(move || {
        let mut decoder = Decoder::<BoardFrame>::new();
        let mut buf = [0u8; 256];
        while let Ok(n) = reader.read(&mut buf) {
            if n == 0 {
                return;
            }
            let mut ok = true;
            decoder.feed(&buf[..n], |f| {
                ok &= tx.send(f.expect("the board sent a bad frame")).is_ok();
            });
            if !ok {
                return;
            }
        }
    });
    rx
}

fn next(rx: &mpsc::Receiver<BoardFrame>) -> BoardFrame {
    rx.recv_timeout(TIMEOUT).expect("no frame from the board")
}

fn wait_exit(child: &mut Child) {
    let deadline = Instant::now() + TIMEOUT;
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            assert!(status.success(), "{status}");
            return;
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            panic!("firmware-virtual did not exit after its link closed");
        }
        thread::sleep(Duration::from_millis(10));
    }
}

fn announcement(stdout: ChildStdout, prefix: &str) -> String {
    let mut line = String::new();
    BufReader::new(stdout).read_line(&mut line).unwrap();
    let rest = line
        .strip_prefix(prefix)
        .unwrap_or_else(|| panic!("expected `{prefix}…`, got {line:?}"));
    rest.trim_end().to_string()
}

/// Hello at boot, Ack + Hello for a ping, Actuators with the same seq for an Imu frame.
fn conversation(rx: &mpsc::Receiver<BoardFrame>, tx: &mut impl Write) {
    assert!(matches!(next(rx), BoardFrame::Hello(_)));
    tx.write_all(&ping(7)).unwrap();
    tx.flush().unwrap();
    assert_eq!(next(rx), BoardFrame::Ack { id: 7 });
    assert!(matches!(next(rx), BoardFrame::Hello(_)));
    let (seq, imu) = nasty_imu();
    tx.write_all(&imu).unwrap();
    tx.flush().unwrap();
    let BoardFrame::Actuators(a) = next(rx) else {
        panic!("expected Actuators")
    };
    assert_eq!(a.seq, seq);
}

#[test]
fn stdio_link_answers_and_exits_on_eof() {
    let mut child = spawn(&[]);
    let rx = frames(child.stdout.take().unwrap());
    let mut stdin = child.stdin.take().unwrap();
    conversation(&rx, &mut stdin);
    drop(stdin);
    wait_exit(&mut child);
}

/// A non-blocking tty reader that gives up (EOF) once told to, so the test can close every
/// descriptor it holds on the slave — the board only sees a hangup when the last one goes.
struct StoppableReader {
    file: std::fs::File,
    stop: Arc<AtomicBool>,
}

impl Read for StoppableReader {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        loop {
            if self.stop.load(Ordering::Relaxed) {
                return Ok(0);
            }
            match self.file.read(buf) {
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                    thread::sleep(Duration::from_millis(2));
                }
                other => return other,
            }
        }
    }
}

fn open_tty(path: &str, extra: nix::fcntl::OFlag) -> std::fs::File {
    std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .custom_flags((nix::fcntl::OFlag::O_NOCTTY | extra).bits())
        .open(path)
        .unwrap()
}

#[test]
fn pty_link_is_raw_and_exits_on_hangup() {
    let mut child = spawn(&["--pty"]);
    let path = announcement(child.stdout.take().unwrap(), "PTY ");
    assert!(path.starts_with("/dev/"), "{path}");
    // Opened as plain files, no termios of our own: the board must have made the pty raw.
    let mut tx = open_tty(&path, nix::fcntl::OFlag::empty());
    let stop = Arc::new(AtomicBool::new(false));
    let reader = StoppableReader {
        file: open_tty(&path, nix::fcntl::OFlag::O_NONBLOCK),
        stop: Arc::clone(&stop),
    };
    let rx = frames(reader);
    conversation(&rx, &mut tx);
    drop(tx);
    stop.store(true, Ordering::Relaxed);
    wait_exit(&mut child);
}

#[test]
fn tcp_link_picks_a_port_and_exits_when_the_host_leaves() {
    let mut child = spawn(&["--tcp", "127.0.0.1:0"]);
    let addr = announcement(child.stdout.take().unwrap(), "TCP ");
    assert!(
        addr.starts_with("127.0.0.1:") && !addr.ends_with(":0"),
        "{addr}"
    );
    let stream = TcpStream::connect(&addr).unwrap();
    let rx = frames(stream.try_clone().unwrap());
    let mut tx = stream;
    conversation(&rx, &mut tx);
    tx.shutdown(std::net::Shutdown::Both).unwrap();
    wait_exit(&mut child);
}

/// The watchdog, not the link, trips the failsafe: an armed board that stops hearing frames
/// disarms after its timeout (50 ms by default) and says so, with no byte arriving to wake it.
#[test]
fn an_armed_board_that_hears_nothing_disarms_on_its_own() {
    let mut child = spawn(&[]);
    let rx = frames(child.stdout.take().unwrap());
    let mut stdin = child.stdin.take().unwrap();
    assert!(matches!(next(&rx), BoardFrame::Hello(_)));
    stdin
        .write_all(&wire(&HostFrame::Command(CommandFrame {
            id: 1,
            command: protocol::Command::Arm,
        })))
        .unwrap();
    stdin.flush().unwrap();
    assert_eq!(next(&rx), BoardFrame::Ack { id: 1 });
    let (seq, imu) = nasty_imu();
    stdin.write_all(&imu).unwrap();
    stdin.flush().unwrap();
    let last_frame = Instant::now();
    let BoardFrame::Actuators(a) = next(&rx) else {
        panic!("expected Actuators")
    };
    assert_eq!(a.seq, seq);
    assert!(
        a.status.has(protocol::Status::ARMED),
        "armed before the silence: {:?}",
        a.status
    );

    let log = loop {
        match next(&rx) {
            BoardFrame::Log(l) if l.text.contains("failsafe") => break l,
            _ => {}
        }
    };
    let after = last_frame.elapsed();
    assert!(
        after >= Duration::from_millis(50),
        "tripped after {after:?}, before the 50 ms timeout: {}",
        log.text
    );
    assert!(
        after < Duration::from_secs(2),
        "tripped only after {after:?}"
    );
    drop(stdin);
    wait_exit(&mut child);
}

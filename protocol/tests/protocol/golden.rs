//! Golden byte vectors. The hex lives in README.md (the worked examples) and is read from there,
//! so the documentation and the test cannot drift apart.

use std::collections::BTreeMap;

use crate::common::{decode_all, model, parse_hex, wire};
use protocol::*;

const README: &str = include_str!("../../README.md");

#[derive(Debug, Default)]
struct Golden {
    raw: Vec<u8>,
    wire: Vec<u8>,
}

/// Every "```text" block of the README whose first line is `golden NAME`: a `raw` and a `wire`
/// line, each possibly continued on indented lines.
fn goldens() -> BTreeMap<String, Golden> {
    let mut out = BTreeMap::new();
    let mut lines = README.lines();
    while let Some(line) = lines.next() {
        if line.trim() != "```text" {
            continue;
        }
        let mut block = lines.by_ref().take_while(|l| l.trim() != "```");
        let Some(name) = block.next().and_then(|l| l.strip_prefix("golden ")) else {
            continue;
        };
        let mut g = Golden::default();
        let mut current: Option<&mut Vec<u8>> = None;
        for l in block {
            let (target, hex) = if let Some(h) = l.strip_prefix("raw ") {
                (&mut g.raw, h)
            } else if let Some(h) = l.strip_prefix("wire ") {
                (&mut g.wire, h)
            } else if l.starts_with(' ') {
                let target = current.take().expect("continuation after raw/wire");
                target.extend(parse_hex(l));
                current = Some(target);
                continue;
            } else {
                panic!("golden {name}: unexpected line {l:?}");
            };
            target.extend(parse_hex(hex));
            current = Some(target);
        }
        let name = name.trim().to_string();
        assert!(out.insert(name.clone(), g).is_none(), "golden {name} twice");
    }
    out
}

enum Frame {
    Host(HostFrame),
    Board(BoardFrame),
}

fn frames() -> BTreeMap<&'static str, Frame> {
    use Frame::{Board, Host};
    BTreeMap::from([
        (
            "imu",
            Host(HostFrame::Imu(Imu {
                seq: 7,
                t_us: 1000,
                gyro: [1, -2, 3],
                accel: [0, 0, 2048],
            })),
        ),
        (
            "state",
            Host(HostFrame::State(State {
                seq: 7,
                t_us: 1000,
                q: [1.0, 0.0, 0.0, 0.0],
                omega_rad_s: [0.5, -0.25, 0.0],
            })),
        ),
        (
            "command-arm",
            Host(HostFrame::Command(CommandFrame {
                id: 42,
                command: Command::Arm,
            })),
        ),
        (
            "command-set-failsafe",
            Host(HostFrame::Command(CommandFrame {
                id: 300,
                command: Command::SetFailsafe { timeout_ms: 100 },
            })),
        ),
        (
            "actuators",
            Board(BoardFrame::Actuators(Actuators {
                seq: 7,
                pwm: [32768; 4],
                status: Status::new(Status::ARMED, ControllerKind::Clf),
                torque_nm: [0.01, -0.02, 0.0],
                dhat_nm: [0.0; 3],
                q_est: QuatVec::from_quat([1.0, 0.0, 0.0, 0.0]),
                cycles: 1234,
            })),
        ),
        ("ack", Board(BoardFrame::Ack { id: 42 })),
        (
            "nack",
            Board(BoardFrame::Nack {
                id: 43,
                reason: NackReason::InvalidParameter(ParamId::ClfAlpha),
            }),
        ),
        (
            "hello",
            Board(BoardFrame::Hello(Hello {
                protocol_version: 1,
                firmware_version: [0, 1, 0],
                build_hash: 0xdead_beef,
                board: BoardKind::Virtual,
                controllers: 0b111,
            })),
        ),
        (
            "log",
            Board(BoardFrame::Log(Log::new(LogLevel::Warn, "failsafe"))),
        ),
        // Version 2.
        (
            "command-describe-param",
            Host(HostFrame::Command(CommandFrame {
                id: 44,
                command: Command::DescribeParam(1),
            })),
        ),
        (
            "command-set-param",
            Host(HostFrame::Command(CommandFrame {
                id: 45,
                command: Command::SetParam {
                    index: 0,
                    value: 15.0,
                },
            })),
        ),
        (
            "controller",
            Board(BoardFrame::Controller(ControllerInfo {
                name: short_string("quat-pd"),
                params: 2,
            })),
        ),
        (
            "param",
            Board(BoardFrame::Param(ParamInfo {
                index: 0,
                name: short_string("omega_n"),
                unit: short_string("rad/s"),
                min: 0.5,
                max: 100.0,
                default: 12.0,
                value: 15.0,
            })),
        ),
        (
            "nack-param",
            Board(BoardFrame::Nack {
                id: 45,
                reason: NackReason::ParamOutOfRange(0),
            }),
        ),
    ])
}

/// The README block for `frame`, to paste where one is missing.
fn block(name: &str, frame: &Frame) -> String {
    let hex = |b: &[u8]| {
        b.iter()
            .map(|x| format!("{x:02x}"))
            .collect::<Vec<_>>()
            .join(" ")
    };
    let w = match frame {
        Frame::Host(f) => wire(f),
        Frame::Board(f) => wire(f),
    };
    let raw = model::cobs_decode(&w[..w.len() - 1]).unwrap_or_default();
    format!(
        "```text\ngolden {name}\nraw   {}\nwire  {}\n```\n",
        hex(&raw),
        hex(&w)
    )
}

fn check<F: WireFrame + PartialEq + Clone + std::fmt::Debug>(name: &str, frame: &F, g: &Golden) {
    assert_eq!(
        wire(frame),
        g.wire,
        "{name}: encoder output differs from README"
    );
    let (delimiter, stuffed) = g.wire.split_last().expect("non-empty");
    assert_eq!(*delimiter, 0, "{name}: ends with the delimiter");
    assert_eq!(
        model::cobs_decode(stuffed).as_deref(),
        Some(&g.raw[..]),
        "{name}: README raw is not the unstuffed wire"
    );
    assert_eq!(
        g.raw[0],
        (FRAME_VERSION << 5) | frame.kind(),
        "{name}: header"
    );
    let (data, crc) = g.raw.split_at(g.raw.len() - 2);
    assert_eq!(crc16(data).to_le_bytes(), crc, "{name}: CRC");
    let mut decoder = Decoder::<F>::new();
    assert_eq!(decode_all(&mut decoder, &g.wire), vec![Ok(frame.clone())]);
}

#[test]
fn readme_hex_examples_are_what_the_codec_produces() {
    let goldens = goldens();
    let frames = frames();
    let missing: String = frames
        .iter()
        .filter(|(name, _)| !goldens.contains_key(**name))
        .map(|(name, f)| block(name, f))
        .collect();
    assert_eq!(
        goldens.keys().map(String::as_str).collect::<Vec<_>>(),
        frames.keys().copied().collect::<Vec<_>>(),
        "README golden blocks and this test's frames differ; the README lacks:\n{missing}"
    );
    for (name, frame) in &frames {
        let g = &goldens[*name];
        match frame {
            Frame::Host(f) => check(name, f, g),
            Frame::Board(f) => check(name, f, g),
        }
    }
}

/// The README's field tables for the fixed-layout frames, rebuilt byte by byte.
#[test]
fn fixed_layouts_match_the_field_tables() {
    let g = goldens();
    let mut imu = vec![0x21];
    imu.extend(7u16.to_le_bytes());
    imu.extend(1000u32.to_le_bytes());
    for v in [1i16, -2, 3, 0, 0, 2048] {
        imu.extend(v.to_le_bytes());
    }
    assert_eq!(imu, g["imu"].raw[..19]);

    let mut state = vec![0x22];
    state.extend(7u16.to_le_bytes());
    state.extend(1000u32.to_le_bytes());
    for v in [1.0f32, 0.0, 0.0, 0.0, 0.5, -0.25, 0.0] {
        state.extend(v.to_le_bytes());
    }
    assert_eq!(state, g["state"].raw[..35]);

    let mut act = vec![0x31];
    act.extend(7u16.to_le_bytes());
    for _ in 0..4 {
        act.extend(32768u16.to_le_bytes());
    }
    act.push(0b0000_0001); // armed, controller 0 (clf) in bits 6–7
    for v in [0.01f32, -0.02, 0.0, 0.0, 0.0, 0.0] {
        act.extend(v.to_le_bytes());
    }
    act.extend([0; 6]);
    act.extend(1234u16.to_le_bytes());
    assert_eq!(act, g["actuators"].raw[..44]);
}

#[test]
fn crc_is_ccitt_false() {
    // Check value of CRC-16/CCITT-FALSE, from the CRC catalogue (reveng).
    assert_eq!(crc16(b"123456789"), 0x29b1);
}

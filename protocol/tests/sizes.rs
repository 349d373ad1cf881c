//! Wire sizes are part of the contract: the link budget of issue 2.
use protocol::*;

fn wire_len<F: WireFrame>(f: &F) -> usize {
    let mut buf = [0u8; MAX_WIRE];
    encode(f, &mut buf).unwrap()
}

#[test]
fn imu_frame_fits_24_bytes_whatever_the_data() {
    for v in [0i16, 1, -1, 127, i16::MIN, i16::MAX] {
        let f = HostFrame::Imu(Imu {
            seq: u16::MAX,
            t_us: u32::MAX,
            gyro: [v; 3],
            accel: [v; 3],
        });
        assert_eq!(wire_len(&f), 23, "value {v}");
    }
}

#[test]
fn actuators_frame_fits_48_bytes_whatever_the_data() {
    for v in [0.0f32, f32::MAX, f32::NAN] {
        let f = BoardFrame::Actuators(Actuators {
            seq: u16::MAX,
            pwm: [u16::MAX; 4],
            status: Status(0xff),
            torque_nm: [v; 3],
            dhat_nm: [v; 3],
            q_est: QuatVec([i16::MIN; 3]),
            cycles: u16::MAX,
        });
        assert_eq!(wire_len(&f), 48);
    }
}

#[test]
fn every_command_fits_max_wire() {
    let cmd = Command::SetPid(PidParams {
        kp1: [f32::MAX; 3],
        ki1: [1.0; 3],
        kd1: [1.0; 3],
        kp2: [1.0; 3],
        ki2: [1.0; 3],
    });
    let n = wire_len(&HostFrame::Command(CommandFrame {
        id: u16::MAX,
        command: cmd,
    }));
    assert!(n <= MAX_WIRE, "{n}");
    let log = BoardFrame::Log(Log::new(LogLevel::Error, &"x".repeat(200)));
    assert!(wire_len(&log) <= MAX_WIRE);
}

//! Synthetic trials: deterministic, every field different from its neighbours, so a swapped or
//! dropped field shows up as an inequality.
#![allow(dead_code)]

use hilrig_archive::*;

pub fn period(k: u64) -> PeriodRecord {
    let t = k as f64 * 1e-3;
    let s = |phase: f64| (t * 7.0 + phase).sin();
    let missed = k % 97 == 13;
    let half = (t * 0.5).cos();
    PeriodRecord {
        k,
        t_sim_ns: 5_000_000_000 + k * 1_000_000,
        wall_ns: k * 9_876 + 17,
        truth: TruthRecord {
            q: [half, (t * 0.5).sin() * 0.6, -(t * 0.5).sin() * 0.8, 0.0],
            euler_deg: [10.0 * s(0.0), -5.0 * s(1.0), 2.5 * s(2.0)],
            omega_rad_s: [s(0.3), s(0.6), -s(0.9)],
            rotor_rpm: [
                12_000.0 + s(0.1),
                12_001.0,
                11_999.5,
                12_000.25 * (1.0 + s(0.4)),
            ],
        },
        imu: ImuRecord {
            gyro_counts: [(k % 200) as i16 - 100, i16::MIN, i16::MAX],
            accel_counts: [-1, 0, 8192 - (k % 50) as i16],
            gyro_rad_s: [s(0.3) + 1e-3, s(0.6) - 1e-3, -s(0.9)],
            accel_m_s2: [0.01 * s(5.0), -0.02, 9.80665],
        },
        actuators: (!missed).then(|| ActuatorsRecord {
            seq: (k as u16).wrapping_add(1),
            pwm: [30_000, 31_000 + (k % 100) as u16, 65_535, 0],
            pwm_pct: [45.77, 47.3, 100.0, 0.0],
            armed: k > 3,
            failsafe: k.is_multiple_of(500),
            saturated: k.is_multiple_of(7),
            estop: false,
            non_finite: k % 1000 == 999,
            controller: (k % 3) as u8,
            torque_nm: [0.01 * s(0.2) as f32, -0.02, 0.003 * s(0.7) as f32],
            dhat_nm: [1e-4, -2e-4 * s(0.1) as f32, 0.0],
            q_est: [0.999, 0.01, -0.02 * s(0.5) as f32, 0.0],
            euler_est_deg: [10.0 * s(0.05), -5.0 * s(1.05), 2.5 * s(2.05)],
            cycles: 12_345u16.wrapping_add(k as u16),
        }),
        disturbance: DisturbanceRecord {
            torque_nm: if k >= 200 {
                [0.05, 0.0, -0.01]
            } else {
                [0.0; 3]
            },
            pwm_offset_pct: [0.0, 2.5, 0.0, -2.5],
            active: k >= 200,
        },
        applied_torque_nm: [0.009 * s(0.25), -0.019, 0.002],
        link: LinkRecord {
            rtt_us: (!missed).then_some(180.0 + (k % 11) as f64),
            lateness_us: (k % 5) as f64 * 0.5,
            missed,
            frames_sent: k + 1,
            frames_received: k + 1 - k / 97,
            frames_corrupt: k / 301,
            frames_dropped: k / 97,
            deadline_misses: k / 1000,
        },
    }
}

pub fn events() -> Vec<EventRecord> {
    vec![
        EventRecord {
            t_sim_ns: 5_003_000_000,
            wall_ns: 29_645,
            kind: event_kind::ARMED.into(),
            detail: String::new(),
        },
        EventRecord {
            t_sim_ns: 5_200_000_000,
            wall_ns: 1_975_217,
            kind: event_kind::DISTURBANCE_ONSET.into(),
            detail: "impulse 0.05 N·m about x".into(),
        },
        EventRecord {
            t_sim_ns: 5_700_000_000,
            wall_ns: 7_000_001,
            kind: event_kind::LOG.into(),
            detail: "board: estimator reset (ünïcödé ok)".into(),
        },
    ]
}

pub fn metadata() -> TrialMetadata {
    TrialMetadata {
        trial_id: "t-0042".into(),
        rig_version: "0.1.0+test".into(),
        seed: 0xDEAD_BEEF_0042,
        host: "bench-host".into(),
        config_json: r#"{"controller":"clf","dt_s":0.001,"gains":{"k1":2.5}}"#.into(),
        hello_json: r#"{"firmware":"virtual","controllers":7}"#.into(),
        extra: [("operator".to_string(), "ci".to_string())].into(),
    }
}

/// Writes `n` periods with the events interleaved at their simulation times.
pub fn write_trial(path: &std::path::Path, n: u64, options: &RecorderOptions) -> ArchiveSummary {
    let recorder = Recorder::create_with(path, &metadata(), options).expect("create");
    let mut events = events().into_iter().peekable();
    for k in 0..n {
        let p = period(k);
        while let Some(e) = events.next_if(|e| e.t_sim_ns <= p.t_sim_ns) {
            recorder.event(e).expect("event");
        }
        recorder.period(p).expect("period");
    }
    for e in events {
        recorder.event(e).expect("event");
    }
    recorder.finish().expect("finish")
}

//! The archive's protobuf messages: the schema table (for the descriptor Foxglove reads) and
//! the encoders from records. Field names are what Foxglove shows in its message paths, e.g.
//! `/truth/attitude.roll_deg` or `/board/actuators.torque_nm.x`.
//!
//! Every period message carries `k`, so the period can be reassembled from any channel.

use super::descriptor::{FieldDef, FieldKind, MessageDef};
use super::wire::Encoder;
use crate::records::{EventRecord, PeriodRecord};

/// Protobuf package of every message.
pub const PACKAGE: &str = "hilrig.archive";
/// File name inside the descriptor set.
pub const FILE_NAME: &str = "hilrig/archive.proto";

const fn f(name: &'static str, number: u32, kind: FieldKind) -> FieldDef {
    FieldDef { name, number, kind }
}

use FieldKind::{Bool, Double, Message, Sint32, String as Str, Uint32, Uint64};

const XYZ: &[FieldDef] = &[f("x", 1, Double), f("y", 2, Double), f("z", 3, Double)];
const XYZ_COUNTS: &[FieldDef] = &[f("x", 1, Sint32), f("y", 2, Sint32), f("z", 3, Sint32)];
const M1_4: &[FieldDef] = &[
    f("m1", 1, Double),
    f("m2", 2, Double),
    f("m3", 3, Double),
    f("m4", 4, Double),
];
const M1_4_COUNTS: &[FieldDef] = &[
    f("m1", 1, Uint32),
    f("m2", 2, Uint32),
    f("m3", 3, Uint32),
    f("m4", 4, Uint32),
];

/// Every message type, in descriptor order.
pub const MESSAGES: &[MessageDef] = &[
    MessageDef {
        name: "Vector3",
        fields: XYZ,
    },
    MessageDef {
        name: "Vector3Counts",
        fields: XYZ_COUNTS,
    },
    // Same field numbers as foxglove.Quaternion.
    MessageDef {
        name: "Quaternion",
        fields: &[
            f("x", 1, Double),
            f("y", 2, Double),
            f("z", 3, Double),
            f("w", 4, Double),
        ],
    },
    MessageDef {
        name: "Motors",
        fields: M1_4,
    },
    MessageDef {
        name: "MotorCounts",
        fields: M1_4_COUNTS,
    },
    MessageDef {
        name: "Euler",
        fields: &[
            f("roll_deg", 1, Double),
            f("pitch_deg", 2, Double),
            f("yaw_deg", 3, Double),
        ],
    },
    MessageDef {
        name: "Attitude",
        fields: &[
            f("k", 1, Uint64),
            f("q", 2, Message("Quaternion")),
            f("roll_deg", 3, Double),
            f("pitch_deg", 4, Double),
            f("yaw_deg", 5, Double),
        ],
    },
    MessageDef {
        name: "Rates",
        fields: &[
            f("k", 1, Uint64),
            f("omega_rad_s", 2, Message("Vector3")),
            f("rotor_rpm", 3, Message("Motors")),
            f("applied_torque_nm", 4, Message("Vector3")),
        ],
    },
    MessageDef {
        name: "Imu",
        fields: &[
            f("k", 1, Uint64),
            f("gyro_counts", 2, Message("Vector3Counts")),
            f("accel_counts", 3, Message("Vector3Counts")),
            f("gyro_rad_s", 4, Message("Vector3")),
            f("accel_m_s2", 5, Message("Vector3")),
        ],
    },
    MessageDef {
        name: "Actuators",
        fields: &[
            f("k", 1, Uint64),
            f("seq", 2, Uint32),
            f("pwm", 3, Message("MotorCounts")),
            f("pwm_pct", 4, Message("Motors")),
            f("armed", 5, Bool),
            f("failsafe", 6, Bool),
            f("saturated", 7, Bool),
            f("estop", 8, Bool),
            f("non_finite", 9, Bool),
            f("controller", 10, Uint32),
            f("torque_nm", 11, Message("Vector3")),
            f("dhat_nm", 12, Message("Vector3")),
            f("q_est", 13, Message("Quaternion")),
            f("euler_est", 14, Message("Euler")),
            f("cycles", 15, Uint32),
        ],
    },
    MessageDef {
        name: "Disturbance",
        fields: &[
            f("k", 1, Uint64),
            f("torque_nm", 2, Message("Vector3")),
            f("pwm_offset_pct", 3, Message("Motors")),
            f("active", 4, Bool),
        ],
    },
    MessageDef {
        name: "Link",
        fields: &[
            f("k", 1, Uint64),
            f("wall_ns", 2, Uint64),
            f("rtt_us", 3, Double),
            f("lateness_us", 4, Double),
            f("missed", 5, Bool),
            f("frames_sent", 6, Uint64),
            f("frames_received", 7, Uint64),
            f("frames_corrupt", 8, Uint64),
            f("frames_dropped", 9, Uint64),
            f("deadline_misses", 10, Uint64),
            f("wall_s", 11, Double),
        ],
    },
    MessageDef {
        name: "Event",
        fields: &[
            f("wall_ns", 1, Uint64),
            f("kind", 2, Str),
            f("detail", 3, Str),
        ],
    },
];

/// One channel of the archive.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Topic {
    /// Topic name.
    pub topic: &'static str,
    /// Short message name in [`PACKAGE`].
    pub message: &'static str,
}

/// Channel order is write order within a period; `/link` comes last so a reader knows the
/// period is complete when it sees it.
pub const ATTITUDE: Topic = Topic {
    topic: "/truth/attitude",
    message: "Attitude",
};
/// Body rates, rotor speeds and the torque the actuators produced.
pub const RATES: Topic = Topic {
    topic: "/truth/rates",
    message: "Rates",
};
/// IMU sample, counts and SI.
pub const IMU: Topic = Topic {
    topic: "/imu",
    message: "Imu",
};
/// The board's reply; absent for a missed period.
pub const ACTUATORS: Topic = Topic {
    topic: "/board/actuators",
    message: "Actuators",
};
/// Disturbance torque and PWM offsets.
pub const DISTURBANCE: Topic = Topic {
    topic: "/disturbance",
    message: "Disturbance",
};
/// Link timing and counters; also carries wall time.
pub const LINK: Topic = Topic {
    topic: "/link",
    message: "Link",
};
/// Armed, disarmed, failsafe, estop, abort, board log lines.
pub const EVENTS: Topic = Topic {
    topic: "/events",
    message: "Event",
};

/// All channels, in the order their ids are assigned.
pub const TOPICS: [Topic; 7] = [ATTITUDE, RATES, IMU, ACTUATORS, DISTURBANCE, LINK, EVENTS];

fn vec3(e: &mut Encoder, field: u32, v: [f64; 3]) {
    e.message(field, |m| {
        m.double(1, v[0]);
        m.double(2, v[1]);
        m.double(3, v[2]);
    });
}

fn vec3_f32(e: &mut Encoder, field: u32, v: [f32; 3]) {
    vec3(e, field, v.map(f64::from));
}

/// `q` is `[w, x, y, z]` as in the records; the wire order is foxglove's x, y, z, w.
fn quat(e: &mut Encoder, field: u32, q: [f64; 4]) {
    e.message(field, |m| {
        m.double(1, q[1]);
        m.double(2, q[2]);
        m.double(3, q[3]);
        m.double(4, q[0]);
    });
}

fn motors(e: &mut Encoder, field: u32, v: [f64; 4]) {
    e.message(field, |m| {
        for (i, x) in (1..).zip(v) {
            m.double(i, x);
        }
    });
}

/// Encodes the message of `topic` for `p` into `e` (cleared first). Returns false for the
/// actuators topic of a missed period, which has nothing to write.
pub(crate) fn encode_period(e: &mut Encoder, topic: Topic, p: &PeriodRecord) -> bool {
    e.clear();
    e.uint64(1, p.k);
    match topic.message {
        "Attitude" => {
            quat(e, 2, p.truth.q);
            e.double(3, p.truth.euler_deg[0]);
            e.double(4, p.truth.euler_deg[1]);
            e.double(5, p.truth.euler_deg[2]);
        }
        "Rates" => {
            vec3(e, 2, p.truth.omega_rad_s);
            motors(e, 3, p.truth.rotor_rpm);
            vec3(e, 4, p.applied_torque_nm);
        }
        "Imu" => {
            for (field, counts) in [(2, p.imu.gyro_counts), (3, p.imu.accel_counts)] {
                e.message(field, |m| {
                    for (i, c) in (1..).zip(counts) {
                        m.sint32(i, i32::from(c));
                    }
                });
            }
            vec3(e, 4, p.imu.gyro_rad_s);
            vec3(e, 5, p.imu.accel_m_s2);
        }
        "Actuators" => {
            let Some(a) = &p.actuators else {
                return false;
            };
            e.uint32(2, u32::from(a.seq));
            e.message(3, |m| {
                for (i, c) in (1..).zip(a.pwm) {
                    m.uint32(i, u32::from(c));
                }
            });
            motors(e, 4, a.pwm_pct);
            e.bool(5, a.armed);
            e.bool(6, a.failsafe);
            e.bool(7, a.saturated);
            e.bool(8, a.estop);
            e.bool(9, a.non_finite);
            e.uint32(10, u32::from(a.controller));
            vec3_f32(e, 11, a.torque_nm);
            vec3_f32(e, 12, a.dhat_nm);
            quat(e, 13, a.q_est.map(f64::from));
            vec3(e, 14, a.euler_est_deg);
            e.uint32(15, u32::from(a.cycles));
        }
        "Disturbance" => {
            vec3(e, 2, p.disturbance.torque_nm);
            motors(e, 3, p.disturbance.pwm_offset_pct);
            e.bool(4, p.disturbance.active);
        }
        "Link" => {
            let l = &p.link;
            e.uint64(2, p.wall_ns);
            // NaN marks "no reply": proto3 scalars have no presence, and a gap in a plot is
            // the honest picture of a missing round trip.
            e.double(3, l.rtt_us.unwrap_or(f64::NAN));
            e.double(4, l.lateness_us);
            e.bool(5, l.missed);
            e.uint64(6, l.frames_sent);
            e.uint64(7, l.frames_received);
            e.uint64(8, l.frames_corrupt);
            e.uint64(9, l.frames_dropped);
            e.uint64(10, l.deadline_misses);
            e.double(11, p.wall_ns as f64 * 1e-9);
        }
        _ => return false,
    }
    true
}

pub(crate) fn encode_event(e: &mut Encoder, ev: &EventRecord) {
    e.clear();
    e.uint64(1, ev.wall_ns);
    e.bytes(2, ev.kind.as_bytes());
    e.bytes(3, ev.detail.as_bytes());
}

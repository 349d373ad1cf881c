//! Foxglove's well-known schemas beside the archive's own channels, so Foxglove's panels work on
//! a trial without setup: the 3D panel follows `/foxglove/tf` and draws `/foxglove/scene`, the Log
//! panel lists `/foxglove/log`.
//!
//! - `/foxglove/tf` (`foxglove.FrameTransforms`): `world → body`, the true attitude, and
//!   `world → body_est`, the board's estimate (when its answer carried one).
//! - `/foxglove/scene` (`foxglove.SceneUpdate`): the quadrotor in `body` ('+' frame: motor 1 on
//!   +x, 2 on −y, 3 on −x, 4 on +y), each rotor coloured by its PWM command (blue at the stop
//!   point, red at full duty), and the disturbance torque as an arrow along its axis.
//! - `/foxglove/log` (`foxglove.Log`): every event, its kind as the name.
//!
//! The transforms and the scene are written at most every [`VIZ_PERIOD_NS`] of simulation time
//! (100 Hz), enough for the eye; the archive's own channels keep every period.

use std::io::Write;

use foxglove::Encode;
use foxglove::schemas::{
    ArrowPrimitive, Color, CubePrimitive, CylinderPrimitive, FrameTransform, FrameTransforms, Log,
    Pose, Quaternion, SceneEntity, SceneUpdate, Timestamp, Vector3, log::Level,
};

use crate::mcap_file::McapFile;
use crate::records::{EventRecord, PeriodRecord, event_kind};

/// Transforms of the true and the estimated attitude.
pub const TF_TOPIC: &str = "/foxglove/tf";
/// The quadrotor's scene.
pub const SCENE_TOPIC: &str = "/foxglove/scene";
/// Events as log lines.
pub const LOG_TOPIC: &str = "/foxglove/log";
/// The fixed frame.
pub const WORLD_FRAME: &str = "world";
/// The body, true attitude.
pub const BODY_FRAME: &str = "body";
/// The body as the board estimates it.
pub const BODY_EST_FRAME: &str = "body_est";

/// Simulation time between two transforms or scenes, ns.
pub const VIZ_PERIOD_NS: u64 = 10_000_000;

/// Arm length drawn when the trial's metadata names none (Table 1's), m.
const DEFAULT_ARM_M: f64 = 0.115;
/// A disturbance torque of this size is drawn as an arrow one arm long, N·m.
const ARROW_SCALE_NM: f64 = 5e-3;

/// What one frame of the 3D view shows: the attitudes, the rotor commands and the disturbance.
/// Built from a period of the archive, or from a live sample.
#[derive(Debug, Clone, PartialEq)]
pub struct VizFrame {
    /// Simulation time, ns.
    pub t_ns: u64,
    /// True attitude, body → world, `[w, x, y, z]`.
    pub q: [f64; 4],
    /// The board's estimate, if it answered.
    pub q_est: Option<[f64; 4]>,
    /// Its PWM commands (duty × 65535), if it answered.
    pub pwm: Option<[u16; 4]>,
    /// Disturbance torque, body, N·m.
    pub disturbance_nm: [f64; 3],
}

impl From<&PeriodRecord> for VizFrame {
    fn from(p: &PeriodRecord) -> Self {
        Self {
            t_ns: p.t_sim_ns,
            q: p.truth.q,
            q_est: p.actuators.as_ref().map(|a| a.q_est.map(f64::from)),
            pwm: p.actuators.as_ref().map(|a| a.pwm),
            disturbance_nm: p.disturbance.torque_nm,
        }
    }
}

/// The transforms and the scene of one frame, as the archive writes them (a live view sends the
/// same); `arm_m` sizes the drawn vehicle.
pub fn frame_messages(f: &VizFrame, arm_m: f64) -> (FrameTransforms, SceneUpdate) {
    (transforms(f), scene(f, arm_m))
}

/// An event as a Foxglove log line, as the archive writes it.
pub fn log_message(t_ns: u64, kind: &str, detail: &str) -> Log {
    Log {
        timestamp: Some(timestamp(t_ns)),
        level: level(kind) as i32,
        message: detail.to_string(),
        name: kind.to_string(),
        file: String::new(),
        line: 0,
    }
}

/// The three channels in one writer, and when the next scene is due.
pub(crate) struct FoxgloveChannels {
    tf: u16,
    scene: u16,
    log: u16,
    arm_m: f64,
    next_viz_ns: u64,
}

/// A channel's schema and the channel, both named as Foxglove knows them.
fn add<T: Encode, W: Write>(writer: &mut McapFile<W>, topic: &str) -> std::io::Result<u16> {
    let schema =
        T::get_schema().map_or(Ok(0), |s| writer.add_schema(&s.name, &s.encoding, &s.data))?;
    writer.add_channel(schema, topic, &T::get_message_encoding())
}

impl FoxgloveChannels {
    /// Add the schemas and channels; `arm_m` sizes the drawn vehicle.
    pub(crate) fn add<W: Write>(
        writer: &mut McapFile<W>,
        arm_m: Option<f64>,
    ) -> std::io::Result<Self> {
        Ok(Self {
            tf: add::<FrameTransforms, W>(writer, TF_TOPIC)?,
            scene: add::<SceneUpdate, W>(writer, SCENE_TOPIC)?,
            log: add::<Log, W>(writer, LOG_TOPIC)?,
            arm_m: arm_m
                .filter(|a| a.is_finite() && *a > 0.0)
                .unwrap_or(DEFAULT_ARM_M),
            next_viz_ns: 0,
        })
    }

    /// The messages of one period, `(channel, bytes)`: none until the next is due.
    pub(crate) fn period(&mut self, p: &PeriodRecord) -> Vec<(u16, Vec<u8>)> {
        if p.t_sim_ns < self.next_viz_ns {
            return Vec::new();
        }
        self.next_viz_ns = p.t_sim_ns.saturating_add(VIZ_PERIOD_NS);
        let f = VizFrame::from(p);
        [
            (self.tf, encode(&transforms(&f))),
            (self.scene, encode(&scene(&f, self.arm_m))),
        ]
        .into_iter()
        .filter_map(|(channel, bytes)| Some((channel, bytes?)))
        .collect()
    }

    /// One event as a log line, `(channel, bytes)`.
    pub(crate) fn event(&mut self, e: &EventRecord) -> Option<(u16, Vec<u8>)> {
        let log = log_message(e.t_sim_ns, &e.kind, &e.detail);
        Some((self.log, encode(&log)?))
    }
}

fn encode<T: Encode>(message: &T) -> Option<Vec<u8>> {
    let mut buf = Vec::with_capacity(message.encoded_len().unwrap_or(256));
    // Into a Vec, encoding cannot run out of room.
    message.encode(&mut buf).ok()?;
    Some(buf)
}

fn level(kind: &str) -> Level {
    match kind {
        event_kind::ABORT => Level::Error,
        event_kind::FAILSAFE | event_kind::ESTOP | event_kind::BOARD_EXIT => Level::Warning,
        "non_finite" => Level::Error,
        event_kind::BOARD_STDERR => Level::Debug,
        _ => Level::Info,
    }
}

/// Simulation time as a Foxglove timestamp (the MCAP log time is simulation time too).
fn timestamp(t_ns: u64) -> Timestamp {
    let sec = u32::try_from(t_ns / 1_000_000_000).unwrap_or(u32::MAX);
    Timestamp::new(sec, (t_ns % 1_000_000_000) as u32)
}

/// `[w, x, y, z]`, body → world, as Foxglove's `(x, y, z, w)`.
fn quaternion(q: [f64; 4]) -> Quaternion {
    let [w, x, y, z] = q;
    Quaternion { x, y, z, w }
}

fn vector(x: f64, y: f64, z: f64) -> Vector3 {
    Vector3 { x, y, z }
}

fn transform(t_ns: u64, child: &str, q: [f64; 4]) -> FrameTransform {
    FrameTransform {
        timestamp: Some(timestamp(t_ns)),
        parent_frame_id: WORLD_FRAME.into(),
        child_frame_id: child.into(),
        translation: Some(vector(0.0, 0.0, 0.0)),
        rotation: Some(quaternion(q)),
    }
}

/// `world → body` (truth) and `world → body_est` (the board's estimate, if it sent one).
pub(crate) fn transforms(f: &VizFrame) -> FrameTransforms {
    let mut transforms = vec![transform(f.t_ns, BODY_FRAME, f.q)];
    if let Some(q) = f.q_est {
        let norm = q.iter().map(|c| c * c).sum::<f64>().sqrt();
        if norm.is_finite() && norm > 0.5 {
            transforms.push(transform(f.t_ns, BODY_EST_FRAME, q.map(|c| c / norm)));
        }
    }
    FrameTransforms { transforms }
}

/// Blue at the stop point, red at full duty.
fn rotor_colour(pwm: Option<u16>) -> Color {
    match pwm {
        None => Color {
            r: 0.5,
            g: 0.5,
            b: 0.5,
            a: 0.8,
        },
        Some(pwm) => {
            let u = f64::from(pwm) / 65535.0;
            // The paper's PWM law spans ~5–25 % duty; stretch that range over the colours.
            let s = ((u - 0.05) / 0.20).clamp(0.0, 1.0);
            Color {
                r: s,
                g: 0.2,
                b: 1.0 - s,
                a: 0.9,
            }
        }
    }
}

fn pose_at(x: f64, y: f64, z: f64, q: [f64; 4]) -> Pose {
    Pose {
        position: Some(vector(x, y, z)),
        orientation: Some(quaternion(q)),
    }
}

const IDENTITY: [f64; 4] = [1.0, 0.0, 0.0, 0.0];

/// The rotation taking +x to the unit vector `d`, `[w, x, y, z]`.
fn rotation_from_x(d: [f64; 3]) -> [f64; 4] {
    let [x, y, z] = d;
    // Half-way quaternion between +x and d: (1 + x, 0, −z, y), normalised.
    let (w, qx, qy, qz) = (1.0 + x, 0.0, -z, y);
    let n = (w * w + qx * qx + qy * qy + qz * qz).sqrt();
    if n < 1e-9 {
        // d = −x: half a turn about z.
        return [0.0, 0.0, 0.0, 1.0];
    }
    [w / n, qx / n, qy / n, qz / n]
}

/// The quadrotor in `body`.
pub(crate) fn scene(f: &VizFrame, arm_m: f64) -> SceneUpdate {
    let arm = arm_m;
    let bar = arm * 0.12;
    let cube = |size: Vector3| CubePrimitive {
        pose: Some(pose_at(0.0, 0.0, 0.0, IDENTITY)),
        size: Some(size),
        color: Some(Color {
            r: 0.25,
            g: 0.25,
            b: 0.28,
            a: 1.0,
        }),
    };
    let pwm = f.pwm;
    // Motor 1 on +x, 2 on −y, 3 on −x, 4 on +y (eq. 21's '+' frame).
    let at = [(arm, 0.0), (0.0, -arm), (-arm, 0.0), (0.0, arm)];
    let cylinders = at
        .iter()
        .enumerate()
        .map(|(i, &(x, y))| CylinderPrimitive {
            pose: Some(pose_at(x, y, bar, IDENTITY)),
            size: Some(vector(arm * 0.9, arm * 0.9, bar * 0.5)),
            bottom_scale: 1.0,
            top_scale: 1.0,
            color: Some(rotor_colour(pwm.and_then(|p| p.get(i).copied()))),
        })
        .collect();
    let d = f.disturbance_nm;
    let size = d.iter().map(|c| c * c).sum::<f64>().sqrt();
    let arrows = if size.is_finite() && size > 1e-9 {
        let length = arm * (size / ARROW_SCALE_NM).min(4.0);
        vec![ArrowPrimitive {
            pose: Some(pose_at(0.0, 0.0, 0.0, rotation_from_x(d.map(|c| c / size)))),
            shaft_length: length * 0.8,
            shaft_diameter: bar * 0.5,
            head_length: length * 0.2,
            head_diameter: bar,
            color: Some(Color {
                r: 1.0,
                g: 0.6,
                b: 0.0,
                a: 1.0,
            }),
        }]
    } else {
        Vec::new()
    };
    SceneUpdate {
        deletions: Vec::new(),
        entities: vec![SceneEntity {
            timestamp: Some(timestamp(f.t_ns)),
            frame_id: BODY_FRAME.into(),
            id: "quadrotor".into(),
            lifetime: None,
            frame_locked: true,
            metadata: Vec::new(),
            arrows,
            cubes: vec![
                cube(vector(2.0 * arm, bar, bar)),
                cube(vector(bar, 2.0 * arm, bar)),
            ],
            spheres: Vec::new(),
            cylinders,
            lines: Vec::new(),
            triangles: Vec::new(),
            texts: Vec::new(),
            models: Vec::new(),
        }],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rotate(q: [f64; 4], v: [f64; 3]) -> [f64; 3] {
        let [w, x, y, z] = q;
        let r = [
            [
                1.0 - 2.0 * (y * y + z * z),
                2.0 * (x * y - w * z),
                2.0 * (x * z + w * y),
            ],
            [
                2.0 * (x * y + w * z),
                1.0 - 2.0 * (x * x + z * z),
                2.0 * (y * z - w * x),
            ],
            [
                2.0 * (x * z - w * y),
                2.0 * (y * z + w * x),
                1.0 - 2.0 * (x * x + y * y),
            ],
        ];
        r.map(|row| row[0] * v[0] + row[1] * v[1] + row[2] * v[2])
    }

    #[test]
    fn the_arrow_points_along_the_torque() {
        for d in [
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.0, 0.0, -1.0],
            [-1.0, 0.0, 0.0],
            [0.6, -0.8, 0.0],
        ] {
            let q = rotation_from_x(d);
            let got = rotate(q, [1.0, 0.0, 0.0]);
            for i in 0..3 {
                assert!((got[i] - d[i]).abs() < 1e-12, "{d:?} → {got:?}");
            }
        }
    }

    #[test]
    fn rotor_colours_run_from_blue_at_stop_to_red_at_full() {
        let stop = rotor_colour(Some(3279));
        let full = rotor_colour(Some(16_500));
        assert!(stop.b > 0.95 && stop.r < 0.05, "{stop:?}");
        assert!(full.r > 0.95 && full.b < 0.05, "{full:?}");
        assert_eq!(rotor_colour(None).r, 0.5);
    }
}

//! Betaflight SITL's simulator packets, and the rig's axes mapped onto them.
//!
//! The layouts are Betaflight's documented simulator interface (its "Gazebo bridge" form, the
//! stock SITL build's default): native little-endian C structs on loopback UDP.
//!
//! | packet | port | direction | layout |
//! |---|---|---|---|
//! | flight dynamics | 9003 | rig → SITL | 18 × f64: time s; gyro rad/s xyz; specific force m/s² xyz; attitude quaternion w, x, y, z; velocity xyz; position xyz; pressure Pa |
//! | RC | 9004 | rig → SITL | f64 time s; 16 × u16 channels, µs |
//! | motors | 9002 | SITL → rig | 4 × f32, 0..1 |
//!
//! Axes ([`Fdm::from_rig`]). The rig's body is FLU (x along motor 1, y along motor 4, z along the
//! thrust) and its world z up; this bridge takes the rig's world x as north, so the world is
//! NWU. The packet's gyro is in an FRD sensor frame: (x, −y, −z) of the rig's. Its accelerometer
//! is the specific force negated, in the rig's own FLU axes (Betaflight negates it back into an
//! FLU accelerometer); level and still it reads (0, 0, −9.80665). Measured: with the FRD form of
//! the specific force instead, Betaflight's pitch estimate has the wrong sign — held at 10° nose
//! down it pushes the nose further down, and in a free 60 s trial the pitch runs away while its
//! estimate stays level. The quaternion is the
//! Gazebo plug-in's form of the body (FLU) → world attitude, from which Betaflight recovers the
//! NWU attitude as `Rz(π/2) ⊗ (w, x, −y, −z)`: so a level vehicle facing north sends
//! (√½, 0, 0, √½). Betaflight estimates its attitude itself from the gyro and accelerometer;
//! the quaternion feeds its synthetic magnetometer, which it fuses for heading.
//!
//! Motors. Betaflight's `QUADP` mixer numbers a '+' quad rear, right, left, front; the rig's
//! motors are front, right, rear, left ([`Frame::rig_motors_from_betaflight`]). Betaflight's
//! default spins front and rear in the sense that the rig's vehicle does (measured: with
//! `yaw_motors_reversed` the yaw runs away), so the bridge leaves it off.

/// Bytes of a flight-dynamics packet.
pub const FDM_BYTES: usize = 18 * 8;
/// Bytes of an RC packet.
pub const RC_BYTES: usize = 8 + 16 * 2;
/// Bytes of a motor packet.
pub const SERVO_BYTES: usize = 4 * 4;

/// Port SITL receives flight-dynamics packets on.
pub const PORT_STATE: u16 = 9003;
/// Port SITL receives RC packets on.
pub const PORT_RC: u16 = 9004;
/// Port SITL sends motor packets to.
pub const PORT_MOTORS: u16 = 9002;
/// Port SITL's first UART (MSP) listens on, TCP.
pub const PORT_MSP: u16 = 5761;

/// Standard gravity as Betaflight's simulator interface counts it, m/s².
pub const G: f64 = 9.806_65;

/// One flight-dynamics packet.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Fdm {
    /// Simulation time, s.
    pub time_s: f64,
    /// Body rates in the FRD sensor frame, rad/s.
    pub gyro_frd: [f64; 3],
    /// The negated specific force in the rig's body axes (FLU), m/s²: what Betaflight takes
    /// as its accelerometer after negating it.
    pub accel: [f64; 3],
    /// The attitude in the packet's (Gazebo) form, w, x, y, z.
    pub quat: [f64; 4],
    /// Velocity, m/s (the bench holds the vehicle: zero).
    pub velocity: [f64; 3],
    /// Position: longitude °, latitude °, altitude m.
    pub position: [f64; 3],
    /// Static pressure, Pa.
    pub pressure_pa: f64,
}

/// Hamilton product, scalar first.
pub fn quat_mul(a: [f64; 4], b: [f64; 4]) -> [f64; 4] {
    [
        a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
        a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
        a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
        a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
    ]
}

const HALF_SQRT2: f64 = std::f64::consts::FRAC_1_SQRT_2;

/// The rig's body → world quaternion (FLU → NWU) in the packet's form.
pub fn packet_quat(q_rig: [f64; 4]) -> [f64; 4] {
    // p' = Rz(−π/2) ⊗ q, then p = (p'w, p'x, −p'y, −p'z).
    let p = quat_mul([HALF_SQRT2, 0.0, 0.0, -HALF_SQRT2], q_rig);
    [p[0], p[1], -p[2], -p[3]]
}

/// What Betaflight makes of a packet quaternion: its NWU body → world attitude.
pub fn betaflight_attitude(packet: [f64; 4]) -> [f64; 4] {
    quat_mul(
        [HALF_SQRT2, 0.0, 0.0, HALF_SQRT2],
        [packet[0], packet[1], -packet[2], -packet[3]],
    )
}

/// FLU → FRD for a body vector.
pub fn frd(v_flu: [f64; 3]) -> [f64; 3] {
    [v_flu[0], -v_flu[1], -v_flu[2]]
}

/// The specific force a still vehicle at attitude `q` (body → world, world z up) feels, body
/// axes, m/s²: the world's up axis seen in the body, times `g`.
pub fn specific_force(q: [f64; 4], g: f64) -> [f64; 3] {
    let [w, x, y, z] = q;
    // Third row of R(q): R(q)ᵀ (0, 0, 1).
    [
        2.0 * (x * z - w * y) * g,
        2.0 * (y * z + w * x) * g,
        (1.0 - 2.0 * (x * x + y * y)) * g,
    ]
}

impl Fdm {
    /// A packet for the bench: the rig's attitude `q` (body → world), body rates `omega` and
    /// specific force `accel` in the rig's body axes, at `time_s`; velocity zero, at the
    /// origin's position and sea-level pressure.
    pub fn from_rig(time_s: f64, q: [f64; 4], omega: [f64; 3], accel: [f64; 3]) -> Self {
        Self {
            time_s,
            gyro_frd: frd(omega),
            accel: accel.map(|a| -a),
            quat: packet_quat(q),
            velocity: [0.0; 3],
            // A valid fix (out-of-range coordinates mean "GPS lost" to SITL).
            position: [0.0, 0.0, 0.0],
            pressure_pa: 101_325.0,
        }
    }

    /// The packet's bytes.
    pub fn encode(&self) -> [u8; FDM_BYTES] {
        let mut out = [0u8; FDM_BYTES];
        let values = [self.time_s]
            .iter()
            .chain(&self.gyro_frd)
            .chain(&self.accel)
            .chain(&self.quat)
            .chain(&self.velocity)
            .chain(&self.position)
            .chain(std::iter::once(&self.pressure_pa))
            .copied()
            .collect::<Vec<f64>>();
        for (chunk, v) in out.chunks_exact_mut(8).zip(values) {
            chunk.copy_from_slice(&v.to_le_bytes());
        }
        out
    }
}

/// RC channel order: AETR, then AUX1.. (Betaflight's default `map AETR1234`).
pub mod channel {
    /// Roll (aileron).
    pub const ROLL: usize = 0;
    /// Pitch (elevator).
    pub const PITCH: usize = 1;
    /// Throttle.
    pub const THROTTLE: usize = 2;
    /// Yaw (rudder).
    pub const YAW: usize = 3;
    /// AUX1: arm.
    pub const ARM: usize = 4;
    /// AUX2: angle mode.
    pub const ANGLE: usize = 5;
}

/// An RC packet's bytes.
pub fn encode_rc(time_s: f64, channels: &[u16; 16]) -> [u8; RC_BYTES] {
    let mut out = [0u8; RC_BYTES];
    out[..8].copy_from_slice(&time_s.to_le_bytes());
    for (chunk, c) in out[8..].chunks_exact_mut(2).zip(channels) {
        chunk.copy_from_slice(&c.to_le_bytes());
    }
    out
}

/// A motor packet: four values, Betaflight's motor order. `None` unless exactly 16 bytes.
pub fn decode_servo(bytes: &[u8]) -> Option<[f32; 4]> {
    if bytes.len() != SERVO_BYTES {
        return None;
    }
    let mut m = [0f32; 4];
    for (v, chunk) in m.iter_mut().zip(bytes.chunks_exact(4)) {
        *v = f32::from_le_bytes([chunk[0], chunk[1], chunk[2], chunk[3]]);
    }
    Some(m)
}

/// The vehicle's frame (the rig's, shared with the other stacks' bridges). Betaflight's mixer for
/// '+' is `QUADP` (motors rear, right, left, front, against the rig's front, right, rear, left);
/// for X it is `QUADX` (rear right, front right, rear left, front left), the rig's X order too.
pub use crate::frames::Frame;

/// What Betaflight makes of each frame.
impl Frame {
    /// The CLI line that sets Betaflight's mixer.
    pub fn betaflight_mixer_line(self) -> &'static str {
        match self {
            Frame::Plus => "mixer QUADP",
            Frame::X => "mixer QUADX",
        }
    }

    /// Betaflight's motors in the rig's order.
    pub fn rig_motors_from_betaflight(self, bf: [f32; 4]) -> [f32; 4] {
        match self {
            Frame::Plus => [bf[3], bf[1], bf[0], bf[2]],
            Frame::X => bf,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: &[f64], b: &[f64], tol: f64) -> bool {
        a.iter().zip(b).all(|(x, y)| (x - y).abs() < tol)
    }

    /// Rotation by `angle` about unit `axis`.
    fn axis_angle(axis: [f64; 3], angle: f64) -> [f64; 4] {
        let (s, c) = (angle / 2.0).sin_cos();
        [c, axis[0] * s, axis[1] * s, axis[2] * s]
    }

    #[test]
    fn a_level_vehicle_facing_north_sends_the_plugins_level_quaternion() {
        let p = packet_quat([1.0, 0.0, 0.0, 0.0]);
        assert!(
            close(&p, &[HALF_SQRT2, 0.0, 0.0, HALF_SQRT2], 1e-12),
            "{p:?}"
        );
        // The hemisphere does not matter: −q is the same attitude.
        let m = betaflight_attitude(packet_quat([-1.0, 0.0, 0.0, 0.0]));
        assert!(close(&m, &[-1.0, 0.0, 0.0, 0.0], 1e-12), "{m:?}");
    }

    #[test]
    fn betaflight_recovers_the_rigs_attitude_from_the_packet() {
        for (axis, angle) in [
            ([1.0, 0.0, 0.0], 0.3),
            ([0.0, 1.0, 0.0], -0.7),
            ([0.0, 0.0, 1.0], 1.2),
            ([0.6, 0.0, 0.8], 2.5),
        ] {
            let q = axis_angle(axis, angle);
            let back = betaflight_attitude(packet_quat(q));
            assert!(close(&back, &q, 1e-12), "{q:?} came back as {back:?}");
        }
    }

    #[test]
    fn gyro_goes_to_frd_and_the_accelerometer_is_the_negated_specific_force() {
        let level = Fdm::from_rig(
            0.0,
            [1.0, 0.0, 0.0, 0.0],
            [0.0; 3],
            specific_force([1.0, 0.0, 0.0, 0.0], G),
        );
        assert!(
            close(&level.accel, &[0.0, 0.0, -G], 1e-12),
            "{:?}",
            level.accel
        );
        // A roll rate about the rig's +x (right wing down) is a positive FRD roll; a rig pitch
        // rate about +y (left) is the FRD −y; a rig yaw rate (counter-clockwise from above) is
        // the FRD −z.
        let f = Fdm::from_rig(0.0, [1.0, 0.0, 0.0, 0.0], [0.5, 0.25, 0.125], [0.0; 3]);
        assert_eq!(f.gyro_frd, [0.5, -0.25, -0.125]);
        // Nose down by θ (about the rig's +y), the specific force is (−sin θ, 0, cos θ) g and
        // the packet carries its negation.
        let theta = 10f64.to_radians();
        let q = axis_angle([0.0, 1.0, 0.0], theta);
        let p = Fdm::from_rig(0.0, q, [0.0; 3], specific_force(q, G));
        assert!(
            close(&p.accel, &[theta.sin() * G, 0.0, -theta.cos() * G], 1e-12),
            "{:?}",
            p.accel
        );
        // Rolled by φ = 30° about the rig's x, the accelerometer reads (0, sin φ, cos φ) g.
        let q = axis_angle([1.0, 0.0, 0.0], 30f64.to_radians());
        let a = specific_force(q, 1.0);
        assert!(
            close(&a, &[0.0, 0.5, 0.866_025_403_784_438_6], 1e-12),
            "{a:?}"
        );
    }

    #[test]
    fn packets_have_betaflights_sizes_and_field_order() {
        let f = Fdm {
            time_s: 1.5,
            gyro_frd: [1.0, 2.0, 3.0],
            accel: [4.0, 5.0, 6.0],
            quat: [7.0, 8.0, 9.0, 10.0],
            velocity: [11.0, 12.0, 13.0],
            position: [14.0, 15.0, 16.0],
            pressure_pa: 17.0,
        };
        let b = f.encode();
        assert_eq!(b.len(), 144);
        let at = |i: usize| f64::from_le_bytes(b[i * 8..i * 8 + 8].try_into().unwrap());
        assert_eq!(at(0), 1.5);
        for i in 1..18 {
            assert_eq!(at(i), i as f64);
        }
        let mut ch = [1500u16; 16];
        ch[channel::THROTTLE] = 1000;
        let rc = encode_rc(2.0, &ch);
        assert_eq!(rc.len(), 40);
        assert_eq!(u16::from_le_bytes([rc[12], rc[13]]), 1000);
        let servo: Vec<u8> = [0.25f32, 0.5, 0.75, 1.0]
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect();
        assert_eq!(decode_servo(&servo), Some([0.25, 0.5, 0.75, 1.0]));
        assert_eq!(decode_servo(&servo[..15]), None);
    }

    #[test]
    fn quadp_motors_land_on_the_rigs_arms() {
        // Betaflight: rear, right, left, front. Rig: front, right, rear, left.
        let bf = [0.1, 0.2, 0.3, 0.4];
        assert_eq!(
            Frame::Plus.rig_motors_from_betaflight(bf),
            [0.4, 0.2, 0.1, 0.3]
        );
        assert_eq!(Frame::X.rig_motors_from_betaflight(bf), bf);
    }
}

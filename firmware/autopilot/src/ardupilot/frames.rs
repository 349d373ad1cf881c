//! The rig's axes, motors and PWM law against ArduPilot's.
//!
//! | quantity | rig | ArduPilot (JSON state, ATTITUDE) |
//! |---|---|---|
//! | body axes | FLU: x to the front, y left, z up | FRD: (x, −y, −z) |
//! | world axes | z up, x taken as north (NWU) | NED: (x, −y, −z) |
//! | attitude | body → world, w x y z | body → NED, w x y z: (w, x, −y, −z) of the rig's |
//! | specific force | level reads (0, 0, +g) | level reads (0, 0, −g) |
//!
//! Motors. The rig's '+' numbers front, right, rear, left, with front and rear spinning
//! counter-clockwise seen from above; ArduPilot's quad `PLUS` spins right and left
//! counter-clockwise, its `PLUSREV` (`FRAME_TYPE = 6`) front and rear, as the rig does, in
//! the order right, left, front, rear. The rig's X numbers rear right, front right, rear left,
//! front left, with rear right and front left counter-clockwise: ArduPilot's `BF_X_REV`
//! (`FRAME_TYPE = 18`), in the same order.

pub use crate::frames::{Frame, G};
pub use firmware_core::stack::{default_vehicle, pwm_counts, torque};
use protocol::VehicleParams;

/// ArduPilot's side of the vehicle's frame: which `FRAME_TYPE` flies it, and the motors' order.
impl Frame {
    /// ArduPilot's `FRAME_TYPE` whose motor positions and spins are the rig's.
    pub const fn frame_type(self) -> u8 {
        match self {
            Self::Plus => 6,
            Self::X => 18,
        }
    }

    /// For each rig motor (1..4 as 0..3), the ArduPilot output channel (0-based) driving it.
    pub const fn channels(self) -> [usize; 4] {
        match self {
            // PLUSREV: 1 right, 2 left, 3 front, 4 rear.
            Self::Plus => [2, 0, 3, 1],
            Self::X => [0, 1, 2, 3],
        }
    }

    /// The rig's four motor outputs (µs) from ArduPilot's channels.
    pub fn rig_motors_from_ardupilot(self, pwm: &[u16; 32]) -> [u16; 4] {
        self.channels().map(|c| pwm[c])
    }
}

/// FLU → FRD (or NWU → NED) for a vector.
pub fn frd(v: [f64; 3]) -> [f64; 3] {
    [v[0], -v[1], -v[2]]
}

/// The rig's attitude (FLU → NWU) as ArduPilot's (FRD → NED); its own inverse.
pub fn ned_quat(q: [f64; 4]) -> [f64; 4] {
    [q[0], q[1], -q[2], -q[3]]
}

/// ArduPilot's roll, pitch, yaw (rad; FRD → NED, yaw then pitch then roll) as a rig
/// quaternion (FLU → NWU).
pub fn rig_quat_from_euler(roll: f64, pitch: f64, yaw: f64) -> [f64; 4] {
    let (sr, cr) = (roll / 2.0).sin_cos();
    let (sp, cp) = (pitch / 2.0).sin_cos();
    let (sy, cy) = (yaw / 2.0).sin_cos();
    ned_quat([
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ])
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

/// `q` turned by body rate `omega` (rad/s) for `dt` s, normalised.
pub fn integrate(q: [f64; 4], omega: [f64; 3], dt: f64) -> [f64; 4] {
    let n = (omega[0] * omega[0] + omega[1] * omega[1] + omega[2] * omega[2]).sqrt();
    if n * dt < 1e-12 {
        return q;
    }
    let (s, c) = (n * dt / 2.0).sin_cos();
    let r = quat_mul(q, [c, omega[0] / n * s, omega[1] / n * s, omega[2] / n * s]);
    let norm = r.iter().map(|x| x * x).sum::<f64>().sqrt();
    r.map(|x| x / norm)
}

/// How fast the attitude SITL's compass is made from leans towards the accelerometer's tilt,
/// rad/s per unit of misalignment (a time constant of about a second).
pub const TILT_GAIN: f64 = 1.0;

/// `q` turned by body rate `omega` for `dt`, its tilt pulled towards the one the specific
/// force `accel` (FLU) says (on a stand it is gravity's): the attitude on `Imu` frames, which
/// carry none. The heading is the gyro's integral alone.
pub fn tilt_corrected(q: [f64; 4], omega: [f64; 3], accel: [f64; 3], dt: f64) -> [f64; 4] {
    let n = (accel[0] * accel[0] + accel[1] * accel[1] + accel[2] * accel[2]).sqrt();
    if !(n > 0.5 * G && n < 1.5 * G) {
        return integrate(q, omega, dt);
    }
    let meas = accel.map(|x| x / n);
    let pred = specific_force(q).map(|x| x / G);
    // meas × pred: the body rate that turns the predicted up towards the measured one.
    let e = [
        meas[1] * pred[2] - meas[2] * pred[1],
        meas[2] * pred[0] - meas[0] * pred[2],
        meas[0] * pred[1] - meas[1] * pred[0],
    ];
    let w = [0, 1, 2].map(|k| omega[k] + TILT_GAIN * e[k]);
    integrate(q, w, dt)
}

/// The specific force a still vehicle at attitude `q` (FLU → NWU) feels, FLU, m/s².
pub fn specific_force(q: [f64; 4]) -> [f64; 3] {
    let [w, x, y, z] = q;
    [
        2.0 * (x * z - w * y) * G,
        2.0 * (y * z + w * x) * G,
        (1.0 - 2.0 * (x * x + y * y)) * G,
    ]
}

/// ArduPilot's PWM range, µs (`MOT_PWM_MIN`, `MOT_PWM_MAX` as the bridge sets them).
pub const PWM_MIN_US: u16 = 1000;
/// See [`PWM_MIN_US`].
pub const PWM_MAX_US: u16 = 2000;

/// The rotor speed (rpm) an output of `us` makes: the rig's ESC maps 1000–2000 µs linearly
/// onto 0..`rpm_max`.
pub fn rotor_rpm(v: &VehicleParams, us: u16) -> f64 {
    let a = (f64::from(us) - f64::from(PWM_MIN_US)) / f64::from(PWM_MAX_US - PWM_MIN_US);
    a.clamp(0.0, 1.0) * f64::from(v.rpm_max)
}

/// The hover thrust as a share of full thrust (ArduPilot's `MOT_THST_HOVER`): thrust grows
/// with the square of the rotor speed, and the rotor speed linearly with the output.
pub fn hover_thrust(v: &VehicleParams) -> f64 {
    let hover_rpm = (f64::from(v.mass_kg) * G / (4.0 * f64::from(v.kappa1))).sqrt();
    (hover_rpm / f64::from(v.rpm_max)).powi(2)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: [f64; 4], b: [f64; 4]) -> bool {
        a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-12)
    }

    #[test]
    fn a_right_wing_down_roll_keeps_its_sign_and_pitch_and_yaw_flip() {
        // Right wing down turns about +x by a positive angle in FLU (y left goes up) and in
        // FRD (y right goes down) alike.
        let a = 0.2f64;
        let rig_right_down = [(a / 2.0).cos(), (a / 2.0).sin(), 0.0, 0.0];
        assert!(close(ned_quat(rig_right_down), rig_right_down));
        // ArduPilot's roll +a (right wing down) is the same rotation in the rig's axes.
        let r = rig_quat_from_euler(a, 0.0, 0.0);
        assert!(
            close(r, [(a / 2.0).cos(), (a / 2.0).sin(), 0.0, 0.0]),
            "{r:?}"
        );
        // Nose up in ArduPilot (pitch +a, about FRD +y = right) is about FLU +y (left) by −a.
        let p = rig_quat_from_euler(0.0, a, 0.0);
        assert!(
            close(p, [(a / 2.0).cos(), 0.0, -(a / 2.0).sin(), 0.0]),
            "{p:?}"
        );
        // Heading +a (clockwise from north seen from above) is about the rig's +z (up) by −a.
        let y = rig_quat_from_euler(0.0, 0.0, a);
        assert!(
            close(y, [(a / 2.0).cos(), 0.0, 0.0, -(a / 2.0).sin()]),
            "{y:?}"
        );
    }

    #[test]
    fn a_level_vehicles_specific_force_reads_minus_g_down_in_frd() {
        let f = frd(specific_force([1.0, 0.0, 0.0, 0.0]));
        assert_eq!(f, [0.0, -0.0, -G]);
        // Nose up 30°: the accelerometer sees gravity's share along −x in FRD.
        let t = 30f64.to_radians();
        let nose_up = [(t / 2.0).cos(), 0.0, -(t / 2.0).sin(), 0.0];
        let f = frd(specific_force(nose_up));
        assert!((f[0] - G * t.sin()).abs() < 1e-9, "{f:?}");
    }

    #[test]
    fn the_compass_attitude_leans_back_to_the_accelerometers_tilt_and_keeps_its_heading() {
        // Fed 10° of roll while the accelerometer reads level, still: back within 0.5° in 5 s.
        let a = 10f64.to_radians() / 2.0;
        let yaw = 30f64.to_radians() / 2.0;
        let mut q = quat_mul(
            [yaw.cos(), 0.0, 0.0, yaw.sin()],
            [a.cos(), a.sin(), 0.0, 0.0],
        );
        for _ in 0..5000 {
            q = tilt_corrected(q, [0.0; 3], [0.0, 0.0, G], 1e-3);
        }
        let tilt = (1.0 - 2.0 * (q[1] * q[1] + q[2] * q[2]))
            .acos()
            .to_degrees();
        assert!(tilt < 0.5, "{tilt}° of tilt left");
        let heading = (2.0 * (q[0] * q[3] + q[1] * q[2]))
            .atan2(1.0 - 2.0 * (q[2] * q[2] + q[3] * q[3]))
            .to_degrees();
        assert!((heading - 30.0).abs() < 0.5, "heading {heading}°");
        // A reading that is not gravity's (a bump) is not trusted: the gyro alone.
        let q0 = [1.0, 0.0, 0.0, 0.0];
        assert_eq!(tilt_corrected(q0, [0.0; 3], [0.0, 0.0, 3.0 * G], 1e-3), q0);
    }

    #[test]
    fn the_euler_and_quaternion_forms_agree_through_ned() {
        let (r, p, y) = (0.1, -0.2, 0.7);
        let q = ned_quat(rig_quat_from_euler(r, p, y));
        // Rz(y) Ry(p) Rx(r), built by products.
        let rz = [(y / 2.0).cos(), 0.0, 0.0, (y / 2.0).sin()];
        let ry = [(p / 2.0).cos(), 0.0, (p / 2.0).sin(), 0.0];
        let rx = [(r / 2.0).cos(), (r / 2.0).sin(), 0.0, 0.0];
        assert!(close(q, quat_mul(quat_mul(rz, ry), rx)));
    }

    #[test]
    fn plusrev_channels_land_on_the_rigs_front_right_rear_left() {
        let mut pwm = [0u16; 32];
        // PLUSREV: 1 right, 2 left, 3 front, 4 rear.
        pwm[..4].copy_from_slice(&[1200, 1400, 1100, 1300]);
        assert_eq!(
            Frame::Plus.rig_motors_from_ardupilot(&pwm),
            [1100, 1200, 1300, 1400]
        );
        assert_eq!(
            Frame::X.rig_motors_from_ardupilot(&pwm),
            [1200, 1400, 1100, 1300]
        );
        assert_eq!(Frame::Plus.frame_type(), 6);
        assert_eq!(Frame::X.frame_type(), 18);
    }

    #[test]
    fn arducopters_yaw_factors_match_the_rigs_spin_on_both_frames() {
        // ArduPilot's yaw factor +1 (CCW prop) turns the body clockwise seen from above: the
        // rig's −z. Per ArduPilot channel: (angle clockwise from the front, yaw factor).
        let v = default_vehicle();
        let h = 12_000.0;
        let plusrev = [(90.0, -1.0), (-90.0, -1.0), (0.0, 1.0), (180.0, 1.0)];
        let bfxrev = [(135.0, 1.0), (45.0, -1.0), (-135.0, -1.0), (-45.0, 1.0)];
        for (frame, defs) in [(Frame::Plus, plusrev), (Frame::X, bfxrev)] {
            for (ch, (angle, yaw)) in defs.into_iter().enumerate() {
                let rig = frame.channels().iter().position(|&c| c == ch).unwrap();
                let mut w = [h; 4];
                w[rig] += 100.0;
                let base = torque(&v, frame, [h; 4]);
                let t = torque(&v, frame, w);
                let d = [t[0] - base[0], t[1] - base[1], t[2] - base[2]];
                assert_eq!(d[2].signum(), -f64::signum(yaw), "{frame:?} channel {ch}");
                // A motor at angle θ (clockwise from the front) lifts the body there: roll
                // torque (FRD) ∝ −sin θ, pitch (FRD) ∝ cos θ; in FLU roll keeps, pitch flips.
                let (s, c) = f64::to_radians(angle).sin_cos();
                if s.abs() > 1e-9 {
                    assert_eq!(d[0].signum(), -s.signum(), "{frame:?} ch {ch} roll");
                }
                if c.abs() > 1e-9 {
                    assert_eq!(d[1].signum(), -c.signum(), "{frame:?} ch {ch} pitch");
                }
            }
        }
    }

    #[test]
    fn the_esc_maps_1000_to_2000_us_onto_the_rotor_range_and_the_pwm_law() {
        let v = default_vehicle();
        assert_eq!(rotor_rpm(&v, 1000), 0.0);
        assert_eq!(rotor_rpm(&v, 900), 0.0);
        assert_eq!(rotor_rpm(&v, 2000), 17_300.0);
        assert_eq!(rotor_rpm(&v, 1500), 8_650.0);
        assert_eq!(pwm_counts(&v, 0.0), 3277);
        let hover = hover_thrust(&v);
        assert!((0.45..0.55).contains(&hover), "{hover}");
    }
}

//! The bridge's conversions between Betaflight's world and the rig's: its motor values to rotor
//! speeds, PWM and torque on the rig's vehicle; its attitude estimate to a rig quaternion; the
//! hover throttle; and what it says in its `Hello`.

use protocol::VehicleParams;

use crate::betaflight::{fdm, msp};

pub use firmware_core::stack::{default_vehicle, hello, pwm_counts, torque};

/// Betaflight's motor output when armed at zero throttle.
const MOTOR_IDLE: f64 = 0.055;

/// The RC throttle (µs) at which Betaflight's motors turn the rotors at hover speed, through an
/// ESC that maps its 0..1 linearly onto 0..`rpm_max`.
pub fn hover_throttle_us(v: &VehicleParams) -> u16 {
    let hover_rpm = (f64::from(v.mass_kg) * 9.81 / (4.0 * f64::from(v.kappa1))).sqrt();
    let m = hover_rpm / f64::from(v.rpm_max);
    let us = 1000.0 + 1000.0 * (m - MOTOR_IDLE) / (1.0 - MOTOR_IDLE);
    us.round().clamp(1000.0, 2000.0) as u16
}

/// Rotor speeds (rpm) for Betaflight motor values in the rig's order.
pub fn rotor_rpm(v: &VehicleParams, m: [f32; 4]) -> [f64; 4] {
    m.map(|x| f64::from(x.clamp(0.0, 1.0)) * f64::from(v.rpm_max))
}

/// Betaflight's attitude estimate as a rig quaternion (body FLU → world NWU, ZYX Euler).
pub fn estimate_quat(a: &msp::Attitude) -> [f64; 4] {
    let roll = a.roll_deg.to_radians();
    // Betaflight reports pitch positive nose down, as the rig's about its y (left) is
    // (measured: held 10° nose down, it reports +6° and rising).
    let pitch = a.pitch_deg.to_radians();
    // Heading clockwise from north; the rig's yaw counter-clockwise from its x (north).
    let yaw = -a.heading_deg.to_radians();
    let (sr, cr) = (roll / 2.0).sin_cos();
    let (sp, cp) = (pitch / 2.0).sin_cos();
    let (sy, cy) = (yaw / 2.0).sin_cos();
    [
        cy * cp * cr + sy * sp * sr,
        cy * cp * sr - sy * sp * cr,
        cy * sp * cr + sy * cp * sr,
        sy * cp * cr - cy * sp * sr,
    ]
}

/// Integrate `q` by body rate `omega` over `dt` (for the synthetic magnetometer on `Imu` frames).
pub(super) fn integrate(q: [f64; 4], omega: [f64; 3], dt: f64) -> [f64; 4] {
    let n = (omega[0] * omega[0] + omega[1] * omega[1] + omega[2] * omega[2]).sqrt();
    if n * dt < 1e-12 {
        return q;
    }
    let (s, c) = (n * dt / 2.0).sin_cos();
    let d = [c, omega[0] / n * s, omega[1] / n * s, omega[2] / n * s];
    let r = fdm::quat_mul(q, d);
    let norm = r.iter().map(|x| x * x).sum::<f64>().sqrt();
    r.map(|x| x / norm)
}

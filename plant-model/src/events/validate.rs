//! Each event's own checks: every field finite and in range, naming the field.

use super::{Event, EventProblem, MotorOffset, TIME_EPS_S};
use crate::math::Vec3;

impl Event {
    /// Checks this event alone against a trial that ends at `end_s`.
    pub fn validate(&self, end_s: f64) -> Result<(), EventProblem> {
        let (start_s, _) = self.window();
        non_negative("start_s", start_s)?;
        if start_s > end_s + TIME_EPS_S {
            return Err(EventProblem::StartsAfterEnd { start_s, end_s });
        }
        let optional = |d: Option<f64>| d.map_or(Ok(()), |d| positive("duration_s", d));
        match self {
            Self::TorquePulse {
                duration_s,
                torque_body_nm,
                ..
            }
            | Self::TorqueRamp {
                duration_s,
                torque_body_nm,
                ..
            } => {
                positive("duration_s", *duration_s)?;
                torque3("torque_body_nm", *torque_body_nm)
            }
            Self::TorqueStep { torque_body_nm, .. } => torque3("torque_body_nm", *torque_body_nm),
            Self::TorqueConstant {
                duration_s,
                torque_body_nm,
                ..
            } => {
                optional(*duration_s)?;
                torque3("torque_body_nm", *torque_body_nm)
            }
            Self::TorqueSine {
                duration_s,
                amplitude_body_nm,
                frequency_hz,
                phase_rad,
                ..
            } => {
                optional(*duration_s)?;
                torque3("amplitude_body_nm", *amplitude_body_nm)?;
                positive("frequency_hz", *frequency_hz)?;
                within("frequency_hz", *frequency_hz, MAX_FREQUENCY_HZ, "Hz")?;
                finite("phase_rad", *phase_rad)
            }
            Self::PwmOffset {
                duration_s,
                offsets,
                ..
            } => {
                positive("duration_s", *duration_s)?;
                validate_offsets(offsets)
            }
            Self::Turbulence {
                duration_s,
                rms_torque_body_nm,
                correlation_time_s,
                ..
            } => {
                optional(*duration_s)?;
                validate_turbulence(*rms_torque_body_nm, *correlation_time_s)
            }
            Self::MotorLoss {
                motor,
                remaining_thrust_fraction,
                ..
            } => validate_loss(*motor, *remaining_thrust_fraction),
            Self::GyroBiasStep { bias_dps, .. } => {
                finite3("bias_dps", *bias_dps)?;
                bias_dps.iter().enumerate().try_for_each(|(i, &b)| {
                    within(&format!("bias_dps[{i}]"), b, MAX_RATE_DPS, "°/s")
                })
            }
            Self::NoiseBurst {
                duration_s,
                gyro_std_dps,
                accel_std_mg,
                ..
            } => validate_noise(*duration_s, *gyro_std_dps, *accel_std_mg),
            Self::StuckAxis { duration_s, .. } => optional(*duration_s),
        }
    }
}

fn finite(field: &str, value: f64) -> Result<(), EventProblem> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(EventProblem::NotFinite {
            field: field.into(),
            value,
        })
    }
}

fn non_negative(field: &str, value: f64) -> Result<(), EventProblem> {
    finite(field, value)?;
    if value < 0.0 {
        Err(EventProblem::Negative {
            field: field.into(),
            value,
        })
    } else {
        Ok(())
    }
}

fn positive(field: &str, value: f64) -> Result<(), EventProblem> {
    finite(field, value)?;
    if value > 0.0 {
        Ok(())
    } else {
        Err(EventProblem::NotPositive {
            field: field.into(),
            value,
        })
    }
}

/// The largest disturbance torque on any axis, N·m: a hundred times what tips a 1 kg
/// quadrotor's attitude loop (the paper's pulses are ~0.01–0.1 N·m).
pub const MAX_TORQUE_NM: f64 = 10.0;

/// The highest disturbance frequency, Hz (beyond any control rate the rig flies).
pub const MAX_FREQUENCY_HZ: f64 = 10_000.0;

/// The largest gyro bias or noise, °/s (a MEMS gyro's full scale).
pub const MAX_RATE_DPS: f64 = 2000.0;

/// The largest accelerometer noise, mg (a MEMS accelerometer's full scale).
pub const MAX_ACCEL_MG: f64 = 16_000.0;

/// `|value| <= limit`.
fn within(field: &str, value: f64, limit: f64, unit: &'static str) -> Result<(), EventProblem> {
    if value.abs() <= limit {
        Ok(())
    } else {
        Err(EventProblem::OutOfRange {
            field: field.into(),
            value,
            limit,
            unit,
        })
    }
}

/// Finite torques within [`MAX_TORQUE_NM`] on each axis.
fn torque3(field: &str, v: Vec3) -> Result<(), EventProblem> {
    finite3(field, v)?;
    v.iter()
        .enumerate()
        .try_for_each(|(i, &x)| within(&format!("{field}[{i}]"), x, MAX_TORQUE_NM, "N·m"))
}

fn finite3(field: &str, v: Vec3) -> Result<(), EventProblem> {
    v.iter()
        .enumerate()
        .try_for_each(|(i, &x)| finite(&format!("{field}[{i}]"), x))
}

/// A PWM offset event's offsets: some, each motor 1–4 at most once, each finite.
fn validate_offsets(offsets: &[MotorOffset]) -> Result<(), EventProblem> {
    if offsets.is_empty() {
        return Err(EventProblem::Invalid {
            field: "offsets",
            reason: "is empty".into(),
        });
    }
    let mut seen = [false; 4];
    for o in offsets {
        motor_number(o.motor)?;
        finite("delta_pct", o.delta_pct)?;
        within("delta_pct", o.delta_pct, 100.0, "%")?;
        let slot = &mut seen[usize::from(o.motor - 1)];
        if *slot {
            return Err(EventProblem::DuplicateMotor { motor: o.motor });
        }
        *slot = true;
    }
    Ok(())
}

/// Turbulence: RMS torques ≥ 0 per axis, a positive correlation time.
fn validate_turbulence(
    rms_torque_body_nm: [f64; 3],
    correlation_time_s: f64,
) -> Result<(), EventProblem> {
    rms_torque_body_nm
        .iter()
        .enumerate()
        .try_for_each(|(i, &x)| {
            let field = format!("rms_torque_body_nm[{i}]");
            non_negative(&field, x)?;
            within(&field, x, MAX_TORQUE_NM, "N·m")
        })?;
    positive("correlation_time_s", correlation_time_s)
}

/// A motor loss is of motor 1–4, and leaves a fraction of its thrust in `[0, 1)`.
fn validate_loss(motor: u8, remaining_thrust_fraction: f64) -> Result<(), EventProblem> {
    motor_number(motor)?;
    non_negative("remaining_thrust_fraction", remaining_thrust_fraction)?;
    if remaining_thrust_fraction >= 1.0 {
        return Err(EventProblem::Invalid {
            field: "remaining_thrust_fraction",
            reason: format!("{remaining_thrust_fraction} is no loss; must be < 1"),
        });
    }
    Ok(())
}

/// A noise burst lasts a while and adds some noise: both deviations ≥ 0, not both 0.
fn validate_noise(
    duration_s: f64,
    gyro_std_dps: f64,
    accel_std_mg: f64,
) -> Result<(), EventProblem> {
    positive("duration_s", duration_s)?;
    non_negative("gyro_std_dps", gyro_std_dps)?;
    within("gyro_std_dps", gyro_std_dps, MAX_RATE_DPS, "°/s")?;
    non_negative("accel_std_mg", accel_std_mg)?;
    within("accel_std_mg", accel_std_mg, MAX_ACCEL_MG, "mg")?;
    if gyro_std_dps == 0.0 && accel_std_mg == 0.0 {
        return Err(EventProblem::Invalid {
            field: "gyro_std_dps",
            reason: "both gyro_std_dps and accel_std_mg are 0".into(),
        });
    }
    Ok(())
}

fn motor_number(motor: u8) -> Result<(), EventProblem> {
    if (1..=4).contains(&motor) {
        Ok(())
    } else {
        Err(EventProblem::MotorOutOfRange { motor })
    }
}

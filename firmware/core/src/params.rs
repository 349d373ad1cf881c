//! Checking the parameters a host sends before anything uses them.
//!
//! Every check returns the first parameter that is non-finite or out of range; a board answers
//! it with `Nack(InvalidParameter(id))` and keeps what it had. The ranges are wide (they only
//! reject what cannot be meant, or would overflow the board's arithmetic) and listed in
//! `firmware/README.md`.

use core::ops::RangeInclusive;

use protocol::{ClfParams, EstimatorConfig, ParamId, PidParams, SensorScale, VehicleParams};

use crate::Real;
use crate::clf::ClfGains;
use crate::pid::PidGains;
use crate::vec3::from_f32;

/// A parameter a board refuses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum ParamError {
    /// NaN or infinite.
    NonFinite(ParamId),
    /// Finite but outside the accepted range.
    OutOfRange(ParamId),
}

impl ParamError {
    /// The parameter, as a `Nack` names it.
    pub fn param(self) -> ParamId {
        match self {
            Self::NonFinite(p) | Self::OutOfRange(p) => p,
        }
    }
}

impl core::fmt::Display for ParamError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::NonFinite(p) => write!(f, "parameter {} is not finite", p.name()),
            Self::OutOfRange(p) => write!(f, "parameter {} is out of range", p.name()),
        }
    }
}

impl core::error::Error for ParamError {}

/// Accepted ranges (inclusive).
pub mod range {
    use core::ops::RangeInclusive;

    /// CLF α and β.
    pub const CLF_ALPHA_BETA: RangeInclusive<f32> = 1e-6..=1e3;
    /// CLF δ (0 allowed: ρ⁻¹ = ‖Ω‖ printed, 0 grouped).
    pub const CLF_DELTA: RangeInclusive<f32> = 0.0..=1e3;
    /// CLF Γ entries.
    pub const CLF_GAMMA: RangeInclusive<f32> = 1e-6..=1e4;
    /// Λ entries (0 turns adaptation off).
    pub const CLF_LAMBDA: RangeInclusive<f32> = 0.0..=1e4;
    /// Every PID gain.
    pub const PID_GAIN: RangeInclusive<f32> = 0.0..=1e3;
    /// Principal moments of inertia, kg·m².
    pub const INERTIA_KG_M2: RangeInclusive<f32> = 1e-7..=10.0;
    /// Mass, kg.
    pub const MASS_KG: RangeInclusive<f32> = 1e-3..=100.0;
    /// Arm length, m.
    pub const ARM_M: RangeInclusive<f32> = 1e-3..=10.0;
    /// κ1 (N/rpm²) and κ2 (N·m/rpm²); positive and small enough that 1/κ fits an f32.
    pub const KAPPA: RangeInclusive<f32> = 1e-20..=1e-2;
    /// Rotor speed limits, rpm (`rpm_min < rpm_max`).
    pub const RPM: RangeInclusive<f32> = 0.0..=1e6;
    /// PWM slope, % duty per rpm.
    pub const PWM_SLOPE: RangeInclusive<f32> = 1e-9..=1.0;
    /// PWM intercept, % duty.
    pub const PWM_INTERCEPT: RangeInclusive<f32> = 0.0..=100.0;
    /// Gyro full scale, °/s.
    pub const GYRO_DPS: RangeInclusive<u16> = 1..=8000;
    /// Accelerometer full scale, g.
    pub const ACCEL_G: RangeInclusive<u8> = 1..=64;
    /// Madgwick β, rad/s.
    pub const ESTIMATOR_GAIN: RangeInclusive<f32> = 0.0..=10.0;
    /// Failsafe timeout, ms.
    pub const FAILSAFE_MS: RangeInclusive<u16> = 1..=1000;
}

fn check(param: ParamId, values: &[f32], allowed: RangeInclusive<f32>) -> Result<(), ParamError> {
    for v in values {
        if !v.is_finite() {
            return Err(ParamError::NonFinite(param));
        }
        if !allowed.contains(v) {
            return Err(ParamError::OutOfRange(param));
        }
    }
    Ok(())
}

/// Check `p` and convert it; `rho` of the result is `p.rho`.
pub fn clf_gains<T: Real>(p: &ClfParams) -> Result<ClfGains<T>, ParamError> {
    check(ParamId::ClfAlpha, &[p.alpha], range::CLF_ALPHA_BETA)?;
    check(ParamId::ClfBeta, &[p.beta], range::CLF_ALPHA_BETA)?;
    check(ParamId::ClfDelta, &[p.delta], range::CLF_DELTA)?;
    check(ParamId::ClfGamma, &p.gamma, range::CLF_GAMMA)?;
    check(ParamId::ClfLambda, &p.lambda, range::CLF_LAMBDA)?;
    Ok(clf_gains_unchecked(p))
}

pub(crate) fn clf_gains_unchecked<T: Real>(p: &ClfParams) -> ClfGains<T> {
    ClfGains {
        alpha: T::from_f32(p.alpha),
        beta: T::from_f32(p.beta),
        delta: T::from_f32(p.delta),
        gamma: from_f32(p.gamma),
        lambda: from_f32(p.lambda),
        rho: p.rho.into(),
    }
}

/// Check `p` and convert it.
pub fn pid_gains<T: Real>(p: &PidParams) -> Result<PidGains<T>, ParamError> {
    check(ParamId::PidKp1, &p.kp1, range::PID_GAIN)?;
    check(ParamId::PidKi1, &p.ki1, range::PID_GAIN)?;
    check(ParamId::PidKd1, &p.kd1, range::PID_GAIN)?;
    check(ParamId::PidKp2, &p.kp2, range::PID_GAIN)?;
    check(ParamId::PidKi2, &p.ki2, range::PID_GAIN)?;
    Ok(pid_gains_unchecked(p))
}

pub(crate) fn pid_gains_unchecked<T: Real>(p: &PidParams) -> PidGains<T> {
    PidGains {
        kp1: from_f32(p.kp1),
        ki1: from_f32(p.ki1),
        kd1: from_f32(p.kd1),
        kp2: from_f32(p.kp2),
        ki2: from_f32(p.ki2),
    }
}

/// Check a vehicle description (what [`crate::Mixer::new`] and the CLF's J need).
pub fn check_vehicle(v: &VehicleParams) -> Result<(), ParamError> {
    check(ParamId::Inertia, &v.inertia_kg_m2, range::INERTIA_KG_M2)?;
    check(ParamId::Mass, &[v.mass_kg], range::MASS_KG)?;
    check(ParamId::Arm, &[v.arm_m], range::ARM_M)?;
    check(ParamId::Kappa1, &[v.kappa1], range::KAPPA)?;
    check(ParamId::Kappa2, &[v.kappa2], range::KAPPA)?;
    check(ParamId::RpmMin, &[v.rpm_min], range::RPM)?;
    check(ParamId::RpmMax, &[v.rpm_max], range::RPM)?;
    if v.rpm_max <= v.rpm_min {
        return Err(ParamError::OutOfRange(ParamId::RpmMax));
    }
    check(ParamId::PwmSlope, &[v.pwm_slope], range::PWM_SLOPE)?;
    check(
        ParamId::PwmIntercept,
        &[v.pwm_intercept],
        range::PWM_INTERCEPT,
    )?;
    Ok(())
}

/// Check an IMU full scale.
pub fn check_sensor_scale(s: &SensorScale) -> Result<(), ParamError> {
    if !range::GYRO_DPS.contains(&s.gyro_dps) {
        return Err(ParamError::OutOfRange(ParamId::GyroScale));
    }
    if !range::ACCEL_G.contains(&s.accel_g) {
        return Err(ParamError::OutOfRange(ParamId::AccelScale));
    }
    Ok(())
}

/// Check an estimator configuration (the gain is checked in truth mode too).
pub fn check_estimator(e: &EstimatorConfig) -> Result<(), ParamError> {
    check(ParamId::EstimatorGain, &[e.gain], range::ESTIMATOR_GAIN)
}

/// Check a failsafe timeout.
pub fn check_failsafe_ms(timeout_ms: u16) -> Result<(), ParamError> {
    if range::FAILSAFE_MS.contains(&timeout_ms) {
        Ok(())
    } else {
        Err(ParamError::OutOfRange(ParamId::FailsafeTimeout))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::defaults;

    #[test]
    fn defaults_pass() {
        clf_gains::<f32>(&defaults::clf()).unwrap();
        pid_gains::<f32>(&defaults::pid()).unwrap();
        check_vehicle(&defaults::vehicle()).unwrap();
        check_sensor_scale(&defaults::sensor_scale()).unwrap();
        check_estimator(&defaults::estimator()).unwrap();
        check_failsafe_ms(defaults::FAILSAFE_TIMEOUT_MS).unwrap();
    }

    #[test]
    fn each_clf_field_is_named_when_bad() {
        let d = defaults::clf();
        let cases: [(ClfParams, ParamError); 7] = [
            (
                ClfParams {
                    alpha: f32::NAN,
                    ..d
                },
                ParamError::NonFinite(ParamId::ClfAlpha),
            ),
            (
                ClfParams { alpha: 0.0, ..d },
                ParamError::OutOfRange(ParamId::ClfAlpha),
            ),
            (
                ClfParams { beta: -1.0, ..d },
                ParamError::OutOfRange(ParamId::ClfBeta),
            ),
            (
                ClfParams {
                    delta: f32::INFINITY,
                    ..d
                },
                ParamError::NonFinite(ParamId::ClfDelta),
            ),
            (
                ClfParams {
                    gamma: [30.0, 0.0, 50.0],
                    ..d
                },
                ParamError::OutOfRange(ParamId::ClfGamma),
            ),
            (
                ClfParams {
                    lambda: [0.5, 0.5, -0.1],
                    ..d
                },
                ParamError::OutOfRange(ParamId::ClfLambda),
            ),
            (
                ClfParams {
                    lambda: [f32::NAN; 3],
                    ..d
                },
                ParamError::NonFinite(ParamId::ClfLambda),
            ),
        ];
        for (p, want) in cases {
            assert_eq!(clf_gains::<f32>(&p), Err(want));
        }
        // Λ = 0 and δ = 0 are meaningful, not errors.
        clf_gains::<f32>(&ClfParams {
            lambda: [0.0; 3],
            delta: 0.0,
            ..d
        })
        .unwrap();
    }

    #[test]
    fn each_pid_field_is_named_when_bad() {
        let d = defaults::pid();
        let bad = [-1.0, 0.0, 0.0];
        let cases = [
            (PidParams { kp1: bad, ..d }, ParamId::PidKp1),
            (PidParams { ki1: bad, ..d }, ParamId::PidKi1),
            (PidParams { kd1: bad, ..d }, ParamId::PidKd1),
            (PidParams { kp2: bad, ..d }, ParamId::PidKp2),
            (PidParams { ki2: bad, ..d }, ParamId::PidKi2),
        ];
        for (p, id) in cases {
            assert_eq!(
                pid_gains::<f32>(&p).map(|_| ()).map_err(ParamError::param),
                Err(id)
            );
        }
    }

    #[test]
    fn each_vehicle_field_is_named_when_bad() {
        let d = defaults::vehicle();
        let cases = [
            (
                VehicleParams {
                    inertia_kg_m2: [1e-3, 0.0, 1e-3],
                    ..d
                },
                ParamId::Inertia,
            ),
            (
                VehicleParams {
                    mass_kg: f32::NAN,
                    ..d
                },
                ParamId::Mass,
            ),
            (VehicleParams { arm_m: 0.0, ..d }, ParamId::Arm),
            (VehicleParams { kappa1: 0.0, ..d }, ParamId::Kappa1),
            (
                VehicleParams {
                    kappa2: -1e-11,
                    ..d
                },
                ParamId::Kappa2,
            ),
            (VehicleParams { rpm_min: -1.0, ..d }, ParamId::RpmMin),
            (
                VehicleParams {
                    rpm_max: f32::INFINITY,
                    ..d
                },
                ParamId::RpmMax,
            ),
            (
                VehicleParams {
                    rpm_min: 5000.0,
                    rpm_max: 5000.0,
                    ..d
                },
                ParamId::RpmMax,
            ),
            (
                VehicleParams {
                    pwm_slope: 0.0,
                    ..d
                },
                ParamId::PwmSlope,
            ),
            (
                VehicleParams {
                    pwm_intercept: 101.0,
                    ..d
                },
                ParamId::PwmIntercept,
            ),
        ];
        for (v, id) in cases {
            assert_eq!(check_vehicle(&v).map_err(ParamError::param), Err(id));
        }
    }

    #[test]
    fn scale_estimator_and_failsafe_limits() {
        let s = defaults::sensor_scale();
        let bad_gyro = SensorScale { gyro_dps: 0, ..s };
        assert_eq!(
            check_sensor_scale(&bad_gyro).map_err(ParamError::param),
            Err(ParamId::GyroScale)
        );
        let bad_accel = SensorScale { accel_g: 0, ..s };
        assert_eq!(
            check_sensor_scale(&bad_accel).map_err(ParamError::param),
            Err(ParamId::AccelScale)
        );
        let e = EstimatorConfig {
            gain: f32::NAN,
            ..defaults::estimator()
        };
        assert_eq!(
            check_estimator(&e),
            Err(ParamError::NonFinite(ParamId::EstimatorGain))
        );
        assert!(check_failsafe_ms(0).is_err());
        assert!(check_failsafe_ms(1001).is_err());
        assert!(check_failsafe_ms(1000).is_ok());
    }
}

//! ESC pulse width → the rig's duty percent.
//!
//! The rig's PWM value is a duty: `Pw` (the PWM law's unit, `plant_model::PwmLaw`) is the duty in
//! percent, and the board drives its outputs at a fixed PWM frequency (`PWM_HZ` in
//! `firmware/stm32/src/pwm.rs`: 10 kHz, a period of 100 µs, so a duty of d % is a pulse of
//! d µs; `docs/hardware.md`). A pulse of `p` µs is therefore the duty
//!
//! ```text
//! Pw = 100 · p / period_us        (%)
//! ```
//!
//! with `period_us` the period of the PWM the rig will drive the ESC with:
//! [`RIG_PWM_PERIOD_US`] = 100 µs by default (Multishot, 5–25 µs), 2500 µs for a 400 Hz build
//! driving standard 1000–2000 µs ESC PWM, 20 000 µs for 50 Hz. A pulse longer than the period
//! is an error, not a duty above 100 %.
//!
//! When the stand drove the ESC with another protocol than the rig will (standard PWM on the
//! stand, Multishot on the rig), [`PulseRemap`] maps the stand's throttle range linearly onto
//! the rig's before the conversion: ESCs read throttle as the fraction of their pulse range.

use serde::{Deserialize, Serialize};

use crate::error::CalibrateError;

/// The rig's PWM period, µs: 10 kHz (`firmware/stm32/src/pwm.rs`).
pub const RIG_PWM_PERIOD_US: f64 = 100.0;

/// A linear map of the stand's pulse range onto the rig's.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PulseRemap {
    /// The stand's zero- and full-throttle pulses, µs, e.g. `[1000, 2000]`.
    pub stand_us: [f64; 2],
    /// The rig's, µs, e.g. `[5, 25]` for Multishot.
    pub rig_us: [f64; 2],
}

/// How a logged ESC pulse becomes the rig's duty.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DutyConvention {
    /// The period of the PWM the rig drives the ESC with, µs. Default [`RIG_PWM_PERIOD_US`].
    pub pwm_period_us: f64,
    /// Map the stand's pulse range onto the rig's first; `None` takes pulses as they are.
    pub remap: Option<PulseRemap>,
}

impl Default for DutyConvention {
    fn default() -> Self {
        Self {
            pwm_period_us: RIG_PWM_PERIOD_US,
            remap: None,
        }
    }
}

impl DutyConvention {
    /// Checks a positive period and non-empty ranges.
    pub fn validate(&self) -> Result<(), CalibrateError> {
        if !(self.pwm_period_us.is_finite() && self.pwm_period_us > 0.0) {
            return Err(CalibrateError::BadOption {
                option: "pwm_period_us",
                value: self.pwm_period_us.to_string(),
                problem: "must be a positive number of microseconds",
            });
        }
        if let Some(r) = self.remap {
            let ok = |[a, b]: [f64; 2]| a.is_finite() && b.is_finite() && b > a;
            if !ok(r.stand_us) || !ok(r.rig_us) {
                return Err(CalibrateError::BadOption {
                    option: "remap",
                    value: format!("{:?} → {:?}", r.stand_us, r.rig_us),
                    problem: "each range must be [low, high] µs with high > low",
                });
            }
        }
        Ok(())
    }

    /// The pulse the rig would send for the stand's `stand_us`, µs.
    pub fn rig_pulse_us(&self, stand_us: f64) -> f64 {
        match self.remap {
            None => stand_us,
            Some(PulseRemap {
                stand_us: [s0, s1],
                rig_us: [r0, r1],
            }) => r0 + (stand_us - s0) * (r1 - r0) / (s1 - s0),
        }
    }

    /// The rig's duty for the stand's `stand_us`, %.
    pub fn duty_pct(&self, stand_us: f64) -> f64 {
        100.0 * self.rig_pulse_us(stand_us) / self.pwm_period_us
    }
}

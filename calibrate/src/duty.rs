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
//! with `period_us` the period of the PWM the rig will drive the ESC with. The PWM law is
//! fitted in the log's own unit (the pulse in µs, `pulse = a·w + b`) and this map, a straight
//! line, carries it to the rig's duty: [`DutyMapping`] is that step, written out in the report
//! and the profile.
//!
//! The period is [`DutyConvention::pwm_period_us`] when given. Without it,
//! [`DutyConvention::resolve`] reads it off the log's pulses:
//!
//! - every pulse fits the rig's own period ([`RIG_PWM_PERIOD_US`], e.g. Multishot 5–25 µs):
//!   that period;
//! - every pulse is servo PWM ([`SERVO_PWM_US`], the 1000–2000 µs ESC signal of 50–490 Hz
//!   outputs): [`SERVO_PWM_PERIOD_US`], 400 Hz, the rate multirotor boards drive it at. The ESC
//!   reads the pulse's width, not its duty, so any servo rate flies the motor alike; the rate
//!   only fixes what a duty percent means, and the profile records it;
//! - anything else (OneShot125's 125–250 µs, say, or a mix): refused, asking for the period.
//!
//! When the stand drove the ESC with another protocol than the rig will (standard PWM on the
//! stand, Multishot on the rig), [`PulseRemap`] maps the stand's throttle range linearly onto
//! the rig's before the conversion: ESCs read throttle as the fraction of their pulse range.
//! With a remap and no period, the period is the rig's own.

use serde::{Deserialize, Serialize};

use crate::error::CalibrateError;
use crate::stand::Log;

/// The rig's PWM period, µs: 10 kHz (`firmware/stm32/src/pwm.rs`).
pub const RIG_PWM_PERIOD_US: f64 = 100.0;

/// Pulses taken as servo PWM, µs: the 1000–2000 µs throttle range with room for ESCs
/// calibrated a little wider.
pub const SERVO_PWM_US: [f64; 2] = [800.0, 2200.0];

/// The period servo-PWM pulses are taken at when none is given, µs: 400 Hz.
pub const SERVO_PWM_PERIOD_US: f64 = 2500.0;

/// A linear map of the stand's pulse range onto the rig's.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PulseRemap {
    /// The stand's zero- and full-throttle pulses, µs, e.g. `[1000, 2000]`.
    pub stand_us: [f64; 2],
    /// The rig's, µs, e.g. `[5, 25]` for Multishot.
    pub rig_us: [f64; 2],
}

/// How a logged ESC pulse becomes the rig's duty, as asked for.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DutyConvention {
    /// The period of the PWM the rig drives the ESC with, µs; `None` reads it off the log's
    /// pulses ([`DutyConvention::resolve`]).
    pub pwm_period_us: Option<f64>,
    /// Map the stand's pulse range onto the rig's first; `None` takes pulses as they are.
    pub remap: Option<PulseRemap>,
}

/// Where a [`DutyMapping`]'s period came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum PeriodBasis {
    /// Given (`pwm_period_us`, `--pwm-period-us`).
    Given,
    /// The rig's own period: every pulse fits it, or a remap onto the rig's pulses was given.
    RigDefault,
    /// The log's pulses are servo PWM: [`SERVO_PWM_PERIOD_US`].
    ServoPwmDefault,
}

impl PeriodBasis {
    /// Its name in the profile's `[provenance]`.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Given => "given",
            Self::RigDefault => "rig-default",
            Self::ServoPwmDefault => "servo-pwm-default",
        }
    }
}

/// The map from a logged pulse to the rig's duty that a calibration used.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct DutyMapping {
    /// The PWM period the duty refers to, µs.
    pub pwm_period_us: f64,
    /// The stand's pulse range mapped onto the rig's, if asked for.
    pub remap: Option<PulseRemap>,
    /// Why this period.
    pub basis: PeriodBasis,
    /// The shortest and longest non-zero pulse in the logs, µs.
    pub logged_us: [f64; 2],
}

impl DutyConvention {
    /// Checks a positive period and non-empty ranges.
    pub fn validate(&self) -> Result<(), CalibrateError> {
        if let Some(p) = self.pwm_period_us
            && !(p.is_finite() && p > 0.0)
        {
            return Err(CalibrateError::BadOption {
                option: "pwm_period_us",
                value: p.to_string(),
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

    /// The mapping for `logs`: the given period, or one read off their non-zero pulses (module
    /// docs); an error naming the period option when the pulses do not say which.
    pub fn resolve(&self, logs: &[Log]) -> Result<DutyMapping, CalibrateError> {
        self.validate()?;
        let pulses = logs.iter().flat_map(|l| {
            l.samples
                .iter()
                .filter(|s| s.esc_us > 0.0)
                .map(move |s| (s.esc_us, l, s.line))
        });
        let (lo, hi) = pulses
            .clone()
            .fold((f64::INFINITY, 0.0_f64), |(lo, hi), (p, ..)| {
                (lo.min(p), hi.max(p))
            });
        let logged_us = if lo <= hi { [lo, hi] } else { [0.0, 0.0] };
        let mapping = |pwm_period_us, basis| DutyMapping {
            pwm_period_us,
            remap: self.remap,
            basis,
            logged_us,
        };
        if let Some(p) = self.pwm_period_us {
            return Ok(mapping(p, PeriodBasis::Given));
        }
        let servo = |p: f64| (SERVO_PWM_US[0]..=SERVO_PWM_US[1]).contains(&p);
        if self.remap.is_some() || hi <= RIG_PWM_PERIOD_US {
            Ok(mapping(RIG_PWM_PERIOD_US, PeriodBasis::RigDefault))
        } else if servo(lo) && servo(hi) {
            Ok(mapping(SERVO_PWM_PERIOD_US, PeriodBasis::ServoPwmDefault))
        } else {
            // The first pulse that is neither: it fits neither the rig's period nor servo PWM,
            // or (a log of both) it is the first servo pulse after the rig's pulses.
            let rig_pulses = lo <= RIG_PWM_PERIOD_US;
            let (pulse_us, log, line) = pulses
                .clone()
                .find(|(p, ..)| *p > RIG_PWM_PERIOD_US && (rig_pulses || !servo(*p)))
                .unwrap_or((hi, &logs[0], 0));
            Err(CalibrateError::PwmPeriodNeeded {
                file: log.name.clone(),
                line,
                pulse_us,
                logged_us,
            })
        }
    }
}

impl DutyMapping {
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

    /// `(k, c)` with duty % = k · pulse µs + c: the map is a straight line.
    pub fn line(&self) -> (f64, f64) {
        let c = self.duty_pct(0.0);
        (self.duty_pct(1.0) - c, c)
    }

    /// The map in words, with the formula and why this period: for the report, the profile's
    /// comments and the command line.
    pub fn describe(&self) -> String {
        let (k, c) = self.line();
        let period = short(self.pwm_period_us);
        let hz = short(1e6 / self.pwm_period_us);
        let formula = match self.remap {
            None => format!("Pw = 100 · pulse / {period} µs = {} · pulse %", short(k)),
            Some(r) => format!(
                "the stand's {}–{} µs mapped onto the rig's {}–{} µs, then Pw = 100 · pulse / \
                 {period} µs: Pw = {} · pulse {} {} %",
                short(r.stand_us[0]),
                short(r.stand_us[1]),
                short(r.rig_us[0]),
                short(r.rig_us[1]),
                short(k),
                if c < 0.0 { "−" } else { "+" },
                short(c.abs())
            ),
        };
        let [lo, hi] = self.logged_us.map(short);
        let why = match self.basis {
            PeriodBasis::Given => format!("the PWM period was given ({period} µs, {hz} Hz)"),
            PeriodBasis::RigDefault if self.remap.is_some() => {
                format!("onto the rig's own {period} µs period ({hz} Hz)")
            }
            PeriodBasis::RigDefault => format!(
                "the logged pulses ({lo}–{hi} µs) fit the rig's own {period} µs period ({hz} Hz)"
            ),
            PeriodBasis::ServoPwmDefault => format!(
                "the logged pulses ({lo}–{hi} µs) are servo PWM and no period was given, so the \
                 rig is taken to drive this ESC at {hz} Hz ({period} µs); give --pwm-period-us \
                 for another rate (20000 for 50 Hz), or --remap {lo},{hi},5,25 for the board's \
                 own 10 kHz Multishot output"
            ),
        };
        format!("{formula}, the pulse as logged; {why}")
    }
}

/// `x` to six significant digits, without trailing zeros: 0.04, 2500, 490.196.
fn short(x: f64) -> String {
    if x == 0.0 || !x.is_finite() {
        return x.to_string();
    }
    let decimals = (5 - x.abs().log10().floor() as i32).clamp(0, 15) as usize;
    let s = format!("{x:.decimals$}");
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_owned()
    } else {
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_are_written_short() {
        assert_eq!(short(0.04), "0.04");
        assert_eq!(short(0.020_000_000_000_000_18), "0.02");
        assert_eq!(short(2500.0), "2500");
        assert_eq!(short(1e6 / 2040.0), "490.196");
        assert_eq!(short(-15.000_000_000_01), "-15");
        assert_eq!(short(0.0), "0");
    }
}

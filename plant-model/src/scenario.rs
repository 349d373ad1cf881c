//! A trial's scenario: initial state, onset, length and the schedule of events; the presets.

use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::events::{Event, EventProblem, MotorOffset, overlap};
use crate::math::{Q_HOVER, Quat, Vec3, norm3, quat_from_axis_angle, quat_norm, scale3};
use crate::sensors::{rng_stream, streams};

/// The names [`Scenario::preset`] knows.
pub const PRESETS: &[&str] = &[
    "paper-exp1",
    "paper-exp2",
    "const-torque",
    "random-attitude",
];

/// Every preset hovers this long before the onset.
pub const PRESET_ONSET_S: f64 = 0.5;
/// Every preset ends this long after the onset.
pub const PRESET_AFTER_ONSET_S: f64 = 3.0;

/// Where the vehicle starts.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub enum InitialAttitude {
    /// A given unit quaternion, scalar first.
    #[cfg_attr(feature = "openapi", schema(value_type = [f64; 4]))]
    Quaternion(Quat),
    /// Drawn from the trial seed: a rotation of up to `max_angle_deg` (uniform) about a uniformly
    /// random axis, in the `r0 ≤ 0` hemisphere.
    Random {
        /// Largest rotation from hover (degrees), in (0, 180].
        max_angle_deg: f64,
    },
}

impl InitialAttitude {
    /// The quaternion this resolves to for `seed`.
    pub fn resolve(&self, seed: u64) -> Quat {
        match *self {
            Self::Quaternion(q) => q,
            Self::Random { max_angle_deg } => random_attitude(seed, max_angle_deg),
        }
    }
}

/// The random initial attitude of `seed`: deterministic, at most `max_angle_deg` from hover,
/// `r0 ≤ 0`. Uses its own RNG stream, so it does not depend on the sensor or turbulence draws.
pub fn random_attitude(seed: u64, max_angle_deg: f64) -> Quat {
    let mut rng = rng_stream(seed, streams::INITIAL_ATTITUDE);
    let axis = loop {
        let v: Vec3 = std::array::from_fn(|_| StandardNormal.sample(&mut rng));
        let n = norm3(v);
        // A Gaussian vector is isotropic, so its direction is uniform on the sphere.
        if n > 1e-6 {
            break scale3(v, 1.0 / n);
        }
    };
    let angle_rad = max_angle_deg.to_radians() * rng.random::<f64>();
    quat_from_axis_angle(axis, angle_rad)
}

/// The longest schedule name, in characters.
pub const MAX_NAME_CHARS: usize = 128;

/// The largest initial body rate on any axis, rad/s (2000 °/s).
pub const MAX_INITIAL_OMEGA_RAD_S: f64 = 34.9;

/// A trial scenario. Times are seconds from the trial start.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Name for logs and the catalog.
    pub name: String,
    /// When the disturbance starts; metrics are taken from here to the end.
    #[serde(alias = "onset_secs")]
    pub onset_s: f64,
    /// Whole trial length, onset included.
    #[serde(alias = "duration_secs")]
    pub duration_s: f64,
    /// Until this time the vehicle is clamped at its initial attitude with zero rate (the board
    /// and its estimator run; nothing moves). 0 = free from the start.
    #[serde(default)]
    #[serde(alias = "hold_until_secs")]
    pub hold_until_s: f64,
    /// Initial attitude.
    #[serde(default = "hover_attitude")]
    pub initial_attitude: InitialAttitude,
    /// Initial body rate (rad/s).
    #[serde(default)]
    #[cfg_attr(feature = "openapi", schema(value_type = [f64; 3]))]
    pub initial_omega_rad_s: Vec3,
    /// The schedule.
    #[serde(default)]
    pub events: Vec<Event>,
}

fn hover_attitude() -> InitialAttitude {
    InitialAttitude::Quaternion(Q_HOVER)
}

impl Default for Scenario {
    /// Hover for the preset length with nothing happening.
    fn default() -> Self {
        Self {
            name: "hover".into(),
            onset_s: PRESET_ONSET_S,
            duration_s: PRESET_ONSET_S + PRESET_AFTER_ONSET_S,
            hold_until_s: 0.0,
            initial_attitude: hover_attitude(),
            initial_omega_rad_s: [0.0; 3],
            events: Vec::new(),
        }
    }
}

/// A scenario or schedule that is refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ScheduleError {
    /// One event is malformed; `number` is 1-based, in schedule order.
    #[error("event {number} ({kind}): {problem}")]
    Event {
        /// 1-based position in the schedule.
        number: usize,
        /// The event's `kind`.
        kind: &'static str,
        /// What is wrong.
        problem: EventProblem,
    },
    /// A scenario field outside the events.
    #[error("scenario.{field}: {reason}")]
    Scenario {
        /// Field name.
        field: &'static str,
        /// What is wrong.
        reason: String,
    },
}

/// A preset name that does not exist.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown scenario preset {name:?}; known presets: {}", PRESETS.join(", "))]
pub struct UnknownPreset {
    /// The name asked for.
    pub name: String,
}

impl Scenario {
    /// One of [`PRESETS`]: hover 0.5 s, onset, 3 s more.
    ///
    /// - `paper-exp1`: +0.4 % duty on motor 4 and −0.4 % on motor 2 for 100 ms at the onset,
    ///   nothing for 100 ms, the same again for 100 ms (the paper's Experiment 1).
    /// - `paper-exp2`: ±0.5 % for 100 ms at the onset (Experiment 2).
    /// - `const-torque`: 2e-3 N·m about roll for 2 s from the onset.
    /// - `random-attitude`: no disturbance; the vehicle is held at a seed-drawn attitude (up to
    ///   30° about a random axis) until the onset, then released.
    pub fn preset(name: &str) -> Result<Self, UnknownPreset> {
        let onset = PRESET_ONSET_S;
        let pair = |start_s: f64, delta: f64| Event::PwmOffset {
            start_s,
            duration_s: 0.1,
            offsets: vec![
                MotorOffset {
                    motor: 4,
                    delta_pct: delta,
                },
                MotorOffset {
                    motor: 2,
                    delta_pct: -delta,
                },
            ],
        };
        let (events, initial_attitude, hold_until_s) = match name {
            "paper-exp1" => (
                vec![pair(onset, 0.4), pair(onset + 0.2, 0.4)],
                hover_attitude(),
                0.0,
            ),
            "paper-exp2" => (vec![pair(onset, 0.5)], hover_attitude(), 0.0),
            "const-torque" => (
                vec![Event::TorqueConstant {
                    start_s: onset,
                    duration_s: Some(2.0),
                    torque_body_nm: [2e-3, 0.0, 0.0],
                }],
                hover_attitude(),
                0.0,
            ),
            "random-attitude" => (
                Vec::new(),
                InitialAttitude::Random {
                    max_angle_deg: 30.0,
                },
                onset,
            ),
            _ => {
                return Err(UnknownPreset {
                    name: name.to_owned(),
                });
            }
        };
        Ok(Self {
            name: name.to_owned(),
            onset_s: onset,
            duration_s: onset + PRESET_AFTER_ONSET_S,
            hold_until_s,
            initial_attitude,
            initial_omega_rad_s: [0.0; 3],
            events,
        })
    }

    /// Parses and validates a scenario from TOML.
    pub fn from_toml_str(text: &str) -> Result<Self, crate::ConfigError> {
        let scenario: Self = toml::from_str(text).map_err(|e| crate::ConfigError::toml(&e))?;
        scenario.validate()?;
        Ok(scenario)
    }

    /// The initial attitude for `seed` (only `random` attitudes depend on it).
    pub fn initial_attitude_for_seed(&self, seed: u64) -> Quat {
        self.initial_attitude.resolve(seed)
    }

    /// The name's length and the initial rates' size: what no bench trial exceeds.
    fn check_bounds(&self) -> Result<(), ScheduleError> {
        let bad =
            |field: &'static str, reason: String| Err(ScheduleError::Scenario { field, reason });
        let chars = self.name.chars().count();
        if chars > MAX_NAME_CHARS {
            return bad(
                "name",
                format!("is {chars} characters; a schedule's name has at most {MAX_NAME_CHARS}"),
            );
        }
        if self
            .initial_omega_rad_s
            .iter()
            .any(|w| w.abs() > MAX_INITIAL_OMEGA_RAD_S)
        {
            return bad(
                "initial_omega_rad_s",
                format!(
                    "{:?} is beyond ±{MAX_INITIAL_OMEGA_RAD_S} rad/s (2000 °/s, a gyro's full scale)",
                    self.initial_omega_rad_s
                ),
            );
        }
        Ok(())
    }

    /// Checks times, the initial state and every event, and that no two events overlap where
    /// they may not. The error names the first bad event by number and kind.
    pub fn validate(&self) -> Result<(), ScheduleError> {
        let bad =
            |field: &'static str, reason: String| Err(ScheduleError::Scenario { field, reason });
        self.check_bounds()?;
        if !(self.onset_s.is_finite() && self.onset_s >= 0.0) {
            return bad(
                "onset_s",
                format!("{} must be finite and >= 0", self.onset_s),
            );
        }
        if !(self.duration_s.is_finite() && self.duration_s > self.onset_s) {
            return bad(
                "duration_s",
                format!(
                    "{} must be finite and exceed onset_s = {}",
                    self.duration_s, self.onset_s
                ),
            );
        }
        if !(self.hold_until_s.is_finite() && (0.0..=self.duration_s).contains(&self.hold_until_s))
        {
            return bad(
                "hold_until_s",
                format!("{} must be in [0, duration_s]", self.hold_until_s),
            );
        }
        match self.initial_attitude {
            InitialAttitude::Quaternion(q) => {
                let n = quat_norm(q);
                if !(n.is_finite() && (n - 1.0).abs() <= 1e-6) {
                    return bad(
                        "initial_attitude",
                        format!("{q:?} is not a unit quaternion (norm {n})"),
                    );
                }
            }
            InitialAttitude::Random { max_angle_deg } => {
                if !(max_angle_deg > 0.0 && max_angle_deg <= 180.0) {
                    return bad(
                        "initial_attitude",
                        format!("max_angle_deg = {max_angle_deg} not in (0, 180]"),
                    );
                }
            }
        }
        if !self.initial_omega_rad_s.iter().all(|w| w.is_finite()) {
            return bad(
                "initial_omega_rad_s",
                format!("{:?} is not finite", self.initial_omega_rad_s),
            );
        }

        for (i, event) in self.events.iter().enumerate() {
            let named = |problem| ScheduleError::Event {
                number: i + 1,
                kind: event.kind(),
                problem,
            };
            event.validate(self.duration_s).map_err(named)?;
            if let Some(problem) = overlap(&self.events, i) {
                return Err(named(problem));
            }
        }
        Ok(())
    }
}

//! Configuration errors. Every variant names the offending field.

use crate::scenario::ScheduleError;

/// A configuration value that the plant refuses, with the field it came from.
///
/// `field` is a dotted path (`vehicle.inertia_diag_kg_m2[1]`, `motors.rpm_max`) so the user can
/// find it in the TOML file.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ConfigError {
    /// A NaN or infinity.
    #[error("{field}: {value} is not a finite number")]
    NotFinite {
        /// Dotted path of the field.
        field: String,
        /// The value found.
        value: f64,
    },
    /// Zero or negative where only positive values make sense.
    #[error("{field}: must be > 0, got {value}")]
    NotPositive {
        /// Dotted path of the field.
        field: String,
        /// The value found.
        value: f64,
    },
    /// Negative where zero is allowed.
    #[error("{field}: must be >= 0, got {value}")]
    Negative {
        /// Dotted path of the field.
        field: String,
        /// The value found.
        value: f64,
    },
    /// Any other inconsistency, explained.
    #[error("{field}: {reason}")]
    Invalid {
        /// Dotted path of the field.
        field: String,
        /// What is wrong with it.
        reason: String,
    },
    /// The text is not valid TOML or does not match the schema (unknown or mistyped field).
    #[error("TOML: {message}")]
    Toml {
        /// The parser's message, which names line and field.
        message: String,
    },
    /// The scenario or its disturbance schedule is malformed.
    #[error(transparent)]
    Schedule(#[from] ScheduleError),
}

impl ConfigError {
    /// The same error with `prefix.` put in front of the field path.
    #[must_use]
    pub fn prefixed(self, prefix: &str) -> Self {
        let join = |field: String| format!("{prefix}.{field}");
        match self {
            Self::NotFinite { field, value } => Self::NotFinite {
                field: join(field),
                value,
            },
            Self::NotPositive { field, value } => Self::NotPositive {
                field: join(field),
                value,
            },
            Self::Negative { field, value } => Self::Negative {
                field: join(field),
                value,
            },
            Self::Invalid { field, reason } => Self::Invalid {
                field: join(field),
                reason,
            },
            other @ (Self::Toml { .. } | Self::Schedule(_)) => other,
        }
    }

    pub(crate) fn toml(err: &toml::de::Error) -> Self {
        Self::Toml {
            message: err.to_string(),
        }
    }
}

pub(crate) fn finite(field: &str, value: f64) -> Result<f64, ConfigError> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(ConfigError::NotFinite {
            field: field.to_owned(),
            value,
        })
    }
}

pub(crate) fn positive(field: &str, value: f64) -> Result<f64, ConfigError> {
    finite(field, value)?;
    if value > 0.0 {
        Ok(value)
    } else {
        Err(ConfigError::NotPositive {
            field: field.to_owned(),
            value,
        })
    }
}

pub(crate) fn non_negative(field: &str, value: f64) -> Result<f64, ConfigError> {
    finite(field, value)?;
    if value >= 0.0 {
        Ok(value)
    } else {
        Err(ConfigError::Negative {
            field: field.to_owned(),
            value,
        })
    }
}

/// Applies `check` to each element, naming it `field[i]`.
pub(crate) fn each<const N: usize>(
    field: &str,
    values: [f64; N],
    check: fn(&str, f64) -> Result<f64, ConfigError>,
) -> Result<(), ConfigError> {
    for (i, v) in values.into_iter().enumerate() {
        check(&format!("{field}[{i}]"), v)?;
    }
    Ok(())
}

//! The closed choices of a trial's configuration, each written once: its serde form (TOML,
//! the API's JSON), its clap form (`rig-server trial --sensors …`), its default and the page's
//! options (`GET /api/presets` lists [`Choice::ALL`] and each one's `Default`) all come from the
//! one definition here. A value outside the choice is refused by serde and clap naming the
//! field and the values allowed.

use serde::{Deserialize, Serialize};

/// A closed choice of the configuration.
pub trait Choice: Sized + Copy + PartialEq + 'static {
    /// Every value, in the order the page offers them.
    const ALL: &'static [Self];
    /// Its name in TOML, JSON and on the command line.
    fn name(self) -> &'static str;
    /// The names of [`Choice::ALL`].
    fn names() -> Vec<&'static str> {
        Self::ALL.iter().map(|c| c.name()).collect()
    }
}

macro_rules! choice {
    ($(#[$m:meta])* $name:ident, default $default:ident,
     { $($(#[$vm:meta])* $v:ident = $s:literal),+ $(,)? }) => {
        choice!($(#[$m])* $name, { $($(#[$vm])* $v = $s),+ });

        /// Where the configuration leaves it unset.
        impl Default for $name {
            fn default() -> Self {
                Self::$default
            }
        }
    };
    ($(#[$m:meta])* $name:ident, { $($(#[$vm:meta])* $v:ident = $s:literal),+ $(,)? }) => {
        $(#[$m])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum,
                 utoipa::ToSchema)]
        pub enum $name {
            $($(#[$vm])* #[serde(rename = $s)] #[value(name = $s)] $v),+
        }

        impl Choice for $name {
            const ALL: &'static [Self] = &[$(Self::$v),+];
            fn name(self) -> &'static str {
                match self { $(Self::$v => $s),+ }
            }
        }

        impl std::str::FromStr for $name {
            type Err = String;
            /// Its value by name; an error names the values allowed.
            fn from_str(s: &str) -> Result<Self, String> {
                Self::ALL.iter().copied().find(|c| c.name() == s).ok_or_else(|| {
                    format!("{s:?} is not one of {}", Self::names().join(", "))
                })
            }
        }

        impl std::fmt::Display for $name {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str(self.name())
            }
        }
    };
}

choice!(
    /// The sensors' model.
    Sensors, default Ideal, {
        /// No noise, no bias.
        Ideal = "ideal",
        /// Datasheet noise and bias.
        Realistic = "realistic",
    }
);

choice!(
    /// The actuators' model.
    Actuators, default Realistic, {
        /// PWM → ESC → rotors.
        Realistic = "realistic",
        /// The commanded torque applied directly.
        Ideal = "ideal",
    }
);

choice!(
    /// The board's attitude estimate.
    Estimator, default Madgwick, {
        /// Madgwick's filter on the IMU frames.
        Madgwick = "madgwick",
        /// The true state.
        Truth = "truth",
    }
);

choice!(
    /// How the rig paces periods (unset: the board's default).
    Timing, {
        /// Wait for every reply; simulated time is exact.
        Lockstep = "lockstep",
        /// Absolute deadlines on the wall clock; a late reply is a miss.
        RealTime = "realtime",
    }
);

choice!(
    /// The CLF's ρ⁻¹ form.
    Rho, default Printed, {
        /// As printed in the paper.
        Printed = "printed",
        /// Grouped.
        Grouped = "grouped",
    }
);

#[cfg(test)]
mod tests {
    use super::*;

    fn round_trips<C: Choice + Serialize + for<'de> Deserialize<'de> + clap::ValueEnum>() {
        for c in C::ALL {
            let json = serde_json::to_string(c).unwrap_or_default();
            assert_eq!(json, format!("\"{}\"", c.name()));
            let back: C = serde_json::from_str(&json).unwrap_or_else(|e| panic!("{json}: {e}"));
            assert!(back == *c);
            let parsed = C::from_str(c.name(), false).unwrap_or_else(|e| panic!("{e}"));
            assert!(parsed == *c, "clap reads {}", c.name());
        }
        assert!(serde_json::from_str::<C>("\"bogus\"").is_err());
    }

    #[test]
    fn each_choice_reads_back_its_own_name_in_serde_and_clap_and_refuses_others() {
        round_trips::<Sensors>();
        round_trips::<Actuators>();
        round_trips::<Estimator>();
        round_trips::<Timing>();
        round_trips::<Rho>();
    }
}

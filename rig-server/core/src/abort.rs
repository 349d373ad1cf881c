//! Why a trial ended early: a stable code that programs match on (the catalog, the API, the
//! page, the board panel) and a message for people. Nothing matches on the message.

use serde::{Deserialize, Serialize};

/// The class of an abort. Serialised as its snake-case name, which is stable: the catalog
/// stores it and API clients match on it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum AbortCode {
    /// The operator's emergency stop (pressed during the trial, or latched before it).
    EmergencyStop,
    /// The operator stopped the trial, or cancelled it before it started.
    OperatorStop,
    /// The rig was shutting down (SIGTERM, Ctrl-C).
    Shutdown,
    /// The board could not be opened (no such port, QEMU would not start, not allowed).
    BoardOpen,
    /// No greeting from the board, or one in another protocol version.
    Handshake,
    /// The board does not offer the controller the trial asks for.
    ControllerNotOffered,
    /// The board refused, or did not acknowledge, its configuration.
    Configure,
    /// The board refused to arm, or did not acknowledge the arm command.
    Arm,
    /// The byte link failed mid-trial (port vanished, connection closed).
    LinkLost,
    /// The board stopped answering; its own failsafe is what disarms it.
    BoardSilent,
    /// The plant could not be built from the configuration.
    Plant,
    /// The trial's archive could not be written.
    Archive,
    /// Not enough free disk, or over a limit the operator set.
    Resources,
    /// The stored configuration no longer passes the checks (a queue from an older rig).
    Config,
    /// rig-server stopped while the trial was running (found when it started again).
    Interrupted,
    /// The trial's thread panicked; the board was told to disarm.
    Panic,
    /// A fleet worker stopped renewing its claim on the trial (killed, powered off, cut off
    /// from the catalog); the trial is flown again by another.
    LeaseLost,
}

impl AbortCode {
    /// Every code.
    pub const ALL: [AbortCode; 17] = [
        Self::EmergencyStop,
        Self::OperatorStop,
        Self::Shutdown,
        Self::BoardOpen,
        Self::Handshake,
        Self::ControllerNotOffered,
        Self::Configure,
        Self::Arm,
        Self::LinkLost,
        Self::BoardSilent,
        Self::Plant,
        Self::Archive,
        Self::Resources,
        Self::Config,
        Self::Interrupted,
        Self::Panic,
        Self::LeaseLost,
    ];

    /// The stable name (the catalog's column value and the API's).
    pub const fn name(self) -> &'static str {
        match self {
            Self::EmergencyStop => "emergency_stop",
            Self::OperatorStop => "operator_stop",
            Self::Shutdown => "shutdown",
            Self::BoardOpen => "board_open",
            Self::Handshake => "handshake",
            Self::ControllerNotOffered => "controller_not_offered",
            Self::Configure => "configure",
            Self::Arm => "arm",
            Self::LinkLost => "link_lost",
            Self::BoardSilent => "board_silent",
            Self::Plant => "plant",
            Self::Archive => "archive",
            Self::Resources => "resources",
            Self::Config => "config",
            Self::Interrupted => "interrupted",
            Self::Panic => "panic",
            Self::LeaseLost => "lease_lost",
        }
    }

    /// Inverse of [`AbortCode::name`].
    pub fn from_name(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|c| c.name() == s)
    }

    /// Whether the rig lost the board: the board panel shows the link as lost.
    pub const fn loses_the_link(self) -> bool {
        matches!(self, Self::BoardOpen | Self::LinkLost | Self::BoardSilent)
    }
}

impl std::fmt::Display for AbortCode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// An abort: its code and what a person reads.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Abort {
    /// The class.
    pub code: AbortCode,
    /// What happened, for people.
    pub message: String,
}

impl Abort {
    /// An abort of class `code`.
    pub fn new(code: AbortCode, message: impl Into<String>) -> Self {
        Self {
            code,
            message: message.into(),
        }
    }
}

impl std::fmt::Display for Abort {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} ({})", self.message, self.code)
    }
}

/// What a caught panic said, if it said it as text.
pub fn panic_message(panic: &(dyn std::any::Any + Send)) -> String {
    panic
        .downcast_ref::<&str>()
        .map(|s| (*s).to_string())
        .or_else(|| panic.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "a panic without a message".into())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_code_has_a_distinct_name_that_round_trips_through_json() {
        let mut names: Vec<&str> = AbortCode::ALL.iter().map(|c| c.name()).collect();
        names.sort_unstable();
        names.dedup();
        assert_eq!(names.len(), AbortCode::ALL.len());
        for c in AbortCode::ALL {
            assert_eq!(AbortCode::from_name(c.name()), Some(c));
            let json = serde_json::to_string(&c).unwrap();
            assert_eq!(json, format!("\"{}\"", c.name()));
            assert_eq!(serde_json::from_str::<AbortCode>(&json).unwrap(), c);
        }
        assert_eq!(AbortCode::from_name("link lost"), None);
    }
}

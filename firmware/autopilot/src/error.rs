//! The Betaflight and ArduPilot bridges' errors: an operating-system call that failed and what
//! the bridge was doing, or the bridge's own account of what is wrong (SITL exited, never ready
//! to arm, refused a CLI line, stopped answering).

use std::io;

/// A failure of a stack's bridge.
#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    /// A system call failed while the bridge was `doing` this.
    #[error("{doing}: {cause}")]
    Io {
        /// What the bridge was doing.
        doing: String,
        /// What the system said.
        cause: io::Error,
    },
    /// The bridge's own account.
    #[error("{0}")]
    Failed(String),
}

/// The bridge's results.
pub type Result<T, E = BridgeError> = std::result::Result<T, E>;

/// Say what the bridge was doing when a call failed.
pub(crate) trait Context<T> {
    /// With this context.
    fn context(self, doing: &str) -> Result<T>;
    /// With the context `doing()` gives (built only on failure).
    fn with_context(self, doing: impl FnOnce() -> String) -> Result<T>;
}

impl<T, E: Into<io::Error>> Context<T> for std::result::Result<T, E> {
    fn context(self, doing: &str) -> Result<T> {
        self.with_context(|| doing.to_string())
    }
    fn with_context(self, doing: impl FnOnce() -> String) -> Result<T> {
        self.map_err(|e| BridgeError::Io {
            doing: doing(),
            cause: e.into(),
        })
    }
}

/// Return early with [`BridgeError::Failed`] and a formatted message.
macro_rules! bail {
    ($($arg:tt)*) => {
        return Err($crate::error::BridgeError::Failed(format!($($arg)*)))
    };
}

/// [`bail!`] unless the condition holds.
macro_rules! ensure {
    ($cond:expr, $($arg:tt)*) => {
        if !$cond {
            bail!($($arg)*);
        }
    };
}

pub(crate) use {bail, ensure};

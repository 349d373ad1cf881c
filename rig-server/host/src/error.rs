//! What can go wrong on the host side of a trial, typed: a board that cannot be started or
//! spoken to, QEMU and its monitor, the trial's archive. Each error prints as the chain of what
//! the rig was doing, outermost first (`starting the QEMU board with fw.elf: QMP socket: …`).

use std::fmt;
use std::io;

use rig_core::session::SessionError;

/// A host-side failure.
#[derive(Debug, thiserror::Error)]
pub enum HostError {
    /// The rig's own account of what is wrong (a missing image, QEMU's exit, a closed pipe).
    #[error("{0}")]
    Failed(String),
    /// An operating-system call failed while `doing` (empty: no context yet).
    #[error("{}", Chain(.doing, .source))]
    Io {
        /// What the rig was doing.
        doing: String,
        /// The error.
        source: io::Error,
    },
    /// The board answered a command with a refusal, or not at all.
    #[error("{}", Chain(.doing, .source))]
    Session {
        /// What the rig was doing.
        doing: String,
        /// The session's error.
        source: SessionError,
    },
    /// A JSON value the rig writes or QEMU's monitor sent.
    #[error("{}", Chain(.doing, .source))]
    Json {
        /// What the rig was doing.
        doing: String,
        /// The error.
        source: serde_json::Error,
    },
    /// The trial's archive.
    #[error("{0}")]
    Archive(#[from] hilrig_archive::ArchiveError),
    /// `source` happened while the rig was `doing` this.
    #[error("{doing}: {source}")]
    While {
        /// What the rig was doing.
        doing: String,
        /// What went wrong inside it.
        source: Box<HostError>,
    },
}

/// `doing: source`, or `source` alone when there is no context.
struct Chain<'a, E>(&'a String, &'a E);

impl<E: fmt::Display> fmt::Display for Chain<'_, E> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.0.is_empty() {
            write!(f, "{}", self.1)
        } else {
            write!(f, "{}: {}", self.0, self.1)
        }
    }
}

impl From<io::Error> for HostError {
    fn from(source: io::Error) -> Self {
        Self::Io {
            doing: String::new(),
            source,
        }
    }
}

impl From<SessionError> for HostError {
    fn from(source: SessionError) -> Self {
        Self::Session {
            doing: String::new(),
            source,
        }
    }
}

impl From<serde_json::Error> for HostError {
    fn from(source: serde_json::Error) -> Self {
        Self::Json {
            doing: String::new(),
            source,
        }
    }
}

impl From<std::num::ParseIntError> for HostError {
    fn from(e: std::num::ParseIntError) -> Self {
        Self::Failed(e.to_string())
    }
}

impl HostError {
    /// This error, as what went wrong while `doing`.
    pub fn while_doing(self, doing: impl Into<String>) -> Self {
        let doing = doing.into();
        match self {
            Self::Io { doing: d, source } if d.is_empty() => Self::Io { doing, source },
            Self::Session { doing: d, source } if d.is_empty() => Self::Session { doing, source },
            Self::Json { doing: d, source } if d.is_empty() => Self::Json { doing, source },
            other => Self::While {
                doing,
                source: Box::new(other),
            },
        }
    }
}

/// The host side's results.
pub type Result<T, E = HostError> = std::result::Result<T, E>;

/// Context on a result, as the rig says what it was doing when it failed.
pub trait Doing<T> {
    /// Fail with `doing` as the context.
    fn doing(self, doing: &str) -> Result<T>;
    /// Fail with the context `doing()` gives (built only on failure).
    fn doing_with(self, doing: impl FnOnce() -> String) -> Result<T>;
}

impl<T, E: Into<HostError>> Doing<T> for std::result::Result<T, E> {
    fn doing(self, doing: &str) -> Result<T> {
        self.map_err(|e| e.into().while_doing(doing))
    }
    fn doing_with(self, doing: impl FnOnce() -> String) -> Result<T> {
        self.map_err(|e| e.into().while_doing(doing()))
    }
}

/// Return early with [`HostError::Failed`] and a formatted message.
macro_rules! fail {
    ($($arg:tt)*) => {
        return Err($crate::error::HostError::Failed(format!($($arg)*)))
    };
}
pub(crate) use fail;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_chain_reads_outermost_first_and_keeps_each_kind() {
        let e: std::io::Result<()> = Err(io::Error::new(io::ErrorKind::NotFound, "no such file"));
        let e = e.doing("opening the log").unwrap_err();
        assert_eq!(e.to_string(), "opening the log: no such file");
        assert!(matches!(e, HostError::Io { .. }));
        let outer = Err::<(), _>(e).doing("starting the board").unwrap_err();
        assert_eq!(
            outer.to_string(),
            "starting the board: opening the log: no such file"
        );
        assert!(matches!(outer, HostError::While { .. }));
    }
}

//! The virtual board's one error: an operating-system call that failed, and what the board was
//! doing when it did (`opening a pseudo-terminal: …`).

use std::io;

/// What the board was doing, and what the system said.
#[derive(Debug, thiserror::Error)]
#[error("{doing}: {cause}")]
pub struct BoardError {
    /// What the board was doing.
    pub doing: String,
    /// What the system said.
    pub cause: io::Error,
}

/// The board's results.
pub type Result<T, E = BoardError> = std::result::Result<T, E>;

/// Say what the board was doing when a call failed.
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
        self.map_err(|e| BoardError {
            doing: doing(),
            cause: e.into(),
        })
    }
}

// A failure inside a step becomes the cause of the step around it
// (`opening a pseudo-terminal: grantpt: …`).
impl From<BoardError> for io::Error {
    fn from(e: BoardError) -> Self {
        io::Error::other(e)
    }
}

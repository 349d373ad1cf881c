//! Progress bars and log lines on one terminal: every bar lives in one [`indicatif::MultiProgress`]
//! on standard error, and the log writer ([`LogWriter`], handed to `tracing_subscriber`) hides the
//! bars while it writes a line, so a warning in the middle of a batch never tears its bar. On a
//! standard error that is not a terminal the bars draw nothing and lines go straight through.

use std::io::Write;
use std::sync::LazyLock;

use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget};

static BARS: LazyLock<MultiProgress> =
    LazyLock::new(|| MultiProgress::with_draw_target(ProgressDrawTarget::stderr()));

/// A bar of `len` steps drawn with the others, above the log.
pub fn bar(len: u64) -> ProgressBar {
    BARS.add(ProgressBar::new(len))
}

/// Standard error behind the bars, for `tracing_subscriber::fmt().with_writer(LogWriter)`.
#[derive(Debug, Clone, Copy, Default)]
pub struct LogWriter;

impl Write for LogWriter {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        // One formatted event arrives as one write of whole lines.
        BARS.suspend(|| std::io::stderr().lock().write_all(buf))?;
        Ok(buf.len())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        std::io::stderr().flush()
    }
}

impl<'a> tracing_subscriber::fmt::MakeWriter<'a> for LogWriter {
    type Writer = LogWriter;

    fn make_writer(&'a self) -> Self::Writer {
        *self
    }
}

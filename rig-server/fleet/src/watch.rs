//! Following a fleet batch from the machine that queued it: progress until no slot is pending.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use rig_catalog::batch::BatchStatus;

use crate::{Db, FleetError, queue};

/// Follow `batch_id` every `every` until none of its slots is pending, or `stop` is set;
/// `progress` is called whenever the count of finished slots changes. Lapsed leases are reaped
/// on the way, so a batch whose workers all died moves on as soon as one comes back. A catalog
/// that goes away (a restart) is waited for. Returns the last status.
pub fn follow(
    db: &mut Db,
    batch_id: &str,
    stop: &AtomicBool,
    every: Duration,
    mut progress: impl FnMut(&BatchStatus),
) -> Result<BatchStatus, FleetError> {
    let mut last: Option<BatchStatus> = None;
    loop {
        let status = match queue::reap(db).and_then(|_| queue::progress(db, batch_id)) {
            Ok(s) => s,
            Err(e) if e.is_connection() => {
                if let Some(s) = &last
                    && stop.load(Ordering::SeqCst)
                {
                    return Ok(s.clone());
                }
                tracing::warn!("batch {batch_id}: {e}; waiting for the catalog");
                std::thread::sleep(every.max(Duration::from_millis(500)));
                continue;
            }
            Err(e) => return Err(e),
        };
        if last.as_ref().is_none_or(|l| l.done != status.done) {
            progress(&status);
        }
        if status.pending == 0 || stop.load(Ordering::SeqCst) {
            // The last word is the exact count, from every attempt.
            return queue::status(db, batch_id);
        }
        last = Some(status);
        std::thread::sleep(every);
    }
}

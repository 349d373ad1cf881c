//! The fleet's catalog read as any catalog of batches: [`Db`] is a [`BatchCatalog`], so the
//! report and `rig-server report` read a fleet batch as they read one rig's.

use std::collections::BTreeMap;
use std::path::Path;

use rig_catalog::batch::{BatchCatalog, BatchError, BatchStatus, BatchTrial, Plan};

use crate::{Db, FleetError, queue};

/// A fleet error as a batch error: a missing batch stays [`BatchError::NotFound`], a plan's
/// error stays the plan's, everything else is the backend's, with its message.
fn batch_error(e: FleetError) -> BatchError {
    match e {
        FleetError::NotFound(id) => BatchError::NotFound(id),
        FleetError::Batch(b) => b,
        e => BatchError::Backend(Box::new(e)),
    }
}

/// A connection to the fleet's catalog is a catalog of batches.
impl BatchCatalog for Db {
    fn describe(&self) -> String {
        format!("fleet catalog {}", self.url())
    }

    fn plan(&mut self, batch_id: &str) -> Result<Plan, BatchError> {
        queue::plan(self, batch_id).map_err(batch_error)
    }

    fn status(&mut self, batch_id: &str) -> Result<BatchStatus, BatchError> {
        queue::status(self, batch_id).map_err(batch_error)
    }

    fn trials(&mut self, batch_id: &str) -> Result<Vec<BatchTrial>, BatchError> {
        queue::trials(self, batch_id).map_err(batch_error)
    }

    /// The objects or paths the workers recorded: only archives whose upload was confirmed are
    /// named (an upload that failed leaves its file on the rig and the catalog names none).
    fn archives(&mut self, batch_id: &str) -> Result<BTreeMap<String, String>, BatchError> {
        let rows = self
            .run(|c| {
                c.query(
                    "SELECT trial_id, mcap FROM fleet_attempts
                     WHERE batch_id = $1 AND mcap IS NOT NULL",
                    &[&batch_id],
                )
            })
            .map_err(batch_error)?;
        Ok(rows.iter().map(|r| (r.get(0), r.get(1))).collect())
    }

    /// From the bucket, the shared path or this machine.
    fn fetch_archive(&self, location: &str, to: &Path) -> Result<(), BatchError> {
        crate::archive::fetch(location, to)
            .map(drop)
            .map_err(batch_error)
    }
}

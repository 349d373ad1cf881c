//! Batches: many seeded trials per controller and scenario, and the statistical report that
//! answers "which controller is better, by how much, and how sure are we".
//!
//! - [`plan`]: the plan (TOML or JSON), checked and expanded into slots; the built-in `paper`.
//! - [`store`]: slots and attempts in the trial catalog, which is the queue; resume after a crash.
//! - [`runner`]: flies the queued trials (in parallel for host boards), with a progress bar.
//! - [`report`]: the statistics (`hilrig-stats`), rendered by [`html`] and [`csv`]; [`winners`]:
//!   the report's summary, the winner per scenario and metric.
//! - [`source`]: reading a batch back from whichever catalog holds it; the report from that.
//! - [`workers`]: for a fleet's batch, each worker's share and whether the worker mattered.
//!
//! See `docs/batches.md` for the plan format and the files a batch writes.

pub mod csv;
pub mod html;
pub mod plan;
mod plot;
pub mod report;
pub mod runner;
pub mod source;
pub mod status;
pub mod store;
mod tables;
pub mod winners;
pub mod workers;

use std::path::{Component, Path, PathBuf};

use serde::Serialize;

use crate::catalog::CatalogError;

pub use plan::{Plan, PlanErrors, Seeds};
pub use report::BatchReport;
pub use runner::{RunOptions, batch_dir};
pub use source::{BatchCatalog, build_report, write_report};
pub use store::{BatchStatus, BatchStore, BatchTrial};

/// What can go wrong with a batch.
#[derive(Debug, thiserror::Error)]
pub enum BatchError {
    /// The plan is invalid.
    #[error(transparent)]
    Plan(#[from] PlanErrors),
    /// The catalog failed.
    #[error(transparent)]
    Catalog(#[from] CatalogError),
    /// No such batch.
    #[error("no batch {0} in the catalog")]
    NotFound(String),
    /// Another process holds the batch.
    #[error("batch {batch_id} is being run by another process (it holds {path})")]
    Busy {
        /// Batch id.
        batch_id: String,
        /// The lock file.
        path: PathBuf,
    },
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// What the OS said.
        source: std::io::Error,
    },
    /// A stored or produced JSON document was bad.
    #[error("batch JSON: {0}")]
    Json(String),
    /// Another catalog's backend failed (a fleet's PostgreSQL, an object store).
    #[error(transparent)]
    Backend(Box<dyn std::error::Error + Send + Sync>),
    /// The catalog stayed away when a trial's result was to be recorded.
    #[error(
        "trial {trial_id}: the catalog stayed away and did not take its result ({message}); \
         the batch stops here, and resuming it flies the trial again"
    )]
    Unrecorded {
        /// The trial.
        trial_id: String,
        /// The catalog's last error.
        message: String,
    },
    /// A worker thread panicked (a bug); the trials it held are left `running` for the resume.
    #[error("a batch worker thread panicked")]
    WorkerPanicked,
}

impl BatchError {
    /// An I/O error at `path`.
    pub fn io(path: &Path, source: std::io::Error) -> Self {
        Self::Io {
            path: path.to_path_buf(),
            source,
        }
    }
}

/// The CLI's last line of stdout after `rig-server batch`.
#[derive(Debug, Clone, Serialize)]
pub struct BatchResult {
    /// Batch id (for `--resume` and `rig-server report`).
    pub batch_id: String,
    /// Plan name.
    pub name: String,
    /// Board.
    pub board: String,
    /// Planned trials.
    pub trials: u64,
    /// Slots that ran to their end.
    pub completed: u64,
    /// Slots whose vehicle crashed.
    pub crashed: u64,
    /// Slots whose every attempt was aborted.
    pub aborted: u64,
    /// Slots still queued (the run was stopped).
    pub pending: u64,
    /// Aborted attempts that were flown again.
    pub reruns: u64,
    /// Trials this run found interrupted by an earlier one and marked aborted.
    pub interrupted: Vec<String>,
    /// Where the report was written.
    pub report_dir: PathBuf,
    /// The catalog file.
    pub catalog: PathBuf,
}

impl BatchResult {
    /// From the status at the end of a run.
    pub fn new(
        s: &BatchStatus,
        interrupted: Vec<String>,
        report_dir: PathBuf,
        catalog: PathBuf,
    ) -> Self {
        Self {
            batch_id: s.batch_id.clone(),
            name: s.name.clone(),
            board: s.board.clone(),
            trials: s.total,
            completed: s.completed,
            crashed: s.crashed,
            aborted: s.aborted,
            pending: s.pending,
            reruns: s.reruns,
            interrupted,
            report_dir,
            catalog,
        }
    }
}

/// `to` relative to the directory `from` (both absolute), e.g. `../../../trials/t1.mcap`.
pub fn relative_path(from: &Path, to: &Path) -> PathBuf {
    let from: Vec<Component<'_>> = from.components().collect();
    let to_c: Vec<Component<'_>> = to.components().collect();
    let common = from.iter().zip(&to_c).take_while(|(a, b)| a == b).count();
    if common == 0 {
        return to.to_path_buf();
    }
    let mut out = PathBuf::new();
    for _ in common..from.len() {
        out.push("..");
    }
    for c in &to_c[common..] {
        out.push(c.as_os_str());
    }
    out
}

/// Write `report.html`, `report.json` and `report.csv` of a built report into `out_dir`, each
/// whole or not at all.
pub fn write_files(report: &BatchReport, out_dir: &Path) -> Result<(), BatchError> {
    std::fs::create_dir_all(out_dir).map_err(|e| BatchError::io(out_dir, e))?;
    let json = serde_json::to_string_pretty(report).map_err(|e| BatchError::Json(e.to_string()))?;
    for (name, text) in [
        ("report.json", json),
        ("report.html", html::render(report)),
        ("report.csv", csv::render(report)),
    ] {
        let path = out_dir.join(name);
        // Write then rename, so a dashboard serving the file never sees half of it.
        let tmp = out_dir.join(format!(".{name}.tmp"));
        std::fs::write(&tmp, text).map_err(|e| BatchError::io(&tmp, e))?;
        std::fs::rename(&tmp, &path).map_err(|e| BatchError::io(&path, e))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn relative_paths_climb_to_the_common_ancestor() {
        let p = relative_path(
            Path::new("/d/batches/b1/report"),
            Path::new("/d/trials/t1.mcap"),
        );
        assert_eq!(p, Path::new("../../../trials/t1.mcap"));
        let p = relative_path(Path::new("/d"), Path::new("/d/trials/t1.mcap"));
        assert_eq!(p, Path::new("trials/t1.mcap"));
    }
}

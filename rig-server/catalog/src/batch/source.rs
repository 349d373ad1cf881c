//! One way to read a batch back, whichever catalog holds it: the rig's own SQLite file
//! ([`BatchStore`]) or a fleet's PostgreSQL (a connection to it, `rig_fleet::Db`). The report, the
//! `rig-server report` command and the dashboard's report read a batch only through
//! [`BatchCatalog`], so a batch reads the same from either, and a report built from one equals
//! the report built from the other for the same trials.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::report::{self, BatchReport};
use super::store::{BatchStatus, BatchStore, BatchTrial};
use super::{BatchError, Plan, relative_path, write_files};

/// A catalog that holds batches: what their report needs.
pub trait BatchCatalog {
    /// The catalog, for messages: its file, or its URL with any password hidden.
    fn describe(&self) -> String;
    /// The plan a batch was created with ([`BatchError::NotFound`] if there is no such batch).
    fn plan(&mut self, batch_id: &str) -> Result<Plan, BatchError>;
    /// How far the batch is.
    fn status(&mut self, batch_id: &str) -> Result<BatchStatus, BatchError>;
    /// Every attempt of the batch, in slot then attempt order.
    fn trials(&mut self, batch_id: &str) -> Result<Vec<BatchTrial>, BatchError>;
    /// Where each trial's archive is, by trial id: a path on this machine, or an object's URL
    /// (`s3://…`). A trial the catalog names no archive for is absent.
    fn archives(&mut self, batch_id: &str) -> Result<BTreeMap<String, String>, BatchError>;
    /// Copy the archive at `location` (one of [`BatchCatalog::archives`]'s) to `to`. The
    /// default reads a path on this machine; a catalog whose archives live elsewhere says how.
    fn fetch_archive(&self, location: &str, to: &Path) -> Result<(), BatchError> {
        let from = Path::new(location.strip_prefix("file://").unwrap_or(location));
        std::fs::copy(from, to)
            .map(drop)
            .map_err(|e| BatchError::io(from, e))
    }
}

impl BatchCatalog for BatchStore {
    fn describe(&self) -> String {
        format!("trial catalog {}", self.catalog().location())
    }

    fn plan(&mut self, batch_id: &str) -> Result<Plan, BatchError> {
        BatchStore::plan(self, batch_id)
    }

    fn status(&mut self, batch_id: &str) -> Result<BatchStatus, BatchError> {
        BatchStore::status(self, batch_id)
    }

    fn trials(&mut self, batch_id: &str) -> Result<Vec<BatchTrial>, BatchError> {
        BatchStore::trials(self, batch_id)
    }

    /// The rig's archives are `trials/<id>.mcap` in its data directory, where they exist.
    fn archives(&mut self, batch_id: &str) -> Result<BTreeMap<String, String>, BatchError> {
        let dir = self.mcap_dir();
        Ok(self
            .attempt_ids(batch_id)?
            .into_iter()
            .filter_map(|id| {
                let file = dir.join(format!("{id}.mcap"));
                file.is_file()
                    .then(|| (id, file.to_string_lossy().into_owned()))
            })
            .collect())
    }
}

/// Whether an archive's location is an object's URL rather than a path on this machine.
fn is_remote(location: &str) -> bool {
    location
        .split_once("://")
        .is_some_and(|(scheme, _)| scheme != "file")
}

fn absolute(p: &Path) -> PathBuf {
    std::fs::canonicalize(p)
        .unwrap_or_else(|_| std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf()))
}

/// Build the report of a batch as it stands, for files in `out_dir`: each archive on this
/// machine is linked relative to `out_dir`, an object by its URL. With `fetch`, every archive is
/// first copied into `out_dir/trials` (from wherever it is) and linked there, so the report
/// opens its trials wherever it is read.
pub fn build_report(
    catalog: &mut dyn BatchCatalog,
    batch_id: &str,
    out_dir: &Path,
    fetch: bool,
) -> Result<BatchReport, BatchError> {
    let plan = catalog.plan(batch_id)?;
    let status = catalog.status(batch_id)?;
    let trials = catalog.trials(batch_id)?;
    let mut archives = catalog.archives(batch_id)?;
    if fetch {
        let dir = out_dir.join("trials");
        std::fs::create_dir_all(&dir).map_err(|e| BatchError::io(&dir, e))?;
        for (id, location) in archives.iter_mut() {
            let to = dir.join(format!("{id}.mcap"));
            catalog.fetch_archive(location, &to)?;
            *location = to.to_string_lossy().into_owned();
        }
    }
    let out_abs = absolute(out_dir);
    let href = |trial_id: &str| -> Option<String> {
        let location = archives.get(trial_id)?;
        if is_remote(location) {
            return Some(location.clone());
        }
        let file = absolute(Path::new(
            location.strip_prefix("file://").unwrap_or(location),
        ));
        file.is_file().then(|| {
            relative_path(&out_abs, &file)
                .to_string_lossy()
                .replace('\\', "/")
        })
    };
    Ok(report::build(&plan, status, &trials, &href))
}

/// Write `report.html`, `report.json` and `report.csv` of a batch into `out_dir`
/// ([`build_report`]'s rules for the archives' links).
pub fn write_report(
    catalog: &mut dyn BatchCatalog,
    batch_id: &str,
    out_dir: &Path,
    fetch: bool,
) -> Result<BatchReport, BatchError> {
    std::fs::create_dir_all(out_dir).map_err(|e| BatchError::io(out_dir, e))?;
    let report = build_report(catalog, batch_id, out_dir, fetch)?;
    write_files(&report, out_dir)?;
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_a_scheme_other_than_file_is_remote() {
        assert!(is_remote("s3://bucket/trials/t1.mcap"));
        assert!(is_remote("gs://bucket/t1.mcap"));
        assert!(!is_remote("file:///srv/hilrig/t1.mcap"));
        assert!(!is_remote("/srv/hilrig/t1.mcap"));
        assert!(!is_remote("trials/t1.mcap"));
    }
}

//! The hilrig fleet: several rigs sharing one catalog on PostgreSQL.
//!
//! A batch queued for the fleet (`rig-server batch PLAN --catalog postgres://… --on-fleet`) is
//! written to PostgreSQL as its slots; workers (`rig-server worker --catalog … --name bench-2
//! --board …`) claim the slots their board can fly (`FOR UPDATE SKIP LOCKED`), hold each claim
//! by a lease they renew, and write the result back fenced by that claim. A worker that dies
//! stops renewing: its attempt is marked aborted with the reason and the slot queued again, up
//! to the batch's attempt limit, so no trial is lost and none is counted twice. The report is
//! the one a single rig writes (`rig_catalog::batch::write_report`), read through the same
//! interface ([`Db`] is a `BatchCatalog`).
//!
//! - [`schema`]: the tables and their migrations.
//! - [`archive`]: where the archives go (the worker's directory, a bucket, a shared path).
//! - [`db`]: a connection that comes back after the database restarts.
//! - [`queue`]: batches, claims, leases, results, progress.
//! - [`catalog`]: the fleet's batches read as one rig's are (`rig_catalog::batch::BatchCatalog`).
//! - [`worker`]: a worker's slots and its heartbeat.
//! - [`estop`]: the fleet's emergency stop, for all workers or one, and their acknowledgements.
//! - [`overview`]: the fleet at a glance, for the dashboard.
//! - [`watch`]: following a batch from the machine that queued it.
//! - [`tls`]: TLS to the catalog, verified against a lab's CA or the host's roots.
//! - `cluster` (feature `testing`): a throwaway PostgreSQL in a temporary directory, for tests.
//! - [`own_catalog`]: where a rig keeps its own catalog, a SQLite file or a schema in
//!   PostgreSQL, and how every command on its data directory finds it.
//!
//! `docs/fleet.md` tells how to run it.

#![forbid(unsafe_code)]
#![warn(missing_docs)]

pub mod archive;
pub mod catalog;
#[cfg(any(test, feature = "testing"))]
pub mod cluster;
pub mod db;
pub mod estop;
pub mod overview;
pub mod own_catalog;
pub mod queue;
pub mod schema;
pub mod tls;
pub mod watch;
pub mod worker;

use std::time::Duration;

pub use db::Db;
pub use queue::{Claim, FleetBatch};

/// How long a claim holds without a renewal; workers renew at a third of it.
pub const DEFAULT_LEASE: Duration = Duration::from_secs(10);

/// The channel a new batch is announced on (`NOTIFY`), so idle workers start at once.
pub const WORK_CHANNEL: &str = "hilrig_work";

/// What can go wrong in the fleet.
#[derive(Debug, thiserror::Error)]
pub enum FleetError {
    /// The catalog URL does not parse.
    #[error("--catalog: {0} (expected postgres://USER@HOST:PORT/DATABASE)")]
    Url(String),
    /// The database said no, or could not be reached.
    #[error("catalog {url}: {}", db::describe(source))]
    Db {
        /// The catalog, its password hidden.
        url: String,
        /// What the client said.
        source: postgres::Error,
    },
    /// The schema in the database is newer than this build knows.
    #[error(
        "catalog {url}: its schema is at version {found}, newer than this rig-server's {known}; \
         upgrade rig-server"
    )]
    SchemaTooNew {
        /// The catalog.
        url: String,
        /// Version in the database.
        found: i32,
        /// Newest this build knows.
        known: i32,
    },
    /// No such batch.
    #[error("no batch {0} in the fleet catalog")]
    NotFound(String),
    /// The fleet catalog holds no such thing (a worker, a trial's archive): what, by name.
    #[error("the fleet catalog names no {0}")]
    Missing(String),
    /// A stored document did not parse.
    #[error("fleet catalog JSON: {0}")]
    Json(String),
    /// The plan or the batch failed.
    #[error(transparent)]
    Batch(#[from] rig_catalog::batch::BatchError),
    /// Another worker of this name is up.
    #[error(
        "a worker named {name} is up (host {host}, pid {pid}, heartbeat {age_s:.1} s ago); give \
         this one another --name"
    )]
    NameTaken {
        /// The name.
        name: String,
        /// Its host.
        host: String,
        /// Its process.
        pid: i32,
        /// Seconds since its last heartbeat.
        age_s: f64,
    },
    /// A worker's slot thread panicked (a bug); the worker stops.
    #[error("a worker slot thread panicked")]
    SlotPanicked,
    /// A thread could not be started.
    #[error("starting a thread: {0}")]
    Thread(std::io::Error),
    /// A file or directory failed.
    #[error("{path}: {source}")]
    Io {
        /// Where.
        path: std::path::PathBuf,
        /// What the OS said.
        source: std::io::Error,
    },
    /// The worker's e-stop latch (its data directory's catalog) could not be read.
    #[error("the e-stop latch in {dir}: {message}")]
    Latch {
        /// The data directory.
        dir: std::path::PathBuf,
        /// What the catalog said.
        message: String,
    },
    /// TLS to the catalog could not be set up (the CA file).
    #[error("TLS to the catalog: {0}")]
    Tls(String),
    /// An archive could not be stored or read.
    #[error("archive store: {0}")]
    Archive(String),
    /// The throwaway cluster failed.
    #[error("throwaway PostgreSQL: {0}")]
    Cluster(String),
}

impl FleetError {
    /// Whether the connection itself failed (the database restarting, the network), so the
    /// same request may succeed after a reconnect.
    pub fn is_connection(&self) -> bool {
        match self {
            Self::Db { source, .. } => db::is_connection_error(source),
            _ => false,
        }
    }
}

/// `postgres://user:secret@host/db` → `postgres://user:***@host/db`, for messages and logs.
pub fn redact(url: &str) -> String {
    let Some((scheme, rest)) = url.split_once("://") else {
        return url.to_string();
    };
    let (auth, host) = match rest.rsplit_once('@') {
        Some(x) => x,
        None => return url.to_string(),
    };
    match auth.split_once(':') {
        Some((user, _)) => format!("{scheme}://{user}:***@{host}"),
        None => url.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn passwords_never_reach_a_message() {
        assert_eq!(
            redact("postgres://rig:s3cret@db.lab:5432/hilrig"),
            "postgres://rig:***@db.lab:5432/hilrig"
        );
        assert_eq!(
            redact("postgres://rig@db.lab/hilrig"),
            "postgres://rig@db.lab/hilrig"
        );
        assert_eq!(redact("host=db user=rig"), "host=db user=rig");
    }
}

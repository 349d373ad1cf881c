//! Where a worker's archives go: its own data directory (the default; the catalog records the
//! path) or an object store every rig reads — an S3-compatible bucket (`s3://BUCKET/PREFIX`,
//! credentials and endpoint from the usual `AWS_*` variables) or a shared directory
//! (`file:///PATH`). The `object_store` crate does the talking.
//!
//! An upload is tried three times (0.5 s, then 1 s, then 2 s apart) and checked by reading the
//! object's size back; only then does the catalog name the object and the local copy go. An
//! upload that fails keeps the local file (the worker says where) and the catalog names none: it
//! never names an archive that is not there. The worker tries such files again later
//! (`worker::upload_left_behind`).

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use object_store::path::Path as ObjectPath;
use object_store::{ObjectStore, ObjectStoreExt};

use crate::FleetError;

fn fail(what: impl Into<String>) -> FleetError {
    FleetError::Archive(what.into())
}

/// A worker's archive destination.
pub enum ArchiveStore {
    /// The worker's `DATA_DIR/trials`; the catalog records the absolute path.
    Local,
    /// An object store.
    Objects {
        /// The store.
        store: Arc<dyn ObjectStore>,
        /// Its URL as given (`s3://bucket/prefix`), the stem of every recorded object URL.
        url: String,
        /// The prefix inside the store.
        prefix: String,
        /// Drives the store's requests.
        runtime: tokio::runtime::Runtime,
    },
}

/// The store a URL names and the key inside it: `s3://bucket/a/b` → (the bucket, `a/b`).
fn open(url: &str) -> Result<(Arc<dyn ObjectStore>, String), FleetError> {
    if let Some(rest) = url.strip_prefix("s3://") {
        let (bucket, key) = rest.split_once('/').unwrap_or((rest, ""));
        if bucket.is_empty() {
            return Err(fail(format!(
                "{url}: no bucket (expected s3://BUCKET/PREFIX)"
            )));
        }
        let s3 = object_store::aws::AmazonS3Builder::from_env()
            .with_bucket_name(bucket)
            .build()
            .map_err(|e| fail(format!("{url}: {e}")))?;
        return Ok((Arc::new(s3), key.trim_matches('/').to_string()));
    }
    if let Some(path) = url.strip_prefix("file://") {
        let fs = object_store::local::LocalFileSystem::new_with_prefix(path)
            .map_err(|e| fail(format!("{url}: {e}")))?;
        return Ok((Arc::new(fs), String::new()));
    }
    Err(fail(format!(
        "{url}: an archive store is s3://BUCKET/PREFIX or file:///PATH"
    )))
}

fn runtime() -> Result<tokio::runtime::Runtime, FleetError> {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| fail(format!("starting the archive's I/O runtime: {e}")))
}

fn key(prefix: &str, trial_id: &str) -> ObjectPath {
    let name = format!("trials/{trial_id}.mcap");
    if prefix.is_empty() {
        ObjectPath::from(name)
    } else {
        ObjectPath::from(format!("{prefix}/{name}"))
    }
}

impl ArchiveStore {
    /// From `--archive-store` (`None`: the worker's own directory).
    pub fn parse(url: Option<&str>) -> Result<Self, FleetError> {
        let Some(url) = url else {
            return Ok(Self::Local);
        };
        let url = url.trim_end_matches('/').to_string();
        let (store, prefix) = open(&url)?;
        Ok(Self::Objects {
            store,
            prefix,
            url,
            runtime: runtime()?,
        })
    }

    /// Put the trial's archive where it belongs; what the catalog records (an absolute path or
    /// an object URL). Objects are tried three times and their size checked.
    pub fn keep(&self, local: &Path, trial_id: &str) -> Result<String, FleetError> {
        let local = std::path::absolute(local).unwrap_or_else(|_| local.to_path_buf());
        let Self::Objects {
            store,
            url,
            prefix,
            runtime,
        } = self
        else {
            return Ok(local.to_string_lossy().into_owned());
        };
        let bytes = std::fs::read(&local).map_err(|source| FleetError::Io {
            path: local.clone(),
            source,
        })?;
        let size = bytes.len() as u64;
        let key = key(prefix, trial_id);
        let payload = object_store::PutPayload::from(bytes);
        let mut wait = Duration::from_millis(500);
        let mut last = String::new();
        for attempt in 1..=3 {
            let put = runtime.block_on(async {
                store.put(&key, payload.clone()).await?;
                store.head(&key).await
            });
            match put {
                Ok(meta) if meta.size == size => {
                    let _ = std::fs::remove_file(&local);
                    return Ok(format!("{url}/trials/{trial_id}.mcap"));
                }
                Ok(meta) => last = format!("{key} holds {} bytes, not {size}", meta.size),
                Err(e) => last = e.to_string(),
            }
            if attempt < 3 {
                std::thread::sleep(wait);
                wait *= 2;
            }
        }
        Err(fail(format!(
            "uploading {} to {url}: {last} (after 3 tries; the file stays here)",
            local.display()
        )))
    }
}

/// Read an archive the catalog names (a path, or an object URL) into `to`.
pub fn fetch(recorded: &str, to: &Path) -> Result<PathBuf, FleetError> {
    let io = |source| FleetError::Io {
        path: to.to_path_buf(),
        source,
    };
    let local = recorded.strip_prefix("file://").unwrap_or(recorded);
    if !local.contains("://") {
        std::fs::copy(local, to).map_err(io)?;
        return Ok(to.to_path_buf());
    }
    let (store, key) = open(recorded)?;
    let bytes = runtime()?
        .block_on(async {
            store
                .get(&ObjectPath::from(key.as_str()))
                .await?
                .bytes()
                .await
        })
        .map_err(|e| fail(format!("{recorded}: {e}")))?;
    std::fs::write(to, &bytes).map_err(io)?;
    Ok(to.to_path_buf())
}

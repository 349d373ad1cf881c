//! Where a rig keeps its own catalog (its trials, queue, e-stop latch and batches): the SQLite
//! file in its data directory (the default), or a schema of its own in a PostgreSQL database
//! (`serve --catalog postgres://…`), with the same tables and migrations
//! (`rig_catalog::schema`).
//!
//! A data directory whose catalog is in PostgreSQL says so in a file, [`POINTER_FILE`]: the
//! database's URL without its password, and the schema. Every command that opens the data
//! directory's catalog (`rig-server estop`, `batch`, `report`, `serve`) reads it, so a press of
//! `rig-server estop press` on the bench host reaches the latch the server follows, never a
//! second one beside it; a server started on that data directory with another catalog, or
//! none, is refused with the reason.

use std::path::{Path, PathBuf};

use rig_catalog::batch::{BatchError, BatchStore};
use rig_catalog::catalog::{Catalog, CatalogError};

use crate::tls::TlsOptions;
use crate::{Db, FleetError, redact};

/// In a data directory whose catalog is in PostgreSQL: where it is.
pub const POINTER_FILE: &str = "catalog-postgres.toml";

/// A server's hold on its catalog's schema ([`CatalogAt::hold_for_server`]).
pub struct Held {
    _connection: Option<postgres::Client>,
}

/// A rig's own catalog.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum CatalogAt {
    /// `DIR/catalog.sqlite`.
    File(PathBuf),
    /// The schema `schema` of the database at `url`.
    Postgres {
        /// The database (a password in it is used, never written down or shown).
        url: String,
        /// The rig's schema in it.
        schema: String,
    },
}

/// Why a rig's catalog could not be found or opened.
#[derive(Debug, thiserror::Error)]
pub enum OwnCatalogError {
    /// The catalog said no.
    #[error(transparent)]
    Catalog(#[from] CatalogError),
    /// The database could not be reached, or its URL read.
    #[error(transparent)]
    Fleet(#[from] FleetError),
    /// The schema name is not one the rig accepts.
    #[error(
        "--catalog-schema {0:?}: a schema name is 1 to 63 characters of a-z, 0-9 and _, \
         starting with a letter"
    )]
    Schema(String),
    /// The data directory's pointer file is unreadable, or names another catalog.
    #[error("{0}")]
    Pointer(String),
}

/// Whether `s` is a schema name the rig creates, and writes into a statement without quoting.
pub fn valid_schema(s: &str) -> bool {
    let mut chars = s.chars();
    chars.next().is_some_and(|c| c.is_ascii_lowercase())
        && s.len() <= 63
        && chars.all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_')
}

/// The default schema of this host's rig: `rig_` and the host name, lower case, other
/// characters as `_`.
pub fn default_schema() -> String {
    let host = std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|h| h.trim().to_string())
        .unwrap_or_else(|_| "host".into());
    let mut s: String = format!("rig_{host}")
        .chars()
        .map(|c| {
            let c = c.to_ascii_lowercase();
            if c.is_ascii_lowercase() || c.is_ascii_digit() {
                c
            } else {
                '_'
            }
        })
        .collect();
    s.truncate(63);
    s
}

#[derive(serde::Serialize, serde::Deserialize)]
struct Pointer {
    url: String,
    schema: String,
}

fn pointer_path(data_dir: &Path) -> PathBuf {
    data_dir.join(POINTER_FILE)
}

fn read_pointer(data_dir: &Path) -> Result<Option<Pointer>, OwnCatalogError> {
    let path = pointer_path(data_dir);
    match std::fs::read_to_string(&path) {
        Ok(text) => toml::from_str(&text)
            .map(Some)
            .map_err(|e| OwnCatalogError::Pointer(format!("{}: {e}", path.display()))),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(OwnCatalogError::Pointer(format!("{}: {e}", path.display()))),
    }
}

impl CatalogAt {
    /// The catalog of the data directory `data_dir`: where its pointer file says, else its
    /// SQLite file. A password for the database comes from the environment (`PGPASSWORD`,
    /// `HILRIG_CATALOG_PASSWORD_FILE`), as for the fleet.
    pub fn of_data_dir(data_dir: &Path) -> Result<Self, OwnCatalogError> {
        Ok(match read_pointer(data_dir)? {
            Some(p) => CatalogAt::Postgres {
                url: p.url,
                schema: p.schema,
            },
            None => CatalogAt::File(data_dir.to_path_buf()),
        })
    }

    /// What a server on `data_dir` asked for (`--catalog URL`, `--catalog-schema NAME`) uses,
    /// checked against what the data directory already names. Once the server holds it,
    /// [`CatalogAt::remember`] writes it down for the other commands.
    pub fn for_server(
        data_dir: &Path,
        url: Option<&str>,
        schema: Option<&str>,
    ) -> Result<Self, OwnCatalogError> {
        let named = read_pointer(data_dir)?;
        let Some(url) = url else {
            return match named {
                None => Ok(CatalogAt::File(data_dir.to_path_buf())),
                Some(p) => Err(OwnCatalogError::Pointer(format!(
                    "{} keeps its catalog in schema {} of {} ({}): start the server with \
                     --catalog {} --catalog-schema {}, or remove that file to keep a SQLite \
                     catalog here",
                    data_dir.display(),
                    p.schema,
                    p.url,
                    pointer_path(data_dir).display(),
                    p.url,
                    p.schema
                ))),
            };
        };
        let schema = schema.map_or_else(default_schema, str::to_string);
        if !valid_schema(&schema) {
            return Err(OwnCatalogError::Schema(schema));
        }
        let shown = redact(url);
        if let Some(p) = named
            && (p.url != shown || p.schema != schema)
        {
            return Err(OwnCatalogError::Pointer(format!(
                "{} keeps its catalog in schema {} of {}, not schema {schema} of {shown} \
                 ({}): give that --catalog and --catalog-schema, or another --data-dir",
                data_dir.display(),
                p.schema,
                p.url,
                pointer_path(data_dir).display()
            )));
        }
        Ok(CatalogAt::Postgres {
            url: url.to_string(),
            schema,
        })
    }

    /// Name a database catalog in `data_dir`'s pointer file, so every command on the directory
    /// opens it; written once the server holds the schema, so a mistyped URL leaves no pointer.
    pub fn remember(&self, data_dir: &Path) -> Result<(), OwnCatalogError> {
        let CatalogAt::Postgres { url, schema } = self else {
            return Ok(());
        };
        let path = pointer_path(data_dir);
        if path.is_file() {
            return Ok(());
        }
        let text = toml::to_string(&Pointer {
            url: redact(url),
            schema: schema.clone(),
        })
        .map_err(|e| OwnCatalogError::Pointer(format!("writing {}: {e}", path.display())))?;
        std::fs::create_dir_all(data_dir)
            .and_then(|()| std::fs::write(&path, text))
            .map_err(|e| OwnCatalogError::Pointer(format!("writing {}: {e}", path.display())))
    }

    /// Where it is, for people: the file, or the database without its password and the schema.
    pub fn describe(&self) -> String {
        match self {
            CatalogAt::File(dir) => dir
                .join(rig_catalog::catalog::CATALOG_FILE)
                .display()
                .to_string(),
            CatalogAt::Postgres { url, schema } => format!("{} (schema {schema})", redact(url)),
        }
    }

    /// Open it, bringing its schema up to date (on PostgreSQL creating the rig's schema first).
    pub fn open(&self) -> Result<Catalog, OwnCatalogError> {
        match self {
            CatalogAt::File(dir) => Ok(Catalog::open(dir)?),
            CatalogAt::Postgres { url, schema } => {
                if !valid_schema(schema) {
                    return Err(OwnCatalogError::Schema(schema.clone()));
                }
                let connect = Db::configured(url, &TlsOptions::from_env())?.connector();
                let setup =
                    format!("CREATE SCHEMA IF NOT EXISTS {schema}; SET search_path TO {schema}");
                let connector: rig_catalog::db::Connector = Box::new(move || {
                    let mut c = connect()?;
                    c.batch_execute(&setup)?;
                    Ok(c)
                });
                Ok(Catalog::on_postgres(connector, &self.describe())?)
            }
        }
    }

    /// On PostgreSQL, take the rig's schema for this server: a second server on the same
    /// schema (another host with the same name, a second server here) would fly the same queue
    /// on another board, so it is refused. Held while the returned guard's connection lasts.
    pub fn hold_for_server(&self) -> Result<Held, OwnCatalogError> {
        let CatalogAt::Postgres { url, schema } = self else {
            return Ok(Held { _connection: None });
        };
        let db = Db::configured(url, &TlsOptions::from_env())?;
        let failed = |source| FleetError::Db {
            url: redact(url),
            source,
        };
        let mut c = db.connector()().map_err(failed)?;
        let got: bool = c
            .query_one(
                "SELECT pg_try_advisory_lock(hashtext($1))",
                &[&format!("hilrig rig catalog {schema}")],
            )
            .map_err(failed)?
            .get(0);
        if !got {
            return Err(OwnCatalogError::Pointer(format!(
                "schema {schema} of {} is in use by another rig-server: give each rig its own \
                 --catalog-schema",
                redact(url)
            )));
        }
        Ok(Held {
            _connection: Some(c),
        })
    }

    /// Open it for batches, their archives under `data_dir/trials`.
    pub fn batches(&self, data_dir: &Path) -> Result<BatchStore, BatchError> {
        std::fs::create_dir_all(data_dir).map_err(|e| BatchError::io(data_dir, e))?;
        let catalog = self.open().map_err(|e| match e {
            OwnCatalogError::Catalog(c) => BatchError::Catalog(c),
            e => BatchError::Backend(Box::new(e)),
        })?;
        Ok(BatchStore::with_catalog(catalog, data_dir))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schema_names_are_checked_and_the_default_is_one() {
        assert!(valid_schema(&default_schema()), "{}", default_schema());
        for ok in ["rig_bench2", "a", "lab_rig_01"] {
            assert!(valid_schema(ok), "{ok}");
        }
        for bad in [
            "",
            "2rig",
            "Rig",
            "rig-2",
            "rig;drop",
            "rig\"x",
            &"r".repeat(64),
        ] {
            assert!(!valid_schema(bad), "{bad}");
        }
    }

    #[test]
    fn a_data_dir_names_its_database_and_refuses_another_or_none() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        assert_eq!(
            CatalogAt::for_server(d, None, None).unwrap(),
            CatalogAt::File(d.to_path_buf())
        );
        let url = "postgres://rig:secret@db.lab:5432/hilrig";
        let at = CatalogAt::for_server(d, Some(url), Some("rig_a")).unwrap();
        assert!(matches!(&at, CatalogAt::Postgres { schema, .. } if schema == "rig_a"));
        at.remember(d).unwrap();
        let written = std::fs::read_to_string(d.join(POINTER_FILE)).unwrap();
        assert!(!written.contains("secret"), "{written}");
        // Every command on the data directory now finds the database.
        assert!(matches!(
            CatalogAt::of_data_dir(d).unwrap(),
            CatalogAt::Postgres { schema, .. } if schema == "rig_a"
        ));
        // The same again is fine; another schema, another database or none is refused.
        assert!(CatalogAt::for_server(d, Some(url), Some("rig_a")).is_ok());
        let e = CatalogAt::for_server(d, Some(url), Some("rig_b")).unwrap_err();
        assert!(e.to_string().contains("not schema rig_b"), "{e}");
        let e = CatalogAt::for_server(d, None, None)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("--catalog-schema rig_a") && !e.contains("secret"),
            "{e}"
        );
        let e = CatalogAt::for_server(d, Some(url), Some("Rig")).unwrap_err();
        assert!(e.to_string().starts_with("--catalog-schema \"Rig\""), "{e}");
    }
}

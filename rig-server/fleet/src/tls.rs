//! TLS to the fleet's catalog (rustls, through `tokio-postgres-rustls`).
//!
//! The URL's `sslmode` decides: `disable` never encrypts; `prefer` (the client's default)
//! encrypts when the server offers it, and then verifies its certificate; `require` refuses a
//! server that does not. The certificate is verified against the PEM file
//! `HILRIG_CATALOG_CA_FILE` names (a lab's own CA), else against the host's trusted roots; the
//! name checked is the URL's host. There is no "encrypt but trust anyone" mode.
//!
//! A rig proves who it is with a client certificate when `HILRIG_CATALOG_CERT_FILE` (its
//! certificate chain, PEM) and `HILRIG_CATALOG_KEY_FILE` (its private key, PEM, readable by its
//! owner only) name one: for a server whose `pg_hba.conf` says `hostssl … cert`.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use rustls::pki_types::pem::PemObject;
use rustls::pki_types::{CertificateDer, PrivateKeyDer};
use tokio_postgres_rustls::MakeRustlsConnect;

use crate::FleetError;

/// Which roots verify the catalog's certificate, and the rig's own certificate if it has one.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct TlsOptions {
    /// A PEM file of the CA(s) to trust instead of the host's roots.
    pub ca_file: Option<PathBuf>,
    /// The rig's certificate chain (PEM), shown to the server.
    pub cert_file: Option<PathBuf>,
    /// The private key of that certificate (PEM; mode 0600 or stricter).
    pub key_file: Option<PathBuf>,
}

impl TlsOptions {
    /// From `HILRIG_CATALOG_CA_FILE`, `HILRIG_CATALOG_CERT_FILE` and `HILRIG_CATALOG_KEY_FILE`.
    pub fn from_env() -> Self {
        let var = |name| std::env::var_os(name).map(PathBuf::from);
        Self {
            ca_file: var("HILRIG_CATALOG_CA_FILE"),
            cert_file: var("HILRIG_CATALOG_CERT_FILE"),
            key_file: var("HILRIG_CATALOG_KEY_FILE"),
        }
    }
}

/// The rig's certificate and key, read and checked.
fn client_identity(
    cert_file: &Path,
    key_file: &Path,
) -> Result<(Vec<CertificateDer<'static>>, PrivateKeyDer<'static>), FleetError> {
    use std::os::unix::fs::PermissionsExt;
    let certs = CertificateDer::pem_file_iter(cert_file)
        .and_then(|it| it.collect::<Result<Vec<_>, _>>())
        .map_err(|e| {
            fail(format!(
                "HILRIG_CATALOG_CERT_FILE {}: {e}",
                cert_file.display()
            ))
        })?;
    if certs.is_empty() {
        return Err(fail(format!(
            "HILRIG_CATALOG_CERT_FILE {}: no certificate in it",
            cert_file.display()
        )));
    }
    let mode = std::fs::metadata(key_file)
        .map_err(|e| {
            fail(format!(
                "HILRIG_CATALOG_KEY_FILE {}: {e}",
                key_file.display()
            ))
        })?
        .permissions()
        .mode();
    if mode & 0o077 != 0 {
        return Err(fail(format!(
            "HILRIG_CATALOG_KEY_FILE {}: mode {:04o} lets other users read the rig's key; \
             `chmod 600` it",
            key_file.display(),
            mode & 0o7777
        )));
    }
    let key = PrivateKeyDer::from_pem_file(key_file).map_err(|e| {
        fail(format!(
            "HILRIG_CATALOG_KEY_FILE {}: {e}",
            key_file.display()
        ))
    })?;
    Ok((certs, key))
}

fn fail(what: String) -> FleetError {
    FleetError::Tls(what)
}

fn roots_from(file: &Path) -> Result<rustls::RootCertStore, FleetError> {
    let mut roots = rustls::RootCertStore::empty();
    let certs = CertificateDer::pem_file_iter(file)
        .map_err(|e| fail(format!("{}: {e}", file.display())))?;
    for cert in certs {
        let cert = cert.map_err(|e| fail(format!("{}: {e}", file.display())))?;
        roots
            .add(cert)
            .map_err(|e| fail(format!("{}: {e}", file.display())))?;
    }
    if roots.is_empty() {
        return Err(fail(format!("{}: no certificate in it", file.display())));
    }
    Ok(roots)
}

fn host_roots() -> rustls::RootCertStore {
    let mut roots = rustls::RootCertStore::empty();
    let found = rustls_native_certs::load_native_certs();
    roots.add_parsable_certificates(found.certs);
    roots
}

/// The connector for `options`.
pub fn connector(options: &TlsOptions) -> Result<MakeRustlsConnect, FleetError> {
    let roots = match &options.ca_file {
        Some(file) => roots_from(file)?,
        None => host_roots(),
    };
    let provider = Arc::new(rustls::crypto::aws_lc_rs::default_provider());
    let builder = rustls::ClientConfig::builder_with_provider(provider)
        .with_safe_default_protocol_versions()
        .map_err(|e| fail(e.to_string()))?
        .with_root_certificates(roots);
    let config = match (&options.cert_file, &options.key_file) {
        (None, None) => builder.with_no_client_auth(),
        (Some(cert), Some(key)) => {
            let (certs, key) = client_identity(cert, key)?;
            builder
                .with_client_auth_cert(certs, key)
                .map_err(|e| fail(format!("the rig's certificate and key: {e}")))?
        }
        _ => {
            return Err(fail(
                "HILRIG_CATALOG_CERT_FILE and HILRIG_CATALOG_KEY_FILE go together: give both \
                 (the rig's certificate and its key) or neither"
                    .into(),
            ));
        }
    };
    Ok(MakeRustlsConnect::new(config))
}

//! TLS to the fleet's catalog (rustls, through `tokio-postgres-rustls`).
//!
//! The URL's `sslmode` decides: `disable` never encrypts; `prefer` (the client's default)
//! encrypts when the server offers it, and then verifies its certificate; `require` refuses a
//! server that does not. The certificate is verified against the PEM file
//! `HILRIG_CATALOG_CA_FILE` names (a lab's own CA), else against the host's trusted roots; the
//! name checked is the URL's host. There is no "encrypt but trust anyone" mode.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use rustls::pki_types::CertificateDer;
use rustls::pki_types::pem::PemObject;
use tokio_postgres_rustls::MakeRustlsConnect;

use crate::FleetError;

/// Which roots verify the catalog's certificate.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct TlsOptions {
    /// A PEM file of the CA(s) to trust instead of the host's roots.
    pub ca_file: Option<PathBuf>,
}

impl TlsOptions {
    /// From `HILRIG_CATALOG_CA_FILE`.
    pub fn from_env() -> Self {
        Self {
            ca_file: std::env::var_os("HILRIG_CATALOG_CA_FILE").map(PathBuf::from),
        }
    }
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
    let config = rustls::ClientConfig::builder_with_provider(provider)
        .with_safe_default_protocol_versions()
        .map_err(|e| fail(e.to_string()))?
        .with_root_certificates(roots)
        .with_no_client_auth();
    Ok(MakeRustlsConnect::new(config))
}

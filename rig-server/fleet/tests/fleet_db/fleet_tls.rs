//! TLS to the fleet's catalog, on a real PostgreSQL that admits TCP clients over TLS only: the
//! lab's CA verifies it, a plain connection is refused by the server, a certificate from
//! another CA is refused by the client.

#![allow(clippy::unwrap_used)] // test code: a failed unwrap is a failed test

use rig_fleet::cluster::Cluster;
use rig_fleet::tls::TlsOptions;
use rig_fleet::{Db, FleetError};

fn with_ca(file: std::path::PathBuf) -> TlsOptions {
    TlsOptions {
        ca_file: Some(file),
        ..TlsOptions::default()
    }
}

/// Whether this connection's session is encrypted, as the server sees it.
fn encrypted(db: &mut Db) -> bool {
    db.run(|c| {
        c.query_one(
            "SELECT ssl FROM pg_stat_ssl WHERE pid = pg_backend_pid()",
            &[],
        )
    })
    .unwrap()
    .get(0)
}

#[test]
fn the_catalog_over_tls_is_verified_against_the_labs_ca_and_plain_tcp_is_refused() {
    let pg = Cluster::start_tls().expect("throwaway PostgreSQL with TLS");
    let url = format!("{}?sslmode=require", pg.url());
    let mut db = Db::open_with(&url, &with_ca(pg.ca_file())).unwrap();
    assert!(encrypted(&mut db), "the session is not encrypted");
    // The default mode (prefer) encrypts too, once the server offers it.
    let mut db = Db::open_with(&pg.url(), &with_ca(pg.ca_file())).unwrap();
    assert!(encrypted(&mut db));

    // Without TLS the server turns the client away.
    let plain = format!("{}?sslmode=disable", pg.url());
    let err = Db::open_with(&plain, &TlsOptions::default())
        .err()
        .expect("refused");
    let text = err.to_string();
    eprintln!("plain TCP: {text}");
    assert!(
        text.contains("no encryption") || text.contains("pg_hba"),
        "{text}"
    );

    // A certificate the lab's CA did not sign is refused by the client.
    let err = Db::open_with(&url, &with_ca(pg.other_ca_file()))
        .err()
        .expect("refused");
    assert!(matches!(err, FleetError::Db { .. }), "{err}");
    let text = err.to_string();
    eprintln!("another CA: {text}");
    assert!(
        text.contains("UnknownIssuer") || text.contains("certificate"),
        "{text}"
    );

    // A CA file that is not there is named.
    let err = Db::open_with(&url, &with_ca("/nonexistent/ca.pem".into()))
        .err()
        .expect("refused");
    assert!(err.to_string().contains("/nonexistent/ca.pem"), "{err}");
}

#[test]
fn a_server_that_asks_for_certificates_admits_the_rig_by_its_own_and_no_other() {
    use std::os::unix::fs::PermissionsExt;
    let pg =
        Cluster::start_tls_client_certs().expect("throwaway PostgreSQL with client certificates");
    let url = format!("{}?sslmode=require", pg.url());
    let (cert, key) = pg.client_cert(false);
    let with = |cert: &std::path::Path, key: &std::path::Path| TlsOptions {
        ca_file: Some(pg.ca_file()),
        cert_file: Some(cert.to_path_buf()),
        key_file: Some(key.to_path_buf()),
    };
    // Its certificate, signed by the lab's CA for the user in the URL: admitted, encrypted.
    let mut db = Db::open_with(&url, &with(&cert, &key)).unwrap();
    assert!(encrypted(&mut db));
    let user: String = db
        .run(|c| c.query_one("SELECT current_user::text", &[]))
        .unwrap()
        .get(0);
    assert_eq!(user, "hilrig");

    // No certificate: the server turns the rig away.
    let err = Db::open_with(&url, &with_ca(pg.ca_file()))
        .err()
        .expect("refused");
    eprintln!("no certificate: {err}");
    assert!(matches!(err, FleetError::Db { .. }), "{err}");

    // A certificate another CA signed: refused too.
    let (other_cert, other_key) = pg.client_cert(true);
    let err = Db::open_with(&url, &with(&other_cert, &other_key))
        .err()
        .expect("refused");
    eprintln!("another CA's certificate: {err}");
    assert!(matches!(err, FleetError::Db { .. }), "{err}");

    // A key other users can read is refused before anything is sent, naming the fix.
    std::fs::set_permissions(&key, std::fs::Permissions::from_mode(0o644)).unwrap();
    let err = Db::open_with(&url, &with(&cert, &key))
        .err()
        .expect("refused");
    let text = err.to_string();
    assert!(
        text.contains("HILRIG_CATALOG_KEY_FILE") && text.contains("chmod 600"),
        "{text}"
    );
    std::fs::set_permissions(&key, std::fs::Permissions::from_mode(0o600)).unwrap();

    // A certificate without its key (or a key without its certificate) names both variables.
    let half = TlsOptions {
        cert_file: Some(cert.clone()),
        ..with_ca(pg.ca_file())
    };
    let text = Db::open_with(&url, &half)
        .err()
        .expect("refused")
        .to_string();
    assert!(
        text.contains("HILRIG_CATALOG_CERT_FILE") && text.contains("HILRIG_CATALOG_KEY_FILE"),
        "{text}"
    );
}

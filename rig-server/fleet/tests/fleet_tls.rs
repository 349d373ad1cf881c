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

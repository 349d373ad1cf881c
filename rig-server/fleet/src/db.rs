//! One connection to the fleet's catalog that comes back after the database restarts.
//!
//! Every request goes through [`Db::run`]: on a connection error (the server restarting, the
//! network cut) the client is dropped and the next request connects again; the caller decides
//! whether to ask again (a worker holding a finished trial does, for three leases). SQL errors
//! (a constraint, a bug) are returned as they are.

use std::str::FromStr;
use std::time::Duration;

use postgres::Client;
use postgres::config::SslMode;
use postgres::fallible_iterator::FallibleIterator;

use crate::tls::TlsOptions;
use crate::{FleetError, redact};

/// What the server or the connection said, whole: the server's message with its detail and
/// hint (the client's own text is just "db error"), else the chain of causes.
pub fn describe(e: &postgres::Error) -> String {
    rig_catalog::db::describe_postgres(e)
}

pub use rig_catalog::db::is_connection_error;

/// The catalog's password from the environment, so it is never in a process's arguments:
/// `PGPASSWORD`, or the first line of the file `HILRIG_CATALOG_PASSWORD_FILE` names (a secret
/// mounted by systemd's `LoadCredential` or Kubernetes).
fn password_from_env() -> Result<Option<String>, FleetError> {
    if let Ok(p) = std::env::var("PGPASSWORD") {
        return Ok(Some(p));
    }
    let Some(file) = std::env::var_os("HILRIG_CATALOG_PASSWORD_FILE") else {
        return Ok(None);
    };
    let text = std::fs::read_to_string(&file).map_err(|source| FleetError::Io {
        path: file.into(),
        source,
    })?;
    Ok(text.lines().next().map(str::to_string))
}

/// A connection to the fleet's catalog.
pub struct Db {
    config: postgres::Config,
    /// `None` with `sslmode=disable`.
    tls: Option<tokio_postgres_rustls::MakeRustlsConnect>,
    url: String,
    client: Option<Client>,
    listening: Vec<String>,
}

impl Db {
    /// Connect to `url` and bring its schema to this build's version.
    pub fn open(url: &str) -> Result<Self, FleetError> {
        Self::open_with(url, &TlsOptions::from_env())
    }

    /// [`Db::open`] with these TLS roots.
    pub fn open_with(url: &str, tls: &TlsOptions) -> Result<Self, FleetError> {
        let mut db = Self::connect_with(url, tls)?;
        crate::schema::migrate(&mut db, crate::schema::MIGRATIONS.len())?;
        Ok(db)
    }

    /// Connect to `url` without touching its schema.
    pub fn connect(url: &str) -> Result<Self, FleetError> {
        Self::connect_with(url, &TlsOptions::from_env())
    }

    /// [`Db::connect`] with these TLS roots.
    pub fn connect_with(url: &str, tls: &TlsOptions) -> Result<Self, FleetError> {
        let mut db = Self::configured(url, tls)?;
        db.client()?;
        Ok(db)
    }

    /// The settings [`Db::connect_with`] connects with (the URL read, the password from the
    /// environment, TLS), not connected yet: for [`Db::connector`] alone.
    pub fn configured(url: &str, tls: &TlsOptions) -> Result<Self, FleetError> {
        let mut config = postgres::Config::from_str(url).map_err(|e| {
            // The parser's message may quote the URL; say it without the password.
            FleetError::Url(format!("{}: {e}", redact(url)).replace(url, &redact(url)))
        })?;
        if config.get_connect_timeout().is_none() {
            config.connect_timeout(Duration::from_secs(5));
        }
        if config.get_password().is_none()
            && let Some(password) = password_from_env()?
        {
            config.password(password);
        }
        if config.get_options().is_none() {
            // The server's notices (`… already exists, skipping`) are not the operator's news.
            // A statement the server cannot finish in the time a caller waits for it
            // (`rig_catalog::db::PG_ANSWER`) is cancelled there too.
            config.options(&format!(
                "-c client_min_messages=warning -c statement_timeout={}",
                rig_catalog::db::PG_ANSWER.as_millis()
            ));
        }
        if config.get_application_name().is_none() {
            config.application_name("hilrig");
        }
        let tls = match config.get_ssl_mode() {
            SslMode::Disable => None,
            _ => Some(crate::tls::connector(tls)?),
        };
        Ok(Self {
            config,
            tls,
            url: redact(url),
            client: None,
            listening: Vec::new(),
        })
    }

    /// Makes new connections with this one's settings (TLS, password, options).
    pub fn connector(
        &self,
    ) -> impl Fn() -> Result<Client, postgres::Error> + Send + 'static + use<> {
        let config = self.config.clone();
        let tls = self.tls.clone();
        move || match &tls {
            Some(tls) => config.connect(tls.clone()),
            None => config.connect(postgres::NoTls),
        }
    }

    /// The catalog's URL, its password hidden.
    pub fn url(&self) -> &str {
        &self.url
    }

    fn err(&self, source: postgres::Error) -> FleetError {
        FleetError::Db {
            url: self.url.clone(),
            source,
        }
    }

    fn client(&mut self) -> Result<&mut Client, FleetError> {
        if self.client.as_ref().is_some_and(Client::is_closed) {
            self.client = None;
        }
        if self.client.is_none() {
            let connected = match &self.tls {
                Some(tls) => self.config.connect(tls.clone()),
                None => self.config.connect(postgres::NoTls),
            };
            let mut client = connected.map_err(|e| self.err(e))?;
            for channel in &self.listening {
                client
                    .batch_execute(&format!("LISTEN {channel}"))
                    .map_err(|e| self.err(e))?;
            }
            self.client = Some(client);
        }
        match self.client.as_mut() {
            Some(c) => Ok(c),
            None => unreachable!("connected just above"),
        }
    }

    /// Run `f` on the connection (connecting first if it was lost).
    pub fn run<T>(
        &mut self,
        f: impl FnOnce(&mut Client) -> Result<T, postgres::Error>,
    ) -> Result<T, FleetError> {
        let client = self.client()?;
        match f(client) {
            Ok(v) => Ok(v),
            Err(e) => {
                if is_connection_error(&e) {
                    self.client = None;
                }
                Err(self.err(e))
            }
        }
    }

    /// `LISTEN` on `channel`, on this connection and every later one.
    pub fn listen(&mut self, channel: &str) -> Result<(), FleetError> {
        if !self.listening.iter().any(|c| c == channel) {
            self.listening.push(channel.to_string());
            let sql = format!("LISTEN {channel}");
            self.run(|c| c.batch_execute(&sql))?;
        }
        Ok(())
    }

    /// Wait up to `timeout` for a notification on a channel this connection listens on; true
    /// when one came (every one pending is consumed).
    pub fn wait(&mut self, timeout: Duration) -> Result<bool, FleetError> {
        self.run(|c| {
            let mut notes = c.notifications();
            let got = notes.timeout_iter(timeout).next()?.is_some();
            while notes.iter().next()?.is_some() {}
            Ok(got)
        })
    }
}

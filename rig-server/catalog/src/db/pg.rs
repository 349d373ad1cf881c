//! The PostgreSQL connection's own thread, and the bounded wait for its answers.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use super::{Connector, DbError};

/// The connection and how to make it again.
pub(super) struct PgConnection {
    pub(super) client: Option<postgres::Client>,
    pub(super) connect: Option<Connector>,
}

/// A statement for the connection's thread.
type Job = Box<dyn FnOnce(&mut PgConnection) + Send>;

/// A PostgreSQL connection on a thread of its own, made again after it is lost (the server
/// restarted, the network was cut) when a [`Connector`] was given, at the next statement
/// outside a transaction.
///
/// The synchronous client runs a runtime of its own for each call, which panics when called
/// from a thread that drives an async runtime (the server's handlers); its own thread never
/// does, and the caller only waits on a channel. The thread ends when the [`Db`] is dropped.
///
/// A caller waits at most [`PG_ANSWER`] for its answer. While one statement has been waiting
/// longer than that, later ones fail at once instead of queuing behind it: a frozen server
/// makes every call fail fast with [`DbError::Unresponsive`], never hang its caller.
pub(super) struct Pg {
    jobs: std::sync::mpsc::Sender<Job>,
    /// When the statement in progress started (ms after `epoch`, plus one); 0 when idle.
    busy_since: Arc<AtomicU64>,
    epoch: Instant,
}

/// The longest a caller waits for PostgreSQL to answer one statement; also the server-side
/// `statement_timeout` the catalog's connections are made with.
pub const PG_ANSWER: Duration = Duration::from_secs(5);

impl Pg {
    pub(super) fn start(conn: PgConnection) -> Result<Self, DbError> {
        let (jobs, todo) = std::sync::mpsc::channel::<Job>();
        let busy_since = Arc::new(AtomicU64::new(0));
        let epoch = Instant::now();
        let busy = Arc::clone(&busy_since);
        std::thread::Builder::new()
            .name("catalog-pg".into())
            .spawn(move || {
                let mut conn = conn;
                for job in todo {
                    busy.store(epoch.elapsed().as_millis() as u64 + 1, Ordering::SeqCst);
                    job(&mut conn);
                    busy.store(0, Ordering::SeqCst);
                }
            })
            .map_err(|e| DbError::Thread(e.to_string()))?;
        Ok(Self {
            jobs,
            busy_since,
            epoch,
        })
    }

    /// How long the statement in progress has waited, if one is.
    fn stuck_for(&self) -> Option<Duration> {
        let since = self.busy_since.load(Ordering::SeqCst);
        (since > 0).then(|| {
            self.epoch
                .elapsed()
                .saturating_sub(Duration::from_millis(since - 1))
        })
    }

    /// Run `f` on the connection's thread and wait for it; `in_transaction`: a lost connection
    /// is the transaction's error, not made again.
    pub(super) fn run<T: Send + 'static>(
        &self,
        in_transaction: bool,
        f: impl FnOnce(&mut postgres::Client) -> Result<T, postgres::Error> + Send + 'static,
    ) -> Result<T, DbError> {
        let (answer, answered) = std::sync::mpsc::sync_channel(1);
        let job: Job = Box::new(move |conn: &mut PgConnection| {
            let lost = conn.client.as_ref().is_none_or(postgres::Client::is_closed);
            if lost
                && !in_transaction
                && let Some(connect) = &conn.connect
            {
                match connect() {
                    Ok(c) => conn.client = Some(c),
                    Err(e) => {
                        let _ = answer.send(Err(DbError::from(e)));
                        return;
                    }
                }
            }
            let out = match conn.client.as_mut() {
                Some(c) => f(c).map_err(DbError::from),
                None => Err(DbError::Missing("the PostgreSQL connection (lost)")),
            };
            let _ = answer.send(out);
        });
        if let Some(stuck) = self.stuck_for().filter(|s| *s > PG_ANSWER) {
            return Err(DbError::Unresponsive(format!(
                "PostgreSQL has not answered a statement for {:.1} s",
                stuck.as_secs_f64()
            )));
        }
        self.jobs
            .send(job)
            .map_err(|_| DbError::Thread("the connection's thread has ended".into()))?;
        match answered.recv_timeout(PG_ANSWER) {
            Ok(out) => out,
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) => Err(DbError::Unresponsive(format!(
                "PostgreSQL did not answer within {} s",
                PG_ANSWER.as_secs()
            ))),
            Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => Err(DbError::Thread(
                "the connection's thread ended mid-statement".into(),
            )),
        }
    }
}

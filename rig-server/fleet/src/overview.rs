//! The fleet at a glance, for the dashboard: every worker with its board, heartbeat, the trials
//! it holds and whether it acknowledged the latest e-stop change; the latest batches' progress.

use serde::Serialize;

use crate::{Db, FleetError, estop};

/// One worker as the dashboard shows it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct WorkerView {
    /// Its name.
    pub name: String,
    /// The board it flies.
    pub board: String,
    /// Extra classes it claims, comma-separated.
    pub tags: String,
    /// Trials at once.
    pub slots: i32,
    /// Its host.
    pub host: String,
    /// `up` or `stopped`.
    pub state: String,
    /// Seconds since its last heartbeat.
    pub heartbeat_age_s: f64,
    /// The trials it holds now.
    pub flying: Vec<String>,
    /// Whether the e-stop holds it.
    pub estop_latched: bool,
    /// Whether its own e-stop (not the whole fleet's) is latched.
    pub estop_own: bool,
    /// Whether it acknowledged the latest e-stop change that concerns it (live workers only).
    pub estop_acknowledged: bool,
}

/// One batch's progress.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BatchView {
    /// Batch id.
    pub batch_id: String,
    /// Plan name.
    pub name: String,
    /// Queued, ms since the Unix epoch.
    pub created_ms: i64,
    /// Planned trials.
    pub total: i64,
    /// Slots with a completed or crashed attempt.
    pub finished: i64,
    /// Attempts flying now.
    pub flying: i64,
}

/// A rig whose own catalog is a schema of this database (`serve --catalog`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RigView {
    /// Its schema.
    pub schema: String,
    /// Trials in its catalog.
    pub trials: i64,
    /// Of which queued.
    pub queued: i64,
    /// The trial it flies now.
    pub running: Option<String>,
    /// Whether its own e-stop latch is set.
    pub estop_latched: bool,
    /// When its last trial ended, ms since the Unix epoch.
    pub last_finished_ms: Option<i64>,
    /// Why its catalog could not be read (a schema newer or older than this build's).
    pub error: Option<String>,
}

/// The fleet.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Overview {
    /// The catalog, its password hidden.
    pub catalog: String,
    /// Whether the e-stop for every worker is latched.
    pub estop_latched: bool,
    /// Every worker that ever registered, by name.
    pub workers: Vec<WorkerView>,
    /// The ten newest batches.
    pub batches: Vec<BatchView>,
    /// The rigs that keep their own catalog here, by schema.
    pub rigs: Vec<RigView>,
}

/// Every schema of the database that holds a rig's catalog, read at a glance.
fn rigs(db: &mut Db) -> Result<Vec<RigView>, FleetError> {
    let schemas: Vec<String> = db
        .run(|c| {
            c.query(
                "SELECT table_schema::text FROM information_schema.tables
                 WHERE table_name = 'rig_catalog_schema' ORDER BY 1",
                &[],
            )
        })?
        .iter()
        .map(|r| r.get(0))
        .collect();
    let mut out = Vec::new();
    // Only names the rig makes (`own_catalog`), so the name is safe in the statement's text.
    for schema in schemas
        .into_iter()
        .filter(|s| crate::own_catalog::valid_schema(s))
    {
        let sql = format!(
            "SELECT (SELECT count(*) FROM {schema}.trials),
                    (SELECT count(*) FROM {schema}.trials WHERE status = 'queued'),
                    (SELECT id FROM {schema}.trials WHERE status = 'running' LIMIT 1),
                    COALESCE((SELECT latched <> 0 FROM {schema}.estop WHERE id = 1), false),
                    (SELECT max(finished_ms) FROM {schema}.trials)"
        );
        let view = match db.run(|c| c.query_one(&sql, &[])) {
            Ok(r) => RigView {
                schema,
                trials: r.get(0),
                queued: r.get(1),
                running: r.get(2),
                estop_latched: r.get(3),
                last_finished_ms: r.get(4),
                error: None,
            },
            Err(e) => RigView {
                schema,
                trials: 0,
                queued: 0,
                running: None,
                estop_latched: false,
                last_finished_ms: None,
                error: Some(e.to_string()),
            },
        };
        out.push(view);
    }
    Ok(out)
}

/// Read the overview.
pub fn overview(db: &mut Db) -> Result<Overview, FleetError> {
    let acks = estop::acknowledgements(db)?;
    let (estop_latched, _) = estop::holds(db, "*")?;
    let own: Vec<String> = db
        .run(|c| {
            c.query(
                "SELECT scope FROM fleet_estop WHERE latched AND scope <> '*'",
                &[],
            )
        })?
        .iter()
        .map(|r| r.get(0))
        .collect();
    let rows = db.run(|c| {
        c.query(
            "SELECT w.name, w.board, w.tags, w.slots, w.host, w.state,
                    extract(epoch FROM now() - w.heartbeat)::float8,
                    COALESCE((SELECT array_agg(a.trial_id ORDER BY a.trial_id) FROM fleet_attempts a
                              WHERE a.worker = w.name AND a.status = 'running'), '{}')
             FROM fleet_workers w ORDER BY w.name",
            &[],
        )
    })?;
    let workers = rows
        .iter()
        .map(|r| {
            let name: String = r.get(0);
            let ack = acks.iter().find(|a| a.worker == name);
            WorkerView {
                board: r.get(1),
                tags: r.get(2),
                slots: r.get(3),
                host: r.get(4),
                state: r.get(5),
                heartbeat_age_s: r.get(6),
                flying: r.get(7),
                estop_latched: ack.is_some_and(|a| a.latched),
                estop_acknowledged: ack.is_none_or(|a| a.acknowledged),
                estop_own: own.contains(&name),
                name,
            }
        })
        .collect();
    let rows = db.run(|c| {
        c.query(
            "SELECT b.batch_id, b.name, b.created_ms,
                    (SELECT count(*) FROM fleet_slots s WHERE s.batch_id = b.batch_id),
                    (SELECT count(DISTINCT a.slot) FROM fleet_attempts a
                     WHERE a.batch_id = b.batch_id AND a.status IN ('completed', 'crashed')),
                    (SELECT count(*) FROM fleet_attempts a
                     WHERE a.batch_id = b.batch_id AND a.status = 'running')
             FROM fleet_batches b ORDER BY b.created_ms DESC, b.batch_id DESC LIMIT 10",
            &[],
        )
    })?;
    let batches = rows
        .iter()
        .map(|r| BatchView {
            batch_id: r.get(0),
            name: r.get(1),
            created_ms: r.get(2),
            total: r.get(3),
            finished: r.get(4),
            flying: r.get(5),
        })
        .collect();
    Ok(Overview {
        catalog: db.url().to_string(),
        estop_latched,
        workers,
        batches,
        rigs: rigs(db)?,
    })
}

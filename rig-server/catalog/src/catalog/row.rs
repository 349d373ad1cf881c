//! A trial's row as the catalog holds it, and its reading into a [`TrialRow`].

use crate::db::{DbError, Row};

use rig_core::abort::AbortCode;
use rig_core::engine::TrialReport;

use super::{CatalogError, CatalogStatus, TrialRow};

/// The columns every trial query selects, in [`RawRow::read`]'s order.
pub(super) const ROW_COLUMNS: &str = "id, batch_id, status, abort_reason, config_json, board, controller, \
     scenario, seed, rate_hz, duration_s, created_ms, started_ms, finished_ms, report_json, mcap, \
     abort_code";

/// A row as read, before its JSON columns are parsed.
pub(super) struct RawRow {
    id: String,
    batch_id: Option<String>,
    status: String,
    abort_reason: Option<String>,
    config_json: String,
    board: String,
    controller: String,
    scenario: String,
    seed: i64,
    rate_hz: f64,
    duration_s: f64,
    created_ms: i64,
    started_ms: Option<i64>,
    finished_ms: Option<i64>,
    report_json: Option<String>,
    mcap: Option<String>,
    abort_code: Option<String>,
}

impl RawRow {
    pub(super) fn read(r: &Row) -> Result<Self, DbError> {
        Ok(Self {
            id: r.get(0)?,
            batch_id: r.get(1)?,
            status: r.get(2)?,
            abort_reason: r.get(3)?,
            config_json: r.get(4)?,
            board: r.get(5)?,
            controller: r.get(6)?,
            scenario: r.get(7)?,
            seed: r.get(8)?,
            rate_hz: r.get(9)?,
            duration_s: r.get(10)?,
            created_ms: r.get(11)?,
            started_ms: r.get(12)?,
            finished_ms: r.get(13)?,
            report_json: r.get(14)?,
            mcap: r.get(15)?,
            abort_code: r.get(16)?,
        })
    }

    pub(super) fn parse(self, at: &str) -> Result<TrialRow, CatalogError> {
        let bad = |column, source| CatalogError::BadJson {
            at: at.to_string(),
            id: self.id.clone(),
            column,
            source,
        };
        let config = serde_json::from_str(&self.config_json).map_err(|e| bad("config_json", e))?;
        let report = match &self.report_json {
            Some(s) => Some(serde_json::from_str(s).map_err(|e| bad("report_json", e))?),
            None => None,
        };
        // An unknown status can only come from a newer writer; show it as aborted, not fail.
        let status = CatalogStatus::from_name(&self.status).unwrap_or(CatalogStatus::Aborted);
        Ok(TrialRow {
            id: self.id,
            batch_id: self.batch_id,
            status,
            abort_code: self
                .abort_code
                .as_deref()
                .and_then(AbortCode::from_name)
                .or_else(|| report.as_ref().and_then(|r: &TrialReport| r.abort_code)),
            abort_reason: self.abort_reason,
            config,
            board: self.board,
            controller: self.controller,
            scenario: self.scenario,
            seed: self.seed as u64,
            rate_hz: self.rate_hz,
            duration_s: self.duration_s,
            created_ms: self.created_ms,
            started_ms: self.started_ms,
            finished_ms: self.finished_ms,
            report,
            has_mcap: self.mcap.is_some(),
        })
    }
}

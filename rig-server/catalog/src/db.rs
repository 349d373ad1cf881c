//! The catalog's SQL on either backend: the embedded SQLite file (a single rig's default) or a
//! PostgreSQL database. Each statement is written once, in the part of SQL both read alike:
//! `?N` placeholders (sent to PostgreSQL as `$N`), `BIGINT`, `DOUBLE PRECISION` and `TEXT`
//! columns (SQLite's INTEGER, REAL and TEXT affinities), `ON CONFLICT DO NOTHING`,
//! `RETURNING`, `UPDATE … FROM`, window functions; nothing of `rowid`, `json_each` or `PRAGMA`
//! outside this module and the migration runner.
//!
//! Values cross as [`Value`]: integers, doubles, text and NULL. A row is read by position into
//! the Rust type the caller names; a column that holds something else is an error that says
//! which column and what it held, never a silent default.

use std::cell::Cell;

/// One value bound to a statement or read from a row.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    /// SQL NULL.
    Null,
    /// An integer (booleans are 0 and 1).
    Int(i64),
    /// A double.
    Real(f64),
    /// Text.
    Text(String),
}

impl Value {
    fn kind(&self) -> &'static str {
        match self {
            Value::Null => "NULL",
            Value::Int(_) => "an integer",
            Value::Real(_) => "a double",
            Value::Text(_) => "text",
        }
    }
}

impl From<i64> for Value {
    fn from(v: i64) -> Self {
        Value::Int(v)
    }
}
impl From<u32> for Value {
    fn from(v: u32) -> Self {
        Value::Int(i64::from(v))
    }
}
impl From<bool> for Value {
    fn from(v: bool) -> Self {
        Value::Int(i64::from(v))
    }
}
impl From<f64> for Value {
    fn from(v: f64) -> Self {
        Value::Real(v)
    }
}
impl From<&str> for Value {
    fn from(v: &str) -> Self {
        Value::Text(v.to_string())
    }
}
impl From<String> for Value {
    fn from(v: String) -> Self {
        Value::Text(v)
    }
}
impl From<&String> for Value {
    fn from(v: &String) -> Self {
        Value::Text(v.clone())
    }
}
impl<T: Into<Value>> From<Option<T>> for Value {
    fn from(v: Option<T>) -> Self {
        v.map_or(Value::Null, Into::into)
    }
}

/// Bind a list of values: `params![a, b, c]`.
macro_rules! params {
    ($($v:expr),* $(,)?) => {
        &[$($crate::db::Value::from($v)),*]
    };
}
pub(crate) use params;

/// A type a column is read into.
pub trait FromValue: Sized {
    /// What the type is, for the error.
    const WHAT: &'static str;
    /// `None`: the value is not one of these.
    fn from_value(v: &Value) -> Option<Self>;
}

impl FromValue for i64 {
    const WHAT: &'static str = "an integer";
    fn from_value(v: &Value) -> Option<Self> {
        match v {
            Value::Int(i) => Some(*i),
            _ => None,
        }
    }
}
impl FromValue for u32 {
    const WHAT: &'static str = "an integer from 0 to 4294967295";
    fn from_value(v: &Value) -> Option<Self> {
        i64::from_value(v).and_then(|i| u32::try_from(i).ok())
    }
}
impl FromValue for bool {
    const WHAT: &'static str = "0 or 1";
    fn from_value(v: &Value) -> Option<Self> {
        match v {
            Value::Int(0) => Some(false),
            Value::Int(1) => Some(true),
            _ => None,
        }
    }
}
impl FromValue for f64 {
    const WHAT: &'static str = "a number";
    fn from_value(v: &Value) -> Option<Self> {
        match v {
            Value::Real(f) => Some(*f),
            // SQLite stores a whole REAL written as an integer literal as one.
            Value::Int(i) => Some(*i as f64),
            _ => None,
        }
    }
}
impl FromValue for String {
    const WHAT: &'static str = "text";
    fn from_value(v: &Value) -> Option<Self> {
        match v {
            Value::Text(s) => Some(s.clone()),
            _ => None,
        }
    }
}
impl<T: FromValue> FromValue for Option<T> {
    const WHAT: &'static str = T::WHAT;
    fn from_value(v: &Value) -> Option<Self> {
        match v {
            Value::Null => Some(None),
            v => T::from_value(v).map(Some),
        }
    }
}

/// One row of a result.
#[derive(Debug, Clone, PartialEq)]
pub struct Row(Vec<Value>);

impl Row {
    /// Column `i` (from 0) as a `T`.
    pub fn get<T: FromValue>(&self, i: usize) -> Result<T, DbError> {
        let v = self.0.get(i).unwrap_or(&Value::Null);
        T::from_value(v).ok_or_else(|| DbError::Column {
            column: i,
            expected: T::WHAT,
            found: v.kind(),
        })
    }
}

/// What a backend said, or a column that held the wrong type.
#[derive(Debug, thiserror::Error)]
pub enum DbError {
    /// SQLite failed.
    #[error("{0}")]
    Sqlite(#[from] rusqlite::Error),
    /// PostgreSQL failed (its message, detail and hint).
    #[error("{}", describe_postgres(.0))]
    Postgres(#[from] postgres::Error),
    /// The PostgreSQL connection's thread could not start, or has ended.
    #[error("{0}")]
    Thread(String),
    /// PostgreSQL did not answer within [`PG_ANSWER`] (the server is stopped, frozen or cut
    /// off). A write that timed out may still apply once the server answers again.
    #[error("{0}")]
    Unresponsive(String),
    /// A row that must be there is not (the latch's, after its migration).
    #[error("{0} is missing")]
    Missing(&'static str),
    /// A column held something the reader did not expect.
    #[error("column {column} holds {found}, expected {expected}")]
    Column {
        /// Position in the row, from 0.
        column: usize,
        /// What the reader asked for.
        expected: &'static str,
        /// What was there.
        found: &'static str,
    },
}

/// Whether `e` is the connection failing (the server restarting or shutting down, the network
/// cut) rather than the request, so that the same request may succeed after a reconnect.
pub fn is_connection_error(e: &postgres::Error) -> bool {
    if e.is_closed() {
        return true;
    }
    if let Some(db) = e.as_db_error() {
        // Class 08: connection exception; 57P: the server shutting down or starting.
        let code = db.code().code();
        return code.starts_with("08") || code.starts_with("57P");
    }
    std::error::Error::source(e).is_some_and(|s| s.is::<std::io::Error>())
}

/// The server's message with its detail and hint (the client's own text is "db error").
pub fn describe_postgres(e: &postgres::Error) -> String {
    let Some(db) = e.as_db_error() else {
        let mut s = e.to_string();
        let mut cause = std::error::Error::source(e);
        while let Some(c) = cause {
            s.push_str(&format!(": {c}"));
            cause = c.source();
        }
        return s;
    };
    let mut s = format!("{}: {}", db.severity(), db.message());
    if let Some(d) = db.detail() {
        s.push_str(&format!(" ({d})"));
    }
    if let Some(h) = db.hint() {
        s.push_str(&format!("; hint: {h}"));
    }
    s
}

/// Which backend a connection is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dialect {
    /// The embedded SQLite file.
    Sqlite,
    /// A PostgreSQL database.
    Postgres,
}

/// Makes a new PostgreSQL connection, set up for the catalog (its TLS, its `search_path`).
pub type Connector = Box<dyn Fn() -> Result<postgres::Client, postgres::Error> + Send>;

mod pg;
pub use pg::PG_ANSWER;
use pg::{Pg, PgConnection};

enum Backend {
    Sqlite(rusqlite::Connection),
    // Boxed: a client is several times a SQLite connection's size.
    Postgres(Box<Pg>),
}

/// A connection to the catalog's database.
pub struct Db {
    backend: Backend,
    /// Open [`Db::transaction`]s: an inner one joins the outer one.
    depth: Cell<u32>,
}

/// `?N` → `$N` for PostgreSQL (the catalog's statements hold no `?` in a literal).
fn to_postgres(sql: &str) -> String {
    let mut out = String::with_capacity(sql.len());
    let mut chars = sql.chars().peekable();
    while let Some(c) = chars.next() {
        if c == '?' && chars.peek().is_some_and(char::is_ascii_digit) {
            out.push('$');
        } else {
            out.push(c);
        }
    }
    out
}

impl rusqlite::ToSql for Value {
    fn to_sql(&self) -> rusqlite::Result<rusqlite::types::ToSqlOutput<'_>> {
        use rusqlite::types::{ToSqlOutput, Value as V, ValueRef};
        Ok(match self {
            Value::Null => ToSqlOutput::Owned(V::Null),
            Value::Int(i) => ToSqlOutput::Owned(V::Integer(*i)),
            Value::Real(f) => ToSqlOutput::Owned(V::Real(*f)),
            Value::Text(s) => ToSqlOutput::Borrowed(ValueRef::Text(s.as_bytes())),
        })
    }
}

impl postgres::types::ToSql for Value {
    fn to_sql(
        &self,
        ty: &postgres::types::Type,
        out: &mut bytes::BytesMut,
    ) -> Result<postgres::types::IsNull, Box<dyn std::error::Error + Sync + Send>> {
        use postgres::types::Type;
        match self {
            Value::Null => Ok(postgres::types::IsNull::Yes),
            Value::Int(i) => match *ty {
                Type::INT2 => i16::try_from(*i)?.to_sql(ty, out),
                Type::INT4 => i32::try_from(*i)?.to_sql(ty, out),
                Type::BOOL => (*i != 0).to_sql(ty, out),
                Type::FLOAT8 => (*i as f64).to_sql(ty, out),
                Type::INT8 => i.to_sql(ty, out),
                _ => Err(format!("an integer bound to a {ty} parameter").into()),
            },
            Value::Real(f) => match *ty {
                Type::FLOAT4 => (*f as f32).to_sql(ty, out),
                Type::FLOAT8 => f.to_sql(ty, out),
                _ => Err(format!("a double bound to a {ty} parameter").into()),
            },
            Value::Text(s) => s.as_str().to_sql(ty, out),
        }
    }

    fn accepts(_: &postgres::types::Type) -> bool {
        true
    }

    postgres::types::to_sql_checked!();
}

fn sqlite_value(v: rusqlite::types::ValueRef<'_>) -> Value {
    use rusqlite::types::ValueRef;
    match v {
        ValueRef::Null => Value::Null,
        ValueRef::Integer(i) => Value::Int(i),
        ValueRef::Real(f) => Value::Real(f),
        ValueRef::Text(t) | ValueRef::Blob(t) => Value::Text(String::from_utf8_lossy(t).into()),
    }
}

fn postgres_row(row: &postgres::Row) -> Result<Row, postgres::Error> {
    use postgres::types::Type;
    let mut values = Vec::with_capacity(row.len());
    for (i, col) in row.columns().iter().enumerate() {
        let v = match *col.type_() {
            Type::INT8 => row.try_get::<_, Option<i64>>(i)?.map(Value::Int),
            Type::INT4 => row
                .try_get::<_, Option<i32>>(i)?
                .map(|v| Value::Int(v.into())),
            Type::INT2 => row
                .try_get::<_, Option<i16>>(i)?
                .map(|v| Value::Int(v.into())),
            Type::BOOL => row
                .try_get::<_, Option<bool>>(i)?
                .map(|v| Value::Int(v.into())),
            Type::FLOAT8 => row.try_get::<_, Option<f64>>(i)?.map(Value::Real),
            Type::FLOAT4 => row
                .try_get::<_, Option<f32>>(i)?
                .map(|v| Value::Real(v.into())),
            _ => row.try_get::<_, Option<String>>(i)?.map(Value::Text),
        };
        values.push(v.unwrap_or(Value::Null));
    }
    Ok(Row(values))
}

fn refs(params: &[Value]) -> Vec<&(dyn postgres::types::ToSql + Sync)> {
    params
        .iter()
        .map(|v| v as &(dyn postgres::types::ToSql + Sync))
        .collect()
}

impl Db {
    /// A SQLite connection.
    pub fn sqlite(conn: rusqlite::Connection) -> Self {
        Self {
            backend: Backend::Sqlite(conn),
            depth: Cell::new(0),
        }
    }

    /// A PostgreSQL connection, not made again once lost.
    pub fn postgres(client: postgres::Client) -> Result<Self, DbError> {
        Self::on_thread(PgConnection {
            client: Some(client),
            connect: None,
        })
    }

    /// A PostgreSQL connection made by `connect`, and made again by it after it is lost.
    pub fn postgres_with(connect: Connector) -> Result<Self, DbError> {
        Self::on_thread(PgConnection {
            client: Some(connect()?),
            connect: Some(connect),
        })
    }

    fn on_thread(conn: PgConnection) -> Result<Self, DbError> {
        Ok(Self {
            backend: Backend::Postgres(Box::new(Pg::start(conn)?)),
            depth: Cell::new(0),
        })
    }

    /// Which backend this is.
    pub fn dialect(&self) -> Dialect {
        match self.backend {
            Backend::Sqlite(_) => Dialect::Sqlite,
            Backend::Postgres(_) => Dialect::Postgres,
        }
    }

    /// Run a statement that returns no rows; the number of rows it changed.
    pub fn execute(&self, sql: &str, params: &[Value]) -> Result<u64, DbError> {
        match &self.backend {
            Backend::Sqlite(c) => {
                let n = c
                    .prepare_cached(sql)?
                    .execute(rusqlite::params_from_iter(params))?;
                Ok(n as u64)
            }
            Backend::Postgres(pg) => {
                let (sql, params) = (to_postgres(sql), params.to_vec());
                pg.run(self.depth.get() > 0, move |c| {
                    c.execute(&sql, &refs(&params))
                })
            }
        }
    }

    /// Run a statement and read every row it returns.
    pub fn query(&self, sql: &str, params: &[Value]) -> Result<Vec<Row>, DbError> {
        match &self.backend {
            Backend::Sqlite(c) => {
                let mut st = c.prepare_cached(sql)?;
                let n = st.column_count();
                let mut rows = st.query(rusqlite::params_from_iter(params))?;
                let mut out = Vec::new();
                while let Some(r) = rows.next()? {
                    let mut values = Vec::with_capacity(n);
                    for i in 0..n {
                        values.push(sqlite_value(r.get_ref(i)?));
                    }
                    out.push(Row(values));
                }
                Ok(out)
            }
            Backend::Postgres(pg) => {
                let (sql, params) = (to_postgres(sql), params.to_vec());
                pg.run(self.depth.get() > 0, move |c| {
                    c.query(&sql, &refs(&params))?
                        .iter()
                        .map(postgres_row)
                        .collect::<Result<Vec<Row>, _>>()
                })
            }
        }
    }

    /// The first row a statement returns, if any.
    pub fn query_opt(&self, sql: &str, params: &[Value]) -> Result<Option<Row>, DbError> {
        Ok(self.query(sql, params)?.into_iter().next())
    }

    /// Run statements separated by `;`, without parameters.
    pub fn batch(&self, sql: &str) -> Result<(), DbError> {
        match &self.backend {
            Backend::Sqlite(c) => Ok(c.execute_batch(sql)?),
            Backend::Postgres(pg) => {
                let sql = sql.to_string();
                pg.run(self.depth.get() > 0, move |c| c.batch_execute(&sql))
            }
        }
    }

    /// Run `f` in one transaction: committed if it returns `Ok`, rolled back otherwise. Inside
    /// another, `f` is part of that one (PostgreSQL would otherwise commit the outer one at the
    /// inner `COMMIT`).
    pub fn transaction<T, E: From<DbError>>(
        &self,
        f: impl FnOnce(&Self) -> Result<T, E>,
    ) -> Result<T, E> {
        if self.depth.get() > 0 {
            return f(self);
        }
        self.batch("BEGIN")?;
        self.depth.set(1);
        let open = Open {
            db: self,
            done: false,
        };
        let out = f(self);
        open.end(out.is_ok())?;
        out
    }
}

/// An open [`Db::transaction`]: ended by [`Open::end`], or rolled back when dropped on the way
/// out of a panic, so the connection is never left inside a transaction.
struct Open<'a> {
    db: &'a Db,
    done: bool,
}

impl Open<'_> {
    fn end(mut self, commit: bool) -> Result<(), DbError> {
        self.done = true;
        self.db.depth.set(0);
        if commit {
            let committed = self.db.batch("COMMIT");
            if committed.is_err() {
                // SQLite keeps the transaction open after a failed COMMIT (a busy file).
                let _ = self.db.batch("ROLLBACK");
            }
            committed
        } else {
            // The caller's error is the one to report; a failed rollback ends the
            // transaction anyway.
            let _ = self.db.batch("ROLLBACK");
            Ok(())
        }
    }
}

impl Drop for Open<'_> {
    fn drop(&mut self) {
        if !self.done {
            self.db.depth.set(0);
            let _ = self.db.batch("ROLLBACK");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn placeholders_become_postgres_ones_and_nothing_else_changes() {
        assert_eq!(
            to_postgres("SELECT a FROM t WHERE b = ?1 AND (?2 IS NULL OR c = ?2) AND d = '?'"),
            "SELECT a FROM t WHERE b = $1 AND ($2 IS NULL OR c = $2) AND d = '?'"
        );
    }

    #[test]
    fn a_column_of_the_wrong_type_is_an_error_that_names_it() {
        let row = Row(vec![Value::Int(3), Value::Text("x".into()), Value::Null]);
        assert_eq!(row.get::<i64>(0).unwrap(), 3);
        assert_eq!(row.get::<Option<String>>(2).unwrap(), None);
        let e = row.get::<i64>(1).unwrap_err().to_string();
        assert_eq!(e, "column 1 holds text, expected an integer");
        let e = row.get::<String>(2).unwrap_err().to_string();
        assert_eq!(e, "column 2 holds NULL, expected text");
        assert!(row.get::<u32>(0).is_ok());
        assert!(Row(vec![Value::Int(-1)]).get::<u32>(0).is_err());
    }

    #[test]
    fn a_failed_transaction_on_sqlite_leaves_nothing_behind() {
        let db = Db::sqlite(rusqlite::Connection::open_in_memory().unwrap());
        db.batch("CREATE TABLE t (a BIGINT NOT NULL)").unwrap();
        let r: Result<(), DbError> = db.transaction(|db| {
            db.execute("INSERT INTO t (a) VALUES (?1)", params![1_i64])?;
            db.execute("INSERT INTO t (a) VALUES (?1)", params![None::<i64>])?;
            Ok(())
        });
        assert!(r.is_err(), "NOT NULL refused the second insert");
        let n: i64 = db
            .query_opt("SELECT COUNT(*) FROM t", &[])
            .unwrap()
            .unwrap()
            .get(0)
            .unwrap();
        assert_eq!(n, 0);
    }
}

//! The history database: every OMA result (per mode: frequency, damping,
//! their spread, MAC to the configured shape, the shape, the baseline's
//! compensated view), the environmental readings, every crossing's measured
//! and predicted figures, every alert, and the learned `modal_shift`
//! baseline, in one SQLite file that survives restarts and upgrades.
//!
//! SQLite because the daemon is one process on one machine: an embedded,
//! transactional file that operators can also open with `sqlite3`, with no
//! server to run (rusqlite, the library bundled and compiled in, so the build
//! needs no system package and every site runs the same SQLite).
//!
//! - [`schema`]: the schema, its version (`PRAGMA user_version`) and the
//!   migrations that bring an older file up to date; WAL, so `spanwatch
//!   history` reads while the daemon writes.
//! - [`store`]: inserts in transactions, retention by age, the baseline, and
//!   the queries behind `spanwatch history`.
//! - [`writer`]: the daemon's one writer thread behind a bounded queue that
//!   never blocks the pipeline (a full queue drops and counts).

pub mod schema;
pub mod store;
pub mod writer;

pub use store::{
    AlertRow, BaselineRow, CrossingRow, EnvRow, History, ModeEntry, OmaEntry, Range, Store,
};
pub use writer::{Entry, HistoryTx, WriterStats};

#[derive(Debug, thiserror::Error)]
pub enum HistoryError {
    #[error("{path}: {reason}")]
    Open { path: String, reason: String },
    #[error("{path}: schema version {found} was written by a newer spanwatch (this one knows up to {known}); not touched")]
    Newer {
        path: String,
        found: i64,
        known: i64,
    },
    #[error(
        "{path}: a SQLite database of another application (application_id {found:#x}); not touched"
    )]
    Foreign { path: String, found: i64 },
    #[error("history database: {0}")]
    Sql(#[from] rusqlite::Error),
}

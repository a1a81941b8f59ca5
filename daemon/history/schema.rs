//! The history schema and its migrations.
//!
//! `PRAGMA user_version` is the schema version. [`MIGRATIONS`]`[k]` takes a
//! file from version k to k + 1, in one transaction; a file at an older
//! version is brought up to date when it is opened, one newer than this
//! build knows is refused rather than guessed at. A new release only ever
//! appends a migration.

use super::HistoryError;
use rusqlite::Connection;
use std::path::Path;
use std::time::Duration;

/// 'SPWH': marks the file as spanwatch's (`PRAGMA application_id`).
pub const APPLICATION_ID: i64 = 0x5350_5748;

/// Times are data time in ns since the epoch (the stream's clock: a replay
/// stores the recording's times). Shapes, environment snapshots and alert
/// details are JSON text.
pub const MIGRATIONS: &[&str] = &[
    // 0 -> 1
    "CREATE TABLE oma_runs (
        id INTEGER PRIMARY KEY,
        t_ns INTEGER NOT NULL,
        window_s REAL NOT NULL,
        channels INTEGER NOT NULL,
        air_c REAL,
        environment TEXT NOT NULL
    );
    CREATE INDEX oma_runs_t ON oma_runs(t_ns);
    CREATE TABLE oma_modes (
        run_id INTEGER NOT NULL REFERENCES oma_runs(id) ON DELETE CASCADE,
        track INTEGER NOT NULL,
        mode INTEGER,
        frequency_hz REAL NOT NULL,
        damping_ratio REAL NOT NULL,
        frequency_std_hz REAL,
        damping_std REAL,
        mac_reference REAL,
        shape TEXT NOT NULL,
        baseline_state TEXT,
        expected_hz REAL,
        structure_c REAL,
        residual_rel REAL,
        shift_rel REAL,
        ewma_rel REAL,
        limit_rel REAL,
        alert INTEGER NOT NULL DEFAULT 0
    );
    CREATE INDEX oma_modes_run ON oma_modes(run_id);
    CREATE TABLE environment (
        t_ns INTEGER NOT NULL,
        sensor TEXT NOT NULL,
        temperature_c REAL NOT NULL,
        humidity_pct REAL,
        wind_mps REAL
    );
    CREATE INDEX environment_t ON environment(t_ns);
    CREATE TABLE crossings (
        t_ns INTEGER NOT NULL,
        crossing TEXT NOT NULL,
        source TEXT NOT NULL,
        measured_mtvv_mps2 REAL,
        predicted_mtvv_mps2 REAL,
        ratio REAL,
        exceeded INTEGER NOT NULL,
        detail TEXT NOT NULL
    );
    CREATE INDEX crossings_t ON crossings(t_ns);
    CREATE TABLE alerts (
        t_ns INTEGER NOT NULL,
        kind TEXT NOT NULL,
        subkind TEXT NOT NULL,
        channel TEXT,
        message TEXT NOT NULL,
        detail TEXT NOT NULL
    );
    CREATE INDEX alerts_t ON alerts(t_ns);
    CREATE TABLE baseline (
        id INTEGER PRIMARY KEY CHECK (id = 1),
        epoch INTEGER NOT NULL,
        saved_ns INTEGER NOT NULL,
        training_started_ns INTEGER,
        state TEXT NOT NULL
    );",
    // 1 -> 2: time in each comfort class per UTC day (days since 1970-01-01)
    // and channel, added to as the daemon runs.
    "CREATE TABLE class_time (
        day INTEGER NOT NULL,
        channel TEXT NOT NULL,
        class INTEGER NOT NULL,
        seconds REAL NOT NULL,
        PRIMARY KEY (day, channel, class)
    );",
];

/// The version this build writes.
pub fn current_version() -> i64 {
    MIGRATIONS.len() as i64
}

/// Opens (creating it and its directory if needed) and migrates the file.
/// `read_only` opens an existing file without creating or migrating it.
pub fn open(path: &Path, read_only: bool) -> Result<Connection, HistoryError> {
    let shown = path.display().to_string();
    let fail = |reason: String| HistoryError::Open {
        path: shown.clone(),
        reason,
    };
    if path.is_dir() {
        return Err(fail("is a directory, not a database file".into()));
    }
    let conn = if read_only {
        if !path.exists() {
            return Err(fail("no such file".into()));
        }
        Connection::open_with_flags(
            path,
            rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY | rusqlite::OpenFlags::SQLITE_OPEN_NO_MUTEX,
        )
    } else {
        if let Some(d) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(d)
                .map_err(|e| fail(format!("cannot create {}: {e}", d.display())))?;
        }
        Connection::open(path)
    }
    .map_err(|e| fail(e.to_string()))?;
    // A writer holding the lock (a checkpoint) is waited for, briefly.
    conn.busy_timeout(Duration::from_secs(5))
        .map_err(|e| fail(e.to_string()))?;
    // Reading the header tells a non-database file ("file is not a database").
    let app: i64 = conn
        .pragma_query_value(None, "application_id", |r| r.get(0))
        .map_err(|e| fail(e.to_string()))?;
    let version: i64 = conn.pragma_query_value(None, "user_version", |r| r.get(0))?;
    if app != 0 && app != APPLICATION_ID {
        return Err(HistoryError::Foreign {
            path: shown,
            found: app,
        });
    }
    if app == 0 {
        let tables: i64 = conn.query_row("SELECT count(*) FROM sqlite_master", [], |r| r.get(0))?;
        if tables > 0 {
            return Err(HistoryError::Foreign {
                path: shown,
                found: 0,
            });
        }
    }
    if version > current_version() {
        return Err(HistoryError::Newer {
            path: shown,
            found: version,
            known: current_version(),
        });
    }
    if read_only {
        return Ok(conn);
    }
    // WAL: readers (`spanwatch history`) never block the writer; NORMAL
    // sync: a power cut may lose the last transactions, never the file.
    conn.pragma_update(None, "journal_mode", "WAL")?;
    conn.pragma_update(None, "synchronous", "NORMAL")?;
    conn.pragma_update(None, "foreign_keys", "ON")?;
    migrate(&conn, version)?;
    Ok(conn)
}

fn migrate(conn: &Connection, from: i64) -> Result<(), HistoryError> {
    for (k, sql) in MIGRATIONS.iter().enumerate().skip(from as usize) {
        let tx = conn.unchecked_transaction()?;
        tx.execute_batch(sql)?;
        tx.pragma_update(None, "user_version", k as i64 + 1)?;
        tx.pragma_update(None, "application_id", APPLICATION_ID)?;
        tx.commit()?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir(name: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!(
            "spanwatch-history-schema-{name}-{}",
            std::process::id()
        ));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn a_new_file_is_migrated_and_reopening_changes_nothing() {
        let p = dir("new").join("sub/h.sqlite");
        let c = open(&p, false).unwrap();
        let v: i64 = c
            .pragma_query_value(None, "user_version", |r| r.get(0))
            .unwrap();
        assert_eq!(v, current_version());
        let mode: String = c
            .pragma_query_value(None, "journal_mode", |r| r.get(0))
            .unwrap();
        assert_eq!(mode, "wal");
        c.execute(
            "INSERT INTO alerts VALUES (1, 'k', 's', NULL, 'm', '{}')",
            [],
        )
        .unwrap();
        drop(c);
        let c = open(&p, false).unwrap();
        let n: i64 = c
            .query_row("SELECT count(*) FROM alerts", [], |r| r.get(0))
            .unwrap();
        assert_eq!(n, 1);
        let ro = open(&p, true).unwrap();
        assert_eq!(
            ro.query_row("SELECT count(*) FROM alerts", [], |r| r.get::<_, i64>(0))
                .unwrap(),
            1
        );
    }

    #[test]
    fn newer_foreign_and_non_database_files_are_refused_untouched() {
        let d = dir("refuse");
        let newer = d.join("newer.sqlite");
        {
            let c = open(&newer, false).unwrap();
            c.pragma_update(None, "user_version", current_version() + 1)
                .unwrap();
        }
        assert!(
            matches!(open(&newer, false), Err(HistoryError::Newer { found, .. }) if found == current_version() + 1)
        );
        let foreign = d.join("foreign.sqlite");
        {
            let c = Connection::open(&foreign).unwrap();
            c.execute_batch("CREATE TABLE t (x)").unwrap();
        }
        assert!(matches!(
            open(&foreign, false),
            Err(HistoryError::Foreign { .. })
        ));
        let text = d.join("notes.txt");
        std::fs::write(
            &text,
            "not a database, just text that is long enough to have a header",
        )
        .unwrap();
        let e = open(&text, false).unwrap_err().to_string();
        assert!(
            e.contains("notes.txt") && e.contains("not a database"),
            "{e}"
        );
        assert!(std::fs::read_to_string(&text)
            .unwrap()
            .starts_with("not a database"));
        let e = open(&d, false).unwrap_err().to_string();
        assert!(e.contains("directory"), "{e}");
        assert!(open(&d.join("absent.sqlite"), true)
            .unwrap_err()
            .to_string()
            .contains("no such file"));
    }
}

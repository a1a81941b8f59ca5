//! Rows in and out of the history file.

use super::{schema, HistoryError};
use rusqlite::{params, Connection, OptionalExtension};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// One OMA analysis: when (end of its window, data time), what it saw.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OmaEntry {
    pub t_ns: u64,
    pub window_s: f64,
    pub channels: u32,
    /// The baseline's air-temperature sensor at that time.
    pub air_c: Option<f64>,
    /// Every environmental sensor's latest reading (JSON array).
    pub environment: serde_json::Value,
    pub modes: Vec<ModeEntry>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModeEntry {
    pub track: u64,
    /// Index of the configured mode the track follows, if any.
    pub mode: Option<u64>,
    pub frequency_hz: f64,
    pub damping_ratio: f64,
    pub frequency_std_hz: Option<f64>,
    pub damping_std: Option<f64>,
    /// MAC with the configured mode's shape at the sensors.
    pub mac_reference: Option<f64>,
    /// (channel, value) pairs.
    pub shape: Vec<(String, f64)>,
    /// `training`, `compensated`, `uncompensated`; None without a baseline.
    pub baseline_state: Option<String>,
    pub expected_hz: Option<f64>,
    pub structure_c: Option<f64>,
    pub residual_rel: Option<f64>,
    pub shift_rel: Option<f64>,
    pub ewma_rel: Option<f64>,
    pub limit_rel: Option<f64>,
    pub alert: bool,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EnvRow {
    pub t_ns: u64,
    pub sensor: String,
    pub temperature_c: f64,
    pub humidity_pct: Option<f64>,
    pub wind_mps: Option<f64>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CrossingRow {
    pub t_ns: u64,
    pub crossing: String,
    pub source: String,
    pub measured_mtvv_mps2: Option<f64>,
    pub predicted_mtvv_mps2: Option<f64>,
    pub ratio: Option<f64>,
    pub exceeded: bool,
    pub detail: serde_json::Value,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AlertRow {
    pub t_ns: u64,
    pub kind: String,
    pub subkind: String,
    pub channel: Option<String>,
    pub message: String,
    pub detail: serde_json::Value,
}

/// The learned baseline (`oma::baseline::Baseline` as JSON).
#[derive(Debug, Clone, PartialEq)]
pub struct BaselineRow {
    pub epoch: u64,
    pub saved_ns: u64,
    pub training_started_ns: Option<u64>,
    pub state: String,
}

/// Data time bounds, inclusive; None = open.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Range {
    pub from_ns: Option<u64>,
    pub to_ns: Option<u64>,
}

impl Range {
    fn bounds(&self) -> (i64, i64) {
        (
            self.from_ns.map_or(i64::MIN, to_i64),
            self.to_ns.map_or(i64::MAX, to_i64),
        )
    }
}

/// What a range of the history holds.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct History {
    pub analyses: Vec<OmaEntry>,
    pub environment: Vec<EnvRow>,
    pub crossings: Vec<CrossingRow>,
    pub alerts: Vec<AlertRow>,
    /// Time in each comfort class per day and channel, days in order.
    pub time_in_class: Vec<crate::comfort::ClassDayRow>,
}

pub struct Store {
    conn: Connection,
}

fn to_i64(t: u64) -> i64 {
    t.min(i64::MAX as u64) as i64
}
fn to_u64(t: i64) -> u64 {
    t.max(0) as u64
}
/// SQLite stores a NaN as NULL; keep that explicit.
fn finite(v: f64) -> Option<f64> {
    v.is_finite().then_some(v)
}
fn json_text(v: &serde_json::Value) -> String {
    serde_json::to_string(v).unwrap_or_else(|_| "null".into())
}
fn json_of(s: String) -> serde_json::Value {
    serde_json::from_str(&s).unwrap_or(serde_json::Value::String(s))
}

impl Store {
    /// Opens and migrates (creates) the file for writing.
    pub fn open(path: &Path) -> Result<Store, HistoryError> {
        Ok(Store {
            conn: schema::open(path, false)?,
        })
    }

    /// Opens an existing file for reading only (`spanwatch history`).
    pub fn open_read_only(path: &Path) -> Result<Store, HistoryError> {
        Ok(Store {
            conn: schema::open(path, true)?,
        })
    }

    /// Everything in `f` in one transaction: all of it is kept or none.
    pub fn write<T>(
        &mut self,
        f: impl FnOnce(&mut Batch<'_>) -> Result<T, HistoryError>,
    ) -> Result<T, HistoryError> {
        let tx = self.conn.transaction()?;
        let out = {
            let mut b = Batch { tx: &tx };
            f(&mut b)?
        };
        tx.commit()?;
        Ok(out)
    }

    /// Deletes rows older than `before_ns` (the baseline stays); the count.
    pub fn prune(&mut self, before_ns: u64) -> Result<usize, HistoryError> {
        let t = to_i64(before_ns);
        let tx = self.conn.transaction()?;
        let mut n = 0;
        n += tx.execute(
            "DELETE FROM oma_modes WHERE run_id IN (SELECT id FROM oma_runs WHERE t_ns < ?1)",
            [t],
        )?;
        for table in ["oma_runs", "environment", "crossings", "alerts"] {
            n += tx.execute(&format!("DELETE FROM {table} WHERE t_ns < ?1"), [t])?;
        }
        // Whole days only: a day goes once all of it is older.
        n += tx.execute(
            "DELETE FROM class_time WHERE day < ?1",
            [t.div_euclid(86_400_000_000_000)],
        )?;
        tx.commit()?;
        Ok(n)
    }

    pub fn baseline(&self) -> Result<Option<BaselineRow>, HistoryError> {
        Ok(self
            .conn
            .query_row(
                "SELECT epoch, saved_ns, training_started_ns, state FROM baseline WHERE id = 1",
                [],
                |r| {
                    Ok(BaselineRow {
                        epoch: to_u64(r.get(0)?),
                        saved_ns: to_u64(r.get(1)?),
                        training_started_ns: r.get::<_, Option<i64>>(2)?.map(to_u64),
                        state: r.get(3)?,
                    })
                },
            )
            .optional()?)
    }

    /// Rows in `range`, oldest first.
    pub fn read(&self, range: Range) -> Result<History, HistoryError> {
        let (lo, hi) = range.bounds();
        let mut analyses = Vec::new();
        {
            let mut runs = self.conn.prepare(
                "SELECT id, t_ns, window_s, channels, air_c, environment FROM oma_runs
                 WHERE t_ns BETWEEN ?1 AND ?2 ORDER BY t_ns, id",
            )?;
            let mut modes = self.conn.prepare(
                "SELECT track, mode, frequency_hz, damping_ratio, frequency_std_hz, damping_std,
                        mac_reference, shape, baseline_state, expected_hz, structure_c,
                        residual_rel, shift_rel, ewma_rel, limit_rel, alert
                 FROM oma_modes WHERE run_id = ?1 ORDER BY track",
            )?;
            let rows = runs.query_map(params![lo, hi], |r| {
                Ok((
                    r.get::<_, i64>(0)?,
                    OmaEntry {
                        t_ns: to_u64(r.get(1)?),
                        window_s: r.get(2)?,
                        channels: r.get(3)?,
                        air_c: r.get(4)?,
                        environment: json_of(r.get(5)?),
                        modes: Vec::new(),
                    },
                ))
            })?;
            for row in rows {
                let (id, mut e) = row?;
                e.modes = modes
                    .query_map([id], |r| {
                        let shape: String = r.get(7)?;
                        Ok(ModeEntry {
                            track: to_u64(r.get(0)?),
                            mode: r.get::<_, Option<i64>>(1)?.map(to_u64),
                            frequency_hz: r.get(2)?,
                            damping_ratio: r.get(3)?,
                            frequency_std_hz: r.get(4)?,
                            damping_std: r.get(5)?,
                            mac_reference: r.get(6)?,
                            shape: serde_json::from_str(&shape).unwrap_or_default(),
                            baseline_state: r.get(8)?,
                            expected_hz: r.get(9)?,
                            structure_c: r.get(10)?,
                            residual_rel: r.get(11)?,
                            shift_rel: r.get(12)?,
                            ewma_rel: r.get(13)?,
                            limit_rel: r.get(14)?,
                            alert: r.get::<_, i64>(15)? != 0,
                        })
                    })?
                    .collect::<Result<_, _>>()?;
                analyses.push(e);
            }
        }
        let environment = self
            .conn
            .prepare(
                "SELECT t_ns, sensor, temperature_c, humidity_pct, wind_mps FROM environment
                 WHERE t_ns BETWEEN ?1 AND ?2 ORDER BY t_ns, rowid",
            )?
            .query_map(params![lo, hi], |r| {
                Ok(EnvRow {
                    t_ns: to_u64(r.get(0)?),
                    sensor: r.get(1)?,
                    temperature_c: r.get(2)?,
                    humidity_pct: r.get(3)?,
                    wind_mps: r.get(4)?,
                })
            })?
            .collect::<Result<_, _>>()?;
        let crossings = self
            .conn
            .prepare(
                "SELECT t_ns, crossing, source, measured_mtvv_mps2, predicted_mtvv_mps2, ratio,
                        exceeded, detail FROM crossings
                 WHERE t_ns BETWEEN ?1 AND ?2 ORDER BY t_ns, rowid",
            )?
            .query_map(params![lo, hi], |r| {
                Ok(CrossingRow {
                    t_ns: to_u64(r.get(0)?),
                    crossing: r.get(1)?,
                    source: r.get(2)?,
                    measured_mtvv_mps2: r.get(3)?,
                    predicted_mtvv_mps2: r.get(4)?,
                    ratio: r.get(5)?,
                    exceeded: r.get::<_, i64>(6)? != 0,
                    detail: json_of(r.get(7)?),
                })
            })?
            .collect::<Result<_, _>>()?;
        let alerts = self
            .conn
            .prepare(
                "SELECT t_ns, kind, subkind, channel, message, detail FROM alerts
                 WHERE t_ns BETWEEN ?1 AND ?2 ORDER BY t_ns, rowid",
            )?
            .query_map(params![lo, hi], |r| {
                Ok(AlertRow {
                    t_ns: to_u64(r.get(0)?),
                    kind: r.get(1)?,
                    subkind: r.get(2)?,
                    channel: r.get(3)?,
                    message: r.get(4)?,
                    detail: json_of(r.get(5)?),
                })
            })?
            .collect::<Result<_, _>>()?;
        let mut days = crate::comfort::ClassDays::default();
        {
            let day = |t: i64| t.div_euclid(86_400_000_000_000);
            let mut q = self.conn.prepare(
                "SELECT day, channel, class, seconds FROM class_time
                 WHERE day BETWEEN ?1 AND ?2 ORDER BY day, channel, class",
            )?;
            let rows = q.query_map(params![day(lo), day(hi)], |r| {
                Ok((
                    r.get::<_, i64>(0)?,
                    r.get::<_, String>(1)?,
                    r.get::<_, i64>(2)?,
                    r.get::<_, f64>(3)?,
                ))
            })?;
            for row in rows {
                let (d, ch, class, secs) = row?;
                let v = days.seconds.entry((d, ch)).or_insert([0.0; 4]);
                if let Some(x) = usize::try_from(class - 1).ok().and_then(|k| v.get_mut(k)) {
                    *x += secs;
                }
            }
        }
        Ok(History {
            analyses,
            environment,
            crossings,
            alerts,
            time_in_class: days.rows(),
        })
    }

    /// The latest data time in the file (any table but the baseline).
    pub fn latest_ns(&self) -> Result<Option<u64>, HistoryError> {
        let t: Option<i64> = self.conn.query_row(
            "SELECT max(t) FROM (SELECT max(t_ns) AS t FROM oma_runs UNION ALL
                SELECT max(t_ns) FROM environment UNION ALL SELECT max(t_ns) FROM crossings
                UNION ALL SELECT max(t_ns) FROM alerts)",
            [],
            |r| r.get(0),
        )?;
        Ok(t.map(to_u64))
    }

    /// Rows per table (for the summary line and the tests).
    pub fn counts(&self) -> Result<Vec<(&'static str, u64)>, HistoryError> {
        let mut out = Vec::new();
        for t in [
            "oma_runs",
            "oma_modes",
            "environment",
            "crossings",
            "alerts",
        ] {
            let n: i64 = self
                .conn
                .query_row(&format!("SELECT count(*) FROM {t}"), [], |r| r.get(0))?;
            out.push((t, to_u64(n)));
        }
        Ok(out)
    }
}

/// Inserts inside one transaction ([`Store::write`]).
pub struct Batch<'a> {
    tx: &'a rusqlite::Transaction<'a>,
}

impl Batch<'_> {
    pub fn oma(&mut self, e: &OmaEntry) -> Result<(), HistoryError> {
        self.tx
            .prepare_cached(
                "INSERT INTO oma_runs (t_ns, window_s, channels, air_c, environment)
                 VALUES (?1, ?2, ?3, ?4, ?5)",
            )?
            .execute(params![
                to_i64(e.t_ns),
                e.window_s,
                e.channels,
                e.air_c.and_then(finite),
                json_text(&e.environment)
            ])?;
        let id = self.tx.last_insert_rowid();
        let mut ins = self.tx.prepare_cached(
            "INSERT INTO oma_modes (run_id, track, mode, frequency_hz, damping_ratio,
                frequency_std_hz, damping_std, mac_reference, shape, baseline_state, expected_hz,
                structure_c, residual_rel, shift_rel, ewma_rel, limit_rel, alert)
             VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14, ?15, ?16, ?17)",
        )?;
        for m in &e.modes {
            ins.execute(params![
                id,
                to_i64(m.track),
                m.mode.map(to_i64),
                m.frequency_hz,
                m.damping_ratio,
                m.frequency_std_hz.and_then(finite),
                m.damping_std.and_then(finite),
                m.mac_reference.and_then(finite),
                serde_json::to_string(&m.shape).unwrap_or_else(|_| "[]".into()),
                m.baseline_state,
                m.expected_hz.and_then(finite),
                m.structure_c.and_then(finite),
                m.residual_rel.and_then(finite),
                m.shift_rel.and_then(finite),
                m.ewma_rel.and_then(finite),
                m.limit_rel.and_then(finite),
                m.alert as i64
            ])?;
        }
        Ok(())
    }

    pub fn environment(&mut self, r: &EnvRow) -> Result<(), HistoryError> {
        self.tx
            .prepare_cached(
                "INSERT INTO environment (t_ns, sensor, temperature_c, humidity_pct, wind_mps)
                 VALUES (?1, ?2, ?3, ?4, ?5)",
            )?
            .execute(params![
                to_i64(r.t_ns),
                r.sensor,
                r.temperature_c,
                r.humidity_pct.and_then(finite),
                r.wind_mps.and_then(finite)
            ])?;
        Ok(())
    }

    pub fn crossing(&mut self, c: &CrossingRow) -> Result<(), HistoryError> {
        self.tx
            .prepare_cached(
                "INSERT INTO crossings (t_ns, crossing, source, measured_mtvv_mps2,
                    predicted_mtvv_mps2, ratio, exceeded, detail)
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8)",
            )?
            .execute(params![
                to_i64(c.t_ns),
                c.crossing,
                c.source,
                c.measured_mtvv_mps2.and_then(finite),
                c.predicted_mtvv_mps2.and_then(finite),
                c.ratio.and_then(finite),
                c.exceeded as i64,
                json_text(&c.detail)
            ])?;
        Ok(())
    }

    pub fn alert(&mut self, a: &AlertRow) -> Result<(), HistoryError> {
        self.tx
            .prepare_cached(
                "INSERT INTO alerts (t_ns, kind, subkind, channel, message, detail)
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6)",
            )?
            .execute(params![
                to_i64(a.t_ns),
                a.kind,
                a.subkind,
                a.channel,
                a.message,
                json_text(&a.detail)
            ])?;
        Ok(())
    }

    /// Adds a stretch's time in class to its days' totals.
    pub fn class_time(&mut self, d: &crate::comfort::ClassDays) -> Result<(), HistoryError> {
        let mut st = self.tx.prepare_cached(
            "INSERT INTO class_time (day, channel, class, seconds) VALUES (?1, ?2, ?3, ?4)
             ON CONFLICT(day, channel, class) DO UPDATE SET seconds = seconds + excluded.seconds",
        )?;
        for ((day, ch), v) in &d.seconds {
            for (k, secs) in v.iter().enumerate() {
                if *secs > 0.0 {
                    st.execute(params![day, ch, k as i64 + 1, secs])?;
                }
            }
        }
        Ok(())
    }

    pub fn baseline(&mut self, b: &BaselineRow) -> Result<(), HistoryError> {
        self.tx
            .prepare_cached(
                "INSERT INTO baseline (id, epoch, saved_ns, training_started_ns, state)
                 VALUES (1, ?1, ?2, ?3, ?4)
                 ON CONFLICT(id) DO UPDATE SET epoch = excluded.epoch, saved_ns = excluded.saved_ns,
                    training_started_ns = excluded.training_started_ns, state = excluded.state",
            )?
            .execute(params![
                to_i64(b.epoch),
                to_i64(b.saved_ns),
                b.training_started_ns.map(to_i64),
                b.state
            ])?;
        Ok(())
    }
}

//! UTC calendar times without a time-zone library: Unix time to civil date
//! and back (proleptic Gregorian), as file-name stamps, readable times and
//! the times the command line takes.

/// `YYYYMMDDTHHMMSSZ` of a Unix time (proleptic Gregorian, UTC).
pub fn utc_stamp(secs: u64) -> String {
    let (y, m, d) = civil_from_days((secs / 86_400) as i64);
    let rem = secs % 86_400;
    format!(
        "{y:04}{m:02}{d:02}T{:02}{:02}{:02}Z",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

/// (year, month, day) of a day count since 1970-01-01 (Howard Hinnant's
/// civil_from_days, proleptic Gregorian).
pub fn civil_from_days(days: i64) -> (i64, u32, u32) {
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    (yoe + era * 400 + i64::from(m <= 2), m as u32, d as u32)
}

/// Days since 1970-01-01 of a civil date (the inverse of [`civil_from_days`]).
pub fn days_from_civil(y: i64, m: u32, d: u32) -> i64 {
    let y = if m <= 2 { y - 1 } else { y };
    let era = y.div_euclid(400);
    let yoe = y - era * 400;
    let mp = (m as i64 + 9) % 12;
    let doy = (153 * mp + 2) / 5 + d as i64 - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    era * 146_097 + doe - 719_468
}

/// `YYYY-MM-DD`, `YYYY-MM-DDTHH:MM[:SS][Z]` (UTC; a space for the `T` too),
/// or Unix seconds: ns since the epoch.
pub fn parse_time(s: &str) -> Result<u64, String> {
    let t = s.trim();
    if let Ok(secs) = t.parse::<f64>() {
        if (0.0..9.2e9).contains(&secs) {
            return Ok((secs * 1e9) as u64);
        }
        return Err(format!("{s:?}: Unix seconds out of range"));
    }
    let bad =
        || format!("{s:?}: expected YYYY-MM-DD, YYYY-MM-DDTHH:MM[:SS]Z (UTC) or Unix seconds");
    let t = t.strip_suffix('Z').unwrap_or(t);
    let (date, time) = match t.split_once(['T', ' ']) {
        Some((d, tm)) => (d, Some(tm)),
        None => (t, None),
    };
    let num = |v: &str, lo: u32, hi: u32| -> Result<u32, String> {
        v.parse::<u32>()
            .ok()
            .filter(|n| (lo..=hi).contains(n))
            .ok_or_else(bad)
    };
    let d: Vec<&str> = date.split('-').collect();
    let [y, m, day] = d[..] else {
        return Err(bad());
    };
    let y = num(y, 1970, 2261)? as i64;
    let (m, day) = (num(m, 1, 12)?, num(day, 1, 31)?);
    let days = days_from_civil(y, m, day);
    if civil_from_days(days) != (y, m, day) {
        return Err(format!("{s:?}: no such date"));
    }
    let mut secs = days as u64 * 86_400;
    if let Some(tm) = time {
        let p: Vec<&str> = tm.split(':').collect();
        let (h, mi, se) = match p[..] {
            [h, mi] => (h, mi, "0"),
            [h, mi, se] => (h, mi, se),
            _ => return Err(bad()),
        };
        secs += num(h, 0, 23)? as u64 * 3600 + num(mi, 0, 59)? as u64 * 60;
        secs += num(se, 0, 60)? as u64;
    }
    Ok(secs * 1_000_000_000)
}

/// `YYYY-MM-DD HH:MM:SSZ` of ns since the epoch.
pub fn datetime(ns: u64) -> String {
    let secs = ns / 1_000_000_000;
    let (y, m, d) = civil_from_days((secs / 86_400) as i64);
    let r = secs % 86_400;
    format!(
        "{y:04}-{m:02}-{d:02} {:02}:{:02}:{:02}Z",
        r / 3600,
        r % 3600 / 60,
        r % 60
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn civil_dates_round_trip() {
        for days in [-719_468i64, -1, 0, 59, 60, 10_957, 20_805, 2_932_896] {
            let (y, m, d) = civil_from_days(days);
            assert_eq!(days_from_civil(y, m, d), days, "{y}-{m}-{d}");
        }
        assert_eq!(civil_from_days(20_805), (2026, 12, 18));
    }

    #[test]
    fn times_parse_as_utc_and_bad_ones_say_what_is_expected() {
        let day = 20_805u64 * 86_400 * 1_000_000_000;
        assert_eq!(parse_time("2026-12-18").unwrap(), day);
        assert_eq!(
            parse_time("2026-12-18T06:30Z").unwrap(),
            day + 23_400_000_000_000
        );
        assert_eq!(
            parse_time("2026-12-18 06:30:15").unwrap(),
            day + 23_415_000_000_000
        );
        assert_eq!(parse_time("1766016000").unwrap(), 1_766_016_000_000_000_000);
        assert_eq!(datetime(day + 23_415_000_000_000), "2026-12-18 06:30:15Z");
        for bad in [
            "2026-02-30",
            "2026-13-01",
            "yesterday",
            "2026-12-18T25:00",
            "-5",
        ] {
            assert!(parse_time(bad).is_err(), "{bad}");
        }
        assert!(parse_time("2026-02-30")
            .unwrap_err()
            .contains("no such date"));
    }
}

//! The small vocabulary every section's validation is written in: a rejected
//! key with its reason, and range checks that say the allowed range.
//!
//! Ranges are what a footbridge site can mean, not what the types allow: a
//! value outside them is a typo or a unit mistake (Hz for kHz, % for a
//! fraction) and is refused at load, before it reaches an allocation or a
//! filter design.

/// A rejected key (dotted path, `a.b[2].c`) and why.
#[derive(Debug, Clone, PartialEq)]
pub struct Bad {
    pub key: String,
    pub reason: String,
}

pub type Check = Result<(), Bad>;

pub fn bad(key: impl Into<String>, reason: impl Into<String>) -> Check {
    Err(Bad {
        key: key.into(),
        reason: reason.into(),
    })
}

/// `lo <= v <= hi`, finite. `unit` follows the number in the message.
pub fn within(key: &str, v: f64, lo: f64, hi: f64, unit: &str) -> Check {
    if v.is_finite() && v >= lo && v <= hi {
        Ok(())
    } else {
        bad(key, format!("must be in [{lo}, {hi}]{unit}, got {v}"))
    }
}

/// `0 < v <= hi`, finite.
pub fn positive_up_to(key: &str, v: f64, hi: f64, unit: &str) -> Check {
    if v.is_finite() && v > 0.0 && v <= hi {
        Ok(())
    } else {
        bad(key, format!("must be in (0, {hi}]{unit}, got {v}"))
    }
}

/// `lo <= v <= hi` for counts.
pub fn count(key: &str, v: u64, lo: u64, hi: u64) -> Check {
    if (lo..=hi).contains(&v) {
        Ok(())
    } else {
        bad(key, format!("must be in {lo}..={hi}, got {v}"))
    }
}

/// `v` is one of `allowed`.
pub fn one_of(key: &str, v: &str, allowed: &[&str]) -> Check {
    if allowed.contains(&v) {
        Ok(())
    } else {
        let list: Vec<String> = allowed.iter().map(|a| format!("{a:?}")).collect();
        bad(
            key,
            format!("expected one of {}, got {v:?}", list.join(", ")),
        )
    }
}

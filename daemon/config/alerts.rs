//! `[[alerts.hooks]]`: where alerts go (commands and webhooks).

use super::check::{bad, count, positive_up_to, Check};
use serde::{Deserialize, Serialize};

/// Every alert kind the daemon raises; a hook's `events` names some of them.
pub const ALERT_KINDS: &[&str] = &["comfort", "prediction_exceeded", "fault", "modal_shift"];

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, Default)]
#[serde(deny_unknown_fields)]
pub struct AlertsConfig {
    #[serde(default)]
    pub hooks: Vec<HookConfig>,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct HookConfig {
    pub name: String,
    /// Event kinds this hook receives (`ALERT_KINDS`); empty = all.
    #[serde(default)]
    pub events: Vec<String>,
    /// Channels whose alerts this hook receives (e.g. `["A11"]`: the comfort
    /// channel only, not a comfort alert from each of 18 sensors); empty =
    /// all. Alerts about no channel (modal shifts, stream gaps) always pass.
    #[serde(default)]
    pub channels: Vec<String>,
    /// argv of a command to run (never through a shell); the event arrives
    /// as JSON on stdin.
    #[serde(default)]
    pub command: Vec<String>,
    /// A URL to POST the event's JSON to.
    #[serde(default)]
    pub webhook: Option<String>,
    #[serde(default = "default_hook_timeout")]
    pub timeout_s: f64,
    #[serde(default = "default_hook_retries")]
    pub retries: u32,
    /// At most this many deliveries per minute; the rest are counted and dropped.
    #[serde(default = "default_hook_rate")]
    pub max_per_minute: u32,
}

fn default_hook_timeout() -> f64 {
    5.0
}
fn default_hook_retries() -> u32 {
    3
}
fn default_hook_rate() -> u32 {
    12
}

impl AlertsConfig {
    pub(super) fn check(&self) -> Check {
        let mut names = std::collections::BTreeSet::new();
        for (i, h) in self.hooks.iter().enumerate() {
            let k = format!("alerts.hooks[{i}]");
            if h.name.trim().is_empty() {
                return bad(format!("{k}.name"), "must not be empty");
            }
            if !names.insert(h.name.as_str()) {
                return bad(
                    format!("{k}.name"),
                    format!("duplicate hook name {:?}", h.name),
                );
            }
            if h.command.is_empty() && h.webhook.is_none() {
                return bad(
                    &k,
                    format!("hook {:?} has neither `command` nor `webhook`", h.name),
                );
            }
            if h.command.first().is_some_and(|p| p.is_empty()) {
                return bad(format!("{k}.command"), "the program (argv[0]) is empty");
            }
            for (j, e) in h.events.iter().enumerate() {
                if !ALERT_KINDS.contains(&e.as_str()) {
                    return bad(
                        format!("{k}.events[{j}]"),
                        format!(
                            "unknown alert kind {e:?}: expected one of {}",
                            ALERT_KINDS.join(", ")
                        ),
                    );
                }
            }
            if let Some(j) = h.channels.iter().position(|c| c.is_empty()) {
                return bad(format!("{k}.channels[{j}]"), "empty channel id");
            }
            if let Some(url) = &h.webhook {
                if let Err(e) = parse_url(url) {
                    return bad(format!("{k}.webhook"), e);
                }
            }
            positive_up_to(&format!("{k}.timeout_s"), h.timeout_s, 300.0, " s")?;
            count(&format!("{k}.retries"), h.retries as u64, 0, 20)?;
            count(
                &format!("{k}.max_per_minute"),
                h.max_per_minute as u64,
                1,
                6000,
            )?;
        }
        Ok(())
    }
}

/// `http://host[:port][/path]` -> (host, port, path).
pub fn parse_url(url: &str) -> Result<(String, u16, String), String> {
    let rest = url
        .strip_prefix("http://")
        .ok_or_else(|| format!("{url:?}: only http:// URLs are supported"))?;
    let (auth, path) = match rest.find('/') {
        Some(i) => (&rest[..i], &rest[i..]),
        None => (rest, "/"),
    };
    let (host, port) = host_port(url, auth, 80)?;
    if path.contains(|c: char| c.is_whitespace() || c.is_control()) {
        return Err(format!(
            "{url:?}: the path has spaces or control characters"
        ));
    }
    Ok((host, port, path.to_string()))
}

/// `host[:port]` of `url`'s authority `auth` (an IPv6 host in brackets), the
/// port `default` when it names none: what the webhook and broker URLs share.
pub(super) fn host_port(url: &str, auth: &str, default: u16) -> Result<(String, u16), String> {
    let (host, port) = match auth.rsplit_once(':') {
        Some((h, p)) if !h.ends_with(']') || auth.starts_with('[') => (
            h,
            p.parse::<u16>()
                .ok()
                .filter(|&p| p != 0)
                .ok_or_else(|| format!("{url:?}: bad port {p:?}"))?,
        ),
        _ => (auth, default),
    };
    let host = host.trim_start_matches('[').trim_end_matches(']');
    if host.is_empty() {
        return Err(format!("{url:?}: no host"));
    }
    if host.contains(|c: char| c.is_whitespace() || c.is_control() || c == '@') {
        return Err(format!("{url:?}: bad host {host:?}"));
    }
    Ok((host.to_string(), port))
}

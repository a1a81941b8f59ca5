//! `[mqtt]`: events to an MQTT broker for a fleet of bridges (`service::fleet`).

use super::check::{bad, within, Check};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct MqttConfig {
    pub enabled: bool,
    /// `mqtt://HOST[:PORT]` (1883 by default). Plain TCP: for TLS to a
    /// central broker, bridge through a broker on the site (README, "A fleet
    /// of bridges").
    pub broker: String,
    /// The topic prefix is `spanwatch/<site>/<bridge>/`; both are one topic
    /// level each (no `/`, `+`, `#`).
    pub site: String,
    /// Empty: the `[bridge] name`.
    pub bridge: String,
    /// Empty: `spanwatch-<site>-<bridge>`. Must be unique on the broker.
    pub client_id: String,
    pub username: Option<String>,
    /// A file holding the password (first line), so the configuration can
    /// stay world-readable. Relative: to the configuration file.
    pub password_file: Option<PathBuf>,
    /// The on-disk outbox. Relative: to `$STATE_DIRECTORY` under systemd,
    /// else to the configuration file's directory.
    pub outbox: PathBuf,
    /// The outbox's budget; beyond it the oldest messages are dropped and
    /// counted (`spanwatch_mqtt_dropped_total`).
    pub outbox_max_mb: f64,
    pub keep_alive_s: f64,
}

impl Default for MqttConfig {
    fn default() -> Self {
        MqttConfig {
            enabled: false,
            broker: "mqtt://127.0.0.1:1883".into(),
            site: "site".into(),
            bridge: String::new(),
            client_id: String::new(),
            username: None,
            password_file: None,
            outbox: PathBuf::from("outbox"),
            outbox_max_mb: 256.0,
            keep_alive_s: 30.0,
        }
    }
}

/// `mqtt://host[:port]` -> (host, port).
pub fn parse_broker(url: &str) -> Result<(String, u16), String> {
    let rest = url.strip_prefix("mqtt://").ok_or_else(|| {
        format!("{url:?}: expected mqtt://HOST[:PORT] (TLS: bridge through a local broker)")
    })?;
    let rest = rest.strip_suffix('/').unwrap_or(rest);
    if let Some(c) = rest.chars().find(|c| "/?#".contains(*c)) {
        return Err(format!(
            "{url:?}: {c:?} after the host (a broker URL has no path)"
        ));
    }
    super::alerts::host_port(url, rest, 1883)
}

/// Whether `s` can be one MQTT topic level.
pub fn topic_level(s: &str) -> Result<(), String> {
    if s.is_empty() {
        return Err("must not be empty".into());
    }
    if s.len() > 128 {
        return Err(format!("{} bytes (at most 128)", s.len()));
    }
    if let Some(c) = s
        .chars()
        .find(|c| "/+#".contains(*c) || c.is_control() || c.is_whitespace())
    {
        return Err(format!("{s:?}: {c:?} cannot be in one topic level"));
    }
    Ok(())
}

impl MqttConfig {
    /// The bridge's topic level: `bridge`, else the bridge's name.
    pub fn bridge_level(&self, bridge_name: &str) -> String {
        if self.bridge.is_empty() {
            bridge_name.to_string()
        } else {
            self.bridge.clone()
        }
    }

    pub(super) fn check(&self, bridge_name: &str) -> Check {
        if let Err(e) = parse_broker(&self.broker) {
            return bad("mqtt.broker", e);
        }
        if let Err(e) = topic_level(&self.site) {
            return bad("mqtt.site", e);
        }
        if self.enabled {
            if let Err(e) = topic_level(&self.bridge_level(bridge_name)) {
                return bad(
                    "mqtt.bridge",
                    format!("{e} (empty: the [bridge] name, which must then be one topic level)"),
                );
            }
            if self.outbox.as_os_str().is_empty() {
                return bad("mqtt.outbox", "must name a directory");
            }
        }
        if self.client_id.len() > 128 || self.client_id.contains(|c: char| c.is_control()) {
            return bad("mqtt.client_id", "at most 128 bytes, no control characters");
        }
        if self.password_file.is_some() && self.username.is_none() {
            return bad("mqtt.password_file", "needs mqtt.username");
        }
        within("mqtt.outbox_max_mb", self.outbox_max_mb, 0.1, 1e6, " MB")?;
        within("mqtt.keep_alive_s", self.keep_alive_s, 5.0, 3600.0, " s")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn broker_urls_parse_or_say_why_not() {
        assert_eq!(
            parse_broker("mqtt://broker.example").unwrap(),
            ("broker.example".into(), 1883)
        );
        assert_eq!(
            parse_broker("mqtt://10.0.0.2:11883").unwrap(),
            ("10.0.0.2".into(), 11883)
        );
        assert_eq!(
            parse_broker("mqtt://[::1]:1884/").unwrap(),
            ("::1".into(), 1884)
        );
        for bad in [
            "mqtts://x",
            "tcp://x:1883",
            "mqtt://",
            "mqtt://x:0",
            "mqtt://x:port",
            "mqtt://a b",
        ] {
            assert!(parse_broker(bad).is_err(), "{bad}");
        }
        assert!(topic_level("bridge-7").is_ok());
        for bad in ["", "a/b", "a+", "#", "a b"] {
            assert!(topic_level(bad).is_err(), "{bad:?}");
        }
    }
}

//! `[http]`: the daemon's status endpoint.

use super::check::{bad, count, Check};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct HttpConfig {
    /// Address of `/health`, `/status`, `/metrics` and the live page. Port 0
    /// binds an ephemeral port (tests); the bound address is printed on
    /// stdout and written to `address_file` when set.
    pub listen: String,
    /// File the bound address (`127.0.0.1:PORT`) is written to once listening,
    /// relative to the configuration file.
    pub address_file: Option<PathBuf>,
    /// Connections served at once; more wait in the kernel's backlog (they are
    /// not accepted until one finishes), so a flood of idle clients cannot
    /// take the descriptors the recorder and the hooks need.
    pub max_connections: usize,
}

impl Default for HttpConfig {
    fn default() -> Self {
        HttpConfig {
            listen: "127.0.0.1:9808".into(),
            address_file: None,
            max_connections: 64,
        }
    }
}

impl HttpConfig {
    pub(super) fn check(&self) -> Check {
        if self.listen.parse::<std::net::SocketAddr>().is_err() {
            return bad(
                "http.listen",
                format!(
                    "expected IP:PORT (e.g. \"127.0.0.1:9808\"), got {:?}",
                    self.listen
                ),
            );
        }
        count("http.max_connections", self.max_connections as u64, 1, 4096)
    }
}

//! The daemon (`spanwatch run`): sources, the one pipeline, live stages,
//! recorder, alert hooks, HTTP status and metrics, systemd integration.
pub mod baseline;
pub mod compare;
pub mod detect;
pub mod fleet;
pub mod hooks;
pub mod http;
pub mod live;
pub mod liveness;
pub mod log;
pub mod metrics;
pub mod notify;
pub mod outbox;
pub mod reload;
pub mod run;
pub mod shift;
pub mod state;

//! Events to an MQTT broker, for a fleet of bridges watched in one place.
//!
//! Topics below `spanwatch/<site>/<bridge>/`:
//!
//! | topic | retained | what |
//! | --- | --- | --- |
//! | `status` | yes | `{"state":"online"}` at each connection; the last will, and a clean stop, `offline` |
//! | `event/alert/<kind>` | no | every alert (`comfort`, `fault`, `modal_shift`, `prediction_exceeded`) |
//! | `event/crossing` | no | each crossing's comparison with the prediction |
//! | `event/modes` | no | each OMA result |
//! | `event/health` | no | a change of `/health` (the troubles) |
//! | `state/modes`, `state/health`, `state/comfort/<channel>` | yes | the latest of each |
//!
//! Every message but `status` goes through the on-disk [`Outbox`] at QoS 1
//! and leaves it only on the broker's PUBACK: nothing is lost while the
//! broker is down or across a restart of the daemon (up to the outbox's
//! budget). QoS 1 delivers at least once: a message in flight when a
//! connection broke is sent again, so every payload carries an `id`
//! (`<outbox epoch>-<seq>`, unique for the bridge) by which a consumer drops
//! repeats. The `data` of an alert, crossing or modes message is the value
//! the recorder writes to `/spanwatch/alerts`, `/spanwatch/crossings` or
//! `/spanwatch/modes`.
//!
//! The client runs on a thread of its own (with a one-thread tokio runtime
//! for rumqttc, and the outbox's file I/O): a slow disk or broker stalls
//! only it. Sending never waits: a full queue drops and counts.

use super::outbox::Outbox;
use super::state::{Counters, Shared};
use crate::config::{parse_broker, Config, MqttConfig};
use rumqttc::{AsyncClient, Event, LastWill, MqttOptions, Outgoing, Packet, QoS};
use serde_json::json;
use std::collections::VecDeque;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::mpsc;
use tokio::time::Instant;

/// Messages in flight (published, not yet acknowledged) at most.
const WINDOW: usize = 32;
/// Events queued for the fleet thread before new ones are dropped.
const QUEUE: usize = 4096;
/// How long a stop waits for the broker to take what is pending.
const DRAIN: Duration = Duration::from_secs(5);

/// The fleet client's counters (`/metrics`).
#[derive(Debug, Default)]
pub struct FleetStats {
    /// 1 while connected.
    pub connected: AtomicU64,
    pub connects: AtomicU64,
    /// Messages the broker acknowledged.
    pub acked: AtomicU64,
    /// Messages lost: the queue to the fleet thread was full, the outbox
    /// could not be written, or its budget was exceeded.
    pub dropped: AtomicU64,
    /// Messages in the outbox not yet acknowledged.
    pub pending: AtomicU64,
}

enum Msg {
    Event {
        kind: &'static str,
        /// `alert`: its kind; `comfort` state: the channel.
        sub: Option<String>,
        t_ns: u64,
        data: serde_json::Value,
    },
    Stop,
}

/// Where the daemon's threads hand events to the fleet client.
#[derive(Clone)]
pub struct FleetTx {
    tx: mpsc::Sender<Msg>,
    stats: Arc<FleetStats>,
}

impl FleetTx {
    fn send(&self, m: Msg) {
        if self.tx.try_send(m).is_err() {
            Counters::inc(&self.stats.dropped);
        }
    }
    /// An alert, as recorded (`serde_json::to_value(&Alert)`).
    pub fn alert(&self, kind: &str, t_ns: u64, data: serde_json::Value) {
        self.send(Msg::Event {
            kind: "alert",
            sub: Some(kind.to_string()),
            t_ns,
            data,
        });
    }
    pub fn crossing(&self, t_ns: u64, data: serde_json::Value) {
        self.send(Msg::Event {
            kind: "crossing",
            sub: None,
            t_ns,
            data,
        });
    }
    pub fn modes(&self, t_ns: u64, data: serde_json::Value) {
        self.send(Msg::Event {
            kind: "modes",
            sub: None,
            t_ns,
            data,
        });
    }
}

/// The running client: `stop` delivers what it can and ends it.
pub struct Fleet {
    tx: FleetTx,
    join: std::thread::JoinHandle<()>,
}

impl Fleet {
    pub fn sender(&self) -> FleetTx {
        self.tx.clone()
    }
    /// Waits (at most [`DRAIN`] and a little) for the outbox to empty,
    /// then says `offline` and disconnects; what is left stays on disk.
    pub fn stop(self) {
        let _ = self.tx.tx.try_send(Msg::Stop);
        let _ = self.join.join();
    }
}

/// A topic level from a channel id (MQTT's separators and wildcards replaced).
fn level(s: &str) -> String {
    s.chars()
        .map(|c| {
            if "/+#".contains(c) || c.is_control() || c.is_whitespace() {
                '_'
            } else {
                c
            }
        })
        .collect()
}

/// The topic prefix `spanwatch/<site>/<bridge>`.
pub fn prefix(cfg: &Config) -> String {
    format!(
        "spanwatch/{}/{}",
        cfg.mqtt.site,
        cfg.mqtt.bridge_level(&cfg.bridge.name)
    )
}

/// Opens the outbox and starts the client thread. An outbox that cannot be
/// opened costs the fleet messages, never the monitoring: the error is the
/// caller's to log.
pub fn start(cfg: &Config, shared: &Arc<Shared>) -> Result<Fleet, String> {
    let m = &cfg.mqtt;
    let (mut outbox, rec) =
        Outbox::open(&m.outbox, (m.outbox_max_mb * 1e6) as u64).map_err(|e| e.to_string())?;
    let prefix = prefix(cfg);
    if rec.cut_bytes > 0 {
        super::log::write(
            super::log::Level::Warning,
            format_args!(
                "mqtt outbox {}: {} damaged byte(s) cut off its end (a crash mid-write)",
                m.outbox.display(),
                rec.cut_bytes
            ),
        );
    }
    let opts = options(m, &prefix, &cfg.bridge.name)?;
    let stats = Arc::new(FleetStats::default());
    stats.pending.store(outbox.pending(), Ordering::Relaxed);
    let _ = shared.mqtt.set(stats.clone());
    let (tx, rx) = mpsc::channel(QUEUE);
    let st = stats.clone();
    let sh = shared.clone();
    let site = m.site.clone();
    let bridge = m.bridge_level(&cfg.bridge.name);
    super::log::write(
        super::log::Level::Info,
        format_args!(
            "mqtt: publishing to {} under {prefix}/ ({} message(s) waiting in the outbox)",
            m.broker, rec.pending
        ),
    );
    let join = std::thread::Builder::new()
        .name("mqtt".into())
        .spawn(move || {
            let rt = match tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .build()
            {
                Ok(rt) => rt,
                Err(e) => {
                    super::log::write(
                        super::log::Level::Err,
                        format_args!("mqtt: no runtime ({e}); no fleet messages"),
                    );
                    return;
                }
            };
            let mut c = Client {
                outbox: &mut outbox,
                rx,
                stats: st,
                shared: sh,
                prefix,
                site,
                bridge,
                health: None,
            };
            rt.block_on(c.run(opts));
            let _ = outbox.sync();
        })
        .map_err(|e| format!("mqtt thread: {e}"))?;
    Ok(Fleet {
        tx: FleetTx { tx, stats },
        join,
    })
}

fn options(m: &MqttConfig, prefix: &str, bridge_name: &str) -> Result<MqttOptions, String> {
    let (host, port) = parse_broker(&m.broker)?;
    let id = if m.client_id.is_empty() {
        format!("spanwatch-{}-{}", m.site, m.bridge_level(bridge_name))
    } else {
        m.client_id.clone()
    };
    let mut o = MqttOptions::new(id, host, port);
    o.set_keep_alive(Duration::from_secs_f64(m.keep_alive_s));
    o.set_clean_session(true);
    o.set_max_packet_size(1 << 20, 1 << 20);
    o.set_last_will(LastWill::new(
        format!("{prefix}/status"),
        json!({"state": "offline", "reason": "connection lost"}).to_string(),
        QoS::AtLeastOnce,
        true,
    ));
    if let Some(u) = &m.username {
        let pw = match &m.password_file {
            Some(p) => std::fs::read_to_string(p)
                .map_err(|e| format!("mqtt.password_file {}: {e}", p.display()))?
                .lines()
                .next()
                .unwrap_or("")
                .to_string(),
            None => String::new(),
        };
        o.set_credentials(u.clone(), pw);
    }
    Ok(o)
}

/// A message handed to rumqttc, until its PUBACK.
struct Flight {
    /// None: not from the outbox (`status`).
    seq: Option<u64>,
    pkid: Option<u16>,
    acked: bool,
}

struct Client<'a> {
    outbox: &'a mut Outbox,
    rx: mpsc::Receiver<Msg>,
    stats: Arc<FleetStats>,
    shared: Arc<Shared>,
    prefix: String,
    site: String,
    bridge: String,
    /// The troubles last published.
    health: Option<Vec<String>>,
}

fn unix_s() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

impl Client<'_> {
    /// Appends one message (an envelope around `data`) to the outbox.
    fn put(&mut self, topic: &str, retain: bool, kind: &str, t_ns: u64, data: &serde_json::Value) {
        let id = format!("{}-{}", self.outbox.epoch(), self.outbox.next_seq());
        let body = json!({
            "id": id,
            "site": self.site,
            "bridge": self.bridge,
            "kind": kind,
            "t_ns": t_ns,
            "data": data,
        })
        .to_string();
        let before = self.outbox.dropped;
        if let Err(e) = self.outbox.append(topic, retain, body) {
            Counters::inc(&self.stats.dropped);
            super::log::events().write(
                "mqtt-outbox",
                super::log::Level::Err,
                format_args!("mqtt: {e}: a {kind} message is lost"),
            );
        }
        let lost = self.outbox.dropped - before;
        if lost > 0 {
            Counters::add(&self.stats.dropped, lost);
            super::log::events().write(
                "mqtt-outbox",
                super::log::Level::Warning,
                format_args!(
                    "mqtt: the outbox is over its budget (mqtt.outbox_max_mb): its {lost} oldest message(s) dropped"
                ),
            );
        }
        self.stats
            .pending
            .store(self.outbox.pending(), Ordering::Relaxed);
    }

    fn take(&mut self, m: Msg) {
        let Msg::Event {
            kind,
            sub,
            t_ns,
            data,
        } = m
        else {
            return;
        };
        match kind {
            "alert" => {
                let k = level(sub.as_deref().unwrap_or("alert"));
                self.put(&format!("event/alert/{k}"), false, kind, t_ns, &data);
                if k == "comfort" {
                    if let Some(ch) = data["channel"].as_str() {
                        let ch = level(ch);
                        self.put(&format!("state/comfort/{ch}"), true, "comfort", t_ns, &data);
                    }
                }
            }
            "modes" => {
                self.put("event/modes", false, kind, t_ns, &data);
                self.put("state/modes", true, kind, t_ns, &data);
            }
            _ => self.put(&format!("event/{kind}"), false, kind, t_ns, &data),
        }
    }

    /// A change of the daemon's troubles becomes a health message.
    fn check_health(&mut self) {
        let t = self.shared.troubles();
        if self.health.as_ref() == Some(&t) {
            return;
        }
        let data = json!({"ok": t.is_empty(), "troubles": &t, "unix_s": unix_s()});
        self.health = Some(t);
        let now_ns = (unix_s() * 1e9) as u64;
        self.put("event/health", false, "health", now_ns, &data);
        self.put("state/health", true, "health", now_ns, &data);
    }

    async fn run(&mut self, opts: MqttOptions) {
        let mut attempt = 0u32;
        let mut stop_by: Option<Instant> = None;
        let mut tick = tokio::time::interval(Duration::from_millis(500));
        self.check_health();
        loop {
            let (client, mut el) = AsyncClient::new(opts.clone(), 2 * WINDOW);
            self.outbox.rewind();
            let mut flights: VecDeque<Flight> = VecDeque::new();
            let mut connected = false;
            let broken = loop {
                if connected {
                    while flights.len() < WINDOW {
                        let e = match self.outbox.next_unsent() {
                            Ok(Some(e)) => e,
                            Ok(None) => break,
                            Err(e) => {
                                super::log::events().write(
                                    "mqtt-outbox",
                                    super::log::Level::Err,
                                    format_args!("mqtt: {e}"),
                                );
                                break;
                            }
                        };
                        let topic = format!("{}/{}", self.prefix, e.topic);
                        if client
                            .try_publish(topic, QoS::AtLeastOnce, e.retain, e.body)
                            .is_err()
                        {
                            break;
                        }
                        flights.push_back(Flight {
                            seq: Some(e.seq),
                            pkid: None,
                            acked: false,
                        });
                    }
                }
                if let Some(by) = stop_by {
                    let done = self.outbox.pending() == 0 && flights.is_empty();
                    if done || Instant::now() >= by {
                        if connected {
                            self.say_offline(&client, &mut el).await;
                        }
                        return;
                    }
                }
                tokio::select! {
                    m = self.rx.recv() => match m {
                        Some(Msg::Stop) | None => stop_by = Some(stop_by.unwrap_or_else(|| Instant::now() + DRAIN)),
                        Some(m) => self.take(m),
                    },
                    r = el.poll() => match r {
                        Ok(Event::Incoming(Packet::ConnAck(_))) => {
                            connected = true;
                            attempt = 0;
                            Counters::inc(&self.stats.connects);
                            self.stats.connected.store(1, Ordering::Relaxed);
                            super::log::events().write(
                                "mqtt-connect",
                                super::log::Level::Info,
                                format_args!("mqtt: connected; {} message(s) to send", self.outbox.pending()),
                            );
                            let online = json!({"state": "online", "version": env!("CARGO_PKG_VERSION"), "unix_s": unix_s()});
                            if client
                                .try_publish(format!("{}/status", self.prefix), QoS::AtLeastOnce, true, online.to_string())
                                .is_ok()
                            {
                                flights.push_back(Flight { seq: None, pkid: None, acked: false });
                            }
                        }
                        Ok(Event::Outgoing(Outgoing::Publish(pkid))) => {
                            if let Some(f) = flights.iter_mut().find(|f| f.pkid.is_none()) {
                                f.pkid = Some(pkid);
                            }
                        }
                        Ok(Event::Incoming(Packet::PubAck(a))) => {
                            if let Some(f) = flights.iter_mut().find(|f| f.pkid == Some(a.pkid) && !f.acked) {
                                f.acked = true;
                            }
                            self.retire(&mut flights);
                        }
                        Ok(_) => {}
                        Err(e) => break e.to_string(),
                    },
                    _ = tick.tick() => {
                        self.check_health();
                        let _ = self.outbox.sync();
                    }
                }
            };
            drop(client);
            self.stats.connected.store(0, Ordering::Relaxed);
            let wait = super::hooks::backoff(attempt).min(Duration::from_secs(10));
            attempt += 1;
            super::log::events().write(
                "mqtt-connect",
                super::log::Level::Warning,
                format_args!(
                    "mqtt: {broken}; {} message(s) kept in the outbox, connecting again in {:.1} s",
                    self.outbox.pending(),
                    wait.as_secs_f64()
                ),
            );
            let until = Instant::now() + wait;
            loop {
                if stop_by.is_some_and(|by| Instant::now() >= by) {
                    return;
                }
                tokio::select! {
                    _ = tokio::time::sleep_until(until) => break,
                    m = self.rx.recv() => match m {
                        Some(Msg::Stop) | None => {
                            // The broker is away: what is pending stays on disk.
                            return;
                        }
                        Some(m) => self.take(m),
                    },
                    _ = tick.tick() => {
                        self.check_health();
                        let _ = self.outbox.sync();
                    }
                }
            }
        }
    }

    /// Acknowledged flights at the front leave; the outbox learns the last.
    fn retire(&mut self, flights: &mut VecDeque<Flight>) {
        let mut through = None;
        while flights.front().is_some_and(|f| f.acked) {
            let f = flights.pop_front().expect("front");
            if let Some(s) = f.seq {
                through = Some(s);
                Counters::inc(&self.stats.acked);
            }
        }
        if let Some(s) = through {
            if let Err(e) = self.outbox.ack_through(s) {
                super::log::events().write(
                    "mqtt-outbox",
                    super::log::Level::Err,
                    format_args!("mqtt: {e} (acknowledged messages may be sent again)"),
                );
            }
            self.stats
                .pending
                .store(self.outbox.pending(), Ordering::Relaxed);
        }
    }

    /// A clean stop: `offline` (retained), then DISCONNECT.
    async fn say_offline(&mut self, client: &AsyncClient, el: &mut rumqttc::EventLoop) {
        let off = json!({"state": "offline", "reason": "stopped", "unix_s": unix_s()});
        let _ = client.try_publish(
            format!("{}/status", self.prefix),
            QoS::AtLeastOnce,
            true,
            off.to_string(),
        );
        let by = Instant::now() + Duration::from_secs(2);
        let mut disconnecting = false;
        while let Ok(Ok(ev)) = tokio::time::timeout_at(by, el.poll()).await {
            match ev {
                Event::Incoming(Packet::PubAck(_)) if !disconnecting => {
                    disconnecting = true;
                    let _ = client.try_disconnect();
                }
                Event::Outgoing(Outgoing::Disconnect) => break,
                _ => {}
            }
        }
        self.stats.connected.store(0, Ordering::Relaxed);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn channel_ids_become_one_topic_level() {
        assert_eq!(level("A11"), "A11");
        assert_eq!(level("x/y+#z w"), "x_y__z_w");
    }
}

//! Fleet messages against a real MQTT broker (Debian's `mosquitto`, which
//! `.ci/run` installs): a daemon replays a SYNTHETIC walking campaign while
//! the broker is killed (SIGKILL) and started again mid-run. Every alert,
//! crossing and OMA result the daemon recorded must reach a subscriber
//! exactly as recorded, none missing and none extra; QoS 1 may repeat a
//! message that was in flight when the broker died, and the repeats are
//! counted and must be the same message (the same `id`).

mod common;
use common::daemon::*;
use rumqttc::{Client, Event, MqttOptions, Packet, QoS};
use spanwatch::record::reader::{Item, Reader};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// Debian installs it in /usr/sbin, which a user's PATH may not hold.
fn mosquitto() -> &'static str {
    if Path::new("/usr/sbin/mosquitto").exists() {
        "/usr/sbin/mosquitto"
    } else {
        "mosquitto"
    }
}

struct Broker {
    child: Option<Child>,
    conf: PathBuf,
    log: PathBuf,
    port: u16,
}

impl Broker {
    fn spawn(&mut self) {
        let log = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&self.log)
            .unwrap();
        let child = Command::new(mosquitto())
            .arg("-c")
            .arg(&self.conf)
            .stdout(Stdio::null())
            .stderr(log)
            .spawn()
            .unwrap();
        self.child = Some(child);
        let port = self.port;
        wait_for("the broker to listen", 20.0, || {
            std::net::TcpStream::connect(("127.0.0.1", port)).is_ok()
        });
    }
    fn kill(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

impl Drop for Broker {
    fn drop(&mut self) {
        self.kill();
        if std::thread::panicking() {
            let log = std::fs::read_to_string(&self.log).unwrap_or_default();
            eprintln!(
                "--- mosquitto log:\n{}",
                &log[log.len().saturating_sub(4000)..]
            );
        }
    }
}

/// A broker with persistence (saved every second), so that a subscriber's
/// session and the messages queued for it survive the kill.
fn broker(dir: &Path) -> Option<Broker> {
    let required = std::env::var("SPANWATCH_REQUIRE_MOSQUITTO").is_ok_and(|v| v == "1");
    if Command::new(mosquitto()).arg("-h").output().is_err() {
        assert!(!required, "mosquitto required but not runnable");
        eprintln!("note: mosquitto not found; the fleet messages are not tested against a broker");
        return None;
    }
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let data = dir.join("mosquitto-data");
    std::fs::create_dir_all(&data).unwrap();
    // Run as root, mosquitto drops to its own user: it must be able to write here.
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&data, std::fs::Permissions::from_mode(0o777)).unwrap();
    let conf = dir.join("mosquitto.conf");
    std::fs::write(
        &conf,
        format!(
            "listener {port} 127.0.0.1\nallow_anonymous true\npersistence true\npersistence_location {}/\nautosave_interval 1\n",
            data.display()
        ),
    )
    .unwrap();
    let mut b = Broker {
        child: None,
        conf,
        log: dir.join("mosquitto.log"),
        port,
    };
    b.spawn();
    Some(b)
}

#[derive(Debug, Clone)]
struct Got {
    topic: String,
    retain: bool,
    body: serde_json::Value,
}

/// A subscriber to `spanwatch/#` with a persistent session, reconnecting
/// whenever the broker goes.
fn subscriber(port: u16) -> Arc<Mutex<Vec<Got>>> {
    let got = Arc::new(Mutex::new(Vec::new()));
    let g = got.clone();
    let mut o = MqttOptions::new("fleet-test-consumer", "127.0.0.1", port);
    o.set_clean_session(false);
    o.set_keep_alive(Duration::from_secs(5));
    o.set_max_packet_size(1 << 20, 1 << 20);
    let (client, mut conn) = Client::new(o, 64);
    std::thread::spawn(move || {
        for ev in conn.iter() {
            match ev {
                Ok(Event::Incoming(Packet::ConnAck(_))) => {
                    let _ = client.try_subscribe("spanwatch/#", QoS::AtLeastOnce);
                }
                Ok(Event::Incoming(Packet::Publish(p))) => {
                    let body = serde_json::from_slice(&p.payload).unwrap_or_default();
                    g.lock().unwrap().push(Got {
                        topic: p.topic.clone(),
                        retain: p.retain,
                        body,
                    });
                }
                Ok(_) => {}
                Err(_) => std::thread::sleep(Duration::from_millis(100)),
            }
        }
    });
    got
}

/// Walking crossings (comfort alerts on many sensors, crossings compared with
/// the prediction) with ambient response between them for the OMA.
fn campaign(dir: &Path) -> PathBuf {
    synth(
        dir,
        "fleet",
        "name = \"mqtt-test\"\ndescription = \"synthetic: 6 crossings at 1.9 Hz with quiet between\"\n[campaign]\nkind = \"walking\"\nquiet_s = 8.0\nspeed_sd_mps = 0.0\nsubjects = [ { id = \"S1\", mass_kg = 71.8 }, { id = \"S2\", mass_kg = 80.0 } ]\nseries = [ { subjects = [\"S1\", \"S2\"], step_hz = 1.9, speed_mps = 1.3, crossings = 3 } ]\n",
        11,
        false,
    )
    .0
}

/// What the recorder wrote to each derived topic, as JSON values.
fn recorded(dir: &Path) -> BTreeMap<String, Vec<serde_json::Value>> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    files.sort();
    let mut out: BTreeMap<String, Vec<serde_json::Value>> = BTreeMap::new();
    for f in files {
        for it in Reader::open(&f).unwrap() {
            if let Item::Other { topic, data, .. } = it {
                if [
                    "/spanwatch/alerts",
                    "/spanwatch/crossings",
                    "/spanwatch/modes",
                ]
                .contains(&&*topic)
                {
                    out.entry(topic.to_string())
                        .or_default()
                        .push(serde_json::from_slice(&data).unwrap());
                }
            }
        }
    }
    out
}

fn sorted(mut v: Vec<serde_json::Value>) -> Vec<String> {
    let mut s: Vec<String> = v.drain(..).map(|x| x.to_string()).collect();
    s.sort();
    s
}

#[test]
fn every_recorded_event_reaches_the_broker_across_a_broker_kill() {
    let dir = fresh_dir("mqtt");
    let Some(mut b) = broker(&dir) else {
        return;
    };
    let got = subscriber(b.port);
    wait_for("the subscriber's session", 20.0, || {
        // Its subscription is saved by the broker's next autosave.
        std::fs::read_dir(dir.join("mosquitto-data")).is_ok_and(|mut d| d.next().is_some())
    });
    let rec = campaign(&dir);
    let cfg = config_with(
        &dir,
        &format!(
            "kind = \"mcap\"\npath = \"{}\"\nspeed = 3.0\n",
            rec.display()
        ),
        &format!(
            "\n[mqtt]\nenabled = true\nbroker = \"mqtt://127.0.0.1:{}\"\nsite = \"test-site\"\nbridge = \"span-1\"\noutbox = \"{}\"\n\n[live]\noma_ambient_only = false\n",
            b.port,
            dir.join("outbox").display()
        ),
        &[
            ("length_s = 600.0", "length_s = 20.0"),
            ("update_interval_s = 60.0", "update_interval_s = 10.0"),
            ("min_length_s = 120.0", "min_length_s = 15.0"),
        ],
    );
    let d = start(&cfg);
    let events = |g: &Mutex<Vec<Got>>| {
        g.lock()
            .unwrap()
            .iter()
            .filter(|x| x.topic.contains("/event/"))
            .count()
    };
    wait_for("the first events at the broker", 60.0, || events(&got) >= 3);
    b.kill();
    // Events go on while the broker is away: they wait in the outbox.
    wait_for("events held in the outbox", 60.0, || {
        metric(&get(d.addr, "/metrics").1, "spanwatch_mqtt_outbox_messages")
            .is_some_and(|n| n >= 3.0)
    });
    let held = metric(&get(d.addr, "/metrics").1, "spanwatch_mqtt_outbox_messages").unwrap();
    b.spawn();
    wait_for("the end of the replay", 120.0, || {
        status(d.addr)["source_done"] == true
    });
    wait_for("the outbox to empty", 60.0, || {
        let m = get(d.addr, "/metrics").1;
        metric(&m, "spanwatch_mqtt_outbox_messages") == Some(0.0)
            && metric(&m, "spanwatch_mqtt_connected") == Some(1.0)
    });
    let m = get(d.addr, "/metrics").1;
    assert_eq!(metric(&m, "spanwatch_mqtt_dropped_total"), Some(0.0));
    assert!(metric(&m, "spanwatch_mqtt_connects_total").unwrap() >= 2.0);
    let log = d.log();
    stop(d);
    assert!(
        log.contains("kept in the outbox, connecting again"),
        "{log}"
    );

    let truth = recorded(&dir.join("rec"));
    let n_truth: usize = truth.values().map(Vec::len).sum();
    let want = |topic: &str| truth.get(topic).map_or(0, Vec::len);
    assert!(want("/spanwatch/alerts") >= 4, "{truth:?}");
    assert!(want("/spanwatch/crossings") >= 4, "{truth:?}");
    assert!(want("/spanwatch/modes") >= 1, "{truth:?}");
    // Once the daemon stopped, its clean "offline" is the last status.
    wait_for("every recorded event and the offline status", 30.0, || {
        let g = got.lock().unwrap();
        let ids: std::collections::BTreeSet<&str> = g
            .iter()
            .filter(|x| x.topic.contains("/event/") && !x.topic.ends_with("/event/health"))
            .filter_map(|x| x.body["id"].as_str())
            .collect();
        ids.len() >= n_truth
            && g.iter()
                .rev()
                .find(|x| x.topic.ends_with("/status"))
                .is_some_and(|x| x.body["reason"] == "stopped")
    });
    let g = got.lock().unwrap().clone();
    let prefix = "spanwatch/test-site/span-1/";
    assert!(
        g.iter().all(|x| x.topic.starts_with(prefix)),
        "{:?}",
        g[0].topic
    );

    // Repeats (QoS 1): the same id, the same message.
    let mut by_id: BTreeMap<String, Got> = BTreeMap::new();
    let mut repeats = 0;
    for x in g.iter().filter(|x| x.topic.contains("/event/")) {
        let id = x.body["id"]
            .as_str()
            .expect("every message has an id")
            .to_string();
        match by_id.get(&id) {
            Some(first) => {
                repeats += 1;
                assert_eq!(first.body, x.body, "id {id} repeated with other content");
                assert_eq!(first.topic, x.topic);
            }
            None => {
                by_id.insert(id, x.clone());
            }
        }
        assert!(!x.retain, "{} retained", x.topic);
    }
    let of = |pat: &str| -> Vec<serde_json::Value> {
        by_id
            .values()
            .filter(|x| x.topic[prefix.len()..].starts_with(pat))
            .map(|x| x.body["data"].clone())
            .collect()
    };
    // Exactly as recorded: count and content.
    for (topic, pat) in [
        ("/spanwatch/alerts", "event/alert/"),
        ("/spanwatch/crossings", "event/crossing"),
        ("/spanwatch/modes", "event/modes"),
    ] {
        let sent = of(pat);
        let rec = truth.get(topic).cloned().unwrap_or_default();
        assert_eq!(
            sent.len(),
            rec.len(),
            "{topic}: {} at the broker, {} recorded",
            sent.len(),
            rec.len()
        );
        assert_eq!(sorted(sent), sorted(rec), "{topic}: content differs");
    }
    // Alerts go to their kind's topic.
    for x in by_id.values().filter(|x| x.topic.contains("/event/alert/")) {
        assert!(
            x.topic.ends_with(x.body["data"]["kind"].as_str().unwrap()),
            "{}",
            x.topic
        );
    }
    // The retained state: the last modes, the comfort class per channel.
    let last_modes = g
        .iter()
        .rev()
        .find(|x| x.topic.ends_with("/event/modes"))
        .unwrap();
    let state_modes = g
        .iter()
        .rev()
        .find(|x| x.topic.ends_with("/state/modes"))
        .expect("state/modes");
    assert_eq!(state_modes.body["data"], last_modes.body["data"]);
    assert!(g.iter().any(|x| x.topic.contains("/state/comfort/A")));
    assert!(g.iter().any(|x| x.topic.ends_with("/state/health")));
    eprintln!(
        "mqtt: {n_truth} recorded events, {} unique at the broker, {repeats} QoS 1 repeat(s), {held} held in the outbox while the broker was down",
        by_id.values().filter(|x| !x.topic.ends_with("/event/health")).count()
    );
}

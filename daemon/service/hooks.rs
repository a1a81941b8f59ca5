//! Alert hooks: each configured hook gets a bounded queue and a tokio task
//! that runs its command (argv, never a shell; the alert as JSON on stdin
//! and in `SPANWATCH_EVENT*` environment variables) and/or POSTs the JSON to
//! its webhook, with a timeout per attempt, retries with exponential back-off
//! (0.5 s, 1 s, 2 s, ... capped at 30 s) and at most `max_per_minute`
//! deliveries in any 60 s. Raising an alert never waits: a full queue (a slow
//! or failing hook) drops the alert and counts it.

use super::state::{Alert, Counters, Shared};
use crate::config::{parse_url, HookConfig};
use std::collections::VecDeque;
use std::future::Future;
use std::sync::Arc;
use std::time::Duration;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::sync::mpsc;
use tokio::time::Instant;

/// Alerts queued per hook before new ones are dropped.
pub const QUEUE: usize = 64;

pub fn backoff(attempt: u32) -> Duration {
    Duration::from_millis(500u64.saturating_mul(1u64 << attempt.min(16)))
        .min(Duration::from_secs(30))
}

/// Records an alert (the recorder's `/spanwatch/alerts`).
pub type RecordAlert = Box<dyn Fn(&Alert) + Send + Sync>;

struct HookHandle {
    name: String,
    events: Vec<String>,
    channels: Vec<String>,
    tx: mpsc::Sender<Arc<Alert>>,
}

impl HookHandle {
    fn wants(&self, a: &Alert) -> bool {
        let kind = self.events.is_empty() || self.events.iter().any(|e| e == a.kind);
        let channel = self.channels.is_empty()
            || a.channel
                .as_ref()
                .is_none_or(|c| self.channels.iter().any(|x| x == c));
        kind && channel
    }
}

/// Where alerts go: the status snapshot, the recorder (through `record`),
/// and every hook whose `events` and `channels` lists admit the alert.
pub struct AlertBus {
    hooks: std::sync::RwLock<Vec<HookHandle>>,
    shared: Arc<Shared>,
    record: Option<RecordAlert>,
    rt: tokio::runtime::Handle,
}

fn spawn_hooks(
    hooks: &[HookConfig],
    shared: &Arc<Shared>,
    rt: &tokio::runtime::Handle,
) -> Vec<HookHandle> {
    let mut handles = Vec::new();
    for h in hooks {
        let (tx, rx) = mpsc::channel(QUEUE);
        shared.hook(&h.name, |_| ());
        let cfg = h.clone();
        let sh = shared.clone();
        rt.spawn(async move {
            let c2 = cfg.clone();
            run_hook(&cfg, rx, sh, move |a: Arc<Alert>, pending: Pending| {
                let c = c2.clone();
                async move { deliver(&c, &a, pending).await }
            })
            .await
        });
        handles.push(HookHandle {
            name: h.name.clone(),
            events: h.events.clone(),
            channels: h.channels.clone(),
            tx,
        });
    }
    handles
}

impl AlertBus {
    /// Starts one task per hook on the current tokio runtime.
    pub fn start(
        hooks: &[HookConfig],
        shared: Arc<Shared>,
        rt: &tokio::runtime::Handle,
        record: Option<RecordAlert>,
    ) -> AlertBus {
        AlertBus {
            hooks: std::sync::RwLock::new(spawn_hooks(hooks, &shared, rt)),
            shared,
            record,
            rt: rt.clone(),
        }
    }

    /// New hooks (a configuration reload). The old hooks' tasks deliver what
    /// they have queued and end; counters stay by hook name.
    pub fn reconfigure(&self, hooks: &[HookConfig]) {
        let new = spawn_hooks(hooks, &self.shared, &self.rt);
        *self.hooks.write().unwrap_or_else(|e| e.into_inner()) = new;
    }

    pub fn raise(&self, a: Alert) {
        Counters::inc(&self.shared.counters.alerts);
        // Faults are logged where they are found (`Stages::fault`).
        if a.kind != "fault" {
            super::log::events().write(
                "alert",
                super::log::Level::Notice,
                format_args!("alert {}/{}: {}", a.kind, a.subkind, a.message),
            );
        }
        if let Some(r) = &self.record {
            r(&a);
        }
        let a = Arc::new(a);
        for h in self.hooks.read().unwrap_or_else(|e| e.into_inner()).iter() {
            if !h.wants(&a) {
                continue;
            }
            if h.tx.try_send(a.clone()).is_err() {
                self.shared.hook(&h.name, |c| c.dropped += 1);
                super::log::events().write(
                    "hook-queue",
                    super::log::Level::Warning,
                    format_args!(
                        "hook {:?}: {} alert dropped: its queue of {QUEUE} is full (the hook is too slow)",
                        h.name, a.kind
                    ),
                );
            }
        }
        self.shared.live().push_alert((*a).clone());
    }
}

/// Which of a hook's two deliveries are still owed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Pending {
    pub command: bool,
    pub webhook: bool,
}

/// The hook loop, generic in its delivery so its timing (rate limit,
/// back-off) is testable on tokio's paused clock. `deliver` returns what is
/// still pending after one attempt (both false = done).
pub async fn run_hook<F, Fut>(
    cfg: &HookConfig,
    mut rx: mpsc::Receiver<Arc<Alert>>,
    shared: Arc<Shared>,
    deliver: F,
) where
    F: Fn(Arc<Alert>, Pending) -> Fut,
    Fut: Future<Output = (Pending, Option<String>)>,
{
    let mut sent: VecDeque<Instant> = VecDeque::new();
    while let Some(a) = rx.recv().await {
        let now = Instant::now();
        while sent
            .front()
            .is_some_and(|t| now.duration_since(*t) >= Duration::from_secs(60))
        {
            sent.pop_front();
        }
        if sent.len() >= cfg.max_per_minute as usize {
            shared.hook(&cfg.name, |c| c.rate_limited += 1);
            super::log::events().write(
                "hook-rate",
                super::log::Level::Warning,
                format_args!(
                    "hook {:?}: {} alert dropped: over max_per_minute = {}",
                    cfg.name, a.kind, cfg.max_per_minute
                ),
            );
            continue;
        }
        sent.push_back(now);
        let mut pending = Pending {
            command: !cfg.command.is_empty(),
            webhook: cfg.webhook.is_some(),
        };
        let mut attempt = 0u32;
        loop {
            let (left, err) = deliver(a.clone(), pending).await;
            pending = left;
            if !pending.command && !pending.webhook {
                shared.hook(&cfg.name, |c| c.delivered += 1);
                break;
            }
            if attempt >= cfg.retries {
                shared.hook(&cfg.name, |c| c.failed += 1);
                super::log::events().write(
                    "hook",
                    super::log::Level::Warning,
                    format_args!(
                        "hook {:?}: {} alert not delivered after {} attempt(s): {}",
                        cfg.name,
                        a.kind,
                        attempt + 1,
                        err.unwrap_or_default()
                    ),
                );
                break;
            }
            shared.hook(&cfg.name, |c| c.retries += 1);
            tokio::time::sleep(backoff(attempt)).await;
            attempt += 1;
        }
    }
}

async fn deliver(cfg: &HookConfig, a: &Alert, mut p: Pending) -> (Pending, Option<String>) {
    let body = match serde_json::to_vec(a) {
        Ok(b) => b,
        Err(e) => return (p, Some(e.to_string())),
    };
    let timeout = Duration::from_secs_f64(cfg.timeout_s);
    let mut err = None;
    if p.command {
        match tokio::time::timeout(timeout, run_command(&cfg.command, a, &body)).await {
            Ok(Ok(())) => p.command = false,
            Ok(Err(e)) => err = Some(format!("command: {e}")),
            Err(_) => err = Some(format!("command: timed out after {} s", cfg.timeout_s)),
        }
    }
    if p.webhook {
        if let Some(url) = &cfg.webhook {
            match tokio::time::timeout(timeout, post(url, &body)).await {
                Ok(Ok(())) => p.webhook = false,
                Ok(Err(e)) => err = Some(format!("webhook: {e}")),
                Err(_) => err = Some(format!("webhook: timed out after {} s", cfg.timeout_s)),
            }
        }
    }
    (p, err)
}

/// Bytes of a hook's stderr kept for the log; the rest is read and dropped,
/// so a hook that prints megabytes neither blocks on a full pipe nor floods
/// the journal.
pub const HOOK_STDERR_KEEP: usize = 2048;

/// Kills a hook's whole process group when dropped: on completion, on an
/// error and when the timeout drops the delivery future. `kill_on_drop`
/// reaches only the direct child, and a `sh -c` hook's own children (or a
/// hung `curl` it started) would outlive it and pile up.
struct GroupKill(Option<u32>);

impl Drop for GroupKill {
    fn drop(&mut self) {
        if let Some(pid) = self.0.and_then(|p| i32::try_from(p).ok()) {
            // SAFETY: kill(2) on our own child's process group (pgid = its pid,
            // set by process_group(0)); ESRCH when it is already gone.
            unsafe {
                libc::kill(-pid, libc::SIGKILL);
            }
        }
    }
}

/// Runs argv with the alert on stdin and in the environment, in a process
/// group of its own that is killed when this future ends or is dropped.
async fn run_command(argv: &[String], a: &Alert, body: &[u8]) -> Result<(), String> {
    let (prog, args) = argv.split_first().ok_or("empty command")?;
    let mut cmd = tokio::process::Command::new(prog);
    cmd.args(args)
        .env("SPANWATCH_EVENT", String::from_utf8_lossy(body).as_ref())
        .env("SPANWATCH_EVENT_KIND", a.kind)
        .env("SPANWATCH_EVENT_SUBKIND", &a.subkind)
        .env("SPANWATCH_EVENT_TIME_NS", a.t_ns.to_string())
        .env(
            "SPANWATCH_EVENT_CHANNEL",
            a.channel.as_deref().unwrap_or(""),
        )
        .env("SPANWATCH_EVENT_MESSAGE", &a.message)
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .process_group(0)
        .kill_on_drop(true);
    let mut child = cmd.spawn().map_err(|e| format!("{prog}: {e}"))?;
    let _group = GroupKill(child.id());
    let stderr = child.stderr.take();
    let keep = tokio::spawn(async move {
        let mut kept = Vec::new();
        if let Some(mut e) = stderr {
            let mut buf = [0u8; 4096];
            while let Ok(n) = e.read(&mut buf).await {
                if n == 0 {
                    break;
                }
                let room = HOOK_STDERR_KEEP.saturating_sub(kept.len());
                kept.extend_from_slice(&buf[..n.min(room)]);
            }
        }
        kept
    });
    if let Some(mut stdin) = child.stdin.take() {
        // A command that does not read its stdin is not an error (EPIPE).
        let _ = stdin.write_all(body).await;
    }
    let status = child.wait().await.map_err(|e| e.to_string())?;
    drop(_group);
    // The group is gone, so the pipe's writers are too: this ends at once.
    let kept = keep.await.unwrap_or_default();
    if status.success() {
        Ok(())
    } else {
        let err = String::from_utf8_lossy(&kept);
        let err = err.trim();
        if err.is_empty() {
            Err(format!("{prog} exited with {status}"))
        } else {
            Err(format!("{prog} exited with {status}: {err}"))
        }
    }
}

/// A minimal HTTP/1.1 POST (Connection: close); any 2xx status is success.
pub async fn post(url: &str, body: &[u8]) -> Result<(), String> {
    let (host, port, path) = parse_url(url)?;
    let mut s = tokio::net::TcpStream::connect((host.as_str(), port))
        .await
        .map_err(|e| format!("connect {host}:{port}: {e}"))?;
    let head = format!(
        "POST {path} HTTP/1.1\r\nHost: {host}:{port}\r\nUser-Agent: spanwatch/{}\r\nContent-Type: application/json\r\nContent-Length: {}\r\nConnection: close\r\n\r\n",
        env!("CARGO_PKG_VERSION"),
        body.len()
    );
    s.write_all(head.as_bytes())
        .await
        .map_err(|e| e.to_string())?;
    s.write_all(body).await.map_err(|e| e.to_string())?;
    let mut buf = Vec::with_capacity(256);
    let mut chunk = [0u8; 256];
    while !buf.windows(2).any(|w| w == b"\r\n") && buf.len() < 4096 {
        let n = s.read(&mut chunk).await.map_err(|e| e.to_string())?;
        if n == 0 {
            break;
        }
        buf.extend_from_slice(&chunk[..n]);
    }
    let line = String::from_utf8_lossy(&buf);
    let status = line
        .split_whitespace()
        .nth(1)
        .and_then(|c| c.parse::<u16>().ok())
        .ok_or_else(|| "no HTTP status line in the reply".to_string())?;
    if (200..300).contains(&status) {
        Ok(())
    } else {
        Err(format!("HTTP status {status}"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Mutex;

    fn hook(retries: u32, per_minute: u32) -> HookConfig {
        HookConfig {
            name: "h".into(),
            events: vec![],
            channels: vec![],
            command: vec!["true".into()],
            webhook: None,
            timeout_s: 1.0,
            retries,
            max_per_minute: per_minute,
        }
    }

    fn alert(kind: &'static str) -> Alert {
        Alert {
            kind,
            subkind: "entered".into(),
            t_ns: 42,
            channel: Some("A11".into()),
            message: "m".into(),
            detail: serde_json::json!({"to": 3}),
        }
    }

    #[test]
    fn urls_parse() {
        assert_eq!(
            parse_url("http://127.0.0.1:8080/x/y").unwrap(),
            ("127.0.0.1".into(), 8080, "/x/y".into())
        );
        assert_eq!(
            parse_url("http://host").unwrap(),
            ("host".into(), 80, "/".into())
        );
        assert_eq!(
            parse_url("http://[::1]:9/a").unwrap(),
            ("::1".into(), 9, "/a".into())
        );
        assert!(parse_url("https://x").is_err());
        assert!(parse_url("http://x:99999/").is_err());
    }

    #[tokio::test(start_paused = true)]
    async fn retries_back_off_exponentially_then_give_up() {
        let shared = Arc::new(Shared::new());
        let (tx, rx) = mpsc::channel(4);
        let times = Arc::new(Mutex::new(Vec::new()));
        let t0 = Instant::now();
        let tm = times.clone();
        tx.send(Arc::new(alert("fault"))).await.unwrap();
        drop(tx);
        run_hook(&hook(3, 100), rx, shared.clone(), move |_, p| {
            tm.lock().unwrap().push(t0.elapsed().as_secs_f64());
            async move { (p, Some("down".to_string())) }
        })
        .await;
        assert_eq!(*times.lock().unwrap(), vec![0.0, 0.5, 1.5, 3.5]);
        let c = shared.hook("h", |c| c.clone());
        assert_eq!((c.delivered, c.failed, c.retries), (0, 1, 3));
    }

    #[tokio::test(start_paused = true)]
    async fn a_retry_only_repeats_the_failed_delivery() {
        let shared = Arc::new(Shared::new());
        let (tx, rx) = mpsc::channel(4);
        tx.send(Arc::new(alert("fault"))).await.unwrap();
        drop(tx);
        let seen = Arc::new(Mutex::new(Vec::new()));
        let s2 = seen.clone();
        let mut cfg = hook(3, 100);
        cfg.webhook = Some("http://127.0.0.1:1/".into());
        run_hook(&cfg, rx, shared.clone(), move |_, p| {
            let n = {
                let mut v = s2.lock().unwrap();
                v.push(p);
                v.len()
            };
            // The command succeeds at once, the webhook on the 2nd attempt.
            let left = Pending {
                command: false,
                webhook: p.webhook && n < 2,
            };
            async move { (left, None) }
        })
        .await;
        let v = seen.lock().unwrap().clone();
        assert_eq!(
            v,
            vec![
                Pending {
                    command: true,
                    webhook: true
                },
                Pending {
                    command: false,
                    webhook: true
                }
            ]
        );
        assert_eq!(shared.hook("h", |c| (c.delivered, c.retries)), (1, 1));
    }

    #[tokio::test(start_paused = true)]
    async fn rate_limit_drops_beyond_max_per_minute_and_recovers() {
        let shared = Arc::new(Shared::new());
        let (tx, rx) = mpsc::channel(64);
        let sh = shared.clone();
        let task = tokio::spawn(async move {
            run_hook(&hook(0, 3), rx, sh, |_, _| async {
                (
                    Pending {
                        command: false,
                        webhook: false,
                    },
                    None,
                )
            })
            .await
        });
        for _ in 0..5 {
            tx.send(Arc::new(alert("comfort"))).await.unwrap();
        }
        tokio::time::sleep(Duration::from_secs(30)).await;
        assert_eq!(shared.hook("h", |c| (c.delivered, c.rate_limited)), (3, 2));
        // 61 s after the first three the window is free again.
        tokio::time::sleep(Duration::from_secs(31)).await;
        tx.send(Arc::new(alert("comfort"))).await.unwrap();
        drop(tx);
        task.await.unwrap();
        assert_eq!(shared.hook("h", |c| (c.delivered, c.rate_limited)), (4, 2));
    }

    #[test]
    fn a_full_queue_drops_and_counts_and_filters_apply() {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        let shared = Arc::new(Shared::new());
        let mut slow = hook(0, 1000);
        slow.command = vec!["sleep".into(), "10".into()];
        slow.timeout_s = 30.0;
        let mut other = hook(0, 1000);
        other.name = "only-modal".into();
        other.events = vec!["modal_shift".into()];
        // The tasks never run: nothing drives this runtime, so the queue fills.
        let bus = AlertBus::start(&[slow, other], shared.clone(), rt.handle(), None);
        for _ in 0..QUEUE + 5 {
            bus.raise(alert("fault"));
        }
        assert_eq!(shared.hook("h", |c| c.dropped), 5);
        assert_eq!(shared.hook("only-modal", |c| c.dropped), 0);
        assert_eq!(Counters::get(&shared.counters.alerts), QUEUE as u64 + 5);
        drop(bus);
    }

    #[test]
    fn a_channel_filter_passes_its_channels_and_alerts_about_none() {
        let h = |events: &[&str], channels: &[&str]| HookHandle {
            name: "h".into(),
            events: events.iter().map(|s| s.to_string()).collect(),
            channels: channels.iter().map(|s| s.to_string()).collect(),
            tx: mpsc::channel(1).0,
        };
        let on = |kind: &'static str, ch: Option<&str>| Alert {
            channel: ch.map(str::to_string),
            ..alert(kind)
        };
        let a11 = h(&[], &["A11"]);
        assert!(a11.wants(&on("comfort", Some("A11"))));
        assert!(!a11.wants(&on("comfort", Some("A12"))));
        assert!(a11.wants(&on("modal_shift", None)));
        let both = h(&["comfort"], &["A11"]);
        assert!(!both.wants(&on("fault", Some("A11"))));
        assert!(!both.wants(&on("comfort", Some("A01"))));
        assert!(h(&[], &[]).wants(&on("fault", Some("A01"))));
    }

    #[tokio::test]
    async fn command_gets_the_alert_on_stdin_and_env_and_times_out() {
        let dir = std::env::temp_dir().join(format!("spanwatch-hooks-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let out = dir.join("stdin.json");
        let a = alert("comfort");
        let body = serde_json::to_vec(&a).unwrap();
        run_command(&["tee".into(), out.display().to_string()], &a, &body)
            .await
            .unwrap();
        let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
        assert_eq!(
            (
                v["kind"].as_str(),
                v["channel"].as_str(),
                v["detail"]["to"].as_i64()
            ),
            (Some("comfort"), Some("A11"), Some(3))
        );
        let env_out = dir.join("env.txt");
        run_command(
            &[
                "sh".into(),
                "-c".into(),
                format!(
                    "printf '%s %s' \"$SPANWATCH_EVENT_KIND\" \"$SPANWATCH_EVENT_CHANNEL\" > {}",
                    env_out.display()
                ),
            ],
            &a,
            &body,
        )
        .await
        .unwrap();
        assert_eq!(std::fs::read_to_string(&env_out).unwrap(), "comfort A11");
        assert!(run_command(&["false".into()], &a, &body).await.is_err());
        let mut cfg = hook(0, 10);
        cfg.command = vec!["sleep".into(), "5".into()];
        cfg.timeout_s = 0.2;
        let t = std::time::Instant::now();
        let (left, err) = deliver(
            &cfg,
            &a,
            Pending {
                command: true,
                webhook: false,
            },
        )
        .await;
        assert!(left.command && err.unwrap().contains("timed out"));
        assert!(t.elapsed() < Duration::from_secs(2));
    }

    #[tokio::test]
    async fn webhook_posts_json_and_non_2xx_fails() {
        let l = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = l.local_addr().unwrap();
        let server = tokio::spawn(async move {
            let mut got = Vec::new();
            for status in ["200 OK", "500 Internal Server Error"] {
                let (mut s, _) = l.accept().await.unwrap();
                let mut buf = Vec::new();
                let mut chunk = [0u8; 1024];
                loop {
                    let n = s.read(&mut chunk).await.unwrap();
                    buf.extend_from_slice(&chunk[..n]);
                    let text = String::from_utf8_lossy(&buf).to_string();
                    if let Some(i) = text.find("\r\n\r\n") {
                        let len: usize = text
                            .lines()
                            .find_map(|l| l.strip_prefix("Content-Length: "))
                            .unwrap()
                            .trim()
                            .parse()
                            .unwrap();
                        if buf.len() >= i + 4 + len {
                            got.push(text);
                            break;
                        }
                    }
                }
                s.write_all(format!("HTTP/1.1 {status}\r\nContent-Length: 0\r\n\r\n").as_bytes())
                    .await
                    .unwrap();
            }
            got
        });
        let url = format!("http://{addr}/alerts");
        post(&url, br#"{"kind":"fault"}"#).await.unwrap();
        assert!(post(&url, b"{}").await.unwrap_err().contains("500"));
        let got = server.await.unwrap();
        assert!(got[0].starts_with("POST /alerts HTTP/1.1\r\n"));
        assert!(got[0].ends_with("\r\n\r\n{\"kind\":\"fault\"}"));
    }
}

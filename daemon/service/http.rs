//! A minimal HTTP/1.1 responder on tokio: `GET`/`HEAD` of `/health`,
//! `/status`, `/metrics` and `/` (the live page), one request per connection
//! (`Connection: close`). Hand-written because four read-only routes do not
//! justify hyper's dependency tree; request heads are bounded (8 KiB, 5 s).

use super::live::live_page;
use super::metrics;
use super::state::{Counters, Shared};
use serde_json::json;
use std::sync::Arc;
use std::time::Duration;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};

/// Longest request head (request line and headers) read before answering 431.
pub const MAX_HEAD: usize = 8192;

/// Serves connections from `listener`, at most `max_connections` at once: a
/// connection over the limit is answered `503` at once and closed (as many
/// again at most are being turned away; beyond that they are closed
/// unanswered), so that a flood of idle clients holds at most twice
/// `max_connections` descriptors, never the ones the recorder and the hooks
/// need, and `/health` keeps answering (each served connection has 5 s for
/// its request head and 10 s in all).
pub async fn serve(listener: Arc<TcpListener>, shared: Arc<Shared>, max_connections: usize) {
    let slots = Arc::new(tokio::sync::Semaphore::new(max_connections.max(1)));
    let turning_away = Arc::new(tokio::sync::Semaphore::new(max_connections.max(1)));
    loop {
        let Ok((mut stream, _)) = listener.accept().await else {
            // Out of descriptors and the like: back off instead of spinning.
            tokio::time::sleep(Duration::from_millis(100)).await;
            continue;
        };
        let Ok(permit) = slots.clone().try_acquire_owned() else {
            Counters::inc(&shared.counters.http_rejected);
            // As many again are told "503" properly (their request taken
            // for up to 1 s, so that closing does not reset the connection
            // before they read it); past that they are closed at once.
            let Ok(turned) = turning_away.clone().try_acquire_owned() else {
                drop(stream);
                continue;
            };
            tokio::spawn(async move {
                let busy = Response {
                    status: "503 Service Unavailable",
                    content_type: "text/plain; charset=utf-8",
                    body: "too many connections\n".into(),
                };
                let len = busy.body.len();
                let _ = tokio::time::timeout(Duration::from_secs(1), async {
                    write(&mut stream, &busy, len).await;
                    let mut sink = [0u8; 1024];
                    let mut taken = 0;
                    while taken < MAX_HEAD {
                        match stream.read(&mut sink).await {
                            Ok(n) if n > 0 => taken += n,
                            _ => break,
                        }
                    }
                })
                .await;
                drop(turned);
            });
            continue;
        };
        let sh = shared.clone();
        tokio::spawn(async move {
            let _ = tokio::time::timeout(Duration::from_secs(10), handle(stream, sh)).await;
            drop(permit);
        });
    }
}

/// The request line of a complete request head.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RequestHead {
    pub method: String,
    /// As sent, query string included ([`route`] strips it).
    pub path: String,
}

/// Why a request head is refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum HeadError {
    /// No blank line within [`MAX_HEAD`] bytes: 431.
    #[error("request head larger than {MAX_HEAD} bytes")]
    TooLarge,
    /// Not `METHOD PATH HTTP/1.x`: 400.
    #[error("bad request line")]
    BadRequestLine,
}

/// Parses what has arrived of a request so far: `Ok(None)` while the head
/// (up to the blank line) is incomplete and still within [`MAX_HEAD`] bytes.
/// Pure so that it can be tested and fuzzed without a socket; `handle` calls
/// it after every read. The limit is checked only when no terminator is in
/// `buf`, so a head that ends within the last read is still served even when
/// that read took `buf` a little past `MAX_HEAD` (reads are 1 KiB).
pub fn parse_request_head(buf: &[u8]) -> Result<Option<RequestHead>, HeadError> {
    let Some(end) = buf.windows(4).position(|w| w == b"\r\n\r\n") else {
        return if buf.len() > MAX_HEAD {
            Err(HeadError::TooLarge)
        } else {
            Ok(None)
        };
    };
    let head = String::from_utf8_lossy(&buf[..end]);
    let mut parts = head.lines().next().unwrap_or("").split_whitespace();
    match (parts.next(), parts.next(), parts.next()) {
        (Some(m), Some(p), Some(v)) if v.starts_with("HTTP/1.") => Ok(Some(RequestHead {
            method: m.to_string(),
            path: p.to_string(),
        })),
        _ => Err(HeadError::BadRequestLine),
    }
}

pub struct Response {
    pub status: &'static str,
    pub content_type: &'static str,
    pub body: String,
}

/// Routes one request (method, path) to its response.
pub fn route(method: &str, path: &str, shared: &Shared) -> Response {
    let path = path.split('?').next().unwrap_or(path);
    if method != "GET" && method != "HEAD" {
        return Response {
            status: "405 Method Not Allowed",
            content_type: "text/plain; charset=utf-8",
            body: "only GET and HEAD\n".into(),
        };
    }
    match path {
        "/health" => {
            let troubles = shared.troubles();
            if troubles.is_empty() {
                Response {
                    status: "200 OK",
                    content_type: "text/plain; charset=utf-8",
                    body: "ok\n".into(),
                }
            } else {
                Response {
                    status: "503 Service Unavailable",
                    content_type: "text/plain; charset=utf-8",
                    body: format!("{}\n", troubles.join("\n")),
                }
            }
        }
        "/status" => Response {
            status: "200 OK",
            content_type: "application/json",
            body: status_json(shared).to_string(),
        },
        "/metrics" => Response {
            status: "200 OK",
            content_type: "text/plain; version=0.0.4; charset=utf-8",
            body: metrics::render(shared),
        },
        "/" => Response {
            status: "200 OK",
            content_type: "text/html; charset=utf-8",
            body: live_page().into(),
        },
        _ => Response {
            status: "404 Not Found",
            content_type: "text/plain; charset=utf-8",
            body: "not found\n".into(),
        },
    }
}

pub fn status_json(shared: &Shared) -> serde_json::Value {
    let c = &shared.counters;
    let l = shared.live();
    let channels: Vec<_> = l
        .channels
        .iter()
        .enumerate()
        .map(|(i, ch)| {
            json!({
                "id": ch,
                "rms_mps2": l.rms.get(i).copied().filter(|v| v.is_finite()),
                "comfort_class": l.comfort_class.get(i).map(|c| format!("CL{c}")),
            })
        })
        .collect();
    json!({
        "source": l.source,
        "source_done": l.source_done,
        "uptime_s": shared.started.elapsed().as_secs_f64(),
        "heartbeat_age_s": shared.heartbeat_age_s(),
        "blocks": Counters::get(&c.blocks),
        "skipped_blocks": Counters::get(&c.skipped_blocks),
        "environment": l.environment,
        "samples": Counters::get(&c.samples),
        "ingest_dropped_blocks": Counters::get(&c.ingest_dropped),
        "queues": shared
            .queues
            .each()
            .iter()
            .map(|(name, q)| {
                let (depth, max) = q.get();
                (name.to_string(), json!({"depth": depth, "max": max}))
            })
            .collect::<serde_json::Map<_, _>>(),
        "rms_t_ns": l.rms_t_ns,
        "channels": channels,
        "modes": l.modes,
        "crossings": l.crossings,
        "faults": l.faults,
        "faults_by_kind": l.faults_by_kind,
        "health": l.health_active.iter().map(|(c, k)| json!({"channel": c, "state": k})).collect::<Vec<_>>(),
        "alerts": l.alerts,
        "alerts_total": Counters::get(&c.alerts),
        "hooks": l.hooks,
        "latency_ms": {
            "p50": l.latency.quantile(0.5).map(|v| v * 1e3),
            "p99": l.latency.quantile(0.99).map(|v| v * 1e3),
            "max": l.latency.max_s * 1e3,
            "count": l.latency.total_count,
        },
        "pipeline_lag_s": l.lag_s,
        "recording": l.recording,
        "recorder_down": l.recorder_down,
        "history_down": l.history_down,
        "recorded_blocks": Counters::get(&c.recorded_blocks),
        "recorder_lost_blocks": Counters::get(&c.recorder_lost_blocks),
        "history": shared.history.get().map(|h| json!({
            "written": Counters::get(&h.written),
            "dropped": Counters::get(&h.dropped),
            "failed": Counters::get(&h.failed),
            "pruned": Counters::get(&h.pruned),
        })),
        "config": l.config,
        "threads": super::liveness::Part::ALL.iter().map(|p| json!({"thread": p.name(), "heartbeat_age_s": shared.liveness.age_s(*p)})).collect::<Vec<_>>(),
        "comfort_limits": l.comfort_limits,
        "comfort_history": {
            "channel": l.comfort_limits.as_ref().map(|c| c.channel.as_str()),
            "bucket_s": l.comfort_history.bucket_s(),
            "t_ns": l.comfort_history.t_ns().collect::<Vec<_>>(),
            "rms_mps2": l.comfort_history.rms().collect::<Vec<_>>(),
        },
    })
}

async fn handle(mut s: TcpStream, shared: Arc<Shared>) {
    let mut buf = Vec::with_capacity(1024);
    let mut chunk = [0u8; 1024];
    let head = loop {
        match parse_request_head(&buf) {
            Ok(Some(h)) => break Ok(h),
            Err(e) => break Err(e),
            Ok(None) => {}
        }
        match tokio::time::timeout(Duration::from_secs(5), s.read(&mut chunk)).await {
            Ok(Ok(n)) if n > 0 => buf.extend_from_slice(&chunk[..n]),
            _ => return,
        }
    };
    Counters::inc(&shared.counters.http_requests);
    let resp = match head {
        Err(HeadError::TooLarge) => Response {
            status: "431 Request Header Fields Too Large",
            content_type: "text/plain; charset=utf-8",
            body: "request head too large\n".into(),
        },
        Err(HeadError::BadRequestLine) => Response {
            status: "400 Bad Request",
            content_type: "text/plain; charset=utf-8",
            body: "bad request line\n".into(),
        },
        Ok(h) => {
            let mut r = route(&h.method, &h.path, &shared);
            if h.method == "HEAD" {
                let len = r.body.len();
                r.body = String::new();
                write(&mut s, &r, len).await;
                return;
            }
            r
        }
    };
    let len = resp.body.len();
    write(&mut s, &resp, len).await;
}

async fn write(s: &mut TcpStream, r: &Response, len: usize) {
    let head = format!(
        "HTTP/1.1 {}\r\nContent-Type: {}\r\nContent-Length: {len}\r\nCache-Control: no-store\r\nConnection: close\r\n\r\n",
        r.status, r.content_type
    );
    let _ = s.write_all(head.as_bytes()).await;
    let _ = s.write_all(r.body.as_bytes()).await;
    let _ = s.shutdown().await;
}

/// A GET for tests and benches: (status code, body).
pub async fn get(addr: std::net::SocketAddr, path: &str) -> std::io::Result<(u16, String)> {
    let mut s = TcpStream::connect(addr).await?;
    s.write_all(
        format!("GET {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n").as_bytes(),
    )
    .await?;
    let mut buf = Vec::new();
    s.read_to_end(&mut buf).await?;
    let text = String::from_utf8_lossy(&buf).to_string();
    let code = text
        .split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or(0);
    let body = text
        .split_once("\r\n\r\n")
        .map(|x| x.1.to_string())
        .unwrap_or_default();
    Ok((code, body))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::service::state::ComfortLimitsInfo;

    #[tokio::test]
    async fn serves_the_routes_over_a_socket() {
        let l = TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = l.local_addr().unwrap();
        let shared = Arc::new(Shared::new());
        shared.beat();
        Counters::add(&shared.counters.blocks, 3);
        tokio::spawn(serve(Arc::new(l), shared.clone(), 8));
        let (code, body) = get(addr, "/health").await.unwrap();
        assert_eq!((code, body.as_str()), (200, "ok\n"));
        let (code, body) = get(addr, "/status").await.unwrap();
        assert_eq!(code, 200);
        let v: serde_json::Value = serde_json::from_str(&body).unwrap();
        assert_eq!(v["blocks"], 3);
        let (code, body) = get(addr, "/metrics").await.unwrap();
        assert_eq!(code, 200);
        assert!(body.contains("\nspanwatch_blocks_total 3\n"));
        let (code, body) = get(addr, "/").await.unwrap();
        assert!(code == 200 && body.contains("<html"));
        assert_eq!(get(addr, "/nope").await.unwrap().0, 404);
        // A malformed request line and a POST.
        let mut s = TcpStream::connect(addr).await.unwrap();
        s.write_all(b"garbage\r\n\r\n").await.unwrap();
        let mut b = String::new();
        s.read_to_string(&mut b).await.unwrap();
        assert!(b.starts_with("HTTP/1.1 400"));
        assert_eq!(
            route("POST", "/status", &shared).status,
            "405 Method Not Allowed"
        );
    }

    #[test]
    fn status_carries_the_comfort_limits_and_history() {
        let shared = Shared::new();
        let v = status_json(&shared);
        assert!(v["comfort_limits"].is_null());
        assert_eq!(v["comfort_history"]["t_ns"], json!([]));
        {
            let mut l = shared.live();
            l.comfort_limits = Some(ComfortLimitsInfo {
                channel: "A11".into(),
                class_limits_mps2: vec![0.5, 1.0, 2.5],
                en1990_limit_mps2: 0.7,
                crossing_metric: "mtvv".into(),
                rms_window_s: 1.0,
            });
            // Two values in the first 0.5 s bucket, one in the next.
            l.comfort_history.push(1_000_000_000, 0.25);
            l.comfort_history.push(1_100_000_000, 0.75);
            l.comfort_history.push(1_600_000_000, 0.5);
        }
        let v: serde_json::Value =
            serde_json::from_str(&route("GET", "/status", &shared).body).unwrap();
        assert_eq!(
            v["comfort_limits"]["class_limits_mps2"],
            json!([0.5, 1.0, 2.5])
        );
        assert_eq!(v["comfort_limits"]["en1990_limit_mps2"], json!(0.7));
        assert_eq!(v["comfort_limits"]["channel"], "A11");
        let h = &v["comfort_history"];
        assert_eq!(h["channel"], "A11");
        assert_eq!(h["bucket_s"], json!(0.5));
        assert_eq!(h["t_ns"], json!([1_100_000_000u64, 1_600_000_000u64]));
        assert_eq!(h["rms_mps2"], json!([0.75, 0.5]));
    }

    #[test]
    fn request_heads_parse_and_wait_for_the_blank_line() {
        let h = |b: &[u8]| parse_request_head(b);
        assert_eq!(
            h(b"GET /status?x=1 HTTP/1.1\r\nHost: a\r\n\r\nbody"),
            Ok(Some(RequestHead {
                method: "GET".into(),
                path: "/status?x=1".into()
            }))
        );
        // Incomplete heads wait, whatever they hold so far.
        assert_eq!(h(b""), Ok(None));
        assert_eq!(h(b"GET / HTTP/1.1\r\nHost: a\r\n"), Ok(None));
        assert_eq!(h(b"garbage\r\n"), Ok(None));
        // Complete but not `METHOD PATH HTTP/1.x`.
        assert_eq!(h(b"garbage\r\n\r\n"), Err(HeadError::BadRequestLine));
        assert_eq!(h(b"GET / HTTP/2\r\n\r\n"), Err(HeadError::BadRequestLine));
        assert_eq!(h(b"\r\n\r\n"), Err(HeadError::BadRequestLine));
        // Not UTF-8: replaced, not refused (the path then matches no route).
        assert_eq!(
            h(b"GET /\xff HTTP/1.0\r\n\r\n").unwrap().unwrap().path,
            "/\u{fffd}"
        );
    }

    #[test]
    fn request_head_limit_is_checked_only_without_a_terminator() {
        let mut big = b"GET / HTTP/1.1\r\nX: ".to_vec();
        big.resize(MAX_HEAD, b'a');
        assert_eq!(parse_request_head(&big), Ok(None));
        big.push(b'a');
        assert_eq!(parse_request_head(&big), Err(HeadError::TooLarge));
        // The read that crossed the limit also brought the end of the head:
        // served, as before the parser was factored out of `handle`.
        big.extend_from_slice(b"\r\n\r\n");
        assert_eq!(parse_request_head(&big).unwrap().unwrap().path, "/");
    }

    #[tokio::test]
    async fn oversized_and_head_requests_over_a_socket() {
        let l = TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = l.local_addr().unwrap();
        let shared = Arc::new(Shared::new());
        shared.beat();
        tokio::spawn(serve(Arc::new(l), shared.clone(), 8));
        let mut s = TcpStream::connect(addr).await.unwrap();
        let mut big = b"GET / HTTP/1.1\r\nX: ".to_vec();
        // One byte over: the server reads it all before answering, so closing
        // leaves nothing unread (which would reset the connection).
        big.resize(MAX_HEAD + 1, b'a');
        s.write_all(&big).await.unwrap();
        let mut b = Vec::new();
        s.read_to_end(&mut b).await.unwrap();
        assert!(
            b.starts_with(b"HTTP/1.1 431"),
            "{}",
            String::from_utf8_lossy(&b)
        );
        let mut s = TcpStream::connect(addr).await.unwrap();
        s.write_all(b"HEAD /health HTTP/1.1\r\n\r\n").await.unwrap();
        let mut b = String::new();
        s.read_to_string(&mut b).await.unwrap();
        assert!(b.starts_with("HTTP/1.1 200") && b.contains("Content-Length: 3\r\n"));
        assert!(b.ends_with("\r\n\r\n"), "HEAD has no body: {b:?}");
        assert_eq!(Counters::get(&shared.counters.http_requests), 2);
    }

    #[test]
    fn health_turns_503_when_a_thread_stalls_or_dies_or_recording_is_down() {
        use crate::service::liveness::Part;
        let shared = Shared::started_at(std::time::Instant::now() - Duration::from_secs(100));
        assert_eq!(route("GET", "/health", &shared).status, "200 OK");
        let _g = shared.liveness.enter(Part::Source);
        shared.liveness.backdate(Part::Source, 0);
        let r = route("GET", "/health", &shared);
        assert_eq!(r.status, "503 Service Unavailable");
        assert!(r.body.contains("source thread stalled"), "{}", r.body);
        shared.liveness.beat(Part::Source);
        assert_eq!(route("GET", "/health", &shared).status, "200 OK");
        shared.live().recorder_down = Some(crate::service::state::RecorderDown {
            error: "No space left on device (os error 28)".into(),
            since_uptime_s: 1.0,
        });
        let r = route("GET", "/health", &shared);
        assert!(
            r.body.contains("recording down: No space left"),
            "{}",
            r.body
        );
    }

    #[tokio::test]
    async fn connections_over_the_limit_are_answered_503_at_once() {
        let l = TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = l.local_addr().unwrap();
        let shared = Arc::new(Shared::new());
        tokio::spawn(serve(Arc::new(l), shared.clone(), 2));
        // Two idle clients hold both slots...
        let _a = TcpStream::connect(addr).await.unwrap();
        let _b = TcpStream::connect(addr).await.unwrap();
        tokio::time::sleep(Duration::from_millis(50)).await;
        // ...so a third is turned away at once rather than queued.
        let t = std::time::Instant::now();
        let (code, _) = get(addr, "/health").await.unwrap();
        assert_eq!(code, 503);
        assert!(t.elapsed() < Duration::from_secs(1));
        assert_eq!(Counters::get(&shared.counters.http_rejected), 1);
        drop((_a, _b));
        tokio::time::sleep(Duration::from_millis(50)).await;
        assert_eq!(get(addr, "/health").await.unwrap().0, 200);
    }
}

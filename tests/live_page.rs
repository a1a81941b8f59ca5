//! The daemon's live page (`/`) in a real browser: the binary on an
//! accelerated replay of a short synthetic walking campaign, then headless
//! Chromium (Debian's `chromium`) on the page twice: the DOM after the
//! script ran (the chart's path holds every point of the RMS history that
//! `/status` serves, the limit lines are drawn, the tables hold the
//! crossings and modes `/status` reports), and a screenshot whose pixels
//! show the chart with its data.
//!
//! Without chromium the test says so and passes, unless
//! `SPANWATCH_REQUIRE_CHROMIUM=1` (CI sets it).

mod common;
use common::daemon::*;
use common::*;
use std::io::{BufReader, Read, Write};
use std::net::{SocketAddr, TcpListener};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// 3 walkers x 1 crossing at 1.9 Hz (running RMS up to ~0.75 m/s^2 at
/// midspan: CL2, above the EN 1990 line), 4 s of quiet between them, and a
/// gap for the faults table: 36 s of data, 13 MB.
const SCENARIO: &str = r#"
name = "live-page"
description = "synthetic: short walking campaign for the live page test"
[campaign]
kind = "walking"
lead_in_s = 2.0
quiet_s = 4.0
subjects = [{ id = "S1", mass_kg = 71.8 }, { id = "S2", mass_kg = 68.8 }, { id = "S3", mass_kg = 78.2 }]
series = [{ subjects = ["S1", "S2", "S3"], step_hz = 1.9, speed_mps = 1.3, crossings = 1 }]
[faults]
gaps = [{ t_s = 12.0, duration_s = 0.2 }]
"#;

/// The series colour of the chart (`#0b57d0` in live.html).
const SERIES: [u8; 3] = [0x0b, 0x57, 0xd0];
/// The EN 1990 line's colour (`#c62828`).
const EN1990: [u8; 3] = [0xc6, 0x28, 0x28];
/// The CL1 zone's fill (`#e2f4e2`).
const CL1: [u8; 3] = [0xe2, 0xf4, 0xe2];

fn chromium_available() -> bool {
    let required = std::env::var("SPANWATCH_REQUIRE_CHROMIUM").is_ok_and(|v| v == "1");
    match Command::new("chromium")
        .arg("--version")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
    {
        Ok(s) if s.success() => true,
        other => {
            assert!(
                !required,
                "SPANWATCH_REQUIRE_CHROMIUM=1 but chromium is not runnable: {other:?}"
            );
            eprintln!(
                "note: chromium not found ({other:?}); the live page is not checked in a browser"
            );
            false
        }
    }
}

/// Headless Chromium on `url` with `extra` flags; stdout. Killed after 60 s.
fn chromium(url: &str, extra: &[&str], profile: &Path) -> String {
    let _ = std::fs::remove_dir_all(profile);
    let mut child = Command::new("chromium")
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--no-first-run",
            // Virtual time runs ahead while the page is idle but waits for
            // its fetches: several polls of /status happen within the budget.
            "--virtual-time-budget=4000",
        ])
        .arg(format!("--user-data-dir={}", profile.display()))
        .args(extra)
        .arg(url)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("run chromium");
    // Read both pipes on threads so that a chatty stderr cannot block it.
    let mut out = child.stdout.take().unwrap();
    let mut err = child.stderr.take().unwrap();
    let o = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = out.read_to_string(&mut s);
        s
    });
    let e = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = err.read_to_string(&mut s);
        s
    });
    let t = Instant::now();
    let st = loop {
        if let Some(st) = child.try_wait().unwrap() {
            break st;
        }
        if t.elapsed() > Duration::from_secs(60) {
            let _ = child.kill();
            let _ = child.wait();
            panic!("chromium {extra:?} did not finish in 60 s");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let (stdout, stderr) = (o.join().unwrap(), e.join().unwrap());
    assert!(st.success(), "chromium {extra:?}: {st}\n{stderr}");
    stdout
}

/// The value of attribute `name` in the first tag that starts with `open`.
fn attr<'a>(html: &'a str, open: &str, name: &str) -> Option<&'a str> {
    let i = html.find(open)?;
    let tag = &html[i..i + html[i..].find('>')?];
    let key = format!(" {name}=\"");
    let j = tag.find(&key)? + key.len();
    Some(&tag[j..j + tag[j..].find('"')?])
}

/// The inner HTML of the element whose opening tag starts with `open`.
fn element<'a>(html: &'a str, open: &str, close: &str) -> &'a str {
    let i = html
        .find(open)
        .unwrap_or_else(|| panic!("no {open} in the DOM"));
    let len = html[i..].find(close).unwrap();
    &html[i..i + len]
}

/// Body rows of the table with id `id`, as their cells' text.
fn rows(html: &str, id: &str) -> Vec<Vec<String>> {
    let table = element(html, &format!("<table id=\"{id}\""), "</table>");
    let body = element(table, "<tbody>", "</tbody>");
    body.split("<tr>")
        .skip(1)
        .map(|r| {
            r.split("<td")
                .skip(1)
                .map(|c| {
                    let c = &c[c.find('>').unwrap() + 1..];
                    c[..c.find("</td>").unwrap()].to_string()
                })
                .collect()
        })
        .collect()
}

/// (x, y) vertices of an SVG path made of M and L commands.
fn vertices(d: &str) -> Vec<(f64, f64)> {
    let nums: Vec<f64> = d
        .split(|c: char| c == 'M' || c == 'L' || c.is_whitespace())
        .filter(|s| !s.is_empty())
        .map(|s| s.parse().unwrap())
        .collect();
    assert_eq!(nums.len() % 2, 0, "{d}");
    nums.chunks(2).map(|p| (p[0], p[1])).collect()
}

struct Image {
    width: usize,
    height: usize,
    /// RGB, row by row.
    rgb: Vec<[u8; 3]>,
}

fn decode_png(path: &Path) -> Image {
    let f = std::fs::File::open(path).unwrap();
    let mut dec = png::Decoder::new(BufReader::new(f));
    dec.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
    let mut r = dec.read_info().unwrap();
    let mut buf = vec![0; r.output_buffer_size().unwrap()];
    let info = r.next_frame(&mut buf).unwrap();
    let n = info.color_type.samples();
    assert!(n >= 3, "colour type {:?}", info.color_type);
    let rgb = buf[..info.buffer_size()]
        .chunks(n)
        .map(|p| [p[0], p[1], p[2]])
        .collect();
    Image {
        width: info.width as usize,
        height: info.height as usize,
        rgb,
    }
}

fn near(p: [u8; 3], c: [u8; 3], tol: i32) -> bool {
    (0..3).all(|k| (p[k] as i32 - c[k] as i32).abs() <= tol)
}

/// Pixels of colour `c` (within `tol`) and their bounding box (x0, y0, x1, y1).
fn colour(img: &Image, c: [u8; 3], tol: i32) -> (usize, (usize, usize, usize, usize)) {
    let mut n = 0;
    let mut bb = (usize::MAX, usize::MAX, 0, 0);
    for (i, &p) in img.rgb.iter().enumerate() {
        if near(p, c, tol) {
            let (x, y) = (i % img.width, i / img.width);
            n += 1;
            bb = (bb.0.min(x), bb.1.min(y), bb.2.max(x), bb.3.max(y));
        }
    }
    (n, bb)
}

#[test]
fn the_live_page_draws_the_rms_history_and_the_tables_in_chromium() {
    if !chromium_available() {
        return;
    }
    let t_start = Instant::now();
    let dir = tmp("live-page");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let scen = dir.join("scenario.toml");
    std::fs::write(&scen, SCENARIO).unwrap();
    let rec = dir.join("in.mcap");
    let out = spanwatch(&[
        "synth",
        scen.to_str().unwrap(),
        "-o",
        rec.to_str().unwrap(),
        "--seed",
        "7",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );

    // The reference configuration; OMA on a 15 s window every 5 s of data,
    // fed the walking response too (this campaign has no ambient stretch),
    // so that the 36 s replay has tracked modes to show.
    let base = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/config/frp-footbridge.toml"
    ))
    .unwrap();
    let head = base[..base.find("\n[source]").unwrap()]
        .replace("min_length_s = 120.0", "min_length_s = 15.0")
        .replace("update_interval_s = 60.0", "update_interval_s = 5.0")
        .replace(
            "[oma.window]",
            "[live]\noma_ambient_only = false\n\n[oma.window]",
        );
    assert!(head.contains("min_length_s = 15.0") && head.contains("update_interval_s = 5.0"));
    assert!(head.contains("oma_ambient_only = false"));
    let cfg = dir.join("spanwatch.toml");
    std::fs::write(
        &cfg,
        format!(
            "{head}\n[source]\nkind = \"mcap\"\npath = \"{}\"\nspeed = 10.0\n\n[http]\nlisten = \"127.0.0.1:0\"\naddress_file = \"{}\"\n",
            rec.display(),
            dir.join("addr").display()
        ),
    )
    .unwrap();
    let d = start(&cfg);
    wait_for("the replay to end with crossings and modes", 240.0, || {
        let s = status(d.addr);
        s["source_done"] == true
            && s["crossings"].as_array().unwrap().len() == 3
            && !s["modes"].as_array().unwrap().is_empty()
    });
    let t_replay = t_start.elapsed();
    // The OMA worker may still be busy with the last window: the page then
    // shows the modes of before or of after it, so both are kept.
    let st = status(d.addr);
    let hist = &st["comfort_history"];
    let n_hist = hist["t_ns"].as_array().unwrap().len();
    // 36 s of data at one point per 0.5 s.
    assert!((60..=76).contains(&n_hist), "{n_hist} history points");
    assert_eq!(hist["channel"], "A11");
    assert_eq!(st["comfort_limits"]["en1990_limit_mps2"], 0.7);
    let hist_max = hist["rms_mps2"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .fold(0.0, f64::max);
    assert!(hist_max > 0.7, "the crossings reach CL2: {hist_max}");

    let url = format!("http://{}/", d.addr);
    let t = Instant::now();
    let dom = chromium(&url, &["--dump-dom"], &dir.join("profile-dom"));
    let t_dom = t.elapsed();
    std::fs::write(dir.join("dom.html"), &dom).unwrap();

    // The chart: every history point drawn, inside the plot area
    // (viewBox 1240 x 300, margins 66 / 176 / 30 / 44).
    let d_attr = attr(&dom, "<path id=\"rms-line\"", "d").expect("the chart's data path");
    let v = vertices(d_attr);
    assert_eq!(v.len(), n_hist, "one vertex per history point");
    assert!(
        v.iter()
            .all(|&(x, y)| (65.9..=1064.1).contains(&x) && (29.9..=256.1).contains(&y)),
        "{v:?}"
    );
    assert!(
        v.windows(2).all(|w| w[0].0 < w[1].0),
        "time runs left to right"
    );
    // The highest vertex is the history's maximum, on the same scale as the
    // EN 1990 line: y = 256 - a / y_max * 226 for both.
    let y_en: f64 = attr(&dom, "<line id=\"en1990-line\"", "y1")
        .expect("the EN 1990 line")
        .parse()
        .unwrap();
    let y_max = 0.7 * 226.0 / (256.0 - y_en);
    let top = v.iter().map(|p| p.1).fold(f64::MAX, f64::min);
    let want_top = 256.0 - hist_max / y_max * 226.0;
    assert!((top - want_top).abs() < 0.2, "{top} vs {want_top}");
    // The scale holds the data and the first class boundary, with room.
    assert!(y_max > hist_max && y_max > 0.5 && y_max < 3.0, "{y_max}");
    for label in [
        ">0.0</text>",
        "EN 1990  0.7 m/s²",
        "CL1 | CL2  0.5 m/s²",
        "HIVOSS classes",
    ] {
        assert!(dom.contains(label), "no {label:?} in the chart");
    }
    assert!(dom.contains("data time, UTC (2026-01-01)") && dom.contains("running RMS a (m/s²)"));

    // The tables hold what /status says, newest first.
    let crossings = rows(&dom, "crossings");
    let ids: Vec<&str> = crossings.iter().map(|r| r[1].as_str()).collect();
    assert_eq!(ids, ["S3-T1", "S2-T1", "S1-T1"]);
    for (r, c) in crossings
        .iter()
        .zip(st["crossings"].as_array().unwrap().iter().rev())
    {
        let mp = c["measured_peak_mps2"].as_f64().unwrap();
        let pp = c["predicted_peak_mps2"].as_f64().unwrap();
        let mm = c["measured_mtvv_mps2"].as_f64().unwrap();
        let pm = c["predicted_mtvv_mps2"].as_f64().unwrap();
        assert_eq!(r[5], format!("{mp:.3}"));
        assert_eq!(r[6], format!("{pp:.3}"));
        assert_eq!(r[7], format!("{:.2}", mp / pp));
        assert_eq!(r[8], format!("{mm:.3}"));
        assert_eq!(r[9], format!("{pm:.3}"));
        assert_eq!(r[10], format!("{:.2}", mm / pm));
        assert_eq!(
            r[12],
            if c["exceeded"] == true {
                "exceeded"
            } else {
                "within"
            }
        );
    }
    let modes = rows(&dom, "modes");
    let after = status(d.addr);
    let shown = |want: &serde_json::Value| {
        let want = want.as_array().unwrap();
        modes.len() == want.len()
            && modes.iter().zip(want).all(|(r, m)| {
                r[0].parse::<u64>().ok() == m["track"].as_u64()
                    && r[1] == format!("{:.3}", m["frequency_hz"].as_f64().unwrap())
                    && r[2] == format!("{:.2}", 100.0 * m["damping_ratio"].as_f64().unwrap())
                    && r[3]
                        == format!(
                            "{:.3} ({})",
                            m["reference_frequency_hz"].as_f64().unwrap(),
                            m["reference"].as_str().unwrap()
                        )
                    // The temperature-compensated view: its state first.
                    && r[6].starts_with(m["baseline"]["state"].as_str().unwrap_or("off"))
            })
    };
    assert!(
        shown(&st["modes"]) || shown(&after["modes"]),
        "modes table {modes:?} is neither {} nor {}",
        st["modes"],
        after["modes"]
    );
    let faults = rows(&dom, "faults");
    assert!(faults.iter().any(|r| r[1] == "gap"), "{faults:?}");
    assert!(!rows(&dom, "alerts").is_empty());
    let class = st["channels"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["id"] == "A11")
        .unwrap()["comfort_class"]
        .as_str()
        .unwrap()
        .to_string();
    assert!(
        dom.contains(&format!("id=\"comfort-class\">{class}</span>")),
        "badge {class}"
    );
    // The replay has ended: the badge says so (not a green "live").
    let conn = element(&dom, "<span id=\"conn\"", "</span>");
    assert!(
        conn.contains("source finished") && conn.contains("class=\"done\""),
        "{conn}"
    );
    // The count is every alert raised, not the table's buffer.
    let total = st["alerts_total"].as_u64().unwrap();
    assert!(total as usize >= st["alerts"].as_array().unwrap().len());
    let counts = element(&dom, "<div class=\"big\" id=\"counts\"", "</div>");
    assert!(
        counts.ends_with(&format!(" {total}")),
        "{counts} vs {total}"
    );

    // The screenshot: the series spans the plot, the limits and zones show.
    let png = dir.join("live-page.png");
    let t = Instant::now();
    chromium(
        &url,
        &[
            &format!("--screenshot={}", png.display()),
            "--window-size=1280,900",
            "--hide-scrollbars",
        ],
        &dir.join("profile-shot"),
    );
    let t_shot = t.elapsed();
    let img = decode_png(&png);
    assert_eq!((img.width, img.height), (1280, 900));
    let (n_series, bb) = colour(&img, SERIES, 12);
    // The plot is ~1000 of 1240 viewBox units wide on a ~1230 px card, the
    // series ~0.75 / 1.2 of its ~280 px height.
    assert!(n_series > 1500, "{n_series} series pixels");
    assert!(bb.2 - bb.0 > 900, "series spans {bb:?}");
    assert!(bb.3 - bb.1 > 100, "series rises and falls: {bb:?}");
    let (n_en, _) = colour(&img, EN1990, 12);
    assert!(n_en > 300, "{n_en} EN 1990 pixels");
    let (n_cl1, cl1) = colour(&img, CL1, 2);
    assert!(
        n_cl1 > 50_000 && cl1.2 - cl1.0 > 900,
        "{n_cl1} CL1 zone pixels {cl1:?}"
    );
    eprintln!(
        "live page: {n_series} series pixels spanning {bb:?}, {n_en} EN 1990, {n_cl1} CL1; {n_hist} history points; replay + waits {t_replay:.2?}, dump-dom {t_dom:.2?}, screenshot {t_shot:.2?}, total {:.2?}; screenshot {}",
        t_start.elapsed(),
        png.display()
    );
}

/// Serves the live page and a fixed `/status` on 127.0.0.1 (any other path
/// gets 404); the address.
fn serve_fixed(status: String) -> SocketAddr {
    let l = TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = l.local_addr().unwrap();
    std::thread::spawn(move || {
        for s in l.incoming() {
            let Ok(mut s) = s else { continue };
            let mut head = Vec::new();
            let mut b = [0u8; 1024];
            while !head.windows(4).any(|w| w == b"\r\n\r\n") {
                match s.read(&mut b) {
                    Ok(0) | Err(_) => break,
                    Ok(n) => head.extend_from_slice(&b[..n]),
                }
            }
            let line = String::from_utf8_lossy(&head)
                .lines()
                .next()
                .unwrap_or("")
                .to_string();
            let path = line.split_whitespace().nth(1).unwrap_or("");
            let path = path.split('?').next().unwrap_or(path);
            let (code, ct, body) = match path {
                "/" => (
                    "200 OK",
                    "text/html; charset=utf-8",
                    spanwatch::service::live::live_page().to_string(),
                ),
                "/status" => ("200 OK", "application/json", status.clone()),
                _ => ("404 Not Found", "text/plain", String::new()),
            };
            let _ = write!(
                s,
                "HTTP/1.1 {code}\r\nContent-Type: {ct}\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}",
                body.len()
            );
        }
    });
    addr
}

/// Every string of a status that a hostile recording or hook could put
/// there (channel ids come from the recording) is markup: the page must show
/// it as text and still draw the rest.
#[test]
fn markup_in_the_status_stays_text() {
    if !chromium_available() {
        return;
    }
    let t0: u64 = 1_767_225_600_000_000_000;
    let ts: Vec<u64> = (0..40).map(|k| t0 + k * 500_000_000).collect();
    let rms: Vec<f64> = (0..40).map(|k| 0.02 * k as f64).collect();
    let x = |tag: &str, k: usize| {
        format!("<{tag} id=\"x{k}\" src=\"y\" onerror=\"document.title='pwned'\">t{k}</{tag}>")
    };
    let status = serde_json::json!({
        "source": x("img", 1),
        "source_done": false,
        "uptime_s": 12.5,
        "heartbeat_age_s": 0.1,
        "blocks": 100,
        "rms_t_ns": t0 + 39 * 500_000_000,
        "channels": [{"id": x("b", 2), "rms_mps2": 0.78, "comfort_class": x("script", 3)}],
        "comfort_limits": {"channel": x("b", 2), "class_limits_mps2": [0.5, 1.0, 2.5],
            "en1990_limit_mps2": 0.7, "crossing_metric": x("i", 4), "rms_window_s": 1.0},
        "comfort_history": {"channel": x("b", 2), "bucket_s": 0.5, "t_ns": ts, "rms_mps2": rms},
        "modes": [{"track": x("u", 5), "frequency_hz": 7.6, "damping_ratio": 0.014,
            "first_frequency_hz": 7.66, "reference_frequency_hz": 7.66,
            "reference": x("b", 17), "time_ns": t0}],
        "crossings": [{"id": x("script", 6), "source": x("em", 7), "t_ns": t0, "mass_kg": 70.0,
            "step_hz": 1.9, "measured_peak_mps2": 1.2, "predicted_peak_mps2": 1.0,
            "measured_mtvv_mps2": 0.7, "predicted_mtvv_mps2": 0.6, "model_frequency_hz": 7.63,
            "model_from_oma": false, "ratio": 1.17, "exceeded": true}],
        "faults": [{"t_ns": t0, "kind": x("img", 8), "description": x("iframe", 9)}],
        "faults_by_kind": {"k": 1},
        "health": [{"channel": x("b", 10), "state": x("img", 11)}],
        "alerts": [{"kind": x("img", 12), "subkind": x("b", 13), "t_ns": t0,
            "channel": x("img", 14), "message": x("svg", 15)}],
        "latency_ms": {"p50": 0.1, "p99": 0.2},
        "pipeline_lag_s": 0.001,
        "recording": x("img", 16),
    });
    let addr = serve_fixed(status.to_string());
    let dir = tmp("live-page-hostile");
    let dom = chromium(
        &format!("http://{addr}/"),
        &["--dump-dom"],
        &dir.join("profile"),
    );
    std::fs::write(dir.join("dom.html"), &dom).unwrap();
    let tags = [
        "img", "b", "script", "i", "u", "script", "em", "img", "iframe", "b", "img", "img", "b",
        "img", "svg", "img", "b",
    ];
    // Lower case: the page upper-cases the crossing metric's name.
    let lower = dom.to_lowercase();
    for (k, tag) in (1..).zip(tags) {
        assert!(
            !lower.contains(&format!("<{tag} id=\"x{k}\"")),
            "string {k} became an element"
        );
        assert!(
            lower.contains(&format!("&lt;{tag} id=\"x{k}\"")),
            "string {k} is not shown as text"
        );
    }
    // No handler in the strings ran.
    assert!(dom.contains("<title>spanwatch live</title>"));
    // The page carried on past the strings: chart, tables, connection state.
    assert_eq!(
        vertices(attr(&dom, "<path id=\"rms-line\"", "d").unwrap()).len(),
        40
    );
    assert_eq!(rows(&dom, "crossings")[0][12], "exceeded");
    assert!(element(&dom, "<span id=\"conn\"", "</span>").contains("live"));
}

/// The y-axis tick labels of the chart, bottom to top.
fn y_ticks(dom: &str) -> Vec<String> {
    dom.split("<text class=\"ytick\"")
        .skip(1)
        .map(|rest| {
            let open = rest.find('>').unwrap() + 1;
            let close = rest.find("</text>").unwrap();
            rest[open..close].to_string()
        })
        .collect()
}

/// Ambient data sit decades below the comfort limits: on the log axis
/// (`?scale=log`, or the button) they are a readable curve, each vertex at
/// its log10 position between the decade below the smallest value and the
/// 1-2-5 top above the limits; the linear axis stays the default.
#[test]
fn the_log_axis_places_ambient_data_by_decade() {
    if !chromium_available() {
        return;
    }
    let t0: u64 = 1_767_225_600_000_000_000;
    let ts: Vec<u64> = (0..40).map(|k| t0 + k * 500_000_000).collect();
    // 0.002 .. 0.02 m/s2, geometric: ambient level, a decade of spread.
    let rms: Vec<f64> = (0..40)
        .map(|k| 0.002 * 10f64.powf(k as f64 / 39.0))
        .collect();
    let status = serde_json::json!({
        "source": "synthetic fixed status", "source_done": false, "uptime_s": 20.0,
        "heartbeat_age_s": 0.1, "blocks": 40, "rms_t_ns": ts[39],
        "channels": [{"id": "A09", "rms_mps2": 0.02, "comfort_class": "CL1"}],
        "comfort_limits": {"channel": "A09", "class_limits_mps2": [0.5, 1.0, 2.5],
            "en1990_limit_mps2": 0.7, "crossing_metric": "mtvv", "rms_window_s": 1.0},
        "comfort_history": {"channel": "A09", "bucket_s": 0.5, "t_ns": ts, "rms_mps2": rms},
        "modes": [], "crossings": [], "faults": [], "faults_by_kind": {}, "health": [],
        "alerts": [], "alerts_total": 0, "latency_ms": {"p50": 0.1, "p99": 0.2},
        "pipeline_lag_s": 0.001, "recording": "off",
    });
    let addr = serve_fixed(status.to_string());
    let dir = tmp("live-page-log-axis");
    let log = chromium(
        &format!("http://{addr}/?scale=log"),
        &["--dump-dom"],
        &dir.join("profile-log"),
    );
    std::fs::write(dir.join("log.html"), &log).unwrap();
    // Top: the limits need 0.805 (EN 1990 x 1.15) -> 1, but the CL2|CL3
    // limit 1.0 would sit on the top edge -> 2. Bottom: the decade below
    // 0.002. 3.3 decades: only the decades are labelled.
    assert_eq!(y_ticks(&log), ["0.001", "0.01", "0.1", "1"]);
    assert!(
        attr(
            &log,
            "<button type=\"button\" id=\"scale-log\"",
            "aria-pressed"
        ) == Some("true")
    );
    assert!(log.contains(">running RMS a (m/s², log scale)</text>"));
    // The plot area: 30 px from the top, 300 - 30 - 44 = 226 px high.
    let (top, bottom) = (30.0, 30.0 + 226.0);
    let span = (2f64 / 0.001).log10();
    let v = vertices(attr(&log, "<path id=\"rms-line\"", "d").unwrap());
    assert_eq!(v.len(), 40);
    for (k, &(_, yy)) in v.iter().enumerate() {
        let want = bottom - (rms[k] / 0.001).log10() / span * (bottom - top);
        assert!(
            (yy - want).abs() < 0.2,
            "vertex {k}: y {yy}, log position {want}"
        );
    }
    // The same status on the default axis: linear from 0, the data a flat
    // line near the bottom (what the log axis is for).
    let lin = chromium(
        &format!("http://{addr}/"),
        &["--dump-dom"],
        &dir.join("profile-lin"),
    );
    let ticks = y_ticks(&lin);
    assert_eq!(
        ticks.first().map(|t| t.parse::<f64>().unwrap()),
        Some(0.0),
        "{ticks:?}"
    );
    assert!(lin.contains(">running RMS a (m/s²)</text>"));
    let v = vertices(attr(&lin, "<path id=\"rms-line\"", "d").unwrap());
    let rise = v.iter().map(|p| p.1).fold(f64::NEG_INFINITY, f64::max)
        - v.iter().map(|p| p.1).fold(f64::INFINITY, f64::min);
    assert!(rise < 5.0, "linear: the ambient series spans {rise} px");
}

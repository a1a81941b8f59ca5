//! `/`: the live page. One self-contained HTML document (inline CSS and
//! JS, nothing fetched but `/status` from the same daemon) that polls
//! `/status` every second and redraws without a reload: the comfort
//! channel's running RMS against time over the comfort class zones and the
//! EN 1990 limit (an SVG drawn by the script from `comfort_history` and
//! `comfort_limits`), the current comfort class, the tracked modes, the last
//! crossings measured against predicted, recent faults and alerts, source,
//! uptime and lag.
//!
//! The page is kept in `live.html` beside this file (an HTML file is easier
//! to read and check in an editor than a Rust string) and compiled in.
//! Data reach the DOM only as text (`textContent`, attribute values), never
//! as markup; the tests below hold the page to that.

const PAGE: &str = include_str!("live.html");

pub fn live_page() -> &'static str {
    PAGE
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_page_is_self_contained() {
        let p = live_page().to_ascii_lowercase();
        assert!(p.starts_with("<!doctype html>"));
        for bad in [
            "http://",
            "https://",
            "src=",
            "<link",
            "@import",
            "url(",
            "<iframe",
            "<img",
            "import(",
            "new worker",
        ] {
            assert!(!p.contains(bad), "the live page contains {bad:?}");
        }
        // The only network call is to the daemon's own /status.
        assert_eq!(p.matches("fetch(").count(), 1);
        assert!(p.contains("fetch('/status'"));
        // Links are to the daemon's own routes.
        for (i, _) in p.match_indices("href=\"") {
            let target = &p[i + 6..];
            assert!(target.starts_with('/'), "link {:?}", &target[..20]);
        }
    }

    #[test]
    fn data_reach_the_dom_as_text_only() {
        let p = live_page();
        for bad in [
            "innerHTML",
            "outerHTML",
            "insertAdjacentHTML",
            "document.write",
            "eval(",
            "new Function",
        ] {
            assert!(!p.contains(bad), "the live page uses {bad}");
        }
        assert!(p.contains("textContent"));
    }

    #[test]
    fn the_page_has_the_elements_the_script_and_the_tests_use() {
        let p = live_page();
        // Every getElementById / $('...') target exists exactly once.
        let mut ids = Vec::new();
        for pat in ["$('", "setText('", "fill('"] {
            for (i, _) in p.match_indices(pat) {
                let rest = &p[i + pat.len()..];
                if let Some(end) = rest.find('\'') {
                    ids.push(rest[..end].to_string());
                }
            }
        }
        assert!(ids.len() > 15, "{ids:?}");
        for id in ids {
            // Ids the script creates itself live in the chart.
            if id == "rms-line" || id == "en1990-line" {
                continue;
            }
            assert_eq!(
                p.matches(&format!("id=\"{id}\"")).count(),
                1,
                "id {id:?} missing or repeated"
            );
        }
        assert!(p.contains("id: 'rms-line'"));
        assert!(p.contains("<svg id=\"chart\""));
        // The chart is drawn from the fields /status carries.
        for field in [
            "comfort_history",
            "comfort_limits",
            "class_limits_mps2",
            "en1990_limit_mps2",
            "rms_mps2",
            "t_ns",
            "crossings",
            "modes",
            "faults",
            "alerts",
            "pipeline_lag_s",
            "uptime_s",
        ] {
            assert!(p.contains(field), "the page does not read {field}");
        }
    }
}

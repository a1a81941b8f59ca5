//! `/`: the live page (issue 7 fills it in; this is its placeholder route).

pub fn live_page() -> &'static str {
    "<!doctype html>\n<html><head><meta charset=\"utf-8\"><title>spanwatch</title></head>\n<body><h1>spanwatch</h1>\n<p>The live page is not built yet. See <a href=\"/status\">/status</a>, <a href=\"/metrics\">/metrics</a>, <a href=\"/health\">/health</a>.</p>\n</body></html>\n"
}

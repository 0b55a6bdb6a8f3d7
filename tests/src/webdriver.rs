//! A minimal W3C WebDriver client over HTTP, for the tests that use the rider's console in a
//! real browser: headless Chromium driven by `chromedriver` (Debian's `chromium` and
//! `chromium-driver`). [`Driver::start`] is `None` where no driver is installed; the test then
//! calls [`crate::cannot_check`].

use serde_json::{json, Value};
use std::net::TcpListener;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// A free local TCP port (for chromedriver, or for a console to listen on).
pub fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free local port")
}

/// One chromedriver process with one headless Chromium session; both end when it drops.
pub struct Driver {
    agent: ureq::Agent,
    base: String,
    session: String,
    process: Child,
}

impl Driver {
    /// Starts chromedriver and a headless Chromium session of 1000 x 760 CSS pixels; `None`
    /// when neither `chromedriver` nor `chromium-driver` is on the PATH.
    pub fn start() -> Option<Self> {
        let exe = ["chromedriver", "chromium-driver"]
            .into_iter()
            .find(|e| Command::new(e).arg("--version").output().is_ok())?;
        let port = free_port();
        let process = Command::new(exe)
            .arg(format!("--port={port}"))
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("start chromedriver");
        let agent: ureq::Agent = ureq::Agent::config_builder()
            .http_status_as_error(false)
            .timeout_global(Some(Duration::from_secs(60)))
            .build()
            .into();
        let base = format!("http://127.0.0.1:{port}");
        let deadline = Instant::now() + Duration::from_secs(20);
        while agent.get(&format!("{base}/status")).call().is_err() {
            assert!(
                Instant::now() < deadline,
                "chromedriver did not answer within 20 s"
            );
            std::thread::sleep(Duration::from_millis(50));
        }
        let mut d = Self {
            agent,
            base,
            session: String::new(),
            process,
        };
        let binary = ["/usr/bin/chromium", "/usr/bin/chromium-browser"]
            .into_iter()
            .find(|p| std::path::Path::new(p).exists());
        let mut options = json!({"args": ["--headless=new", "--no-sandbox", "--disable-gpu",
            "--disable-dev-shm-usage", "--window-size=1000,760"]});
        if let Some(b) = binary {
            options["binary"] = json!(b);
        }
        let r = d.post(
            "/session",
            json!({"capabilities": {"alwaysMatch": {"browserName": "chrome",
                "goog:chromeOptions": options}}}),
        );
        d.session = r["sessionId"]
            .as_str()
            .unwrap_or_else(|| panic!("no WebDriver session: {r}"))
            .to_string();
        Some(d)
    }

    /// One WebDriver command: `path` under `/session` is this session's; the answer's
    /// `value`. A WebDriver error fails the test with the command and the error.
    pub fn request(&self, method: &str, path: &str, body: Option<Value>) -> Value {
        let url = if path.starts_with("/session") && !self.session.is_empty() {
            format!("{}/session/{}{}", self.base, self.session, &path[8..])
        } else {
            format!("{}{}", self.base, path)
        };
        let resp = match (method, body) {
            ("GET", _) => self.agent.get(&url).call(),
            ("DELETE", _) => self.agent.delete(&url).call(),
            (_, b) => self.agent.post(&url).send_json(b.unwrap_or(json!({}))),
        };
        let mut resp = resp.unwrap_or_else(|e| panic!("WebDriver {method} {path}: {e}"));
        let v: Value = resp
            .body_mut()
            .with_config()
            .limit(64 << 20)
            .read_json()
            .unwrap_or_else(|e| panic!("WebDriver {method} {path}: bad JSON: {e}"));
        assert!(
            v["value"].get("error").is_none(),
            "WebDriver {method} {path}: {}",
            v["value"]
        );
        v["value"].clone()
    }

    /// A POST command.
    pub fn post(&self, path: &str, body: Value) -> Value {
        self.request("POST", path, Some(body))
    }

    /// Runs `js` (a function body; `return` gives the value) in the page.
    pub fn script(&self, js: &str) -> Value {
        self.post("/session/execute/sync", json!({"script": js, "args": []}))
    }

    /// Opens `url` in the session.
    pub fn open(&self, url: &str) {
        self.post("/session/url", json!({ "url": url }));
    }

    /// Clicks the viewport point (x, y), CSS pixels, with a mouse.
    pub fn click_at(&self, x: f64, y: f64) {
        self.post(
            "/session/actions",
            json!({"actions": [{"type": "pointer", "id": "mouse",
                "parameters": {"pointerType": "mouse"}, "actions": [
                {"type": "pointerMove", "duration": 0, "origin": "viewport",
                 "x": x.round() as i64, "y": y.round() as i64},
                {"type": "pointerDown", "button": 0},
                {"type": "pointerUp", "button": 0}]}]}),
        );
        self.request("DELETE", "/session/actions", None);
    }

    /// Presses the mouse at viewport point `from`, moves it to `to` in about 300 ms and releases
    /// it there (a press and drag), CSS pixels.
    pub fn drag(&self, from: (f64, f64), to: (f64, f64)) {
        let at = |p: (f64, f64), duration: u64| {
            json!({"type": "pointerMove", "duration": duration, "origin": "viewport",
                   "x": p.0.round() as i64, "y": p.1.round() as i64})
        };
        let mid = ((from.0 + to.0) / 2.0, (from.1 + to.1) / 2.0);
        self.post(
            "/session/actions",
            json!({"actions": [{"type": "pointer", "id": "mouse",
                "parameters": {"pointerType": "mouse"}, "actions": [
                at(from, 0), {"type": "pointerDown", "button": 0},
                at(mid, 150), at(to, 150),
                {"type": "pointerUp", "button": 0}]}]}),
        );
        self.request("DELETE", "/session/actions", None);
    }

    /// Presses and releases `key` on the keyboard (a character, or a WebDriver key code such
    /// as `"\u{E007}"` for Enter), sent to the page's focused element.
    pub fn press_key(&self, key: &str) {
        self.post(
            "/session/actions",
            json!({"actions": [{"type": "key", "id": "keyboard", "actions": [
                {"type": "keyDown", "value": key},
                {"type": "keyUp", "value": key}]}]}),
        );
        self.request("DELETE", "/session/actions", None);
    }

    /// Polls `js` every 50 ms until it returns something other than `null` or `false`, and
    /// returns that; fails the test naming `what` after `timeout`.
    pub fn wait_script(&self, timeout: Duration, what: &str, js: &str) -> Value {
        let deadline = Instant::now() + timeout;
        loop {
            let v = self.script(js);
            if !v.is_null() && v != json!(false) {
                return v;
            }
            assert!(
                Instant::now() < deadline,
                "timed out after {timeout:?} waiting for {what}"
            );
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// A screenshot of the viewport, PNG bytes.
    pub fn screenshot(&self) -> Vec<u8> {
        let shot = self.request("GET", "/session/screenshot", None);
        base64_decode(shot.as_str().expect("screenshot"))
    }
}

impl Drop for Driver {
    fn drop(&mut self) {
        if !self.session.is_empty() {
            let url = format!("{}/session/{}", self.base, self.session);
            let _ = self.agent.delete(&url).call();
        }
        let _ = self.process.kill();
        let _ = self.process.wait();
    }
}

/// Standard base64 (a screenshot), without a crate for one call.
pub fn base64_decode(s: &str) -> Vec<u8> {
    let val = |c: u8| match c {
        b'A'..=b'Z' => Some(c - b'A'),
        b'a'..=b'z' => Some(c - b'a' + 26),
        b'0'..=b'9' => Some(c - b'0' + 52),
        b'+' => Some(62),
        b'/' => Some(63),
        _ => None,
    };
    let mut out = Vec::with_capacity(s.len() * 3 / 4);
    let (mut acc, mut bits) = (0u32, 0);
    for v in s.bytes().filter_map(val) {
        acc = (acc << 6) | v as u32;
        bits += 6;
        if bits >= 8 {
            bits -= 8;
            out.push((acc >> bits) as u8);
        }
    }
    out
}

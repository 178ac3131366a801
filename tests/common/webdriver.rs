//! Debian's headless Chromium driven through chromedriver's W3C WebDriver API (JSON over HTTP,
//! sent with this folder's own client), for the dashboard's tests: open a page, run a script in
//! it, type and click, take a screenshot.

use super::http::request;
use serde_json::{json, Value};
use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

pub const CHROMIUM: &str = "/usr/bin/chromium";
pub const CHROMEDRIVER: &str = "/usr/bin/chromedriver";
/// Set to 1 where the browser must be there (CI): its tests then fail instead of skipping.
pub const REQUIRE_VAR: &str = "DYAD_REQUIRE_CHROMIUM";

/// Whether the browser is installed; `false` (and a line on stderr saying how to install it)
/// lets a test skip, unless [`REQUIRE_VAR`] is 1.
/// Where the dashboard's screenshots go (`target/tmp/dashboard/`, kept as CI artifacts).
pub fn shots() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("dashboard")
}

pub fn available() -> bool {
    let here = Path::new(CHROMIUM).exists() && Path::new(CHROMEDRIVER).exists();
    if !here {
        assert!(
            std::env::var(REQUIRE_VAR).as_deref() != Ok("1"),
            "{REQUIRE_VAR}=1 but {CHROMIUM} or {CHROMEDRIVER} is missing: scripts/test installs them \
             (apt-get install chromium chromium-driver)"
        );
        eprintln!("skipped: no {CHROMIUM} / {CHROMEDRIVER} (apt-get install chromium chromium-driver)");
    }
    here
}

/// A browser session; the driver (and its browser) are killed when it is dropped.
pub struct Browser {
    driver: Child,
    addr: String,
    session: String,
    _profile: tempfile::TempDir,
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

impl Browser {
    /// A headless Chromium with a window of `width` × `height` CSS pixels, as the project's
    /// machines need it: no sandbox (root), no GPU, and none of the background connections
    /// this closed network refuses.
    pub fn start(width: u32, height: u32) -> Browser {
        let port = free_port();
        let mut driver = Command::new(CHROMEDRIVER)
            .arg(format!("--port={port}"))
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .unwrap_or_else(|e| panic!("{CHROMEDRIVER}: {e}"));
        let out = driver.stdout.take().unwrap();
        let mut lines = BufReader::new(out).lines();
        let started = Instant::now();
        while !lines
            .next()
            .and_then(Result::ok)
            .is_some_and(|l| l.contains("started successfully"))
        {
            assert!(
                started.elapsed() < Duration::from_secs(30),
                "chromedriver did not start"
            );
        }
        std::thread::spawn(move || lines.for_each(drop));
        let addr = format!("127.0.0.1:{port}");
        let profile = tempfile::tempdir().unwrap();
        let args = [
            "--headless=new".to_string(),
            "--no-sandbox".into(),
            "--disable-gpu".into(),
            "--disable-dev-shm-usage".into(),
            "--disable-quic".into(),
            "--no-first-run".into(),
            "--disable-background-networking".into(),
            "--disable-component-update".into(),
            "--disable-sync".into(),
            format!("--user-data-dir={}", profile.path().display()),
            format!("--window-size={width},{height}"),
        ];
        let caps = json!({"capabilities": {"alwaysMatch": {
            "browserName": "chrome",
            "goog:chromeOptions": {"binary": CHROMIUM, "args": args},
        }}});
        let reply = call(&addr, "POST", "/session", Some(&caps));
        let session = reply["sessionId"]
            .as_str()
            .unwrap_or_else(|| panic!("no session: {reply}"))
            .to_string();
        Browser {
            driver,
            addr,
            session,
            _profile: profile,
        }
    }

    fn send(&self, method: &str, path: &str, body: Option<&Value>) -> Value {
        call(
            &self.addr,
            method,
            &format!("/session/{}{path}", self.session),
            body,
        )
    }

    /// Opens `url` and waits for it to load.
    pub fn open(&self, url: &str) {
        self.send("POST", "/url", Some(&json!({"url": url})));
    }

    /// The value of `script` (a function body; `arguments` are `args`) run in the page.
    pub fn eval(&self, script: &str, args: Value) -> Value {
        self.send(
            "POST",
            "/execute/sync",
            Some(&json!({"script": script, "args": args})),
        )
    }

    /// Polls `script` until it returns true, for at most `limit`.
    pub fn wait_until(&self, script: &str, limit: Duration) {
        let started = Instant::now();
        while self.eval(script, json!([])) != json!(true) {
            assert!(started.elapsed() < limit, "not true after {limit:?}: {script}");
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    /// The message the dashboard's write form `form` shows under it, once it shows one (the
    /// API's refusal), waiting up to 10 s.
    pub fn form_error(&self, form: &str) -> String {
        let script = format!("return document.querySelector('#{form} .form-error').textContent");
        self.wait_until(&format!("{script} !== ''"), Duration::from_secs(10));
        self.eval(&script, json!([]))
            .as_str()
            .unwrap_or_default()
            .to_string()
    }

    /// Types `token` into the dashboard's token field and presses Enter, as a user does once a
    /// browser session; waits until the page says it is in use.
    pub fn use_token(&self, token: &str) {
        self.eval("document.getElementById('token').focus(); return true", json!([]));
        self.keys(&format!("{token}\u{E007}"));
        self.wait_until(
            "return !document.getElementById('token-set').hidden",
            Duration::from_secs(5),
        );
    }

    /// Presses keys in the focused element (`\u{E004}` is Tab, `\u{E007}` Enter).
    pub fn keys(&self, text: &str) {
        let actions: Vec<Value> = text
            .chars()
            .flat_map(|c| {
                [
                    json!({"type": "keyDown", "value": c}),
                    json!({"type": "keyUp", "value": c}),
                ]
            })
            .collect();
        self.send(
            "POST",
            "/actions",
            Some(&json!({"actions": [{"type": "key", "id": "keyboard", "actions": actions}]})),
        );
    }

    /// A PNG of the window, written to `path` (its folder made).
    pub fn screenshot(&self, path: &Path) {
        use base64::Engine;
        let png = self.send("GET", "/screenshot", None);
        let bytes = base64::engine::general_purpose::STANDARD
            .decode(png.as_str().expect("a screenshot is base64 text"))
            .unwrap();
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(path, bytes).unwrap();
    }
}

impl Drop for Browser {
    fn drop(&mut self) {
        call(&self.addr, "DELETE", &format!("/session/{}", self.session), None);
        let _ = self.driver.kill();
        let _ = self.driver.wait();
    }
}

/// One WebDriver command: its `value`, or a panic with the driver's error.
fn call(addr: &str, method: &str, path: &str, body: Option<&Value>) -> Value {
    let body = body.map(Value::to_string).unwrap_or_default();
    let reply = request(
        addr,
        method,
        path,
        &[("Content-Type", "application/json")],
        body.as_bytes(),
    );
    let v: Value = serde_json::from_slice(&reply.body)
        .unwrap_or_else(|e| panic!("{method} {path}: {e}: {}", reply.text()));
    assert_eq!(reply.status, 200, "{method} {path}: {v}");
    v["value"].clone()
}

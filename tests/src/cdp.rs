//! A small DevTools-protocol client for the browser tests: starts Debian's
//! Chromium headless (never downloads one), opens pages in it, and drives
//! them — evaluate, touch and mouse input, screenshots — over one
//! WebSocket (tungstenite, blocking) with flattened target sessions.
//!
//! chromiumoxide, the field's crate, was not used: it generates types for
//! the whole protocol and pulls in an async stack of its own, a large
//! compile for the dozen commands these tests send; this client is JSON in,
//! JSON out.

use std::collections::VecDeque;
use std::io::{BufRead, BufReader};
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::{Value, json};
use tungstenite::stream::MaybeTlsStream;
use tungstenite::{Message, WebSocket};

/// The environment variable that makes a missing Chromium a failure.
pub const REQUIRE_VAR: &str = "DEX_REQUIRE_CHROMIUM";

/// Chromium's program, if installed (`chromium`, as Debian names it).
pub fn chromium() -> Option<PathBuf> {
    ["/usr/bin/chromium", "/usr/bin/chromium-browser"]
        .iter()
        .map(PathBuf::from)
        .find(|p| p.exists())
}

/// A headless Chromium, killed when dropped.
pub struct Browser {
    child: Child,
    _profile: tempfile::TempDir,
    ws: WebSocket<MaybeTlsStream<TcpStream>>,
    next_id: u64,
    /// Events received while waiting for a reply.
    pub events: VecDeque<Value>,
}

impl std::fmt::Debug for Browser {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Browser")
            .field("pid", &self.child.id())
            .finish()
    }
}

/// One page (a target with its flattened session).
#[derive(Debug, Clone)]
pub struct Page {
    pub session: String,
    pub target: String,
}

impl Browser {
    /// Starts Chromium headless with a fresh profile; `Err` says why not.
    pub fn launch() -> Result<Browser, String> {
        let program =
            chromium().ok_or("Debian's chromium is not installed (apt-get install chromium)")?;
        let profile = tempfile::tempdir().map_err(|e| format!("profile directory: {e}"))?;
        let mut child = Command::new(&program)
            .args([
                "--headless",
                "--no-sandbox",
                "--disable-gpu",
                "--disable-background-networking",
                "--disable-component-update",
                "--disable-sync",
                "--no-first-run",
                "--no-default-browser-check",
                "--disable-dev-shm-usage",
                "--remote-debugging-port=0",
            ])
            .arg(format!("--user-data-dir={}", profile.path().display()))
            .arg("about:blank")
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|e| format!("start {}: {e}", program.display()))?;
        let stderr = child.stderr.take().ok_or("chromium's stderr")?;
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let mut tx = Some(tx);
            for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                if let Some(url) = line.strip_prefix("DevTools listening on ")
                    && let Some(tx) = tx.take()
                {
                    let _ = tx.send(url.trim().to_string());
                }
            }
        });
        let url = match rx.recv_timeout(Duration::from_secs(60)) {
            Ok(u) => u,
            Err(_) => {
                let _ = child.kill();
                return Err("chromium did not print its DevTools address within 60 s".into());
            }
        };
        let (ws, _) =
            tungstenite::connect(url.as_str()).map_err(|e| format!("connect to {url}: {e}"))?;
        if let MaybeTlsStream::Plain(s) = ws.get_ref() {
            s.set_read_timeout(Some(Duration::from_millis(200)))
                .map_err(|e| format!("read timeout: {e}"))?;
        }
        Ok(Browser {
            child,
            _profile: profile,
            ws,
            next_id: 1,
            events: VecDeque::new(),
        })
    }

    /// The browser's process (its renderers and helpers are its children).
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Sends `method` (to `page`'s session, or to the browser) and waits up
    /// to `timeout` for its reply; `Err` carries the protocol's error.
    pub fn call_within(
        &mut self,
        page: Option<&Page>,
        method: &str,
        params: Value,
        timeout: Duration,
    ) -> Result<Value, String> {
        let id = self.next_id;
        self.next_id += 1;
        let mut msg = json!({ "id": id, "method": method, "params": params });
        if let Some(p) = page {
            msg["sessionId"] = json!(p.session);
        }
        self.ws
            .send(Message::text(msg.to_string()))
            .map_err(|e| format!("{method}: send: {e}"))?;
        let end = Instant::now() + timeout;
        while Instant::now() < end {
            let m = match self.ws.read() {
                Ok(m) => m,
                Err(tungstenite::Error::Io(e))
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                    ) =>
                {
                    continue;
                }
                Err(e) => return Err(format!("{method}: {e}")),
            };
            let Message::Text(text) = m else { continue };
            let v: Value = serde_json::from_str(&text).map_err(|e| format!("{method}: {e}"))?;
            if v["id"].as_u64() == Some(id) {
                if let Some(err) = v.get("error") {
                    return Err(format!("{method}: {err}"));
                }
                return Ok(v["result"].clone());
            }
            if v.get("method").is_some() && self.events.len() < 1000 {
                self.events.push_back(v);
            }
        }
        Err(format!("{method}: no reply within {timeout:?}"))
    }

    /// [`Browser::call_within`] with 30 s.
    pub fn call(
        &mut self,
        page: Option<&Page>,
        method: &str,
        params: Value,
    ) -> Result<Value, String> {
        self.call_within(page, method, params, Duration::from_secs(30))
    }

    /// Opens `url` in a new page of `width` × `height` CSS pixels (a touch
    /// screen when `mobile`), and waits until it has loaded.
    pub fn open(
        &mut self,
        url: &str,
        width: u32,
        height: u32,
        mobile: bool,
    ) -> Result<Page, String> {
        let t = self.call(None, "Target.createTarget", json!({ "url": "about:blank" }))?;
        let target = t["targetId"].as_str().ok_or("no targetId")?.to_string();
        let a = self.call(
            None,
            "Target.attachToTarget",
            json!({ "targetId": target, "flatten": true }),
        )?;
        let session = a["sessionId"].as_str().ok_or("no sessionId")?.to_string();
        let page = Page { session, target };
        self.call(
            Some(&page),
            "Emulation.setDeviceMetricsOverride",
            json!({ "width": width, "height": height, "deviceScaleFactor": 1, "mobile": mobile }),
        )?;
        if mobile {
            self.call(
                Some(&page),
                "Emulation.setTouchEmulationEnabled",
                json!({ "enabled": true, "maxTouchPoints": 5 }),
            )?;
        }
        self.call(Some(&page), "Page.enable", json!({}))?;
        // The page in front, so its animation frames run (a headless page
        // behind another one is throttled).
        self.call(Some(&page), "Page.bringToFront", json!({}))?;
        self.call(Some(&page), "Page.navigate", json!({ "url": url }))?;
        if !self.wait_for(
            &page,
            "document.readyState === 'complete'",
            Duration::from_secs(30),
        ) {
            return Err(format!("{url} did not load within 30 s"));
        }
        Ok(page)
    }

    /// Closes `page`.
    pub fn close(&mut self, page: &Page) -> Result<(), String> {
        self.call(
            None,
            "Target.closeTarget",
            json!({ "targetId": page.target }),
        )
        .map(|_| ())
    }

    /// Evaluates `expr` in `page`; its value (JSON), or the exception.
    pub fn eval(&mut self, page: &Page, expr: &str) -> Result<Value, String> {
        let r = self.call(
            Some(page),
            "Runtime.evaluate",
            json!({ "expression": expr, "returnByValue": true, "awaitPromise": true }),
        )?;
        if let Some(ex) = r.get("exceptionDetails") {
            return Err(format!("{expr}: {ex}"));
        }
        Ok(r["result"]["value"].clone())
    }

    /// Waits until `expr` is true in `page` (polled every 50 ms).
    pub fn wait_for(&mut self, page: &Page, expr: &str, timeout: Duration) -> bool {
        let end = Instant::now() + timeout;
        while Instant::now() < end {
            if self.eval(page, expr).is_ok_and(|v| v == json!(true)) {
                return true;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        false
    }

    /// One `Input.dispatchTouchEvent`: `kind` touchStart / touchMove /
    /// touchEnd, with the touch points that are down (`(id, x, y)`, CSS px).
    pub fn touch(
        &mut self,
        page: &Page,
        kind: &str,
        points: &[(u32, f64, f64)],
    ) -> Result<(), String> {
        let pts: Vec<Value> = points
            .iter()
            .map(|&(id, x, y)| json!({ "x": x, "y": y, "id": id, "radiusX": 8, "radiusY": 8, "force": 1 }))
            .collect();
        self.call(
            Some(page),
            "Input.dispatchTouchEvent",
            json!({ "type": kind, "touchPoints": pts }),
        )
        .map(|_| ())
    }

    /// A left click at (x, y) CSS px, as a mouse does it.
    pub fn click(&mut self, page: &Page, x: f64, y: f64) -> Result<(), String> {
        for kind in ["mouseMoved", "mousePressed", "mouseReleased"] {
            self.call(
                Some(page),
                "Input.dispatchMouseEvent",
                json!({ "type": kind, "x": x, "y": y, "button": "left", "clickCount": 1 }),
            )?;
        }
        Ok(())
    }

    /// One key pressed and released on `page` (`key` as the DOM names it:
    /// `Escape`, `Enter`, and its Windows key code, as a keyboard sends it).
    pub fn key(&mut self, page: &Page, key: &str, code: u32) -> Result<(), String> {
        for kind in ["rawKeyDown", "keyUp"] {
            self.call(
                Some(page),
                "Input.dispatchKeyEvent",
                json!({ "type": kind, "key": key, "code": key, "windowsVirtualKeyCode": code, "nativeVirtualKeyCode": code }),
            )?;
        }
        Ok(())
    }

    /// The browser's cookies for `url` (`Network.getCookies`): name,
    /// httpOnly, sameSite, ….
    pub fn cookies(&mut self, page: &Page, url: &str) -> Result<Vec<Value>, String> {
        let r = self.call(Some(page), "Network.getCookies", json!({ "urls": [url] }))?;
        Ok(r["cookies"].as_array().cloned().unwrap_or_default())
    }

    /// The centre of the element `selector`, CSS px.
    pub fn centre_of(&mut self, page: &Page, selector: &str) -> Result<(f64, f64), String> {
        let v = self.eval(
            page,
            &format!(
                "(() => {{ const r = document.querySelector({selector:?}).getBoundingClientRect(); return [r.x + r.width / 2, r.y + r.height / 2]; }})()"
            ),
        )?;
        match (v[0].as_f64(), v[1].as_f64()) {
            (Some(x), Some(y)) => Ok((x, y)),
            _ => Err(format!("no element {selector}: {v}")),
        }
    }

    /// A PNG of the page (the full page when `full`).
    pub fn screenshot(&mut self, page: &Page, path: &Path, full: bool) -> Result<(), String> {
        use base64::Engine as _;
        let r = self.call(
            Some(page),
            "Page.captureScreenshot",
            json!({ "format": "png", "captureBeyondViewport": full }),
        )?;
        let data = r["data"].as_str().ok_or("no screenshot data")?;
        let png = base64::engine::general_purpose::STANDARD
            .decode(data)
            .map_err(|e| format!("screenshot: {e}"))?;
        std::fs::write(path, png).map_err(|e| format!("write {}: {e}", path.display()))
    }
}

impl Drop for Browser {
    fn drop(&mut self) {
        let _ = self.call_within(None, "Browser.close", json!({}), Duration::from_secs(2));
        let end = Instant::now() + Duration::from_secs(3);
        while Instant::now() < end {
            if let Ok(Some(_)) = self.child.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// A browser for a test, or `None` after printing why it was skipped (a
/// failure where [`REQUIRE_VAR`] or `CI` is set).
pub fn browser_or_skip() -> Option<Browser> {
    match Browser::launch() {
        Ok(b) => Some(b),
        Err(why) => {
            crate::skip_unless_required(REQUIRE_VAR, &why);
            None
        }
    }
}

/// Where a test saves a screenshot `name`: `docs/img/` when
/// `DEX_UPDATE_SCREENSHOTS=1` (the README shows those), else the test's
/// temporary directory.
pub fn screenshot_path(name: &str, tmp: &Path) -> PathBuf {
    if std::env::var_os("DEX_UPDATE_SCREENSHOTS").is_some_and(|v| v == "1") {
        kinematics::project_path("docs/img").join(name)
    } else {
        tmp.join(name)
    }
}

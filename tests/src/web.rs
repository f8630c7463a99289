//! Helpers of the web front end's tests: plain HTTP/1.1 requests and
//! WebSocket clients (tungstenite) against `dexctl web`, and a set started
//! with the mapper and the web server in it.

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::path::Path;
use std::time::Duration;

use tungstenite::client::IntoClientRequest;
use tungstenite::stream::MaybeTlsStream;
use tungstenite::{Message, WebSocket};

use crate::{PrefixGuard, Proc, SET_AND_SUPERVISOR, project_path, unique_prefix, wait_healthy};

/// An HTTP response: status, raw headers, body.
#[derive(Debug, Clone)]
pub struct Response {
    pub status: u16,
    pub headers: String,
    pub body: String,
}

/// Sends one HTTP/1.1 request to `addr` (`Host` is `host`, or the address)
/// with extra header lines, and reads the whole response.
pub fn http(
    addr: SocketAddr,
    method: &str,
    path: &str,
    host: Option<&str>,
    headers: &[(&str, &str)],
) -> std::io::Result<Response> {
    http_body(addr, method, path, host, headers, "")
}

/// [`http`] with a body (sent as `application/json` when not empty).
pub fn http_body(
    addr: SocketAddr,
    method: &str,
    path: &str,
    host: Option<&str>,
    headers: &[(&str, &str)],
    body: &str,
) -> std::io::Result<Response> {
    let mut s = TcpStream::connect_timeout(&addr, Duration::from_secs(5))?;
    s.set_read_timeout(Some(Duration::from_secs(10)))?;
    let mut req = format!(
        "{method} {path} HTTP/1.1\r\nHost: {}\r\nConnection: close\r\nContent-Length: {}\r\n",
        host.map_or(addr.to_string(), str::to_string),
        body.len()
    );
    if !body.is_empty() {
        req.push_str("Content-Type: application/json\r\n");
    }
    for (k, v) in headers {
        req.push_str(&format!("{k}: {v}\r\n"));
    }
    req.push_str("\r\n");
    req.push_str(body);
    s.write_all(req.as_bytes())?;
    let mut raw = Vec::new();
    s.read_to_end(&mut raw)?;
    let text = String::from_utf8_lossy(&raw).into_owned();
    let (head, body) = text.split_once("\r\n\r\n").unwrap_or((&text, ""));
    let status = head
        .split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or(0);
    Ok(Response {
        status,
        headers: head.to_string(),
        body: body.to_string(),
    })
}

/// A WebSocket client of `ws://addr/path` with extra headers; `Err` holds
/// the refusal (its HTTP status when the server answered one).
pub fn ws_connect(
    addr: SocketAddr,
    path: &str,
    headers: &[(&str, &str)],
) -> Result<WebSocket<MaybeTlsStream<TcpStream>>, String> {
    let mut req = format!("ws://{addr}{path}")
        .into_client_request()
        .map_err(|e| e.to_string())?;
    for (k, v) in headers {
        req.headers_mut().insert(
            tungstenite::http::HeaderName::from_bytes(k.as_bytes()).map_err(|e| e.to_string())?,
            v.parse()
                .map_err(|e: tungstenite::http::header::InvalidHeaderValue| e.to_string())?,
        );
    }
    match tungstenite::connect(req) {
        Ok((ws, _)) => Ok(ws),
        Err(tungstenite::Error::Http(resp)) => Err(format!("HTTP {}", resp.status().as_u16())),
        Err(e) => Err(e.to_string()),
    }
}

/// Reads the next text message (a state document) within the socket's
/// read timeout.
pub fn next_document(ws: &mut WebSocket<MaybeTlsStream<TcpStream>>) -> Option<serde_json::Value> {
    loop {
        match ws.read() {
            Ok(Message::Text(t)) => return serde_json::from_str(&t).ok(),
            Ok(_) => continue,
            Err(_) => return None,
        }
    }
}

/// The token in a line `WHO: console http://ADDR/?token=T · …` that
/// `dexctl up --web` and `dexctl web` print.
pub fn printed_token(out: &str) -> Option<String> {
    out.lines()
        .filter(|l| l.contains(": console http://"))
        .find_map(|l| l.split("?token=").nth(1))
        .and_then(|t| t.split_whitespace().next())
        .map(str::to_string)
}

/// The emulated set with the teleoperation mapper (TUIO on a free port)
/// and the web server (on a free loopback port) in it, healthy. The set
/// gets 30 s to start (10 by default): the web server starts last, after
/// five others, which on a loaded 2-core machine took longer than 10 s.
pub struct WebSet {
    pub prefix: String,
    pub up: Proc,
    /// The web server's address.
    pub web: SocketAddr,
    /// Its access token (the one `dexctl up` generated and printed).
    pub token: String,
    /// The mapper's TUIO address.
    pub tuio: SocketAddr,
    _dir: tempfile::TempDir,
    _guard: PrefixGuard,
}

impl std::fmt::Debug for WebSet {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("WebSet")
            .field("prefix", &self.prefix)
            .finish()
    }
}

impl WebSet {
    /// Starts it on `world` (a path in the project), with `extra` args to
    /// `dexctl up`.
    pub fn up(tag: &str, world: &str, extra: &[&str]) -> WebSet {
        let prefix = unique_prefix(tag);
        let guard = PrefixGuard(prefix.clone());
        let dir = tempfile::tempdir().expect("tmp");
        let tuio: SocketAddr = format!("127.0.0.1:{}", crate::free_udp_port())
            .parse()
            .expect("addr");
        let web: SocketAddr = format!("127.0.0.1:{}", crate::free_tcp_port())
            .parse()
            .expect("addr");
        let p = |rel: &str| project_path(rel).display().to_string();
        let manifest = format!(
            "[hw_emu]\nworld = {:?}\nmodel = {:?}\nval2_dir = {:?}\n\
             [hand_ctl]\nmodel = {:?}\nposes = {:?}\n\
             [teleop]\ntuio = \"{tuio}\"\n\
             [supervisor]\nstartup_timeout_s = 30.0\n",
            p(world),
            p("models/dexhand_puma560.urdf"),
            p("models/val2"),
            p("models/dexhand_puma560.urdf"),
            p("models/poses.toml"),
        );
        let path = dir.path().join("set.toml");
        std::fs::write(&path, manifest).expect("write the manifest");
        let path = path.display().to_string();
        let web_s = web.to_string();
        let mut args = vec!["up", "--config", &path, "--web", &web_s];
        args.extend_from_slice(extra);
        let up = Proc::spawn("dexctl", &args, &prefix, dir.path());
        let mut all: Vec<&str> = SET_AND_SUPERVISOR.to_vec();
        all.extend(["teleop", "web"]);
        assert!(
            wait_healthy(&prefix, &all, Duration::from_secs(40)),
            "the set with teleop and web was not healthy; stdout:\n{}\nstderr:\n{}",
            up.stdout(),
            up.stderr()
        );
        let token = printed_token(&up.stdout()).unwrap_or_else(|| {
            panic!(
                "dexctl up --web printed no address with a token:\n{}",
                up.stdout()
            )
        });
        WebSet {
            prefix,
            up,
            web,
            token,
            tuio,
            _dir: dir,
            _guard: guard,
        }
    }

    /// The address of page `path` (`/`, `/touch`), with the token (the
    /// server answers with its cookie).
    pub fn url(&self, path: &str) -> String {
        format!("http://{}{path}?token={}", self.web, self.token)
    }

    /// The `Authorization` header's value for this server.
    pub fn bearer(&self) -> String {
        format!("Bearer {}", self.token)
    }

    /// The set's directory (for the test's own files).
    pub fn dir(&self) -> &Path {
        self._dir.path()
    }
}

impl Drop for WebSet {
    fn drop(&mut self) {
        self.up.signal(nix::sys::signal::Signal::SIGINT);
        let _ = self.up.wait_exit(Duration::from_secs(15));
    }
}

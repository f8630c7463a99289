//! The browser front end (`dexctl web`, or `dexctl up --web ADDR`): a
//! console that shows the set live and a touch page that drives the
//! teleoperation mapper from any phone or tablet, served by one small
//! server in `dexctl`.
//!
//! How it is put together:
//! - [`state`]: one thread reads shared memory and turns the newest
//!   samples into a JSON document 30 times a second, into a one-slot
//!   channel (a slow page misses documents, nothing queues);
//! - [`server`]: axum on a single-threaded tokio runtime; one WebSocket
//!   per page carries the documents out and the page's TUIO 1.1 packets
//!   in, each forwarded unchanged as one UDP datagram to the mapper's TUIO
//!   address, so the page is one more TUIO tracker to the mapper;
//! - [`timeline`]: the console's view of `dial/timeline` (the run of
//!   `dexctl run` as bars on their ticks), part of each document;
//! - [`access`]: loopback without a token, any other address only with
//!   one, checked on every request and socket;
//! - [`assets`]: the pages (plain JS, canvas), compiled in.
//!
//! In a set (`dexctl up --web`) it is a process like the others: started
//! last, watched by its heartbeat (`web`), restarted when it dies; its
//! token is kept in the run directory (`web-token`, mode 0600) so a
//! restarted server keeps it.

pub mod access;
pub mod assets;
pub mod server;
pub mod state;
pub mod timeline;

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use anyhow::Context;
use axum::serve::ListenerExt;
use serde_json::{Value, json};
use tokio::sync::watch;

/// The file in the run directory that holds the token of the set's server.
pub const TOKEN_FILE: &str = "web-token";
/// The default address of `dexctl web`.
pub const DEFAULT_BIND: &str = "127.0.0.1:8080";

/// `dexctl web`: serve the console and the touch page for a running set.
#[derive(Debug, Clone, clap::Args)]
pub struct WebArgs {
    /// Address to serve on (IP:PORT). Loopback needs no token; any other
    /// address requires one (`--token`, or one is generated and printed).
    #[arg(long, default_value = DEFAULT_BIND)]
    pub bind: String,
    /// The access token (8-128 of A-Z a-z 0-9 - _ .).
    #[arg(long, env = "DEX_WEB_TOKEN", hide_env_values = true)]
    pub token: Option<String>,
    /// Read the token from this file (its first line) instead.
    #[arg(long, value_name = "FILE", conflicts_with = "token")]
    pub token_file: Option<PathBuf>,
    /// Where the touch page's TUIO packets go: the mapper's address
    /// (default: the `[teleop] tuio` of `--config`, else 127.0.0.1:3333).
    #[arg(long, value_name = "ADDR")]
    pub tuio: Option<String>,
    /// A manifest whose `[teleop]` table names the mapper's TUIO address.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// The process name of its heartbeat (`dexctl status`): a second server
    /// beside a set's own `web` needs a name of its own (letters, digits,
    /// `_`, `-`; at most 20 bytes).
    #[arg(long, default_value = state::WEB, value_parser = crate::process_name)]
    pub name: String,
    /// Close a page's connection when one document has waited this long to
    /// be sent (the page stopped reading: a frozen tab, a tablet gone out
    /// of range), s: its task and send buffer are freed, and the page, if
    /// it lives, reconnects.
    #[arg(long, value_name = "SECS", env = "DEX_WEB_STALL_TIMEOUT_S", default_value_t = DEFAULT_STALL_TIMEOUT_S)]
    pub stall_timeout_s: f64,
}

/// The default `--stall-timeout-s`.
pub const DEFAULT_STALL_TIMEOUT_S: f64 = 15.0;

/// What a server needs, resolved and checked.
#[derive(Debug, Clone)]
pub struct WebOptions {
    pub bind: SocketAddr,
    pub token: Option<String>,
    pub tuio: SocketAddr,
    /// The heartbeat's process name.
    pub name: String,
    /// How long one document may wait to be sent before the connection is
    /// closed.
    pub stall_timeout: Duration,
}

impl WebArgs {
    /// Checks the arguments: the bind address, the token (read, given or
    /// generated and printed), the TUIO target.
    pub fn resolve(&self) -> anyhow::Result<WebOptions> {
        let bind = access::parse_bind(&self.bind)?;
        let given = match &self.token_file {
            Some(f) => Some(
                std::fs::read_to_string(f)
                    .with_context(|| format!("--token-file {}: read it", f.display()))?
                    .lines()
                    .next()
                    .unwrap_or("")
                    .trim()
                    .to_string(),
            ),
            None => self.token.clone(),
        };
        let (token, generated) = access::token_for(bind, given.as_deref())?;
        if generated && let Some(t) = &token {
            println!(
                "dexctl web: {bind} is not a loopback address, so requests need this access token: {t}"
            );
        }
        let tuio = match (&self.tuio, &self.config) {
            (Some(t), _) => t.parse().map_err(|_| {
                anyhow::anyhow!("--tuio {t:?}: expected IP:PORT, e.g. 127.0.0.1:3333")
            })?,
            (None, Some(path)) => crate::launch::manifest::load(path)?
                .manifest
                .teleop
                .map_or(crate::teleop::config::DEFAULT_TUIO, |t| t.tuio),
            (None, None) => crate::teleop::config::DEFAULT_TUIO,
        };
        let s = self.stall_timeout_s;
        if !(s.is_finite() && (0.1..=3600.0).contains(&s)) {
            anyhow::bail!("--stall-timeout-s {s}: expected seconds from 0.1 to 3600, e.g. 15");
        }
        Ok(WebOptions {
            bind,
            token,
            tuio,
            name: self.name.clone(),
            stall_timeout: Duration::from_secs_f64(s),
        })
    }
}

/// The address a browser opens for page `path` (`/`, `/touch`) of a server
/// on `bind` with `token`.
pub fn url(bind: SocketAddr, path: &str, token: Option<&str>) -> String {
    let host = if bind.ip().is_unspecified() {
        "THIS-MACHINE".to_string()
    } else {
        bind.ip().to_string()
    };
    let host = if bind.is_ipv6() && !bind.ip().is_unspecified() {
        format!("[{host}]")
    } else {
        host
    };
    match token {
        Some(t) => format!("http://{host}:{}{path}?token={t}", bind.port()),
        None => format!("http://{host}:{}{path}", bind.port()),
    }
}

/// The robot's joints and their limits, for the console's bars.
fn meta(tuio: SocketAddr) -> Value {
    use kinematics::Robot;
    let joints = match Robot::from_urdf_file(&Robot::default_model_path()) {
        Ok(robot) => (0..robot.dof())
            .map(|i| {
                let l = robot.limits(i);
                json!({
                    "name": robot.joint_name(i),
                    "lower": l.lower.is_finite().then_some(l.lower),
                    "upper": l.upper.is_finite().then_some(l.upper),
                })
            })
            .collect::<Vec<_>>(),
        Err(e) => {
            eprintln!("dexctl web: no joint limits on the console: {e}");
            Vec::new()
        }
    };
    json!({
        "joints": joints,
        "arm_joints": shm_layout::ARM_JOINTS,
        "fingers": ["thumb", "index", "middle", "ring"],
        "tuio": tuio.to_string(),
        "state_rate_hz": state::STATE_RATE_HZ,
    })
}

/// Runs `dexctl web` until SIGINT/SIGTERM.
pub fn run(args: &WebArgs, prefix: &str) -> anyhow::Result<()> {
    let opts = args.resolve()?;
    serve(&opts, prefix)
}

/// Serves `opts` on the set of `prefix` until SIGINT/SIGTERM.
pub fn serve(opts: &WebOptions, prefix: &str) -> anyhow::Result<()> {
    let term = dex_runtime::process::install_termination_handler();
    let stop = Arc::new(AtomicBool::new(false));
    let figures = Arc::new(state::ServerFigures::default());
    let (tx, rx) = watch::channel((0u64, Arc::<str>::from("{}")));
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    let reader = {
        let (prefix, figures, stop) = (prefix.to_string(), figures.clone(), stop.clone());
        let name = opts.name.clone();
        std::thread::Builder::new()
            .name("web-state".into())
            .spawn(move || state::run(&prefix, &name, tx, figures, stop, ready_tx))
            .context("start the state thread")?
    };
    let started = ready_rx
        .recv_timeout(Duration::from_secs(10))
        .map_err(|_| anyhow::anyhow!("the state thread did not start within 10 s"))
        .and_then(|r| r);
    let result = started.and_then(|()| {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .context("start the server's runtime")?;
        rt.block_on(listen(opts, prefix, rx, figures, term))
    });
    stop.store(true, Ordering::Relaxed);
    let _ = reader.join();
    result
}

async fn listen(
    opts: &WebOptions,
    prefix: &str,
    rx: watch::Receiver<(u64, Arc<str>)>,
    figures: Arc<state::ServerFigures>,
    term: &'static AtomicBool,
) -> anyhow::Result<()> {
    let listener = tokio::net::TcpListener::bind(opts.bind)
        .await
        .with_context(|| format!("--bind {}: listen there", opts.bind))?;
    let bind = listener.local_addr()?;
    let udp_from: SocketAddr = if access::is_loopback(opts.tuio.ip()) {
        "127.0.0.1:0"
    } else {
        "0.0.0.0:0"
    }
    .parse()?;
    let udp = tokio::net::UdpSocket::bind(udp_from)
        .await
        .context("open the UDP socket touch input is forwarded from")?;
    let app = server::App {
        prefix: prefix.to_string(),
        token: opts.token.clone(),
        bind,
        tuio: opts.tuio,
        state: rx,
        figures,
        udp: Arc::new(udp),
        meta: Arc::new(meta(opts.tuio)),
        stall_timeout: opts.stall_timeout,
        latch: open_latch(prefix),
    };
    println!(
        "dexctl web: console {} · touch page {} · touch input to TUIO {}",
        url(bind, "/", opts.token.as_deref()),
        url(bind, "/touch", opts.token.as_deref()),
        opts.tuio
    );
    let listener = listener.tap_io(|tcp| {
        if let Err(e) = socket2::SockRef::from(&*tcp).set_send_buffer_size(server::SEND_BUFFER) {
            eprintln!("dexctl web: SO_SNDBUF {}: {e}", server::SEND_BUFFER);
        }
    });
    axum::serve(
        listener,
        server::router(app).into_make_service_with_connect_info::<SocketAddr>(),
    )
    .with_graceful_shutdown(async move {
        while !term.load(Ordering::Relaxed) {
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    })
    .await
    .context("serve")
}

/// The e-stop latch, opened at start so a press of the button only
/// publishes (`None`, said on stderr, when its ports cannot be opened now).
fn open_latch(prefix: &str) -> Option<Arc<crate::launch::latch::LatchService>> {
    match crate::launch::latch::LatchService::start(prefix, "dexctl_web_latch") {
        Ok(l) => Some(Arc::new(l)),
        Err(e) => {
            eprintln!(
                "dexctl web: the e-stop latch could not be opened ahead ({e:#}); the button opens it when pressed"
            );
            None
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_printed_address_carries_the_token_and_names_the_host() {
        let lo: SocketAddr = "127.0.0.1:8080".parse().unwrap();
        assert_eq!(url(lo, "/", None), "http://127.0.0.1:8080/");
        assert_eq!(url(lo, "/touch", None), "http://127.0.0.1:8080/touch");
        let any: SocketAddr = "0.0.0.0:9000".parse().unwrap();
        assert_eq!(
            url(any, "/touch", Some("abcdefgh")),
            "http://THIS-MACHINE:9000/touch?token=abcdefgh"
        );
    }

    #[test]
    fn bad_arguments_are_refused_naming_the_option() {
        let args = |bind: &str, tuio: Option<&str>| WebArgs {
            bind: bind.into(),
            token: None,
            token_file: None,
            tuio: tuio.map(Into::into),
            config: None,
            name: state::WEB.into(),
            stall_timeout_s: DEFAULT_STALL_TIMEOUT_S,
        };
        let e = args("localhost", None).resolve().unwrap_err().to_string();
        assert!(e.starts_with("--bind \"localhost\""), "{e}");
        let e = args("127.0.0.1:1", Some("nowhere"))
            .resolve()
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("--tuio \"nowhere\""), "{e}");
        let ok = args("127.0.0.1:1", Some("127.0.0.1:4444"))
            .resolve()
            .unwrap();
        assert_eq!(ok.tuio.port(), 4444);
        assert!(ok.token.is_none());
    }
}

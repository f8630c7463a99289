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
//! - [`access`]: the access token on every bind, checked on every request
//!   and socket;
//! - [`assets`]: the pages (plain JS, canvas), compiled in.
//!
//! In a set (`dexctl up --web`) it is a process like the others: started
//! last, watched by its heartbeat (`web`), restarted when it dies. `dexctl
//! up` generates its token (or takes `--web-token` / `--web-token-file`),
//! prints the addresses with it, and writes it into the run directory
//! (`web-token`, mode 0600); the server is started with `--token-file` on
//! that file — a path on its command line, never the token, which other
//! users could read in /proc — so a restarted server keeps it.

pub mod access;
pub mod assets;
pub mod server;
pub mod state;
pub mod timeline;

use std::io::IsTerminal;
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
    /// Address to serve on (IP:PORT). Every address needs the access token
    /// (`--token`, `--token-file`, or one is generated and printed).
    #[arg(long, default_value = DEFAULT_BIND)]
    pub bind: String,
    /// The access token (8-128 of A-Z a-z 0-9 - _ .). A command line is
    /// readable by every user in /proc: prefer DEX_WEB_TOKEN or --token-file.
    #[arg(long, env = "DEX_WEB_TOKEN", hide_env_values = true)]
    pub token: Option<String>,
    /// Read the token from this file's first line (refused when group or
    /// others may read or write it: chmod 600); it wins over `--token` and
    /// DEX_WEB_TOKEN (a set's server gets its token this way whatever the
    /// environment holds).
    #[arg(long, value_name = "FILE")]
    pub token_file: Option<PathBuf>,
    /// Print the touch page's address as a QR code (for a tablet's camera)
    /// also when stdout is not a terminal (on a terminal it always is).
    #[arg(long)]
    pub qr: bool,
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
    #[arg(long, value_name = "SECS", env = "DEX_WEB_STALL_TIMEOUT_S", default_value_t = DEFAULT_STALL_TIMEOUT_S, value_parser = stall_timeout)]
    pub stall_timeout_s: f64,
}

/// The default `--stall-timeout-s`.
pub const DEFAULT_STALL_TIMEOUT_S: f64 = 15.0;
/// What `--stall-timeout-s` accepts.
const STALL_TIMEOUT: dex_runtime::duration::Spec =
    dex_runtime::duration::Spec::SECONDS.at_most_s(3600.0);

fn stall_timeout(text: &str) -> Result<f64, dex_runtime::duration::DurationError> {
    STALL_TIMEOUT.parse(text).map(|d| d.as_secs_f64())
}

/// What a server needs, resolved and checked.
#[derive(Debug, Clone)]
pub struct WebOptions {
    pub bind: SocketAddr,
    /// The access token every request must carry.
    pub token: String,
    /// Whether the printed addresses show the token: it was generated here
    /// (nobody knows it otherwise) or stdout is a terminal; a given one is
    /// kept out of logs.
    pub show_token: bool,
    /// Whether to print the QR code even when stdout is not a terminal.
    pub qr: bool,
    pub tuio: SocketAddr,
    /// The heartbeat's process name.
    pub name: String,
    /// How long one document may wait to be sent before the connection is
    /// closed.
    pub stall_timeout: Duration,
}

impl WebArgs {
    /// Checks the arguments: the bind address, the token (read, given or
    /// generated), the TUIO target.
    pub fn resolve(&self) -> anyhow::Result<WebOptions> {
        let bind = access::parse_bind(&self.bind)?;
        let given = match &self.token_file {
            Some(f) => Some(access::read_token_file(f)?),
            None => self.token.clone(),
        };
        let (token, generated) = access::token_for(given.as_deref())?;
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
        let stall = STALL_TIMEOUT
            .check(self.stall_timeout_s)
            .map_err(|e| anyhow::anyhow!("--stall-timeout-s: {e}"))?;
        Ok(WebOptions {
            bind,
            token,
            show_token: generated || std::io::stdout().is_terminal(),
            qr: self.qr,
            tuio,
            name: self.name.clone(),
            stall_timeout: stall,
        })
    }
}

/// What stands for the token in a printed address that must not show it.
pub const TOKEN_HIDDEN: &str = "(the token)";

/// The address a browser opens for page `path` (`/`, `/touch`) of a server
/// on `bind` with `token`; `host` names the machine when `bind` is every
/// interface (`THIS-MACHINE` when not known).
pub fn url(bind: SocketAddr, path: &str, token: &str, host: Option<&str>) -> String {
    let host = if bind.ip().is_unspecified() {
        host.unwrap_or("THIS-MACHINE").to_string()
    } else if bind.is_ipv6() {
        format!("[{}]", bind.ip())
    } else {
        bind.ip().to_string()
    };
    format!("http://{host}:{}{path}?token={token}", bind.port())
}

/// This machine's name as a tablet on its network would reach it: the
/// first address of an interface that is up and not loopback (IPv4 first),
/// else none.
pub fn machine_address() -> Option<String> {
    let mut v4 = None;
    let mut v6 = None;
    // SAFETY: getifaddrs fills a list this function frees with freeifaddrs
    // before returning; every node and its address are read only while the
    // list lives, each address by the size its family gives.
    unsafe {
        let mut list: *mut libc::ifaddrs = std::ptr::null_mut();
        if libc::getifaddrs(&raw mut list) != 0 {
            return None;
        }
        let mut at = list;
        while !at.is_null() {
            let ifa = &*at;
            at = ifa.ifa_next;
            let up = ifa.ifa_flags & (libc::IFF_UP as u32) != 0;
            let lo = ifa.ifa_flags & (libc::IFF_LOOPBACK as u32) != 0;
            if ifa.ifa_addr.is_null() || !up || lo {
                continue;
            }
            match i32::from((*ifa.ifa_addr).sa_family) {
                libc::AF_INET if v4.is_none() => {
                    let sa = &*ifa.ifa_addr.cast::<libc::sockaddr_in>();
                    v4 = Some(
                        std::net::Ipv4Addr::from(u32::from_be(sa.sin_addr.s_addr)).to_string(),
                    );
                }
                libc::AF_INET6 if v6.is_none() => {
                    let sa = &*ifa.ifa_addr.cast::<libc::sockaddr_in6>();
                    let ip = std::net::Ipv6Addr::from(sa.sin6_addr.s6_addr);
                    if !ip.is_unicast_link_local() {
                        v6 = Some(format!("[{ip}]"));
                    }
                }
                _ => {}
            }
        }
        libc::freeifaddrs(list);
    }
    v4.or(v6)
}

/// `text` as a QR code for a terminal: two rows of modules per line (the
/// unicode half blocks), light modules drawn, for a dark background, with
/// the quiet zone.
pub fn qr_text(text: &str) -> anyhow::Result<String> {
    use qrcode::render::unicode::Dense1x2;
    let code = qrcode::QrCode::new(text.as_bytes())
        .with_context(|| format!("make a QR code of {text:?}"))?;
    Ok(code
        .render::<Dense1x2>()
        .dark_color(Dense1x2::Light)
        .light_color(Dense1x2::Dark)
        .quiet_zone(true)
        .build())
}

/// Prints the addresses to open (`who` says who prints them: `dexctl web`,
/// `dexctl: web front end`), with the token when `show_token`, and the
/// touch page's as a QR code when stdout is a terminal or `qr`.
pub fn print_addresses(
    who: &str,
    bind: SocketAddr,
    token: &str,
    show_token: bool,
    qr: bool,
    tail: &str,
) {
    let shown = if show_token { token } else { TOKEN_HIDDEN };
    let host = bind.ip().is_unspecified().then(machine_address).flatten();
    println!(
        "{who}: console {} · touch page {}{tail}",
        url(bind, "/", shown, host.as_deref()),
        url(bind, "/touch", shown, host.as_deref()),
    );
    if qr || std::io::stdout().is_terminal() {
        match qr_text(&url(bind, "/touch", token, host.as_deref())) {
            Ok(code) => println!("{who}: the touch page, for a tablet's camera:\n{code}"),
            Err(e) => eprintln!("{who}: no QR code: {e:#}"),
        }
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
    print_addresses(
        "dexctl web",
        bind,
        &opts.token,
        opts.show_token,
        opts.qr,
        &format!(" · touch input to TUIO {}", opts.tuio),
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
        assert_eq!(
            url(lo, "/", "abcdefgh", None),
            "http://127.0.0.1:8080/?token=abcdefgh"
        );
        let any: SocketAddr = "0.0.0.0:9000".parse().unwrap();
        assert_eq!(
            url(any, "/touch", "abcdefgh", None),
            "http://THIS-MACHINE:9000/touch?token=abcdefgh"
        );
        assert_eq!(
            url(any, "/touch", "abcdefgh", Some("192.0.2.7")),
            "http://192.0.2.7:9000/touch?token=abcdefgh"
        );
        let v6: SocketAddr = "[::1]:80".parse().unwrap();
        assert_eq!(
            url(v6, "/", "abcdefgh", None),
            "http://[::1]:80/?token=abcdefgh"
        );
    }

    #[test]
    fn the_qr_code_is_blocks_with_a_quiet_zone() {
        let code =
            qr_text("http://192.0.2.7:8080/touch?token=0123456789abcdef0123456789abcdef").unwrap();
        let lines: Vec<&str> = code.lines().collect();
        // Version 4 or so: dozens of modules, two per line, plus the zone.
        assert!(lines.len() > 15, "{code}");
        let width = lines[0].chars().count();
        assert!(lines.iter().all(|l| l.chars().count() == width), "{code}");
        assert!(
            code.chars()
                .all(|c| matches!(c, ' ' | '▀' | '▄' | '█' | '\n')),
            "{code}"
        );
        // The quiet zone is light: drawn as full blocks on the first line.
        assert!(lines[0].chars().all(|c| c == '█'), "{}", lines[0]);
    }

    #[test]
    fn bad_arguments_are_refused_naming_the_option() {
        let args = |bind: &str, tuio: Option<&str>| WebArgs {
            bind: bind.into(),
            token: None,
            token_file: None,
            qr: false,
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
        // Loopback too gets a token, generated (and so shown).
        assert_eq!(ok.token.len(), access::GENERATED_TOKEN_HEX);
        assert!(ok.show_token);
    }
}

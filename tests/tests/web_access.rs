//! Who may use `dexctl web`: bound to a non-loopback address it refuses
//! every request and WebSocket without the token (so nothing can latch,
//! clear or touch), takes the token as a query parameter, a bearer header
//! or the cookie it sets, and a generated token is printed; without a token
//! (loopback) it refuses other sites' pages and other host names; a bad
//! bind address is refused naming it.

use std::net::SocketAddr;
use std::time::Duration;

use dex_runtime::ipc::Ipc;
use dex_tests::web::{http, next_document, ws_connect};
use dex_tests::{PrefixGuard, Proc, free_tcp_port, unique_prefix, wait_until};
use shm_layout::health::EStop;
use shm_layout::services;

/// Waits until the server answers HTTP at all.
fn serving(addr: SocketAddr) -> bool {
    wait_until(Duration::from_secs(20), || {
        http(addr, "GET", "/api/meta", None, &[]).is_ok()
    })
}

#[test]
fn off_loopback_every_request_and_socket_needs_the_token() {
    let prefix = unique_prefix("webtok");
    let _guard = PrefixGuard(prefix.clone());
    let dir = tempfile::tempdir().expect("tmp");
    let port = free_tcp_port();
    let token = "lab-tablet-0123";
    let web = Proc::spawn(
        "dexctl",
        &[
            "web",
            "--bind",
            &format!("0.0.0.0:{port}"),
            "--token",
            token,
        ],
        &prefix,
        dir.path(),
    );
    let addr: SocketAddr = format!("127.0.0.1:{port}").parse().expect("addr");
    assert!(serving(addr), "dexctl web did not serve\n{}", web.stderr());
    let ipc = Ipc::open("web_access_test", &prefix).expect("ipc");
    let estop = ipc
        .subscriber::<EStop>(&services::SYSTEM_ESTOP)
        .expect("system/estop");

    // Without the token: every page, asset, API call and the socket.
    for (method, path) in [
        ("GET", "/"),
        ("GET", "/touch"),
        ("GET", "/assets/touch.js"),
        ("GET", "/api/state"),
        ("POST", "/api/estop"),
        ("POST", "/api/estop/clear"),
    ] {
        let r = http(addr, method, path, None, &[]).expect("request");
        assert_eq!(r.status, 401, "{method} {path} without token: {r:?}");
        let wrong = http(
            addr,
            method,
            &format!("{path}?token=lab-tablet-0124"),
            None,
            &[],
        )
        .expect("request");
        assert_eq!(wrong.status, 401, "{method} {path} with a wrong token");
    }
    let refused = ws_connect(addr, "/ws", &[]).map(|_| ()).unwrap_err();
    assert_eq!(refused, "HTTP 401", "the socket without token");
    let refused = ws_connect(addr, "/ws", &[("Cookie", "dex_token=nope-nope-nope")])
        .map(|_| ())
        .unwrap_err();
    assert_eq!(refused, "HTTP 401", "the socket with a wrong cookie");
    // Nothing was latched by the refused posts.
    std::thread::sleep(Duration::from_millis(300));
    assert!(
        estop.receive().expect("receive").is_none(),
        "a refused request changed system/estop"
    );
    assert!(
        dex_runtime::rundir::load_latch(&prefix).is_none_or(|l| !l.latched),
        "a refused request persisted a latch"
    );

    // With it: the query parameter (which sets the cookie), the header, the cookie.
    let page = http(addr, "GET", &format!("/?token={token}"), None, &[]).expect("request");
    assert_eq!(page.status, 200);
    assert!(page.body.contains("E-STOP"), "the console: {}", page.body);
    assert!(
        page.headers.contains(&format!(
            "set-cookie: dex_token={token}; Path=/; HttpOnly; SameSite=Strict"
        )),
        "{}",
        page.headers
    );
    let bearer = format!("Bearer {token}");
    let state = http(
        addr,
        "GET",
        "/api/state",
        None,
        &[("Authorization", &bearer)],
    )
    .expect("get");
    assert_eq!(state.status, 200);
    assert!(state.body.contains("\"type\":\"state\""), "{}", state.body);
    let cookie = format!("dex_token={token}");
    let mut ws = ws_connect(addr, "/ws", &[("Cookie", &cookie)]).expect("socket with the cookie");
    if let tungstenite::stream::MaybeTlsStream::Plain(s) = ws.get_ref() {
        s.set_read_timeout(Some(Duration::from_secs(5)))
            .expect("timeout");
    }
    let doc = next_document(&mut ws).expect("a state document");
    assert_eq!(doc["type"], "state");
    let latched = http(
        addr,
        "POST",
        "/api/estop",
        None,
        &[("Authorization", &bearer)],
    )
    .expect("post");
    assert_eq!(latched.status, 200, "{latched:?}");
    // No device runs here to relay it: the latch is the persisted one, as
    // `dexctl stop` leaves it.
    let latch = dex_runtime::rundir::load_latch(&prefix).expect("a persisted latch");
    assert!(latch.latched, "{latch:?}");
    assert_eq!(latch.origin, "dexctl web");
    // Another site's page is refused even with the token.
    let r = http(
        addr,
        "POST",
        "/api/estop/clear",
        None,
        &[
            ("Authorization", &bearer),
            ("Origin", "http://evil.example"),
        ],
    )
    .expect("post");
    assert_eq!(r.status, 403, "{r:?}");
    drop(ws);
    web.signal(nix::sys::signal::Signal::SIGTERM);
}

#[test]
fn a_generated_token_is_printed_and_loopback_refuses_other_hosts_and_origins() {
    let prefix = unique_prefix("webgen");
    let _guard = PrefixGuard(prefix.clone());
    let dir = tempfile::tempdir().expect("tmp");
    let port = free_tcp_port();
    let mut web = Proc::spawn(
        "dexctl",
        &["web", "--bind", &format!("0.0.0.0:{port}")],
        &prefix,
        dir.path(),
    );
    let addr: SocketAddr = format!("127.0.0.1:{port}").parse().expect("addr");
    let mut token = None;
    assert!(
        wait_until(Duration::from_secs(20), || {
            token = web.stdout().lines().find_map(|l| {
                l.split("access token: ")
                    .nth(1)
                    .map(|t| t.trim().to_string())
            });
            token.is_some()
        }),
        "no token printed: {}\n{}",
        web.stdout(),
        web.stderr()
    );
    let token = token.expect("token");
    assert_eq!(token.len(), 32, "{token}");
    assert!(serving(addr));
    assert_eq!(http(addr, "GET", "/", None, &[]).expect("get").status, 401);
    let ok = http(addr, "GET", &format!("/touch?token={token}"), None, &[]).expect("get");
    assert_eq!(ok.status, 200);
    assert!(ok.body.contains("touch-action") || ok.body.contains("surface"));
    web.signal(nix::sys::signal::Signal::SIGTERM);
    assert!(
        web.wait_exit(Duration::from_secs(10)).is_some(),
        "web did not stop on SIGTERM"
    );

    // Loopback, no token: this machine's names pass, others do not.
    let port = free_tcp_port();
    let lo = Proc::spawn(
        "dexctl",
        &["web", "--bind", &format!("127.0.0.1:{port}")],
        &prefix,
        dir.path(),
    );
    let addr: SocketAddr = format!("127.0.0.1:{port}").parse().expect("addr");
    assert!(serving(addr), "{}", lo.stderr());
    assert_eq!(http(addr, "GET", "/", None, &[]).expect("get").status, 200);
    let local = format!("localhost:{port}");
    assert_eq!(
        http(addr, "GET", "/", Some(&local), &[])
            .expect("get")
            .status,
        200
    );
    let rebound = http(addr, "GET", "/api/state", Some("attacker.example"), &[]).expect("get");
    assert_eq!(rebound.status, 403, "DNS rebinding: {rebound:?}");
    let cross = ws_connect(addr, "/ws", &[("Origin", "http://evil.example")])
        .map(|_| ())
        .unwrap_err();
    assert_eq!(cross, "HTTP 403", "another site's socket");
    drop(lo);

    // A bad bind address is refused, naming it and the form.
    let (status, _, stderr) = dex_tests::run("dexctl", &["web", "--bind", "localhost"], &prefix);
    assert!(!status.success());
    assert!(
        stderr.contains("--bind \"localhost\": expected IP:PORT"),
        "{stderr}"
    );
    let (status, _, stderr) = dex_tests::run(
        "dexctl",
        &["web", "--bind", "127.0.0.1:1", "--token", "x"],
        &prefix,
    );
    assert!(!status.success());
    assert!(
        stderr.contains("--token: a token must be 8 to 128"),
        "{stderr}"
    );
}

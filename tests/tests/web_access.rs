//! Who may use `dexctl web`: on every address, loopback included, it
//! refuses every page, API call and WebSocket without the token (so nothing
//! can latch, clear or touch), takes the token as a query parameter, a
//! bearer header or the cookie it sets (HttpOnly, SameSite=Strict, one per
//! port), prints a generated token in the addresses (and a QR code of the
//! touch page's when asked), refuses a token file others may read, refuses
//! other sites' pages, and clears the stop only with the console's
//! confirmation; a bad bind address is refused naming it.

use std::net::SocketAddr;
use std::time::Duration;

use dex_runtime::ipc::Ipc;
use dex_tests::web::{http, http_body, next_document, printed_token, ws_connect};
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
    let refused = ws_connect(addr, "/ws", &[("Cookie", "dex_token=lab-tablet-0123")])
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
            "set-cookie: dex_token_{port}={token}; Path=/; HttpOnly; SameSite=Strict"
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
    let cookie = format!("dex_token_{port}={token}");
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

/// Waits for the token `dexctl web` prints in its addresses.
fn token_printed(web: &Proc) -> String {
    let mut token = None;
    assert!(
        wait_until(Duration::from_secs(20), || {
            token = printed_token(&web.stdout());
            token.is_some()
        }),
        "no address with a token printed: {}\n{}",
        web.stdout(),
        web.stderr()
    );
    token.expect("token")
}

#[test]
fn on_loopback_too_every_page_api_call_and_socket_needs_the_token() {
    let prefix = unique_prefix("weblo");
    let _guard = PrefixGuard(prefix.clone());
    let dir = tempfile::tempdir().expect("tmp");
    let port = free_tcp_port();
    let web = Proc::spawn(
        "dexctl",
        &["web", "--bind", &format!("127.0.0.1:{port}"), "--qr"],
        &prefix,
        dir.path(),
    );
    let addr: SocketAddr = format!("127.0.0.1:{port}").parse().expect("addr");
    let token = token_printed(&web);
    assert_eq!(token.len(), 32, "a generated token: {token}");
    assert!(serving(addr), "{}", web.stderr());
    // Asked for (--qr; stdout is a file here), the touch page's address as
    // a QR code of half blocks.
    let out = web.stdout();
    assert!(
        out.contains("the touch page, for a tablet's camera:")
            && out
                .lines()
                .filter(|l| l.contains('▀') || l.contains('▄'))
                .count()
                > 10,
        "no QR code printed:\n{out}"
    );
    let ipc = Ipc::open("web_access_lo", &prefix).expect("ipc");
    let estop = ipc
        .subscriber::<EStop>(&services::SYSTEM_ESTOP)
        .expect("system/estop");
    let local = format!("localhost:{port}");
    for (method, path) in [
        ("GET", "/"),
        ("GET", "/touch"),
        ("GET", "/assets/console.js"),
        ("GET", "/api/state"),
        ("GET", "/api/meta"),
        ("POST", "/api/estop"),
        ("POST", "/api/estop/clear"),
    ] {
        for host in [None, Some(local.as_str())] {
            let r = http(addr, method, path, host, &[]).expect("request");
            assert_eq!(
                r.status, 401,
                "{method} {path} (Host {host:?}) without the token: {r:?}"
            );
            assert!(r.body.contains("access token"), "{r:?}");
        }
    }
    let body = r#"{"confirm": true}"#;
    let r = http_body(addr, "POST", "/api/estop/clear", None, &[], body).expect("post");
    assert_eq!(r.status, 401, "a confirmed clear without the token: {r:?}");
    let refused = ws_connect(addr, "/ws", &[]).map(|_| ()).unwrap_err();
    assert_eq!(refused, "HTTP 401", "the socket without the token");
    std::thread::sleep(Duration::from_millis(300));
    assert!(
        estop.receive().expect("receive").is_none(),
        "a refused request changed system/estop"
    );

    // The page opened with ?token= gets the cookie; with it alone the other
    // page (a link), the API and the socket pass.
    let page = http(addr, "GET", &format!("/?token={token}"), None, &[]).expect("get");
    assert_eq!(page.status, 200);
    let set_cookie = page
        .headers
        .lines()
        .find(|l| l.to_ascii_lowercase().starts_with("set-cookie:"))
        .unwrap_or_else(|| panic!("no cookie set: {}", page.headers));
    assert_eq!(
        set_cookie,
        format!("set-cookie: dex_token_{port}={token}; Path=/; HttpOnly; SameSite=Strict")
    );
    let cookie = format!("dex_token_{port}={token}");
    let touch = http(addr, "GET", "/touch", None, &[("Cookie", &cookie)]).expect("get");
    assert_eq!(
        touch.status, 200,
        "the link to the touch page with the cookie"
    );
    assert!(
        touch.body.contains("E-STOP"),
        "the touch page has its stop button"
    );
    let state = http(addr, "GET", "/api/state", None, &[("Cookie", &cookie)]).expect("get");
    assert_eq!(state.status, 200);
    let mut ws =
        ws_connect(addr, "/ws", &[("Cookie", &cookie)]).expect("the socket with the cookie");
    if let tungstenite::stream::MaybeTlsStream::Plain(s) = ws.get_ref() {
        s.set_read_timeout(Some(Duration::from_secs(5)))
            .expect("timeout");
    }
    let doc = next_document(&mut ws).expect("a state document");
    // No set runs under this prefix: the stop is unknown, not clear.
    assert_eq!(doc["estop"], serde_json::Value::Null, "{doc}");
    assert_eq!(doc["set"]["up"], false, "{doc}");
    // Another site's page is refused, token or not.
    let cross = ws_connect(
        addr,
        &format!("/ws?token={token}"),
        &[("Origin", "http://evil.example")],
    )
    .map(|_| ())
    .unwrap_err();
    assert_eq!(cross, "HTTP 403", "another site's socket");
    drop(ws);
    web.signal(nix::sys::signal::Signal::SIGTERM);

    // Without --qr and not on a terminal: no QR code in the log.
    let port = free_tcp_port();
    let quiet = Proc::spawn(
        "dexctl",
        &["web", "--bind", &format!("127.0.0.1:{port}")],
        &prefix,
        dir.path(),
    );
    token_printed(&quiet);
    assert!(
        !quiet.stdout().contains('▀'),
        "a QR code went into a file: {}",
        quiet.stdout()
    );
}

#[test]
fn a_clear_without_the_consoles_confirmation_is_refused_and_the_latch_stays() {
    let prefix = unique_prefix("webclr");
    let _guard = PrefixGuard(prefix.clone());
    let dir = tempfile::tempdir().expect("tmp");
    let port = free_tcp_port();
    let token = "clear-test-token-1";
    let web = Proc::spawn(
        "dexctl",
        &[
            "web",
            "--bind",
            &format!("127.0.0.1:{port}"),
            "--token",
            token,
        ],
        &prefix,
        dir.path(),
    );
    let addr: SocketAddr = format!("127.0.0.1:{port}").parse().expect("addr");
    assert!(serving(addr), "{}", web.stderr());
    // A given token is kept out of what the server prints (a log).
    assert!(
        !web.stdout().contains(token) && web.stdout().contains("?token=(the token)"),
        "{}",
        web.stdout()
    );
    let bearer = format!("Bearer {token}");
    let auth = [("Authorization", bearer.as_str())];
    let latched = http(addr, "POST", "/api/estop", None, &auth).expect("post");
    assert_eq!(latched.status, 200, "{latched:?}");
    let latched_now = || dex_runtime::rundir::load_latch(&prefix).is_some_and(|l| l.latched);
    assert!(latched_now(), "the latch was not persisted");
    for body in ["", "{}", r#"{"confirm": false}"#, "confirm"] {
        let r = http_body(addr, "POST", "/api/estop/clear", None, &auth, body).expect("post");
        assert_eq!(r.status, 400, "a clear with body {body:?}: {r:?}");
        let v: serde_json::Value = serde_json::from_str(&r.body).expect("a JSON error");
        assert_eq!(v["ok"], false);
        let e = v["error"].as_str().unwrap_or("");
        assert!(
            e.starts_with("refused: ") && e.contains(r#"{"confirm": true}"#),
            "the error does not say what is missing: {e}"
        );
        assert!(
            latched_now(),
            "a clear with body {body:?} cleared the latch"
        );
    }
    let cleared = http_body(
        addr,
        "POST",
        "/api/estop/clear",
        None,
        &auth,
        r#"{"confirm": true}"#,
    )
    .expect("post");
    assert_eq!(cleared.status, 200, "{cleared:?}");
    assert!(
        !latched_now(),
        "the confirmed clear did not clear the latch"
    );
    web.signal(nix::sys::signal::Signal::SIGTERM);
}

#[test]
fn a_token_file_that_others_can_read_is_refused_naming_it_and_its_mode() {
    use std::os::unix::fs::PermissionsExt;
    let prefix = unique_prefix("webtf");
    let _guard = PrefixGuard(prefix.clone());
    let dir = tempfile::tempdir().expect("tmp");
    let file = dir.path().join("token");
    std::fs::write(&file, "lab-fixed-token-7\n").expect("write");
    std::fs::set_permissions(&file, std::fs::Permissions::from_mode(0o644)).expect("chmod");
    let f = file.display().to_string();
    // Each must end at once with the error (a server that took the file
    // would serve: it is stopped after 20 s and the test fails).
    let refused = |args: &[&str]| {
        let mut p = Proc::spawn("dexctl", args, &prefix, dir.path());
        let status = p.wait_exit(Duration::from_secs(20));
        assert!(
            status.is_some_and(|s| !s.success()),
            "dexctl {args:?} took a token file of mode 0644: {status:?}\n{}",
            p.stdout()
        );
        p.stderr()
    };
    let free = format!("127.0.0.1:{}", free_tcp_port());
    let stderr = refused(&["web", "--bind", &free, "--token-file", &f]);
    assert!(
        stderr.contains(&format!(
            "--token-file {f}: mode 0644 lets group or others read"
        )),
        "{stderr}"
    );
    let stderr = refused(&["up", "--web", &free, "--web-token-file", &f]);
    assert!(
        stderr.contains(&format!(
            "--web-token-file {f}: mode 0644 lets group or others read"
        )),
        "{stderr}"
    );
    // 0600: taken, and the server answers to that token.
    std::fs::set_permissions(&file, std::fs::Permissions::from_mode(0o600)).expect("chmod");
    let port = free_tcp_port();
    let web = Proc::spawn(
        "dexctl",
        &[
            "web",
            "--bind",
            &format!("127.0.0.1:{port}"),
            "--token-file",
            &f,
        ],
        &prefix,
        dir.path(),
    );
    let addr: SocketAddr = format!("127.0.0.1:{port}").parse().expect("addr");
    assert!(serving(addr), "{}", web.stderr());
    let ok = http(
        addr,
        "GET",
        "/api/meta",
        None,
        &[("Authorization", "Bearer lab-fixed-token-7")],
    )
    .expect("get");
    assert_eq!(ok.status, 200, "{ok:?}");
    web.signal(nix::sys::signal::Signal::SIGTERM);
}

#[test]
fn a_generated_token_is_printed_and_bad_arguments_are_refused() {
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
    let token = token_printed(&web);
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

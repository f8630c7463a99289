//! The pages never claim more than they know, and stop the set from
//! anywhere (Chromium headless against `dexctl up --web` on the emulated
//! set with the mapper, as in `web_browser.rs`):
//! - the console: opened with `?token=`, it keeps the token only as the
//!   HttpOnly, SameSite=Strict cookie (not in the address bar, not readable
//!   by the script); Esc latches the stop (judged on `system/estop`) and a
//!   page-wide banner says so; *clear…* asks in a dialog, and keeping the
//!   stop keeps it, confirming clears it; a page too busy to read its
//!   socket for 4 s while the stop is latched never shows the documents
//!   queued meanwhile as the present (the pill never says `clear` after);
//!   a second server that is killed
//!   shows `gone`; the set's own server killed, the page says it has no
//!   connection, the stop pill says `unknown` and every row is stale with
//!   its age growing; restarted by `dexctl up`, its row's restarts column
//!   says 1 as `dexctl up`'s note says `web×1`; and on a server that
//!   outlives the set, the stopped set's rows are `gone`, a banner says the
//!   set is gone and the pill says `unknown`, never `clear`;
//! - the touch page (on a second server, forwarding to the set's mapper):
//!   its server frozen (SIGSTOP: the socket stays open, no document comes),
//!   the page says it is not connected instead of the last hold and finger
//!   names; thawed, it is connected again, and its E-STOP button, one tap,
//!   latches the stop (the hand holds: `hand/state.estop`).
//!
//! Without Chromium the tests print SKIPPED, unless
//! `DEX_REQUIRE_CHROMIUM=1` or `CI` makes that a failure.

use std::net::SocketAddr;
use std::time::Duration;

use dex_runtime::ipc::Ipc;
use dex_tests::cdp::{Browser, Page, browser_or_skip, screenshot_path};
use dex_tests::web::{WebSet, http};
use dex_tests::{Proc, free_tcp_port, wait_until};
use nix::sys::signal::Signal;
use serde_json::Value;
use shm_layout::hand::HandState;
use shm_layout::health::EStop;
use shm_layout::services;

fn text(b: &mut Browser, page: &Page, expr: &str) -> String {
    b.eval(page, expr)
        .ok()
        .and_then(|v| v.as_str().map(str::to_string))
        .unwrap_or_default()
}

/// The status table as the page shows it: (process, state, age text,
/// restarts text, note).
fn rows(b: &mut Browser, page: &Page) -> Vec<(String, String, String, String, String)> {
    let v = text(
        b,
        page,
        "JSON.stringify([...document.querySelectorAll('#status tbody tr')].map(tr => \
         [tr.dataset.process, tr.dataset.state, tr.cells[5].textContent, tr.cells[6].textContent, tr.cells[8].textContent]))",
    );
    serde_json::from_str(&v).unwrap_or_default()
}

fn row_state(process: &str) -> String {
    format!(
        "(document.querySelector('#status tbody tr[data-process=\"{process}\"]') || {{dataset: {{}}}}).dataset.state"
    )
}

/// The newest latch value on `system/estop` within `timeout`, once it is
/// `want`; its origin.
fn estop_becomes(
    sub: &iceoryx2::port::subscriber::Subscriber<dex_runtime::ipc::IpcService, EStop, ()>,
    want: bool,
    timeout: Duration,
) -> Option<String> {
    let mut seen = None;
    wait_until(timeout, || {
        while let Ok(Some(s)) = sub.receive() {
            if (s.latched == 1) == want {
                seen = Some(s.origin.as_str().to_string());
            }
        }
        seen.is_some()
    });
    seen
}

/// A `dexctl web` beside the set's own, named `name`, with `token`,
/// forwarding touches to the set's mapper.
fn second_server(set: &WebSet, name: &str, token: &str) -> (Proc, SocketAddr) {
    let addr: SocketAddr = format!("127.0.0.1:{}", free_tcp_port())
        .parse()
        .expect("addr");
    let web = Proc::spawn(
        "dexctl",
        &[
            "web",
            "--name",
            name,
            "--bind",
            &addr.to_string(),
            "--token",
            token,
            "--tuio",
            &set.tuio.to_string(),
        ],
        &set.prefix,
        set.dir(),
    );
    assert!(
        wait_until(Duration::from_secs(20), || http(
            addr,
            "GET",
            "/api/meta",
            None,
            &[]
        )
        .is_ok_and(|r| r.status == 401)),
        "dexctl web --name {name} did not serve: {}",
        web.stderr()
    );
    (web, addr)
}

/// The set's own server's pid, from `dexctl status --json`.
fn web_pid(set: &WebSet) -> i32 {
    let (_, out, _) = dex_tests::run("dexctl", &["status", "--json"], &set.prefix);
    let rows: Value = serde_json::from_str(&out).unwrap_or(Value::Null);
    rows.as_array()
        .into_iter()
        .flatten()
        .find(|r| r["process"] == "web")
        .and_then(|r| r["pid"].as_i64())
        .unwrap_or_else(|| panic!("no web row in dexctl status: {out}")) as i32
}

/// Starts recording in the page, every 50 ms, the values of `exprs` while
/// `when` is true (the test reads `window.__seen` afterwards: the moments
/// it looks for may be short, the server being restarted meanwhile).
fn record_while(b: &mut Browser, page: &Page, when: &str, exprs: &str) {
    b.eval(
        page,
        &format!(
            "window.__seen = []; setInterval(() => {{ if ({when}) window.__seen.push({exprs}); }}, 50); true"
        ),
    )
    .expect("install the recorder");
}

fn seen(b: &mut Browser, page: &Page) -> Vec<Value> {
    let v = text(b, page, "JSON.stringify(window.__seen)");
    serde_json::from_str(&v).unwrap_or_default()
}

#[test]
fn the_console_latches_by_key_clears_only_when_confirmed_and_says_what_is_gone() {
    let Some(mut b) = browser_or_skip() else {
        return;
    };
    let set = WebSet::up("webtruth", "models/worlds/default.toml", &[]);
    let ipc = Ipc::open("web_truth_test", &set.prefix).expect("ipc");
    let estop = ipc
        .subscriber::<EStop>(&services::SYSTEM_ESTOP)
        .expect("system/estop");
    let (mut web3, _) = second_server(&set, "web3", "third-server-token");
    let (_web2, addr2) = second_server(&set, "web2", "second-server-token");

    let console = b.open(&set.url("/"), 1400, 1000, false).expect("open");
    assert!(
        b.wait_for(
            &console,
            &format!(
                "{} === 'healthy' && document.getElementById('estopstate').textContent === 'e-stop clear'",
                row_state("web3")
            ),
            Duration::from_secs(20)
        ),
        "the console did not show the set with web3 and the stop clear: {:?}",
        rows(&mut b, &console)
    );
    // The token went from the address bar into an HttpOnly, SameSite=Strict
    // cookie of this port; the script cannot read it; the socket works.
    assert_eq!(text(&mut b, &console, "location.search"), "");
    assert!(!text(&mut b, &console, "document.cookie").contains(&set.token));
    let cookies = b
        .cookies(&console, &format!("http://{}/", set.web))
        .expect("cookies");
    let ours = cookies
        .iter()
        .find(|c| c["name"] == format!("dex_token_{}", set.web.port()))
        .unwrap_or_else(|| panic!("no token cookie: {cookies:?}"));
    assert_eq!(ours["value"], set.token.as_str());
    assert_eq!(ours["httpOnly"], true, "{ours}");
    assert_eq!(ours["sameSite"], "Strict", "{ours}");

    // Esc latches.
    while let Ok(Some(_)) = estop.receive() {}
    b.key(&console, "Escape", 27).expect("Esc");
    let origin = estop_becomes(&estop, true, Duration::from_secs(10));
    assert_eq!(origin.as_deref(), Some("dexctl web"), "Esc did not latch");
    assert!(
        b.wait_for(
            &console,
            "document.getElementById('estopstate').textContent === 'E-STOP LATCHED' \
             && !document.getElementById('banner-estop').hidden \
             && document.getElementById('banner-estop').textContent.startsWith('EMERGENCY STOP LATCHED')",
            Duration::from_secs(10)
        ),
        "no latched pill and banner: pill {:?}, banners shown {:?}, {:?}; the server says {:?}, on a socket {:?}",
        text(&mut b, &console, "document.getElementById('estopstate').textContent"),
        text(
            &mut b,
            &console,
            "[...document.querySelectorAll('.banner')].filter(e => !e.hidden).map(e => e.textContent).join(' | ')"
        ),
        rows(&mut b, &console),
        text(
            &mut b,
            &console,
            "fetch('/api/state').then(r => r.json()).then(d => JSON.stringify({estop: d.estop, set: d.set}))"
        ),
        text(
            &mut b,
            &console,
            "new Promise(r => { const w = new WebSocket('ws://' + location.host + '/ws'); \
             w.onmessage = e => { const d = JSON.parse(e.data); w.close(); \
             r(JSON.stringify({estop: d.estop, set: d.set, rows: d.health.map(h => [h.process, h.estop, h.state])})); }; })"
        ),
    );

    // clear… asks; keeping it keeps the latch.
    let click = |b: &mut Browser, sel: &str| {
        let (x, y) = b.centre_of(&console, sel).expect(sel);
        b.click(&console, x, y).expect("click");
    };
    click(&mut b, "#clear");
    assert!(
        b.wait_for(
            &console,
            "document.getElementById('cleardlg').open",
            Duration::from_secs(5)
        ),
        "clear… did not ask"
    );
    click(&mut b, "#clear-cancel");
    assert!(b.wait_for(
        &console,
        "!document.getElementById('cleardlg').open",
        Duration::from_secs(5)
    ));
    std::thread::sleep(Duration::from_millis(700));
    assert_eq!(
        estop_becomes(&estop, false, Duration::from_millis(10)),
        None,
        "keeping the stop cleared it"
    );
    // (Waited for: on a loaded machine the page may be behind for a moment,
    // and then says `unknown`, not `clear`.)
    assert!(
        b.wait_for(
            &console,
            "document.getElementById('estopstate').textContent === 'E-STOP LATCHED'",
            Duration::from_secs(10)
        ),
        "after keeping the stop the pill says {:?}",
        text(
            &mut b,
            &console,
            "document.getElementById('estopstate').textContent"
        )
    );
    // Confirmed, it clears.
    click(&mut b, "#clear");
    assert!(b.wait_for(
        &console,
        "document.getElementById('cleardlg').open",
        Duration::from_secs(5)
    ));
    click(&mut b, "#clear-confirm");
    assert!(
        estop_becomes(&estop, false, Duration::from_secs(10)).is_some(),
        "the confirmed clear did not clear system/estop: {}",
        text(
            &mut b,
            &console,
            "document.getElementById('estopmsg').textContent"
        )
    );
    assert!(
        b.wait_for(
            &console,
            "document.getElementById('estopstate').textContent === 'e-stop clear' \
             && document.getElementById('banner-estop').hidden",
            Duration::from_secs(10)
        ),
        "the console still shows the latch: pill {:?}; the server says {:?}",
        text(
            &mut b,
            &console,
            "document.getElementById('estopstate').textContent"
        ),
        text(
            &mut b,
            &console,
            "fetch('/api/state').then(r => r.json()).then(d => JSON.stringify({estop: d.estop, set: d.set, \
             rows: d.health.map(h => [h.process, h.estop, h.state, h.heartbeat_age_ms])}))"
        ),
    );

    // A page too busy to read its socket for 4 s (a busy loop in its
    // script), while the stop is latched 1 s into it: the documents queued
    // meanwhile, from before the latch (at least 2 s late, the page's
    // limit, when it reads them), never pass for the present — no
    // write of the pill after the loop says the stop is clear.
    b.eval(
        &console,
        "window.__pill = []; new MutationObserver(() => window.__pill.push([performance.now(), \
         document.getElementById('estopstate').textContent])).observe(document.getElementById('estopstate'), \
         {childList: true, characterData: true, subtree: true}); true",
    )
    .expect("observe the pill");
    let latcher = {
        let (web, bearer) = (set.web, set.bearer());
        std::thread::spawn(move || {
            std::thread::sleep(Duration::from_secs(1));
            http(
                web,
                "POST",
                "/api/estop",
                None,
                &[("Authorization", &bearer)],
            )
            .map(|r| r.status)
        })
    };
    let loop_end = b
        .eval(
            &console,
            "(() => { const t = performance.now(); while (performance.now() - t < 4000) {} return performance.now(); })()",
        )
        .expect("the busy loop")
        .as_f64()
        .expect("its end");
    assert_eq!(latcher.join().expect("the latching thread").ok(), Some(200));
    assert!(
        b.wait_for(
            &console,
            "document.getElementById('estopstate').textContent === 'E-STOP LATCHED'",
            Duration::from_secs(10)
        ),
        "the busy page did not catch up with the latch"
    );
    let writes: Vec<(f64, String)> =
        serde_json::from_str(&text(&mut b, &console, "JSON.stringify(window.__pill)"))
            .unwrap_or_default();
    let after: Vec<&String> = writes
        .iter()
        .filter(|w| w.0 >= loop_end)
        .map(|w| &w.1)
        .collect();
    assert!(
        !after.is_empty() && after.iter().all(|p| p.as_str() != "e-stop clear"),
        "after the busy loop the pill said: {after:?}"
    );

    // A server that stopped for good is gone, not stale forever.
    web3.signal(Signal::SIGKILL);
    let _ = web3.wait_exit(Duration::from_secs(5));
    assert!(
        b.wait_for(
            &console,
            &format!("{} === 'gone'", row_state("web3")),
            Duration::from_secs(10)
        ),
        "web3 is not shown gone: {:?}",
        rows(&mut b, &console)
    );

    // The set's own server killed: no connection, stop unknown, every row
    // stale with its age growing; restarted, its restarts column agrees
    // with dexctl up's note.
    record_while(
        &mut b,
        &console,
        "!document.getElementById('banner-link').hidden",
        "{pill: document.getElementById('estopstate').textContent, \
          banner: document.getElementById('banner-link').textContent, \
          states: [...document.querySelectorAll('#status tbody tr')].map(tr => tr.dataset.state), \
          hand_age: parseInt(document.querySelector('#status tbody tr[data-process=\"hand_ctl\"]').cells[5].textContent)}",
    );
    let pid = web_pid(&set);
    let _ = nix::sys::signal::kill(nix::unistd::Pid::from_raw(pid), Signal::SIGKILL);
    assert!(
        b.wait_for(
            &console,
            &format!(
                "{} === 'healthy' && document.getElementById('banner-link').hidden \
                 && document.querySelector('#status tbody tr[data-process=\"web\"]').cells[6].textContent === '1'",
                row_state("web")
            ),
            Duration::from_secs(40)
        ),
        "the console did not come back with web restarted once: {:?}\n{}",
        rows(&mut b, &console),
        set.up.stderr()
    );
    let offline = seen(&mut b, &console);
    assert!(
        offline.len() >= 3,
        "the page never said it had no connection: {offline:?}"
    );
    for s in &offline {
        assert_eq!(s["pill"], "e-stop unknown", "{s}");
        assert!(
            s["banner"]
                .as_str()
                .is_some_and(|t| t.starts_with("No up-to-date state from the web server")),
            "{s}"
        );
        assert!(
            s["states"]
                .as_array()
                .is_some_and(|v| v.iter().all(|st| st == "stale" || st == "gone")),
            "a row did not show stale while disconnected: {s}"
        );
    }
    let (first, last) = (
        &offline[0]["hand_age"],
        &offline[offline.len() - 1]["hand_age"],
    );
    // The page redraws the ages every 250 ms while disconnected; dexctl up
    // restarts a dead server at once, so the window may be shorter than
    // that: growth is required where the page was offline long enough.
    if offline.len() >= 8 {
        assert!(
            last.as_i64() > first.as_i64(),
            "the ages did not grow while disconnected for {} ms: {first} -> {last}",
            offline.len() * 50
        );
    } else {
        eprintln!(
            "offline for ~{} ms only: too short to see the ages grow",
            offline.len() * 50
        );
    }
    let table = rows(&mut b, &console);
    let note = table
        .iter()
        .find(|r| r.0 == "dexctl")
        .map(|r| r.4.clone())
        .unwrap_or_default();
    assert!(
        note.contains("web×1"),
        "dexctl up's note: {note:?} ({table:?})"
    );
    for r in &table {
        let counted = note
            .split(' ')
            .find_map(|item| item.strip_prefix(&format!("{}×", r.0)))
            .unwrap_or("0");
        assert_eq!(
            r.3, counted,
            "restarts of {} disagree with the note {note:?}",
            r.0
        );
    }

    // On a server that outlives the set: the set stopped, its rows are
    // gone, a banner says so, the stop is unknown.
    let console2 = b
        .open(
            &format!("http://{addr2}/?token=second-server-token"),
            1400,
            1000,
            false,
        )
        .expect("open web2's console");
    assert!(
        b.wait_for(
            &console2,
            &format!("{} === 'healthy'", row_state("hand_ctl")),
            Duration::from_secs(20)
        ),
        "web2's console shows no set: {:?}",
        rows(&mut b, &console2)
    );
    set.up.signal(Signal::SIGINT);
    assert!(
        b.wait_for(
            &console2,
            &format!(
                "{} === 'gone' && {} === 'gone' && !document.getElementById('banner-set').hidden \
                 && document.getElementById('banner-set').textContent.startsWith('The set is gone') \
                 && document.getElementById('estopstate').textContent === 'e-stop unknown'",
                row_state("hand_ctl"),
                row_state("dexctl")
            ),
            Duration::from_secs(30)
        ),
        "web2's console does not say the set is gone: {:?} pill {:?} banner {:?}",
        rows(&mut b, &console2),
        text(&mut b, &console2, "document.getElementById('estopstate').textContent"),
        text(&mut b, &console2, "document.getElementById('banner-set').textContent"),
    );
    let shot = screenshot_path("web-console-set-gone.png", set.dir());
    b.screenshot(&console2, &shot, false).expect("screenshot");
}

#[test]
fn the_touch_pages_stop_button_latches_and_it_says_when_it_is_not_connected() {
    let Some(mut b) = browser_or_skip() else {
        return;
    };
    let set = WebSet::up("webtouchstop", "models/worlds/default.toml", &[]);
    let ipc = Ipc::open("web_touch_stop_test", &set.prefix).expect("ipc");
    let estop = ipc
        .subscriber::<EStop>(&services::SYSTEM_ESTOP)
        .expect("system/estop");
    let hand = ipc
        .subscriber::<HandState>(&services::HAND_STATE)
        .expect("hand/state");
    let (web2, addr2) = second_server(&set, "web2", "touch-server-token");
    let touch = b
        .open(
            &format!("http://{addr2}/touch?token=touch-server-token"),
            900,
            600,
            true,
        )
        .expect("open");
    assert!(
        b.wait_for(
            &touch,
            "document.getElementById('stopstate').textContent === 'stop clear' \
             && document.getElementById('offline').hidden",
            Duration::from_secs(20)
        ),
        "the touch page did not connect: {}",
        text(&mut b, &touch, "document.getElementById('hud').textContent")
    );
    // A finger down, named by the mapper; then the server freezes: the
    // page says it is not connected, and neither the mapper's hold line
    // nor the finger names stay.
    b.touch(&touch, "touchStart", &[(1, 549.0, 330.0)])
        .expect("thumb");
    assert!(
        b.wait_for(
            &touch,
            "document.getElementById('fingers').textContent === '1 touch: thumb'",
            Duration::from_secs(10)
        ),
        "the thumb was not registered: {}",
        text(
            &mut b,
            &touch,
            "document.getElementById('fingers').textContent"
        )
    );
    record_while(
        &mut b,
        &touch,
        "!document.getElementById('offline').hidden",
        "{hud: document.getElementById('hud').textContent, stop: document.getElementById('stopstate').textContent}",
    );
    web2.signal(Signal::SIGSTOP);
    assert!(
        wait_until(Duration::from_secs(10), || seen(&mut b, &touch).len() >= 10),
        "the touch page did not say it is not connected: {}",
        text(&mut b, &touch, "document.getElementById('hud').textContent")
    );
    let shot = screenshot_path("web-touch-offline.png", set.dir());
    b.screenshot(&touch, &shot, false).expect("screenshot");
    for s in seen(&mut b, &touch) {
        let hud = s["hud"].as_str().unwrap_or("");
        assert!(
            hud.contains("1 touch, unconfirmed: no connection")
                && hud.contains("not connected to the server"),
            "{s}"
        );
        assert!(
            !hud.contains("thumb") && !hud.contains("HOLD") && !hud.contains("moving"),
            "the mapper's last state is still shown: {s}"
        );
        assert_eq!(s["stop"], "stop unknown", "{s}");
    }
    // Thawed, its documents come again.
    web2.signal(Signal::SIGCONT);
    b.touch(&touch, "touchEnd", &[]).expect("lift");
    assert!(
        b.wait_for(
            &touch,
            "document.getElementById('stopstate').textContent === 'stop clear' \
             && document.getElementById('offline').hidden",
            Duration::from_secs(20)
        ),
        "the touch page did not come back: {}\n{}",
        text(&mut b, &touch, "document.getElementById('hud').textContent"),
        web2.stderr()
    );

    // One tap on E-STOP: latched, the hand holds.
    while let Ok(Some(_)) = estop.receive() {}
    let (x, y) = b.centre_of(&touch, "#estop").expect("the E-STOP button");
    b.touch(&touch, "touchStart", &[(7, x, y)]).expect("tap");
    b.touch(&touch, "touchEnd", &[]).expect("tap end");
    let origin = estop_becomes(&estop, true, Duration::from_secs(10));
    assert_eq!(
        origin.as_deref(),
        Some("dexctl web"),
        "the tap did not latch: {}",
        text(
            &mut b,
            &touch,
            "document.getElementById('estopmsg').textContent"
        )
    );
    let mut holds = false;
    assert!(
        wait_until(Duration::from_secs(5), || {
            while let Ok(Some(s)) = hand.receive() {
                holds = s.estop == 1;
            }
            holds
        }),
        "the hand does not hold after the tap"
    );
    assert!(b.wait_for(
        &touch,
        "document.getElementById('stopstate').textContent === 'STOP LATCHED'",
        Duration::from_secs(5)
    ));
}

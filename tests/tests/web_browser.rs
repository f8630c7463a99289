//! The pages in a real browser (Debian's Chromium, headless, driven over
//! the DevTools protocol) against `dexctl up --web` on the emulated set
//! with the teleoperation mapper:
//! - on the touch page, touches dispatched with `Input.dispatchTouchEvent`
//!   register thumb first, then index, and sliding them moves the emulated
//!   index finger (judged by `hand/state`, not by the page);
//! - the console shows the four tactile pads, and its E-STOP button,
//!   clicked with the mouse, latches the stop (judged on `system/estop`);
//! - the console shows the DIAL timeline of real `dexctl run`s: hidden
//!   before any run, the events of `curl_extend.dial` as bars going from
//!   running to ok while the cursor moves, then a failing `pick_and_place`
//!   (nothing to grasp in the default world) with `grasp` failed and
//!   highlighted, what follows skipped, and the run's error shown.
//!
//! Screenshots of both pages are saved (into `docs/img/` with
//! `DEX_UPDATE_SCREENSHOTS=1`; the console's with the failed run's
//! timeline on it). Without Chromium the test prints SKIPPED, unless
//! `DEX_REQUIRE_CHROMIUM=1` or `CI` makes that a failure.

use std::time::{Duration, Instant};

use dex_runtime::ipc::Ipc;
use dex_tests::cdp::{Browser, Page, browser_or_skip, screenshot_path};
use dex_tests::web::{WebSet, http};
use dex_tests::{Proc, project_path, wait_until};
use serde_json::Value;
use shm_layout::hand::HandState;
use shm_layout::health::EStop;
use shm_layout::services;

/// The touch page's size (a landscape tablet), CSS px.
const W: f64 = 900.0;
const H: f64 = 600.0;

/// Slides the touches `from` → `to` (normalized page coordinates) over
/// `secs`, one move per 20 ms.
fn slide(
    b: &mut Browser,
    page: &Page,
    from: &[(u32, f64, f64)],
    to: &[(u32, f64, f64)],
    secs: f64,
) {
    let steps = (secs / 0.02) as usize;
    let start = Instant::now();
    for k in 1..=steps {
        let s = k as f64 / steps as f64;
        let pts: Vec<(u32, f64, f64)> = from
            .iter()
            .zip(to)
            .map(|(&(id, x0, y0), &(_, x1, y1))| {
                (id, (x0 + s * (x1 - x0)) * W, (y0 + s * (y1 - y0)) * H)
            })
            .collect();
        b.touch(page, "touchMove", &pts).expect("touchMove");
        let due = start + Duration::from_secs_f64(0.02 * k as f64);
        if let Some(wait) = due.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
    }
}

fn px(points: &[(u32, f64, f64)]) -> Vec<(u32, f64, f64)> {
    points
        .iter()
        .map(|&(id, x, y)| (id, x * W, y * H))
        .collect()
}

#[test]
fn touch_moves_the_fingertip_and_the_console_shows_the_pads_and_latches_the_stop() {
    let Some(mut browser) = browser_or_skip() else {
        return;
    };
    let set = WebSet::up("webui", "models/worlds/default.toml", &[]);
    let ipc = Ipc::open("web_browser_test", &set.prefix).expect("ipc");
    let hand = ipc
        .subscriber::<HandState>(&services::HAND_STATE)
        .expect("hand/state");
    let estop = ipc
        .subscriber::<EStop>(&services::SYSTEM_ESTOP)
        .expect("system/estop");
    let index = || {
        let mut last = None;
        while let Ok(Some(s)) = hand.receive() {
            last = Some(s.joint_rad[1]);
        }
        last
    };
    let mut before = None;
    assert!(wait_until(Duration::from_secs(5), || {
        before = index();
        before.is_some()
    }));
    let before = before.expect("hand/state");

    // The touch page: thumb first, then index; then both slide right.
    let touch = browser
        .open(&set.url("/touch"), W as u32, H as u32, true)
        .expect("open the touch page");
    assert!(
        browser.wait_for(
            &touch,
            "document.getElementById('conn').textContent === 'connected'",
            Duration::from_secs(20)
        ),
        "the touch page did not connect"
    );
    let thumb = (1, 0.61, 0.55);
    let index_f = (2, 0.46, 0.61);
    browser
        .touch(&touch, "touchStart", &px(&[thumb]))
        .expect("thumb down");
    std::thread::sleep(Duration::from_millis(150));
    browser
        .touch(&touch, "touchStart", &px(&[thumb, index_f]))
        .expect("index down");
    std::thread::sleep(Duration::from_millis(400));
    let fingers = browser
        .eval(&touch, "document.getElementById('fingers').textContent")
        .expect("eval");
    assert!(
        fingers.as_str().is_some_and(|t| t.starts_with("2 touches")),
        "the page did not take both touches as pointers: {fingers}"
    );
    // The mapper's view (teleop/state, through the server's documents):
    // the touches named thumb and index as registered, and a hold line
    // from the mapper, not "no mapper state".
    assert!(
        browser.wait_for(
            &touch,
            "document.getElementById('fingers').textContent === '2 touches: thumb, index' \
             && document.getElementById('hold').textContent !== 'no mapper state'",
            Duration::from_secs(5)
        ),
        "the touch page did not show the mapper's registration: {:?} / {:?}",
        browser.eval(&touch, "document.getElementById('fingers').textContent"),
        browser.eval(&touch, "document.getElementById('hold').textContent"),
    );
    let mut after = before;
    let mut moved = false;
    let (mut from, mut to) = ([thumb, index_f], [(1, 0.71, 0.55), (2, 0.56, 0.61)]);
    for _ in 0..3 {
        slide(&mut browser, &touch, &from, &to, 1.0);
        moved = wait_until(Duration::from_secs(1), || {
            if let Some(q) = index() {
                after = q;
            }
            (0..4).map(|j| (after[j] - before[j]).abs()).sum::<f64>() > 0.02
        });
        if moved {
            break;
        }
        std::mem::swap(&mut from, &mut to);
    }
    let shot = screenshot_path("web-touch.png", set.dir());
    browser
        .screenshot(&touch, &shot, false)
        .expect("screenshot");
    browser.touch(&touch, "touchEnd", &[]).expect("lift");
    browser.close(&touch).expect("close the touch page");
    assert!(
        moved,
        "sliding on the touch page did not move the index: {before:?} -> {after:?}\n{}",
        set.up.stderr()
    );

    // The console: four pads drawn from tactile/scan, then the E-STOP button.
    let console = browser
        .open(&set.url("/"), 1400, 1100, false)
        .expect("open the console");
    assert!(
        browser.wait_for(
            &console,
            "document.querySelectorAll('canvas.pad').length === 4 \
             && document.getElementById('tactile-meta').textContent.startsWith('scan ') \
             && [0,1,2,3].every(f => document.getElementById('padcap' + f).textContent.includes('taxels'))",
            Duration::from_secs(20)
        ),
        "the console did not show the four tactile pads"
    );
    assert!(browser.wait_for(
        &console,
        "document.querySelectorAll('#status tbody tr').length >= 7",
        Duration::from_secs(10)
    ));
    while let Ok(Some(_)) = estop.receive() {}
    let (x, y) = browser
        .centre_of(&console, "#estop")
        .expect("the E-STOP button");
    browser.click(&console, x, y).expect("click E-STOP");
    let mut latched = None;
    assert!(
        wait_until(Duration::from_secs(10), || {
            while let Ok(Some(s)) = estop.receive() {
                if s.latched == 1 {
                    latched = Some(*s);
                }
            }
            latched.is_some()
        }),
        "the E-STOP button did not latch system/estop"
    );
    assert_eq!(latched.expect("sample").origin.as_str(), "dexctl web");
    assert!(
        browser.wait_for(
            &console,
            "document.getElementById('estopstate').textContent === 'E-STOP LATCHED'",
            Duration::from_secs(10)
        ),
        "the console does not show the latch"
    );
}

/// The events the console's timeline draws, in order: (name, outcome,
/// start tick, highlighted as failing).
const DRAWN_EVENTS: &str = "JSON.stringify([...document.querySelectorAll('#timeline rect.ev')]\
     .map(r => [r.dataset.name, r.dataset.outcome, +r.dataset.start, r.dataset.failing === '1']))";

fn drawn(browser: &mut Browser, page: &Page) -> Vec<(String, String, u64, bool)> {
    let v = browser.eval(page, DRAWN_EVENTS).expect("eval");
    serde_json::from_str(v.as_str().unwrap_or("[]")).expect("the drawn events")
}

fn text_of(browser: &mut Browser, page: &Page, id: &str) -> String {
    let v = browser
        .eval(
            page,
            &format!("document.getElementById({id:?}).textContent"),
        )
        .expect("eval");
    v.as_str().unwrap_or("").to_string()
}

/// Runs `dexctl run ARGS` on the set to its end; its exit status.
fn dial_run(set: &WebSet, args: &[&str]) -> (Proc, std::process::ExitStatus) {
    let mut all = vec!["run"];
    all.extend_from_slice(args);
    let mut run = Proc::spawn("dexctl", &all, &set.prefix, set.dir());
    let status = run
        .wait_exit(Duration::from_secs(90))
        .unwrap_or_else(|| panic!("dexctl {all:?} did not end within 90 s"));
    (run, status)
}

#[test]
fn the_console_shows_the_dial_timeline_of_a_run_and_highlights_the_failing_event() {
    let Some(mut browser) = browser_or_skip() else {
        return;
    };
    let set = WebSet::up("webtl", "models/worlds/default.toml", &[]);
    let console = browser
        .open(&set.url("/"), 1400, 1200, false)
        .expect("open the console");
    assert!(
        browser.wait_for(
            &console,
            "document.querySelectorAll('#status tbody tr').length >= 7",
            Duration::from_secs(20)
        ),
        "the console shows no status table"
    );
    assert_eq!(
        browser
            .eval(&console, "document.getElementById('timeline-s').hidden")
            .expect("eval"),
        Value::Bool(true),
        "the timeline shows before any run"
    );

    // curl_extend (ticks of 150 ms: 3 s): seen running with the cursor
    // moving, then every event ok.
    let script = project_path("scripts/curl_extend.dial")
        .display()
        .to_string();
    let runner = {
        let (prefix, dir, script) = (set.prefix.clone(), set.dir().to_path_buf(), script.clone());
        std::thread::spawn(move || {
            let mut run = Proc::spawn(
                "dexctl",
                &["run", &script, "--tick-ms", "150"],
                &prefix,
                &dir,
            );
            let st = run.wait_exit(Duration::from_secs(60));
            (st, run.stderr())
        })
    };
    assert!(
        browser.wait_for(
            &console,
            "!document.getElementById('timeline-s').hidden \
             && document.getElementById('timeline-s').dataset.state === 'running' \
             && document.querySelector('#timeline rect.ev[data-outcome=\"running\"]') !== null",
            Duration::from_secs(20)
        ),
        "the console did not show curl_extend running: {:?}",
        browser.eval(&console, DRAWN_EVENTS)
    );
    let cursor = |b: &mut Browser| {
        b.eval(
            &console,
            "+document.getElementById('tl-cursor').getAttribute('x1')",
        )
        .ok()
        .and_then(|v| v.as_f64())
        .unwrap_or(f64::NAN)
    };
    let x0 = cursor(&mut browser);
    std::thread::sleep(Duration::from_millis(400));
    let x1 = cursor(&mut browser);
    let (status, err) = runner.join().expect("the run's thread");
    assert!(
        status.is_some_and(|s| s.success()),
        "dexctl run curl_extend.dial failed: {err}"
    );
    assert!(x1 > x0, "the cursor did not move: {x0} -> {x1}");
    assert!(
        browser.wait_for(
            &console,
            "document.getElementById('timeline-s').dataset.state === 'ok'",
            Duration::from_secs(10)
        ),
        "the console did not mark the run ended ok: {}",
        text_of(&mut browser, &console, "tl-title")
    );
    let ok = |n: &str, start: u64| (n.to_string(), "ok".to_string(), start, false);
    assert_eq!(
        drawn(&mut browser, &console),
        [ok("curl", 1), ok("extend", 7), ok("curl", 11)]
    );
    assert!(
        text_of(&mut browser, &console, "tl-title").contains("ended ok"),
        "{}",
        text_of(&mut browser, &console, "tl-title")
    );

    // pick and place on the empty default world: the grasp closes on
    // nothing (tick 15), the run fails there.
    let script = project_path("scripts/pick_and_place.dial")
        .display()
        .to_string();
    let (run, status) = dial_run(&set, &[&script]);
    assert!(
        !status.success(),
        "pick and place succeeded on an empty world: {}",
        run.stdout()
    );
    assert!(
        browser.wait_for(
            &console,
            "document.getElementById('timeline-s').dataset.state === 'failed' \
             && document.getElementById('timeline-s').dataset.script.endsWith('pick_and_place.dial')",
            Duration::from_secs(10)
        ),
        "the console did not show the failed run: {}",
        text_of(&mut browser, &console, "tl-title")
    );
    let events = drawn(&mut browser, &console);
    let names: Vec<&str> = events.iter().map(|e| e.0.as_str()).collect();
    assert_eq!(
        names,
        [
            "preshape",
            "to_object",
            "grasp",
            "relocate",
            "findtable",
            "open",
            "retract_arm"
        ],
        "{events:?}"
    );
    let failing: Vec<_> = events.iter().filter(|e| e.3).collect();
    assert_eq!(
        failing,
        [&("grasp".to_string(), "failed".to_string(), 15, true)],
        "{events:?}"
    );
    for e in &events {
        let want = match e.0.as_str() {
            "preshape" | "to_object" => "ok",
            "grasp" => "failed",
            _ => "skipped",
        };
        assert_eq!(e.1, want, "{events:?}");
    }
    assert_eq!(
        browser
            .eval(
                &console,
                "document.querySelectorAll('#timeline rect.ev.failing').length"
            )
            .expect("eval"),
        Value::from(1),
        "one bar highlighted"
    );
    let error = text_of(&mut browser, &console, "tl-error");
    assert!(
        error.contains("event `grasp` failed in tick 15"),
        "the run's error is not shown: {error:?}"
    );
    // The stretched ticks the server reports are the ones shaded.
    let bearer = set.bearer();
    let api = http(
        set.web,
        "GET",
        "/api/state",
        None,
        &[("Authorization", &bearer)],
    )
    .expect("/api/state");
    let doc: Value = serde_json::from_str(&api.body).expect("the state document");
    let mut reported: Vec<u64> = doc["timeline"]["stretches"]
        .as_array()
        .expect("stretches")
        .iter()
        .filter_map(|s| s[0].as_u64())
        .collect();
    reported.sort_unstable();
    let shaded = browser
        .eval(
            &console,
            "JSON.stringify([...document.querySelectorAll('#timeline rect.tick.stretched')].map(r => +r.dataset.tick))",
        )
        .expect("eval");
    let mut shaded: Vec<u64> =
        serde_json::from_str(shaded.as_str().unwrap_or("[]")).expect("ticks");
    shaded.sort_unstable();
    assert_eq!(shaded, reported, "stretched ticks shaded vs reported");
    // The picture once the set has settled after the abort (the arm's link
    // reports a moment of trouble right after it; not judged here).
    let _ = browser.wait_for(
        &console,
        "[...document.querySelectorAll('#status tbody tr td:nth-child(3)')].every(td => td.textContent === 'healthy')",
        Duration::from_secs(5),
    );
    let shot = screenshot_path("web-console.png", set.dir());
    browser
        .screenshot(&console, &shot, true)
        .expect("screenshot");
    // A redraw of the same document (resize) keeps it; "hide" puts the
    // ended run away.
    browser
        .eval(&console, "window.dispatchEvent(new Event('resize')); true")
        .expect("resize");
    assert!(
        browser.wait_for(
            &console,
            "document.querySelectorAll('#timeline rect.ev').length === 7",
            Duration::from_secs(5)
        ),
        "a redraw lost the timeline"
    );
    let (x, y) = browser
        .centre_of(&console, "#tl-hide")
        .expect("the hide button");
    browser.click(&console, x, y).expect("click hide");
    assert!(
        browser.wait_for(
            &console,
            "document.getElementById('timeline-s').hidden",
            Duration::from_secs(5)
        ),
        "hide did not hide the ended run"
    );
}

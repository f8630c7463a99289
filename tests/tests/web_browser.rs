//! The pages in a real browser (Debian's Chromium, headless, driven over
//! the DevTools protocol) against `dexctl up --web` on the emulated set
//! with the teleoperation mapper:
//! - on the touch page, touches dispatched with `Input.dispatchTouchEvent`
//!   register thumb first, then index, and sliding them moves the emulated
//!   index finger (judged by `hand/state`, not by the page);
//! - the console shows the four tactile pads, and its E-STOP button,
//!   clicked with the mouse, latches the stop (judged on `system/estop`).
//!
//! Screenshots of both pages are saved (into `docs/img/` with
//! `DEX_UPDATE_SCREENSHOTS=1`). Without Chromium the test prints SKIPPED,
//! unless `DEX_REQUIRE_CHROMIUM=1` or `CI` makes that a failure.

use std::time::{Duration, Instant};

use dex_runtime::ipc::Ipc;
use dex_tests::cdp::{Browser, Page, browser_or_skip, screenshot_path};
use dex_tests::wait_until;
use dex_tests::web::WebSet;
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
    let shot = screenshot_path("web-console.png", set.dir());
    browser
        .screenshot(&console, &shot, true)
        .expect("screenshot");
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

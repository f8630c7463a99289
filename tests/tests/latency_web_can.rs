//! `dexctl latency --path web-can` on the emulated set (`dexctl up`): the
//! tool starts its own `dexctl teleop` mapper and its own `dexctl web`
//! server forwarding to it, writes the touch page's OSC packets on the
//! server's WebSocket, and matches each event to the first POSITION_CMD on
//! the bus carrying the target the mapper made of it. A short run must
//! give a figure with a sample for (nearly) every event and none lost, say
//! which server and mapper it drove and that the server forwarded every
//! packet, and leave neither running. The set runs its own mapper and
//! server (`dexctl up --web`, `[teleop]`): the tool's pair carries heartbeat
//! names of its own, so the set's watchdog never takes them for its own
//! (it once restarted its `web` until it stopped the set).

use dex_tests::run;
use dex_tests::web::WebSet;
use serde_json::Value;

const EVENTS: u64 = 200;

/// The number after `key` in `text` (`key` ends where the number starts).
fn number_after(text: &str, key: &str) -> Option<u64> {
    let rest = text.split(key).nth(1)?;
    let digits: String = rest.chars().take_while(char::is_ascii_digit).collect();
    digits.parse().ok()
}

#[test]
fn web_can_measures_every_event_through_a_server_and_a_mapper_it_starts() {
    let set = WebSet::up("latweb", "models/worlds/default.toml", &[]);
    let dir = tempfile::tempdir().expect("tmp");
    let json = dir.path().join("web.json");
    let count = EVENTS.to_string();
    let (st, out, err) = run(
        "dexctl",
        &[
            "latency",
            "--path",
            "web-can",
            "--count",
            &count,
            "--json",
            json.to_str().expect("utf-8 path"),
        ],
        &set.prefix,
    );
    assert!(st.success(), "dexctl latency failed:\n{out}\n{err}");
    let note = out
        .lines()
        .find(|l| l.contains("web-can: drove a dexctl teleop mapper this tool started"))
        .unwrap_or_else(|| panic!("the run does not say which mapper it drove:\n{out}"));
    assert!(
        note.contains("through a dexctl web server this tool started")
            && note.contains("a WebSocket client sending the page's packets"),
        "the run does not say how the packets went:\n{note}"
    );
    let doc: Value = serde_json::from_str(&std::fs::read_to_string(&json).expect("json written"))
        .expect("valid JSON");
    let figures = doc["figures"].as_array().expect("figures");
    let web = figures
        .iter()
        .find(|f| f["name"] == "web-can")
        .unwrap_or_else(|| panic!("no figure web-can:\n{out}"));
    assert_eq!(web["lost"].as_u64(), Some(0), "events lost:\n{out}");
    let samples = web["samples"].as_u64().unwrap_or(0);
    assert!(
        samples >= EVENTS * 95 / 100,
        "{samples} of {EVENTS} events measured:\n{out}"
    );
    assert!(web["p50_us"].as_f64().is_some_and(|v| v > 0.0));
    // Only the path's own figure: the mapper's period is touch-can's.
    assert!(
        !figures.iter().any(|f| f["name"] == "mapper-period"),
        "web-can reports the mapper's period too:\n{out}"
    );

    // The server forwarded every packet written (150 settling frames, the
    // events, the lift), refused none, and the client read its documents.
    let written = 150 + EVENTS + 1;
    assert_eq!(
        number_after(note, "the server forwarded "),
        Some(written),
        "{note}"
    );
    assert_eq!(number_after(note, "refused "), Some(0), "{note}");
    let documents = number_after(note, "the client read ").unwrap_or(0);
    // 30 documents a second over the run's ≥ 3.5 s of frames.
    assert!(documents >= 60, "{documents} state documents read:\n{note}");

    // The set's own server and mapper went on untouched.
    let up = set.up.stderr();
    assert!(
        !up.contains("missed its heartbeat") && !up.contains("restarted"),
        "the set's watchdog saw the tool's processes as its own:\n{up}"
    );
    assert!(
        dex_tests::wait_healthy(
            &set.prefix,
            &["web", "teleop"],
            std::time::Duration::from_secs(5)
        ),
        "the set's web and teleop are not healthy after the run:\n{up}"
    );

    // Neither process the run started is left.
    for key in ["started (pid ", "server this tool started (pid "] {
        let pid =
            number_after(note, key).unwrap_or_else(|| panic!("no pid after {key:?}:\n{note}"));
        assert!(
            !std::path::Path::new(&format!("/proc/{pid}")).exists(),
            "pid {pid} (after {key:?}) still runs"
        );
    }
}

//! `dexctl hand … --timeout-s` with a duration that is none (NaN, -1,
//! 1e300) is refused by the command line's one duration parser, naming the
//! flag and the value, before anything is sent: hand_ctl shows no request
//! in `hand/state` and the emulated finger does not move. A good timeout
//! on the same command line does send, and moves it (so the test sees it).

mod hand_support;

use std::time::Duration;

use dex_tests::{run, wait_until};
use hand_support::{HandRig, world};

const START: [[f64; 4]; 4] = [[0.0, 0.1, 0.1, 0.1]; 4];

#[test]
fn a_timeout_that_is_not_a_duration_is_refused_and_nothing_is_sent() {
    let rig = HandRig::start(world("default.toml"), START, &[]);
    let before = rig.emu()[1].q_rad;
    let goto = |timeout: &str| {
        run(
            "dexctl",
            &[
                "hand",
                "--timeout-s",
                timeout,
                "goto",
                "1",
                "0",
                "3000",
                "3000",
                "0",
            ],
            &rig.prefix,
        )
    };
    for bad in ["1e300", "NaN", "-1", "0", "inf"] {
        let (st, out, err) = goto(bad);
        assert_eq!(st.code(), Some(2), "{bad}: a usage error; {out}{err}");
        assert!(
            err.contains(&format!(
                "invalid value '{bad}' for '--timeout-s <TIMEOUT_S>'"
            )) && err.contains("expected a number of seconds above 0 up to 1000000"),
            "{bad}: {err}"
        );
        assert!(!err.contains("panicked"), "{bad}: {err}");
    }
    // Nothing reached hand_ctl: no request active, none ended, and the
    // finger is where it was.
    std::thread::sleep(Duration::from_millis(300));
    let st = rig.next_state();
    assert_eq!(st.active.request_id, 0, "{:?}", st.active);
    assert_eq!(st.last_done.request_id, 0, "{:?}", st.last_done);
    assert!(
        st.recent.iter().all(|r| r.request_id == 0),
        "{:?}",
        st.recent
    );
    let now = rig.emu()[1].q_rad;
    for j in 0..4 {
        assert!(
            (now[j] - before[j]).abs() < 1e-3,
            "joint {j} moved: {before:?} -> {now:?}"
        );
    }
    // The same command line with a real timeout sends and moves.
    let (st, out, err) = goto("10");
    assert!(st.success(), "{out}{err}\n{}", rig.stderr());
    assert!(
        wait_until(Duration::from_secs(2), || rig
            .next_state()
            .recent
            .iter()
            .any(|r| r.request_id != 0)),
        "the good request shows in hand/state"
    );
    assert!(
        (rig.emu()[1].q_rad[2] - 30f64.to_radians()).abs() < 0.05,
        "{:?}",
        rig.emu()[1].q_rad
    );
}

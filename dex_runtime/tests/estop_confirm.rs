//! How a process confirms the emergency stop: the heartbeat that reports a
//! change of the latch goes out as soon as the process has acted on it,
//! not at the next 10 Hz beat (`dexctl stop`'s confirmation waits for it);
//! and a latch made for the shutdown of the set is never persisted by a
//! relay that follows it.

use std::time::{Duration, Instant};

use dex_runtime::ipc::{Ipc, retire_prefix};
use dex_runtime::process::{EStopPublisher, SHUTDOWN_ORIGIN};
use dex_runtime::runner::RunContext;
use shm_layout::health::Health;
use shm_layout::services;

fn prefix(tag: &str) -> String {
    format!("tec{tag}{}", std::process::id())
}

#[test]
fn a_change_of_the_latch_is_confirmed_by_a_heartbeat_at_once() {
    let p = prefix("beat");
    let _ = std::fs::remove_dir_all(dex_runtime::rundir::run_dir(&p));
    {
        let ipc = Ipc::open("t_actor", &p).unwrap();
        let health = ipc.subscriber::<Health>(&services::SYSTEM_HEALTH).unwrap();
        let mut cx = RunContext::new(&ipc, "t_actor", true).unwrap();
        let mut publisher = EStopPublisher::new(&ipc).unwrap();
        assert!(!cx.estop());
        cx.beat();
        // The periodic beat has just gone: another call is not due.
        cx.beat();
        let beats = |h: &iceoryx2::port::subscriber::Subscriber<_, Health, ()>| {
            let mut v = Vec::new();
            while let Ok(Some(s)) = h.receive() {
                v.push(*s);
            }
            v
        };
        let before = beats(&health);
        assert_eq!(before.len(), 1, "{before:?}");
        publisher.send_unpersisted(true, "test").unwrap();
        let t = Instant::now();
        while !cx.estop() {
            assert!(
                t.elapsed() < Duration::from_secs(2),
                "the latch never arrived"
            );
            std::thread::sleep(Duration::from_millis(1));
        }
        // Within the heartbeat period: only the change makes it go.
        cx.beat();
        let after = beats(&health);
        assert!(
            t.elapsed() < Duration::from_millis(shm_layout::health::HEARTBEAT_PERIOD_MS),
            "the test was too slow to tell a forced beat from a periodic one"
        );
        assert_eq!(
            after.len(),
            1,
            "no heartbeat confirmed the latch at once: {after:?}"
        );
        assert_eq!(after[0].estop, 1);
        // Nothing changed: the next call is not due again.
        cx.beat();
        assert!(beats(&health).is_empty());
    }
    let _ = retire_prefix(&p);
    let _ = std::fs::remove_dir_all(dex_runtime::rundir::run_dir(&p));
}

#[test]
fn a_relay_never_persists_the_shutdown_latch_it_follows() {
    let p = prefix("relay");
    let _ = std::fs::remove_dir_all(dex_runtime::rundir::run_dir(&p));
    {
        let ipc = Ipc::open("t_relay", &p).unwrap();
        let mut relay = EStopPublisher::new(&ipc).unwrap();
        let mut other = EStopPublisher::new(&ipc).unwrap();
        other.send_unpersisted(true, SHUTDOWN_ORIGIN).unwrap();
        let t = Instant::now();
        while !relay.follow("dexctl up") {
            assert!(
                t.elapsed() < Duration::from_secs(2),
                "the relay never saw the latch"
            );
            std::thread::sleep(Duration::from_millis(1));
        }
        assert_eq!(
            dex_runtime::rundir::load_latch(&p),
            None,
            "the shutdown latch was persisted"
        );
        // Any other latch it follows is persisted.
        other.send_unpersisted(true, "dexctl stop").unwrap();
        let t = Instant::now();
        while dex_runtime::rundir::load_latch(&p).is_none() {
            relay.follow("dexctl up");
            assert!(
                t.elapsed() < Duration::from_secs(2),
                "a stop was not persisted"
            );
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    let _ = retire_prefix(&p);
    let _ = std::fs::remove_dir_all(dex_runtime::rundir::run_dir(&p));
}

//! hw_emu on its own, as a user would run it by hand: it links its PTYs at
//! the paths given, publishes the world and its heartbeat, and on SIGTERM
//! removes its links and its shared memory.

use std::time::Duration;

use dex_tests::{PrefixGuard, Proc, free_udp_port, run, unique_prefix, wait_until};
use nix::sys::signal::Signal;
use serde_json::Value;

#[test]
fn standalone_hw_emu_links_its_ptys_publishes_the_world_and_cleans_up() {
    let prefix = unique_prefix("emu");
    let _guard = PrefixGuard(prefix.clone());
    let dir = tempfile::tempdir().unwrap();
    let models = dex_tests::project_path("models");
    let tactile = dir.path().join("links/tactile");
    let arm = dir.path().join("links/arm");
    let (a, b) = (free_udp_port(), free_udp_port());
    let bus = format!("cannelloni:127.0.0.1:{a}@127.0.0.1:{b}");
    let mut emu = Proc::spawn(
        "hw_emu",
        &[
            "--world",
            models.join("worlds/default.toml").to_str().unwrap(),
            "--model",
            models.join("dexhand_puma560.urdf").to_str().unwrap(),
            "--val2-dir",
            models.join("val2").to_str().unwrap(),
            "--hand-bus",
            &bus,
            "--tactile-link",
            tactile.to_str().unwrap(),
            "--arm-link",
            arm.to_str().unwrap(),
        ],
        &prefix,
        dir.path(),
    );
    assert!(
        wait_until(Duration::from_secs(10), || tactile.exists() && arm.exists()),
        "links not made; stderr:\n{}",
        emu.stderr()
    );
    for link in [&tactile, &arm] {
        let target = std::fs::read_link(link).unwrap();
        assert!(
            target.starts_with("/dev/pts/"),
            "{} → {}",
            link.display(),
            target.display()
        );
    }
    let (st, out, err) = run("dexctl", &["world", "--json"], &prefix);
    assert!(st.success(), "{err}");
    let w: Value = serde_json::from_str(&out).unwrap();
    assert_eq!(w["world_file"], "default.toml");
    assert!(w["n_objects"].as_u64().unwrap() >= 2);
    let (st, out, _) = run("dexctl", &["status", "--json"], &prefix);
    assert!(st.success());
    let rows: Vec<Value> = serde_json::from_str(&out).unwrap();
    let me = rows
        .iter()
        .find(|r| r["process"] == "hw_emu")
        .expect("hw_emu heartbeat");
    assert_eq!(me["state"], "healthy", "{me}; stderr:\n{}", emu.stderr());

    emu.signal(Signal::SIGTERM);
    let st = emu
        .wait_exit(Duration::from_secs(5))
        .expect("hw_emu exits on SIGTERM");
    assert!(st.success(), "{st:?}: {}", emu.stderr());
    assert!(!tactile.exists() && !arm.exists(), "links left behind");
    // hw_emu leaves only iceoryx2's per-prefix segment, which the last tool retires.
    let _ = run("dexctl", &["status"], &prefix);
    let left = dex_runtime::ipc::prefix_files(&prefix);
    assert!(left.is_empty(), "left: {left:?}");
}

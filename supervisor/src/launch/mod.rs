//! Launching and watching the process set: the manifest, the launch plan,
//! the supervised children with their restart policy and health board
//! (`dexctl up`), and the tools that act on a running set (`dexctl status`,
//! `stop`, `clean`, `world`).

pub mod child;
pub mod clean;
pub mod health_board;
pub mod latch;
pub mod manifest;
pub mod plan;
pub mod restart;
pub mod status;
pub mod stop;
pub mod up;
pub mod world_cmd;

/// Waits until a client of the set has seen `hand/state` and `arm/state`:
/// `poll` takes what arrived and says whether each has come. Fails after
/// `timeout`, naming what is missing and how to start it.
pub fn wait_for_devices(
    prefix: &str,
    timeout: std::time::Duration,
    mut poll: impl FnMut() -> (bool, bool),
) -> anyhow::Result<()> {
    let t0 = std::time::Instant::now();
    loop {
        let (hand, arm) = poll();
        if hand && arm {
            return Ok(());
        }
        if t0.elapsed() > timeout {
            let missing: Vec<&str> = [
                (!hand).then_some("hand_ctl (no hand/state)"),
                (!arm).then_some("arm_bridge (no arm/state)"),
            ]
            .into_iter()
            .flatten()
            .collect();
            anyhow::bail!(
                "{} not running on prefix {prefix:?} (waited {:.1} s); start the set with `dexctl up`",
                missing.join(" and "),
                timeout.as_secs_f64()
            );
        }
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
}

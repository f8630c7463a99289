//! Who can reach a set: every iceoryx2 file of a running set's prefix, and
//! its run directory, is readable and writable by the set's user only; and
//! when the prefix's shared memory is damaged (its management segment
//! overwritten, as a stranger could when it was world-writable), `dexctl
//! stop` still latches: through `dexctl up`'s control socket, whose ports
//! were open before the damage, or, with no `dexctl up` answering, by
//! signals; after which `dexctl clean` removes what is left. The control
//! socket serves only its own user. A local user who opens each new file
//! of a starting set's prefix the instant it appears (inotify on `/dev/shm`
//! and `/tmp/iceoryx2`) is refused every one (EACCES), and the set comes up.

use std::io::Write;
use std::os::unix::fs::MetadataExt;
use std::time::Duration;

use dex_runtime::rundir;
use dex_tests::{EmulatedSet, bin, run, wait_until};

#[test]
fn every_file_of_a_running_set_is_private_to_its_user() {
    let set = EmulatedSet::up("privshm", "models/worlds/default.toml");
    let files = dex_runtime::ipc::prefix_files(&set.prefix);
    assert!(
        files
            .iter()
            .any(|f| f.to_string_lossy().ends_with("global_mgmt")),
        "{files:?}"
    );
    for f in &files {
        let mode = std::fs::symlink_metadata(f).expect("stat").mode() & 0o777;
        assert_eq!(mode & 0o077, 0, "{} is mode {mode:o}", f.display());
    }
    let dir = rundir::run_dir(&set.prefix);
    let mode = std::fs::metadata(&dir).expect("run dir").mode() & 0o777;
    assert_eq!(mode, 0o700, "{} is mode {mode:o}", dir.display());
    let name = rundir::PIDS_FILE;
    let mode = std::fs::metadata(dir.join(name)).expect("pids").mode() & 0o777;
    assert_eq!(mode, 0o600, "{name} is mode {mode:o}");
}

#[test]
fn dexctl_stop_stops_a_set_whose_shared_memory_is_damaged_and_clean_removes_the_rest() {
    let mut set = EmulatedSet::up("damagedshm", "models/worlds/default.toml");
    let prefix = set.prefix.clone();
    let pids = rundir::load_pids(&prefix);
    assert_eq!(pids.len(), 5, "{pids:?}");
    let mgmt = dex_runtime::ipc::prefix_files(&prefix)
        .into_iter()
        .find(|f| f.to_string_lossy().ends_with("global_mgmt"))
        .expect("the management segment");
    // 16 bytes over its head, as in the report.
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .open(&mgmt)
        .expect("open the segment");
    f.write_all(&[0xA5; 16]).expect("overwrite");
    drop(f);
    let (st, out, err) = run("dexctl", &["status"], &prefix);
    assert!(
        !st.success(),
        "status works on a damaged segment? {out}{err}"
    );

    // With `dexctl up` answering on its control socket, the stop goes
    // through its ports, opened before the damage: latched and confirmed,
    // the set goes on (held).
    let (st, out, err) = run("dexctl", &["stop"], &prefix);
    assert!(st.success(), "dexctl stop failed:\n{out}\n{err}");
    assert!(
        out.contains("confirmed by hand_ctl, arm_bridge"),
        "not latched through dexctl up: {out}{err}"
    );
    assert!(rundir::load_latch(&prefix).is_some_and(|l| l.latched));
    assert!(
        set.up.wait_exit(Duration::from_millis(300)).is_none(),
        "dexctl up ended; stderr:\n{}",
        set.up.stderr()
    );

    // Without it (its control socket gone), the command's own fallback: the
    // segment refuses a new node, so it stops the set by signals.
    std::fs::remove_file(rundir::run_dir(&prefix).join("control")).expect("the control socket");
    let (st, out, err) = run("dexctl", &["stop"], &prefix);
    assert!(st.success(), "dexctl stop failed:\n{out}\n{err}");
    assert!(out.contains("latched by signals"), "{out}{err}");
    assert!(
        set.up.wait_exit(Duration::from_secs(20)).is_some(),
        "dexctl up still runs; stderr:\n{}",
        set.up.stderr()
    );
    assert!(
        wait_until(Duration::from_secs(10), || !pids
            .iter()
            .any(rundir::is_set_process)),
        "{pids:?}"
    );
    // The latch is persisted for whatever starts next.
    assert!(rundir::load_latch(&prefix).is_some_and(|l| l.latched));

    // The last process of the set removed the damaged segment as it
    // exited; `dexctl clean` removes whatever is still there.
    let (st, out, err) = run("dexctl", &["clean"], &prefix);
    assert!(st.success(), "clean: {out}{err}");
    let left = dex_runtime::ipc::prefix_files(&prefix);
    assert!(left.is_empty(), "left behind: {left:?}");
    assert!(out.contains("kept"), "the latched stop is kept: {out}");
}

#[test]
fn a_stranger_racing_for_a_starting_sets_files_is_refused_every_one() {
    if dex_runtime::peer::my_uid() != 0 {
        dex_tests::skip_unless_required(
            "DEX_REQUIRE_OTHER_UID",
            "playing another user (setpriv --reuid) needs root",
        );
        return;
    }
    // The prefix the set will get: the racer needs it before the set starts.
    let prefix = dex_tests::unique_prefix("race");
    let file_prefix = dex_runtime::ipc::file_prefix(&prefix);
    let dir = tempfile::tempdir().expect("tmp");
    let out = dir.path().join("racer.out");
    let mut racer = std::process::Command::new("setpriv")
        .args(["--reuid=65534", "--regid=65534", "--clear-groups"])
        .arg(bin("shm_racer"))
        .args([file_prefix.as_str(), "40"])
        .stdout(std::fs::File::create(&out).expect("racer out"))
        .spawn()
        .expect("run the racer with setpriv");
    let said = || std::fs::read_to_string(&out).unwrap_or_default();
    assert!(
        wait_until(Duration::from_secs(5), || said().starts_with("ready")),
        "the racer did not start: {}",
        said()
    );
    let set = EmulatedSet::up_as(&prefix, "models/worlds/default.toml");
    let (st, status_out, err) = run("dexctl", &["status"], &set.prefix);
    assert!(
        st.success(),
        "the set is not up beside the racer: {status_out}{err}"
    );
    drop(set);
    let _ = racer.kill();
    let _ = racer.wait();
    let lines = said();
    let opened: Vec<&str> = lines.lines().skip(1).collect();
    assert!(
        opened.iter().any(|l| l.contains("global_mgmt")),
        "the racer saw no management segment appear: {lines}"
    );
    let eacces = format!("errno {}", libc::EACCES);
    for l in &opened {
        assert!(
            l.ends_with(&eacces),
            "a stranger opened a file of the set: {l}\n{lines}"
        );
    }
}

/// The control socket of `dexctl up` answers only its own user: a client
/// of another uid that reaches it anyway (here with CAP_DAC_OVERRIDE past
/// the private run directory and the socket's 0600) is refused by its
/// credentials (SO_PEERCRED) and the latch is not set.
#[test]
fn the_control_socket_refuses_a_client_of_another_user() {
    let python = std::path::Path::new("/usr/bin/python3");
    if !python.exists() {
        dex_tests::skip_unless_required("DEX_REQUIRE_PYTHON", "/usr/bin/python3 is not installed");
        return;
    }
    let set = EmulatedSet::up("ctlsock", "models/worlds/default.toml");
    let path = rundir::run_dir(&set.prefix).join("control");
    let mode = std::fs::symlink_metadata(&path)
        .expect("control socket")
        .mode()
        & 0o777;
    assert_eq!(mode, 0o600, "{} is mode {mode:o}", path.display());
    let client = format!(
        "import socket\ns = socket.socket(socket.AF_UNIX)\ns.connect({:?})\n\
         s.sendall(b'latch intruder\\n')\nprint(s.makefile().readline().strip())\n",
        path.display().to_string()
    );
    let out = std::process::Command::new("setpriv")
        .args([
            "--reuid=65534",
            "--regid=65534",
            "--clear-groups",
            "--inh-caps=+dac_override",
            "--ambient-caps=+dac_override",
        ])
        .arg(python)
        .args(["-c", &client])
        .output()
        .expect("run setpriv");
    let answer = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(
        answer.starts_with("error refused") && answer.contains("65534"),
        "the other user's request was not refused: {answer:?} {}",
        String::from_utf8_lossy(&out.stderr)
    );
    std::thread::sleep(Duration::from_millis(300));
    assert!(
        !rundir::load_latch(&set.prefix).is_some_and(|l| l.latched),
        "the other user latched the stop"
    );
    let (st, out, _) = run("dexctl", &["status", "--json"], &set.prefix);
    assert!(st.success());
    let rows: Vec<serde_json::Value> = serde_json::from_str(&out).expect("status JSON");
    assert!(rows.iter().all(|r| r["estop"] == false), "latched: {out}");
}

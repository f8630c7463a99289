//! `shm_racer PREFIX SECONDS`: what a local user watching `/dev/shm` and
//! `/tmp/iceoryx2` with inotify gets when it opens each new file whose name
//! starts with PREFIX the instant it appears. Prints `ready` once watching,
//! then one line per file, `<path> ok` or `<path> errno <N>` (what
//! `open(O_RDWR)` returned), and stops after SECONDS. The process tests run
//! it as another user (`setpriv`) beside a set starting up.

use std::ffi::{CStr, CString, OsStr};
use std::io::Write;
use std::os::unix::ffi::OsStrExt;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

const DIRS: [&str; 2] = ["/dev/shm", "/tmp/iceoryx2"];

fn watch(fd: i32, dir: &Path, dirs: &mut Vec<(i32, PathBuf)>) {
    let Ok(c) = CString::new(dir.as_os_str().as_bytes()) else {
        return;
    };
    // SAFETY: a valid inotify descriptor and NUL-terminated path.
    let wd =
        unsafe { libc::inotify_add_watch(fd, c.as_ptr(), libc::IN_CREATE | libc::IN_MOVED_TO) };
    if wd >= 0 {
        dirs.push((wd, dir.to_path_buf()));
        // Directories already there (iceoryx2's per-kind subdirectories).
        if let Ok(entries) = std::fs::read_dir(dir) {
            for e in entries.flatten() {
                if e.file_type().is_ok_and(|t| t.is_dir()) {
                    watch(fd, &e.path(), dirs);
                }
            }
        }
    }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let (Some(prefix), Some(secs)) = (args.get(1), args.get(2).and_then(|s| s.parse::<f64>().ok()))
    else {
        eprintln!("usage: shm_racer PREFIX SECONDS");
        std::process::exit(2);
    };
    // SAFETY: plain system call.
    let fd = unsafe { libc::inotify_init1(libc::IN_NONBLOCK | libc::IN_CLOEXEC) };
    if fd < 0 {
        eprintln!("inotify_init1: {}", std::io::Error::last_os_error());
        std::process::exit(1);
    }
    let mut dirs = Vec::new();
    for d in DIRS {
        watch(fd, Path::new(d), &mut dirs);
    }
    let mut out = std::io::stdout();
    let _ = writeln!(out, "ready");
    let _ = out.flush();
    let until = Instant::now() + Duration::from_secs_f64(secs);
    let mut buf = [0u8; 65536];
    while Instant::now() < until {
        let mut p = libc::pollfd {
            fd,
            events: libc::POLLIN,
            revents: 0,
        };
        // SAFETY: one valid pollfd.
        unsafe { libc::poll(&mut p, 1, 50) };
        // SAFETY: reads into the buffer, at most its length.
        let n = unsafe { libc::read(fd, buf.as_mut_ptr().cast(), buf.len()) };
        if n <= 0 {
            continue;
        }
        let mut at = 0usize;
        let n = n as usize;
        let head = size_of::<libc::inotify_event>();
        while at + head <= n {
            // SAFETY: the kernel wrote whole events; read one unaligned.
            let ev: libc::inotify_event =
                unsafe { std::ptr::read_unaligned(buf[at..].as_ptr().cast()) };
            let name_bytes = &buf[at + head..at + head + ev.len as usize];
            at += head + ev.len as usize;
            let Ok(name) = CStr::from_bytes_until_nul(name_bytes) else {
                continue;
            };
            let Some((_, dir)) = dirs.iter().find(|(wd, _)| *wd == ev.wd) else {
                continue;
            };
            let path = dir.join(OsStr::from_bytes(name.to_bytes()));
            if ev.mask & libc::IN_ISDIR != 0 {
                let mut more = Vec::new();
                watch(fd, &path, &mut more);
                dirs.extend(more);
                continue;
            }
            if !name.to_bytes().starts_with(prefix.as_bytes()) {
                continue;
            }
            let Ok(c) = CString::new(path.as_os_str().as_bytes()) else {
                continue;
            };
            // SAFETY: a NUL-terminated path; the descriptor is kept open
            // (as an attacker would) until the program ends.
            let r = unsafe { libc::open(c.as_ptr(), libc::O_RDWR | libc::O_CLOEXEC) };
            let verdict = if r >= 0 {
                "ok".to_string()
            } else {
                format!(
                    "errno {}",
                    std::io::Error::last_os_error().raw_os_error().unwrap_or(0)
                )
            };
            let _ = writeln!(out, "{} {verdict}", path.display());
            let _ = out.flush();
        }
    }
}

//! The emulated PUMA 560 controller, without its serial line: the VAL-II
//! monitor (prompt, echo, error lines, the docs/protocols.md §3 command subset),
//! the program interpreter, motion in real time and the real-time path
//! mode (ALTER). Bytes come in with [`Controller::input`], time advances
//! with [`Controller::tick`], and what the controller sends is taken with
//! [`Controller::take_output`] — one chunk per call site, so a path-mode
//! packet is never split. Time is seconds on any monotonic clock, passed in.
//!
//! While a program or a `DO` motion runs there is no prompt; `ABORT` stops
//! it (the running command ends with `*Aborted*`), `WHERE` and `STATUS` are
//! answered as a real VAL-II monitor answers them while a program runs (their
//! lines only: the prompt still belongs to the running command), any other
//! line is answered with `*Program running*`.
//!
//! Control bytes typed into the monitor are ignored, except backspace/DEL
//! and CR. `0x02` (the correction header) is dropped with its packet only
//! shortly after the path mode ended, when a host may still answer a status
//! packet it got before; anywhere else it is a stray control byte, ignored
//! like the others.

use std::collections::VecDeque;

use arm_bridge::protocol::{
    self, ALTER_CYCLE_MS, ALTER_MISSED_LIMIT, CORRECTION_HEADER, ControllerError, Correction,
    LEAVE, Location, PACKET_LEN, StatusPacket, StatusReply,
};
use arm_bridge::puma560::{self, Config, Joints};
use nalgebra::{Isometry3, Translation3};

use super::files::Library;
use super::instr::{self, ConfigChange, Instr};
use super::motion::{Motion, Target};

/// Deepest CALL nesting.
const MAX_CALL_DEPTH: usize = 16;
/// Longest accepted command line, bytes.
const MAX_LINE: usize = 240;
/// Path samples checked before a straight-line motion starts.
const LINE_CHECKS: usize = 64;
/// After the path mode ends, a correction packet may still arrive this long
/// (a host answering the last status packet before it saw the mode end), s.
const LATE_CORRECTION_S: f64 = 0.25;

/// What waits for time to pass in a running command.
#[derive(Debug, Clone)]
enum Wait {
    None,
    Motion(Motion),
    Until(f64),
}

/// A running `EX` (frames of programs) or `DO` (one instruction).
#[derive(Debug, Clone)]
struct Job {
    /// The program run by EX (for `PROGRAM COMPLETED` and STATUS).
    program: Option<String>,
    /// (program, next step) stack.
    frames: Vec<(String, usize)>,
    /// The instruction of a DO.
    single: Option<Instr>,
    /// Program speed, percent.
    speed: f64,
    wait: Wait,
}

/// The real-time path mode.
#[derive(Debug, Clone)]
struct Alter {
    seq: u8,
    cycle_start: f64,
    missed: u32,
    /// Increment being applied in this cycle (mm, deg).
    inc: [f64; 6],
    /// Fraction of `inc` applied so far.
    applied: f64,
    /// Commanded location, X Y Z (mm) O A T (deg).
    target: [f64; 6],
    rx: Vec<u8>,
    got: Option<Correction>,
    /// The correction for status `.0` is still accepted until time `.1`
    /// (while status `.0 + 1` is on the line), then counts as missed.
    late: Option<(u8, f64)>,
}

#[derive(Debug, Clone)]
enum Mode {
    Idle,
    Busy(Box<Job>),
    Alter(Box<Alter>),
}

/// Counters for tests and the emulator's report.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Counters {
    /// Command lines executed.
    pub lines: u64,
    /// Error lines printed.
    pub errors: u64,
    /// Path-mode cycles run.
    pub alter_cycles: u64,
    /// Path-mode corrections rejected (bad checksum, wrong sequence).
    pub bad_corrections: u64,
}

/// The controller. See the module documentation.
#[derive(Debug)]
pub struct Controller {
    lib: Library,
    q: Joints,
    cfg: Config,
    monitor_speed: f64,
    mode: Mode,
    line: Vec<u8>,
    out: VecDeque<Vec<u8>>,
    last_program: Option<String>,
    program_state: &'static str,
    counters: Counters,
    /// Time a path-mode packet takes on the line, s.
    packet_s: f64,
    /// Bytes still to drop of a late correction packet received in the monitor.
    discard: usize,
    /// When the path mode last ended, s (a correction is late until
    /// [`LATE_CORRECTION_S`] after it).
    alter_left_at: f64,
}

fn deg(q: &Joints) -> [f64; 6] {
    q.map(f64::to_degrees)
}

/// Back along the tool z axis by `mm`.
fn back(pose: &Isometry3<f64>, mm: f64) -> Isometry3<f64> {
    pose * Translation3::new(0.0, 0.0, -mm / 1000.0)
}

impl Controller {
    /// A controller with stored programs and locations `lib`, the arm at
    /// `q` (rad), monitor speed `speed` percent, printing its first prompt.
    pub fn new(lib: Library, q: Joints, speed: f64) -> Self {
        let mut c = Self {
            lib,
            q,
            cfg: puma560::config_of(&q),
            monitor_speed: speed.clamp(1.0, 100.0),
            mode: Mode::Idle,
            line: Vec::new(),
            out: VecDeque::new(),
            last_program: None,
            program_state: "none",
            counters: Counters::default(),
            packet_s: PACKET_LEN as f64 * protocol::byte_time(9600).as_secs_f64(),
            discard: 0,
            alter_left_at: f64::NEG_INFINITY,
        };
        c.send(b"\r\n.");
        c
    }

    /// Sets the line rate (baud), which sets how long a path-mode packet is
    /// on the line: a correction is late once the next status packet has
    /// been sent completely.
    pub fn set_baud(&mut self, baud: u32) {
        self.packet_s = PACKET_LEN as f64 * protocol::byte_time(baud).as_secs_f64();
    }

    /// Joint angles, rad.
    pub fn joints(&self) -> Joints {
        self.q
    }

    /// Whether the arm is moving (a motion runs or the path mode is on).
    pub fn moving(&self) -> bool {
        match &self.mode {
            Mode::Busy(job) => matches!(job.wait, Wait::Motion(_)),
            Mode::Alter(_) => true,
            Mode::Idle => false,
        }
    }

    /// Whether the real-time path mode is on.
    pub fn in_alter(&self) -> bool {
        matches!(self.mode, Mode::Alter(_))
    }

    /// Counters.
    pub fn counters(&self) -> Counters {
        self.counters
    }

    /// The next chunk to send, if any.
    pub fn take_output(&mut self) -> Option<Vec<u8>> {
        self.out.pop_front()
    }

    fn send(&mut self, b: &[u8]) {
        self.out.push_back(b.to_vec());
    }

    fn print(&mut self, line: &str) {
        let mut b = line.as_bytes().to_vec();
        b.extend_from_slice(b"\r\n");
        self.out.push_back(b);
    }

    fn error(&mut self, e: &ControllerError) {
        self.counters.errors += 1;
        self.print(&e.to_string());
    }

    fn prompt(&mut self) {
        self.send(b".");
    }

    /// One byte from the host, at time `now` (s).
    pub fn input(&mut self, b: u8, now: f64) {
        if let Mode::Alter(_) = self.mode {
            self.alter_input(b, now);
            return;
        }
        // A correction packet that arrives just after the path mode ended (a
        // host answering late) is dropped whole, not typed into the monitor.
        // A 0x02 at any other time is a stray control byte (ignored below).
        if self.discard > 0 {
            self.discard -= 1;
            return;
        }
        if b == CORRECTION_HEADER && now - self.alter_left_at <= LATE_CORRECTION_S {
            self.discard = PACKET_LEN - 1;
            return;
        }
        match b {
            b'\r' => {
                self.send(b"\r\n");
                let line = String::from_utf8_lossy(&self.line).into_owned();
                self.line.clear();
                self.counters.lines += 1;
                self.execute_line(line.trim(), now);
            }
            b'\n' => {}
            0x08 | 0x7f => {
                if self.line.pop().is_some() {
                    self.send(b"\x08 \x08");
                }
            }
            // Other control characters (a host's ^D, line noise) are ignored.
            b if b < 0x20 => {}
            _ => {
                if self.line.len() < MAX_LINE {
                    self.line.push(b);
                    self.send(&[b]);
                }
            }
        }
    }

    fn execute_line(&mut self, line: &str, now: f64) {
        if let Mode::Busy(_) = self.mode {
            // A real monitor answers WHERE and STATUS while a program runs;
            // the prompt still belongs to the running command.
            match line.to_ascii_uppercase().as_str() {
                "ABORT" => self.end_job(Err(ControllerError::Aborted)),
                "WHERE" => self.print_where(),
                "STATUS" => self.print_status(),
                _ => self.error(&ControllerError::Busy),
            }
            return;
        }
        let (word, rest) = line
            .split_once(char::is_whitespace)
            .map_or((line, ""), |(w, r)| (w, r.trim()));
        let result = match word.to_ascii_uppercase().as_str() {
            "" | "ABORT" => Ok(()),
            "EX" | "EXECUTE" => self.execute(rest),
            "DO" => self.do_instr(rest, now),
            "HERE" => instr::name(rest).map(|n| {
                let loc = self.location();
                self.lib.locations.insert(n, loc);
            }),
            "WHERE" => {
                self.print_where();
                Ok(())
            }
            "SPEED" => match rest.parse::<f64>() {
                Ok(v) if v > 0.0 && v <= 100.0 => {
                    self.monitor_speed = v;
                    Ok(())
                }
                _ => Err(ControllerError::InvalidArgument),
            },
            "STATUS" => {
                self.print_status();
                Ok(())
            }
            "LISTL" => {
                let mut names: Vec<_> = self.lib.locations.keys().cloned().collect();
                names.sort();
                for n in names {
                    let v = self.lib.locations[&n].values();
                    self.print(&format!("{n:<16}{}", protocol::format_row(&v)));
                }
                Ok(())
            }
            "ALTER" => match rest.to_ascii_uppercase().as_str() {
                "ON" => {
                    self.alter_on(now);
                    return;
                }
                "OFF" => Ok(()),
                _ => Err(ControllerError::InvalidArgument),
            },
            _ => Err(ControllerError::UnknownCommand),
        };
        if let Err(e) = result {
            self.error(&e);
        }
        match self.mode {
            Mode::Idle => self.prompt(),
            // Start at once: the first motion sample is taken now.
            Mode::Busy(_) => self.run_job(now),
            Mode::Alter(_) => {}
        }
    }

    fn print_where(&mut self) {
        for l in protocol::format_where(&self.location(), &deg(&self.q)) {
            self.print(&l);
        }
    }

    fn print_status(&mut self) {
        let s = StatusReply {
            program: self.last_program.clone(),
            program_state: self.program_state.to_string(),
            speed_percent: self.monitor_speed,
            moving: self.moving(),
            config: self.cfg.name(),
        };
        for l in protocol::format_status(&s) {
            self.print(&l);
        }
    }

    fn execute(&mut self, rest: &str) -> Result<(), ControllerError> {
        let name = instr::name(rest.trim().trim_end_matches("()"))?;
        if !self.lib.programs.contains_key(&name) {
            return Err(ControllerError::Undefined);
        }
        self.last_program = Some(name.clone());
        self.program_state = "running";
        self.mode = Mode::Busy(Box::new(Job {
            program: Some(name.clone()),
            frames: vec![(name, 0)],
            single: None,
            speed: 100.0,
            wait: Wait::None,
        }));
        Ok(())
    }

    fn do_instr(&mut self, rest: &str, now: f64) -> Result<(), ControllerError> {
        let ins = instr::parse(rest)?;
        if ins.is_motion() || matches!(ins, Instr::Delay(_) | Instr::Call(_)) {
            self.mode = Mode::Busy(Box::new(Job {
                program: None,
                frames: Vec::new(),
                single: Some(ins),
                speed: 100.0,
                wait: Wait::None,
            }));
            Ok(())
        } else {
            let mut job = Job {
                program: None,
                frames: Vec::new(),
                single: None,
                speed: 100.0,
                wait: Wait::None,
            };
            self.step(&ins, &mut job, now).map(|_| ())
        }
    }

    /// The current flange location.
    pub fn location(&self) -> Location {
        Location::from_pose(&puma560::forward(&self.q))
    }

    fn lookup(&self, name: &str) -> Result<Isometry3<f64>, ControllerError> {
        self.lib
            .locations
            .get(name)
            .map(Location::to_pose)
            .ok_or(ControllerError::Undefined)
    }

    fn solve(&self, pose: &Isometry3<f64>) -> Result<Joints, ControllerError> {
        puma560::inverse(pose, self.cfg, &self.q).map_err(|_| ControllerError::OutOfRange)
    }

    fn joint_move(
        &self,
        pose: Isometry3<f64>,
        speed: f64,
        now: f64,
    ) -> Result<Wait, ControllerError> {
        let to = self.solve(&pose)?;
        Ok(Wait::Motion(Motion::joint(self.q, to, speed, now)))
    }

    fn line_move(&self, to: Isometry3<f64>, speed: f64, now: f64) -> Result<Wait, ControllerError> {
        let from = puma560::forward(&self.q);
        let m = Motion::line(from, to, speed, now);
        // The whole line must be reachable in the current configuration.
        let cfg = puma560::config_of(&self.q);
        let mut near = self.q;
        for k in 1..=LINE_CHECKS {
            let Target::Pose(p) = m.at(k as f64 / LINE_CHECKS as f64) else {
                unreachable!("a line motion yields poses")
            };
            near = puma560::inverse(&p, cfg, &near).map_err(|_| ControllerError::OutOfRange)?;
        }
        Ok(Wait::Motion(m))
    }

    /// Executes one instruction; returns what to wait for.
    fn step(&mut self, ins: &Instr, job: &mut Job, now: f64) -> Result<Wait, ControllerError> {
        let speed = self.monitor_speed / 100.0 * job.speed / 100.0;
        match ins {
            Instr::Move(l) => self.joint_move(self.lookup(l)?, speed, now),
            Instr::Moves(l) => self.line_move(self.lookup(l)?, speed, now),
            Instr::Appro(l, d) => self.joint_move(back(&self.lookup(l)?, *d), speed, now),
            Instr::Appros(l, d) => self.line_move(back(&self.lookup(l)?, *d), speed, now),
            Instr::Depart(d) => self.joint_move(back(&puma560::forward(&self.q), *d), speed, now),
            Instr::Departs(d) => self.line_move(back(&puma560::forward(&self.q), *d), speed, now),
            Instr::Drive {
                joint,
                deg,
                speed: s,
            } => {
                let mut to = self.q;
                to[joint - 1] += deg.to_radians();
                if !puma560::within_limits(&to) {
                    return Err(ControllerError::OutOfRange);
                }
                let v = self.monitor_speed / 100.0 * s / 100.0;
                Ok(Wait::Motion(Motion::joint(self.q, to, v, now)))
            }
            Instr::Delay(s) => Ok(Wait::Until(now + s)),
            Instr::Speed(s) => {
                job.speed = *s;
                Ok(Wait::None)
            }
            Instr::Type(t) => {
                self.print(t);
                Ok(Wait::None)
            }
            Instr::Set { dst, src, shift } => {
                let mut loc = *self
                    .lib
                    .locations
                    .get(src)
                    .ok_or(ControllerError::Undefined)?;
                for (p, d) in loc.pos_mm.iter_mut().zip(shift) {
                    *p += d;
                }
                self.lib.locations.insert(dst.clone(), loc);
                Ok(Wait::None)
            }
            Instr::Here(n) => {
                let loc = self.location();
                self.lib.locations.insert(n.clone(), loc);
                Ok(Wait::None)
            }
            Instr::Call(p) => {
                if !self.lib.programs.contains_key(p) {
                    return Err(ControllerError::Undefined);
                }
                if job.frames.len() >= MAX_CALL_DEPTH {
                    return Err(ControllerError::Other("Too many nested CALLs".into()));
                }
                job.frames.push((p.clone(), 0));
                Ok(Wait::None)
            }
            Instr::Config(c) => {
                match c {
                    ConfigChange::Righty(v) => self.cfg.righty = *v,
                    ConfigChange::Above(v) => self.cfg.above = *v,
                    ConfigChange::Noflip(v) => self.cfg.noflip = *v,
                }
                Ok(Wait::None)
            }
        }
    }

    /// Advances the running command (if any) to time `now`.
    fn run_job(&mut self, now: f64) {
        let Mode::Busy(mut job) = std::mem::replace(&mut self.mode, Mode::Idle) else {
            return;
        };
        // Bound the instructions run without waiting in one tick (a program of
        // only TYPEs and SETs in a CALL loop must not hang the emulator).
        for _ in 0..1000 {
            match &job.wait {
                Wait::Motion(m) => {
                    let (target, done) = m.sample(now);
                    let q = match target {
                        Target::Joints(q) => Ok(q),
                        Target::Pose(p) => {
                            puma560::inverse(&p, puma560::config_of(&self.q), &self.q)
                                .map_err(|_| ControllerError::OutOfRange)
                        }
                    };
                    match q {
                        Ok(q) => self.q = q,
                        Err(e) => {
                            self.mode = Mode::Busy(job);
                            self.end_job(Err(e));
                            return;
                        }
                    }
                    if !done {
                        break;
                    }
                    job.wait = Wait::None;
                }
                Wait::Until(t) => {
                    if now < *t {
                        break;
                    }
                    job.wait = Wait::None;
                }
                Wait::None => {}
            }
            let next = if let Some(ins) = job.single.take() {
                Some(ins)
            } else if job.program.is_none() {
                None
            } else {
                loop {
                    let Some((prog, pc)) = job.frames.last_mut() else {
                        break None;
                    };
                    match self
                        .lib
                        .programs
                        .get(prog.as_str())
                        .and_then(|p| p.get(*pc))
                    {
                        Some(step) => {
                            *pc += 1;
                            break Some(step.instr.clone());
                        }
                        None => {
                            job.frames.pop();
                        }
                    }
                }
            };
            let Some(ins) = next else {
                self.mode = Mode::Busy(job);
                self.end_job(Ok(()));
                return;
            };
            match self.step(&ins, &mut job, now) {
                Ok(w) => job.wait = w,
                Err(e) => {
                    self.mode = Mode::Busy(job);
                    self.end_job(Err(e));
                    return;
                }
            }
        }
        self.mode = Mode::Busy(job);
    }

    fn end_job(&mut self, result: Result<(), ControllerError>) {
        let Mode::Busy(job) = std::mem::replace(&mut self.mode, Mode::Idle) else {
            return;
        };
        let program = job.program.is_some();
        match result {
            Ok(()) => {
                if program {
                    self.program_state = "completed";
                    self.print("PROGRAM COMPLETED");
                }
            }
            Err(e) => {
                if program {
                    self.program_state = if e == ControllerError::Aborted {
                        "aborted"
                    } else {
                        "failed"
                    };
                }
                self.error(&e);
            }
        }
        self.prompt();
    }

    /// Advances time to `now` (s): motions, delays and the path-mode cycle.
    pub fn tick(&mut self, now: f64) {
        match self.mode {
            Mode::Busy(_) => self.run_job(now),
            Mode::Alter(_) => self.alter_tick(now),
            Mode::Idle => {}
        }
    }

    fn alter_on(&mut self, now: f64) {
        let v = self.location().values();
        let a = Alter {
            seq: 0,
            cycle_start: now,
            missed: 0,
            inc: [0.0; 6],
            applied: 0.0,
            target: v,
            rx: Vec::new(),
            got: None,
            late: None,
        };
        let packet = StatusPacket::new(0, &self.location()).encode();
        self.mode = Mode::Alter(Box::new(a));
        self.send(&packet);
    }

    fn alter_leave(&mut self, error: Option<ControllerError>, now: f64) {
        self.mode = Mode::Idle;
        self.alter_left_at = now;
        if let Some(e) = error {
            // The line so far held binary status packets: start a new one.
            self.send(b"\r\n");
            self.error(&e);
        }
        self.prompt();
    }

    fn alter_input(&mut self, b: u8, now: f64) {
        let Mode::Alter(a) = &mut self.mode else {
            return;
        };
        if a.rx.is_empty() {
            match b {
                LEAVE => {
                    self.alter_leave(None, now);
                    return;
                }
                CORRECTION_HEADER => a.rx.push(b),
                _ => self.counters.bad_corrections += 1,
            }
            return;
        }
        a.rx.push(b);
        if a.rx.len() == PACKET_LEN {
            let mut p = [0u8; PACKET_LEN];
            p.copy_from_slice(&a.rx);
            a.rx.clear();
            match Correction::decode(&p) {
                Ok(c) if c.seq == a.seq => a.got = Some(c),
                Ok(c)
                    if a.late
                        .is_some_and(|(seq, until)| seq == c.seq && now <= until) =>
                {
                    // Late but within the next status packet: spread the
                    // increment over what is left of this cycle.
                    let cycle = ALTER_CYCLE_MS as f64 / 1000.0;
                    let frac = ((now - a.cycle_start) / cycle).clamp(0.0, 0.9);
                    a.applied = a.applied.max(frac);
                    let scale = 1.0 / (1.0 - a.applied).max(0.1);
                    a.inc = c.mm_deg().map(|v| v * scale);
                    a.late = None;
                    a.missed = 0;
                }
                _ => self.counters.bad_corrections += 1,
            }
        }
    }

    /// Moves the commanded location by the part of the cycle's increment due
    /// at `now`, and the arm with it.
    fn alter_apply(&mut self, frac: f64) -> Result<(), ControllerError> {
        let Mode::Alter(a) = &mut self.mode else {
            return Ok(());
        };
        let d = frac - a.applied;
        if d <= 0.0 {
            return Ok(());
        }
        a.applied = frac;
        for i in 0..6 {
            a.target[i] += a.inc[i] * d;
        }
        let pose = Location::from_values(a.target).to_pose();
        let q = puma560::inverse(&pose, puma560::config_of(&self.q), &self.q)
            .map_err(|_| ControllerError::OutOfRange)?;
        self.q = q;
        Ok(())
    }

    fn alter_tick(&mut self, now: f64) {
        let cycle = ALTER_CYCLE_MS as f64 / 1000.0;
        loop {
            let Mode::Alter(a) = &self.mode else {
                return;
            };
            let elapsed = now - a.cycle_start;
            let frac = (elapsed / cycle).clamp(0.0, 1.0);
            if let Err(e) = self.alter_apply(frac) {
                self.alter_leave(Some(e), now);
                return;
            }
            if let Mode::Alter(a) = &mut self.mode
                && a.late.is_some_and(|(_, until)| now > until)
            {
                a.late = None;
                a.missed += 1;
                if a.missed >= ALTER_MISSED_LIMIT {
                    self.alter_leave(Some(ControllerError::AlterTimeout), now);
                    return;
                }
            }
            if elapsed < cycle {
                return;
            }
            // A cycle boundary: take the correction answering the last status.
            let Mode::Alter(a) = &mut self.mode else {
                return;
            };
            self.counters.alter_cycles += 1;
            let boundary = a.cycle_start + cycle;
            if a.late.take().is_some() {
                // Still unanswered at the next boundary: missed.
                a.missed += 1;
            }
            match a.got.take() {
                Some(c) => {
                    a.inc = c.mm_deg();
                    a.missed = 0;
                }
                None => {
                    // Zero motion for now; the answer may still come while
                    // the next status packet is on the line.
                    a.inc = [0.0; 6];
                    a.late = Some((a.seq, boundary.max(now) + self.packet_s));
                }
            }
            a.applied = 0.0;
            // Catch up at most one cycle; a stalled emulator restarts the clock.
            a.cycle_start = if now - (a.cycle_start + cycle) > cycle {
                now
            } else {
                a.cycle_start + cycle
            };
            if a.missed >= ALTER_MISSED_LIMIT {
                self.alter_leave(Some(ControllerError::AlterTimeout), now);
                return;
            }
            a.seq = a.seq.wrapping_add(1);
            let seq = a.seq;
            let packet = StatusPacket::new(seq, &self.location()).encode();
            self.send(&packet);
        }
    }
}

#[cfg(test)]
mod tests;

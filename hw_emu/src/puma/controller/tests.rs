//! The controller driven byte by byte on a simulated clock: monitor
//! dialogue, programs, motion timing, ABORT and the path mode.

use super::*;
use arm_bridge::protocol::{PACKET_LEN, STATUS_HEADER};

const LIB: &str = "
.PROGRAM pick()
  SPEED 50
  APPRO obj, 100
  MOVES obj
  TYPE \"at the object\"
  DEPARTS 100
  MOVE home
.END
.PROGRAM bad()
  MOVE nowhere
.END
.PROGRAM far()
  MOVE moon
.END
.LOCATIONS
obj   550  -150  350  0 180 0
home  450  -150  700  0 180 0
moon 3000     0  500  0 180 0
.END
";

struct Rig {
    c: Controller,
    t: f64,
    out: Vec<u8>,
}

impl Rig {
    fn new() -> Self {
        let mut lib = Library::default();
        lib.load_str(LIB, "test.v2").unwrap();
        let q = crate::puma::READY_JOINTS_DEG.map(f64::to_radians);
        let mut r = Rig {
            c: Controller::new(lib, q, 100.0),
            t: 0.0,
            out: Vec::new(),
        };
        r.drain();
        assert_eq!(r.take(), "\r\n.");
        r
    }
    fn drain(&mut self) {
        while let Some(c) = self.c.take_output() {
            self.out.extend(c);
        }
    }
    fn take(&mut self) -> String {
        self.drain();
        String::from_utf8_lossy(&std::mem::take(&mut self.out)).into_owned()
    }
    fn take_bytes(&mut self) -> Vec<u8> {
        self.drain();
        std::mem::take(&mut self.out)
    }
    fn advance(&mut self, dt: f64) {
        let end = self.t + dt;
        while self.t < end {
            self.t += 0.002;
            self.c.tick(self.t);
        }
        self.drain();
    }
    fn send(&mut self, line: &str) {
        for b in line.bytes().chain([b'\r']) {
            self.t += 0.001;
            self.c.input(b, self.t);
        }
        self.drain();
    }
    /// Sends a line and runs the clock until the prompt (at most `limit` s).
    fn command(&mut self, line: &str, limit: f64) -> Vec<String> {
        self.send(line);
        let start = self.t;
        while !self.out.ends_with(b"\r\n.") && self.t - start < limit {
            self.advance(0.01);
        }
        let text = self.take();
        assert!(
            text.ends_with("\r\n."),
            "no prompt after {line:?}: {text:?}"
        );
        let mut lines: Vec<String> = text.split("\r\n").map(String::from).collect();
        assert_eq!(lines.remove(0), line, "echo");
        lines.pop();
        lines
    }
}

#[test]
fn monitor_echoes_answers_and_prompts() {
    let mut r = Rig::new();
    let w = r.command("WHERE", 1.0);
    let reply = arm_bridge::protocol::parse_where(&w).unwrap();
    for (j, r) in reply.joints_deg.iter().zip(crate::puma::READY_JOINTS_DEG) {
        assert!((j - r).abs() < 0.001, "{:?}", reply.joints_deg);
    }
    assert_eq!(r.command("SPEED 30", 1.0), Vec::<String>::new());
    let s = arm_bridge::protocol::parse_status(&r.command("status", 1.0)).unwrap();
    assert_eq!(s.speed_percent, 30.0);
    assert!(!s.moving);
    assert_eq!(r.command("", 1.0), Vec::<String>::new());
}

#[test]
fn errors_are_lines_between_asterisks_and_the_monitor_goes_on() {
    let mut r = Rig::new();
    assert_eq!(
        r.command("EX nothing", 1.0),
        ["*Undefined program or variable*"]
    );
    assert_eq!(r.command("XYZZY 12", 1.0), ["*Unknown command*"]);
    assert_eq!(r.command("DO MOVE moon", 1.0), ["*Location out of range*"]);
    assert_eq!(r.command("DO APPRO obj", 1.0), ["*Invalid argument*"]);
    assert_eq!(
        r.command("EX bad", 1.0),
        ["*Undefined program or variable*"]
    );
    assert_eq!(r.command("EX far", 1.0), ["*Location out of range*"]);
    assert_eq!(r.c.counters().errors, 6);
    assert_eq!(r.command("WHERE", 1.0).len(), 3);
}

#[test]
fn a_program_runs_in_real_time_and_ends_at_its_last_location() {
    let mut r = Rig::new();
    r.send("EX pick");
    assert!(r.c.moving());
    r.advance(0.3);
    assert_eq!(r.take(), "EX pick\r\n", "no prompt while the program runs");
    let mut r = Rig::new();
    let out = r.command("EX pick", 60.0);
    assert_eq!(out, ["at the object", "PROGRAM COMPLETED"]);
    let w = arm_bridge::protocol::parse_where(&r.command("WHERE", 1.0)).unwrap();
    let home = [450.0, -150.0, 700.0];
    for (p, h) in w.location.pos_mm.iter().zip(home) {
        assert!((p - h).abs() < 0.01, "{:?}", w.location);
    }
    // The motion took real time: SPEED 50 of a 0.7 m path and more.
    assert!(r.t > 1.0, "{}", r.t);
}

#[test]
fn abort_stops_a_move_at_once() {
    let mut r = Rig::new();
    r.send("DO MOVE obj");
    r.advance(0.2);
    r.take();
    assert!(r.c.moving());
    let out = r.command("ABORT", 0.1);
    assert_eq!(out, ["*Aborted*"]);
    let q = r.c.joints();
    r.advance(0.5);
    assert_eq!(r.c.joints(), q, "the arm stays where ABORT stopped it");
    assert!(!r.c.moving());
    // Lines other than ABORT, WHERE and STATUS are refused while a motion runs.
    r.send("DO MOVE home");
    r.send("SPEED 20");
    assert!(r.take().contains("*Program running*"));
}

fn status_packets(bytes: &[u8]) -> Vec<StatusPacket> {
    let mut v = Vec::new();
    let mut i = 0;
    while i + PACKET_LEN <= bytes.len() && bytes[i] == STATUS_HEADER {
        let mut p = [0u8; PACKET_LEN];
        p.copy_from_slice(&bytes[i..i + PACKET_LEN]);
        v.push(StatusPacket::decode(&p).unwrap());
        i += PACKET_LEN;
    }
    v
}

#[test]
fn path_mode_applies_corrections_and_times_out_after_ten_missed_cycles() {
    let mut r = Rig::new();
    let z0 = r.c.location().pos_mm[2];
    r.send("ALTER ON");
    let first = r.take_bytes();
    assert!(first.starts_with(b"ALTER ON\r\n"));
    let pk = status_packets(&first[10..]);
    assert_eq!(pk.len(), 1);
    // Answer 20 cycles with −1 mm in z each.
    let mut seq = pk[0].seq;
    for _ in 0..20 {
        for b in Correction::new(seq, [0.0, 0.0, -1.0, 0.0, 0.0, 0.0]).encode() {
            r.t += 0.0002;
            r.c.input(b, r.t);
        }
        // Run the clock to the next status packet.
        let before = r.t;
        while r.out.is_empty() {
            r.advance(0.002);
        }
        assert!(r.t - before < 0.029);
        let pk = status_packets(&std::mem::take(&mut r.out));
        assert_eq!(pk.len(), 1);
        seq = pk[0].seq;
    }
    let z = r.c.location().pos_mm[2];
    assert!((z0 - z - 19.0).abs() < 1.01, "moved {} mm", z0 - z);
    // A corrupt packet counts as missing; then silence: 10 missed cycles in all.
    let mut bad = Correction::new(seq, [0.0, 0.0, -1.0, 0.0, 0.0, 0.0]).encode();
    bad[3] ^= 1;
    for b in bad {
        r.c.input(b, r.t);
    }
    let mut cycles = 0;
    while r.c.in_alter() {
        r.advance(0.028);
        cycles += 1;
        assert!(cycles < 20);
    }
    let z_end = r.c.location().pos_mm[2];
    assert!((z_end - z).abs() < 1.01, "no motion without corrections");
    let tail = r.take();
    // The error starts a line of its own after the binary status packets.
    assert!(tail.ends_with("\r\n*ALTER timeout*\r\n."), "{tail:?}");
    assert_eq!(r.c.counters().bad_corrections, 1);
    assert!((9..=11).contains(&cycles), "{cycles}");
    // Leaving with 0x04 gives the prompt back.
    r.send("ALTER ON");
    r.take();
    r.c.input(LEAVE, r.t);
    assert_eq!(r.take(), ".");
    assert_eq!(r.command("WHERE", 1.0).len(), 3);
}

#[test]
fn a_correction_late_by_less_than_one_packet_still_counts() {
    let mut r = Rig::new();
    let z0 = r.c.location().pos_mm[2];
    r.send("ALTER ON");
    let pk = status_packets(&r.take_bytes()[10..]);
    let mut seq = pk[0].seq;
    for _ in 0..12 {
        // Let the next status go out first, then answer the previous one 5 ms late.
        while r.out.is_empty() {
            r.advance(0.002);
        }
        let next = status_packets(&std::mem::take(&mut r.out))[0].seq;
        r.advance(0.005);
        for b in Correction::new(seq, [0.0, 0.0, -1.0, 0.0, 0.0, 0.0]).encode() {
            r.c.input(b, r.t);
        }
        seq = next;
    }
    assert!(
        r.c.in_alter(),
        "late answers within the packet time are not misses"
    );
    r.advance(0.03);
    let moved = z0 - r.c.location().pos_mm[2];
    assert!((moved - 12.0).abs() < 1.01, "moved {moved} mm");
}

#[test]
fn line_noise_never_wedges_the_monitor() {
    // Seeded noise: every byte value, CRs among them, fed at the line rate.
    let mut r = Rig::new();
    let mut x = 0x2545_f491_4f6c_dd1du64;
    for _ in 0..20_000 {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        let b = if x.is_multiple_of(17) {
            b'\r'
        } else {
            (x >> 24) as u8
        };
        r.t += 0.001;
        r.c.input(b, r.t);
        if x.is_multiple_of(97) {
            r.advance(0.01);
        }
    }
    // Whatever the noise started (a motion, the path mode), stop it and
    // find the prompt again, as the bridge's resync does.
    r.c.input(LEAVE, r.t);
    r.send("ABORT");
    r.advance(0.5);
    r.take();
    let w = r.command("WHERE", 1.0);
    assert!(arm_bridge::protocol::parse_where(&w).is_ok(), "{w:?}");
}

#[test]
fn a_stray_correction_header_in_the_monitor_is_ignored_like_other_control_bytes() {
    let mut r = Rig::new();
    // 0x02 with no path mode anywhere near: the line after it is obeyed.
    r.t += 0.001;
    r.c.input(CORRECTION_HEADER, r.t);
    let w = r.command("WHERE", 1.0);
    assert!(arm_bridge::protocol::parse_where(&w).is_ok(), "{w:?}");
    r.t += 0.001;
    r.c.input(CORRECTION_HEADER, r.t);
    assert_eq!(r.command("SPEED 30", 1.0), Vec::<String>::new());
    let s = arm_bridge::protocol::parse_status(&r.command("STATUS", 1.0)).unwrap();
    assert_eq!(s.speed_percent, 30.0);
    // Right after the path mode ended, a late correction is still dropped
    // whole rather than typed into the monitor.
    r.send("ALTER ON");
    r.take();
    r.c.input(LEAVE, r.t);
    assert_eq!(r.take(), ".");
    let late = Correction::new(3, [0.0, 0.0, 13.0, 10.0, 13.0, 0.0]).encode();
    for b in late {
        r.t += 0.001;
        r.c.input(b, r.t);
    }
    assert_eq!(r.take(), "", "a late correction echoed: it was typed in");
    assert_eq!(r.command("WHERE", 1.0).len(), 3);
    // Long after, a 0x02 is stray again.
    r.advance(1.0);
    r.c.input(CORRECTION_HEADER, r.t);
    assert_eq!(r.command("WHERE", 1.0).len(), 3);
}

#[test]
fn where_and_status_are_answered_while_a_program_runs() {
    let mut r = Rig::new();
    r.send("EX pick");
    r.advance(0.3);
    assert_eq!(r.take(), "EX pick\r\n");
    let q = r.c.joints();
    r.send("WHERE");
    let text = r.take();
    assert!(
        !text.ends_with('.'),
        "a prompt while the program runs: {text:?}"
    );
    let lines: Vec<String> = text.split("\r\n").map(String::from).collect();
    assert_eq!(lines[0], "WHERE", "echo: {text:?}");
    let w =
        arm_bridge::protocol::parse_where(&lines[1..]).unwrap_or_else(|e| panic!("{e}: {text:?}"));
    for (j, q) in w.joints_deg.iter().zip(q) {
        assert!(
            (j - q.to_degrees()).abs() < 1.0,
            "{:?} vs {q:?}",
            w.joints_deg
        );
    }
    r.send("STATUS");
    let text = r.take();
    let lines: Vec<String> = text.split("\r\n").map(String::from).collect();
    let s =
        arm_bridge::protocol::parse_status(&lines[1..]).unwrap_or_else(|e| panic!("{e}: {text:?}"));
    assert_eq!(s.program.as_deref(), Some("pick"));
    assert_eq!(s.program_state, "running");
    assert!(s.moving, "{text:?}");
    // The program goes on to its end and its prompt.
    let start = r.t;
    while !r.out.ends_with(b"\r\n.") && r.t - start < 60.0 {
        r.advance(0.01);
    }
    let text = r.take();
    assert!(text.ends_with("PROGRAM COMPLETED\r\n."), "{text:?}");
}

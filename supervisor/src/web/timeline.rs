//! The console's view of `dial/timeline`: what the page needs to draw the
//! run of `dexctl run` as bars on their ticks, in the state document as
//! `timeline` (small: it goes out 30 times a second).
//!
//! The view keeps the newest sample of the newest run. A run that ends
//! (`ok`, `failed`) stays shown, marked ended with its outcome and how long
//! ago, until the next run begins (or the server restarts): an operator who
//! walks up to the console after a failure still sees which event failed
//! and why. A run whose `dexctl run` vanished without publishing its end
//! (killed) shows as `lost` once the publisher's node is gone.
//!
//! The current tick moves between samples: the view notes when it first
//! saw each tick and puts the cursor that far into it (`tick_pos`, in
//! ticks, 0 at the start of tick 1), stopping at the tick's end while the
//! clock stands (a stretching tick, `waiting_s`). Pure: time is an
//! argument.

use serde_json::{Value, json};
use shm_layout::dial::{DialTimeline, EventEnd, EventOutcome, RunState};

/// The newest run as the console shows it.
#[derive(Debug, Default)]
pub struct TimelineView {
    /// The newest sample (boxed: 11 kB).
    latest: Option<Box<DialTimeline>>,
    /// The events of `latest` as JSON (made once per sample).
    events: Value,
    /// When this view first saw `latest.current_tick`, monotonic ns.
    tick_seen_ns: u64,
    /// Whether the run's publisher was alive at the last look.
    publisher_alive: bool,
}

/// The name of outcome byte `b` as the page colours it.
fn outcome_name(b: u8) -> &'static str {
    EventOutcome::try_from(b).map_or("pending", EventOutcome::name)
}

impl TimelineView {
    /// Takes a new sample seen at `now_ns`.
    pub fn see(&mut self, t: &DialTimeline, now_ns: u64) {
        let same_run = self
            .latest
            .as_ref()
            .is_some_and(|l| l.run_start_ns == t.run_start_ns);
        let same_tick = same_run
            && self
                .latest
                .as_ref()
                .is_some_and(|l| l.current_tick == t.current_tick);
        if !same_tick {
            self.tick_seen_ns = now_ns;
        }
        // A sample from a publisher is proof it lives (until told otherwise).
        self.publisher_alive = true;
        self.events = t
            .events()
            .iter()
            .map(|e| {
                let mut v = json!({
                    "name": e.name.as_str(),
                    "instr": e.instruction.as_str(),
                    "res": e.resource.as_str(),
                    "start": e.start_tick,
                    "ticks": e.ticks,
                    "outcome": outcome_name(e.outcome),
                    "line": e.line,
                });
                if let Ok(end @ (EventEnd::Reached | EventEnd::Contact)) =
                    EventEnd::try_from(e.ended)
                {
                    v["end"] = json!(end.name());
                }
                if e.failing != 0 {
                    v["failing"] = json!(true);
                }
                v
            })
            .collect();
        match &mut self.latest {
            Some(l) => **l = *t,
            None => self.latest = Some(Box::new(*t)),
        }
    }

    /// Whether the shown run still says it runs (the caller then looks
    /// whether its publisher lives).
    pub fn running(&self) -> bool {
        self.latest
            .as_ref()
            .is_some_and(|l| l.state == RunState::Running.as_u8())
    }

    /// What the caller found of the run's publisher (its node alive or not).
    pub fn publisher_alive(&mut self, alive: bool) {
        self.publisher_alive = alive;
    }

    /// The view at `now_ns`: `null` before the first run.
    pub fn json(&self, now_ns: u64) -> Value {
        let Some(t) = self.latest.as_deref() else {
            return Value::Null;
        };
        let state = match RunState::try_from(t.state) {
            Ok(RunState::Running) if !self.publisher_alive => "lost",
            Ok(s) => s.name(),
            Err(_) => "running",
        };
        let ended = state != "running";
        let since_tick_s = now_ns.saturating_sub(self.tick_seen_ns) as f64 * 1e-9;
        let (tick_pos, waiting_s) = match (ended, t.current_tick) {
            (_, 0) => (0.0, 0.0),
            (true, k) => (k as f64, 0.0),
            (false, k) if t.tick_s > 0.0 => (
                (k - 1) as f64 + (since_tick_s / t.tick_s).min(1.0),
                (since_tick_s - t.tick_s).max(0.0),
            ),
            (false, k) => (k as f64, 0.0),
        };
        let last_event_tick = t
            .events()
            .iter()
            .map(|e| u64::from(e.start_tick) + u64::from(e.ticks.max(1)) - 1)
            .max()
            .unwrap_or(0);
        let stretches: Vec<Value> = t
            .stretches()
            .iter()
            .map(|s| json!([s.tick, round_ms(s.duration_s)]))
            .collect();
        let error = match state {
            "lost" => "dexctl run ended without reporting the run's end (killed?)",
            _ => t.error.as_str(),
        };
        json!({
            "run": t.run_start_ns,
            "script": t.script.as_str(),
            "state": state,
            "ended": ended,
            "ended_ago_s": ended.then(|| round_ms(now_ns.saturating_sub(t.time_ns) as f64 * 1e-9)),
            "current_tick": t.current_tick,
            "tick_pos": round_ms(tick_pos),
            "waiting_s": round_ms(waiting_s),
            "ticks": t.nominal_ticks.max(t.current_tick).max(last_event_tick),
            "tick_s": t.tick_s,
            "elapsed_s": round_ms(t.elapsed_s),
            "events": self.events,
            "dropped_events": t.dropped_events,
            "stretches": stretches,
            "stretch_count": t.stretch_count,
            "stretched_s": round_ms(t.stretched_s),
            "error": error,
        })
    }
}

/// `v` to the millisecond (the page needs no more, the document stays short).
fn round_ms(v: f64) -> f64 {
    (v * 1000.0).round() / 1000.0
}

#[cfg(test)]
mod tests {
    use super::*;
    use shm_layout::FixedText;
    use shm_layout::dial::{TimelineEvent, TimelineStretch};

    const MS: u64 = 1_000_000;

    fn event(name: &str, start: u32, ticks: u32, outcome: EventOutcome) -> TimelineEvent {
        TimelineEvent {
            name: FixedText::new(name),
            instruction: FixedText::new("hand_pose"),
            resource: FixedText::new("hand"),
            start_tick: start,
            ticks,
            line: 3,
            outcome: outcome.as_u8(),
            ..TimelineEvent::default()
        }
    }

    fn sample(run: u64, tick: u64, state: RunState, events: &[TimelineEvent]) -> DialTimeline {
        let mut t = DialTimeline {
            run_start_ns: run,
            time_ns: run + tick * 100 * MS,
            script: FixedText::new("a.dial"),
            state: state.as_u8(),
            current_tick: tick,
            nominal_ticks: 10,
            tick_s: 0.1,
            ..DialTimeline::default()
        };
        t.events[..events.len()].copy_from_slice(events);
        t.n_events = events.len() as u32;
        t
    }

    #[test]
    fn nothing_before_the_first_run() {
        assert_eq!(TimelineView::default().json(0), Value::Null);
    }

    #[test]
    fn the_cursor_moves_through_a_tick_and_stops_at_its_end_while_the_clock_stands() {
        let mut v = TimelineView::default();
        let evs = [event("curl", 1, 6, EventOutcome::Running)];
        v.see(&sample(1000, 3, RunState::Running, &evs), 5000 * MS);
        let at = |v: &TimelineView, ms: u64| v.json(ms * MS);
        assert_eq!(at(&v, 5000)["tick_pos"], 2.0);
        assert_eq!(at(&v, 5050)["tick_pos"], 2.5);
        // The same tick again (another event started): the cursor goes on.
        v.see(&sample(1000, 3, RunState::Running, &evs), 5060 * MS);
        assert_eq!(at(&v, 5070)["tick_pos"], 2.7);
        assert_eq!(at(&v, 5100)["waiting_s"], 0.0);
        // Tick 3 stretches: the cursor stands at its end, the wait grows.
        assert_eq!(at(&v, 5400)["tick_pos"], 3.0);
        assert_eq!(at(&v, 5400)["waiting_s"], 0.3);
        v.see(&sample(1000, 4, RunState::Running, &evs), 5500 * MS);
        assert_eq!(at(&v, 5520)["tick_pos"], 3.2);
        let j = at(&v, 5520);
        assert_eq!(j["state"], "running");
        assert_eq!(j["ended"], false);
        assert_eq!(j["ended_ago_s"], Value::Null);
        assert_eq!(j["ticks"], 10);
        assert_eq!(j["events"][0]["name"], "curl");
        assert_eq!(j["events"][0]["outcome"], "running");
        assert_eq!(j["events"][0].get("failing"), None);
    }

    #[test]
    fn an_ended_run_stays_shown_with_its_outcome_until_the_next_run() {
        let mut v = TimelineView::default();
        let mut failed = event("grasp", 15, 1, EventOutcome::Failed);
        failed.failing = 1;
        let mut done = event("preshape", 1, 8, EventOutcome::Ok);
        done.ended = EventEnd::Contact.as_u8();
        let mut t = sample(
            1000,
            15,
            RunState::Failed,
            &[done, failed, event("open", 40, 9, EventOutcome::Skipped)],
        );
        t.error.set("a.dial:9: event `grasp` failed in tick 15");
        t.stretches[0] = TimelineStretch {
            tick: 14,
            duration_s: 2.5,
        };
        t.n_stretches = 1;
        v.see(&t, t.time_ns);
        let j = v.json(t.time_ns + 60_000 * MS);
        assert_eq!(j["state"], "failed");
        assert_eq!(j["ended"], true);
        assert_eq!(j["ended_ago_s"], 60.0);
        assert_eq!(j["tick_pos"], 15.0);
        assert_eq!(j["ticks"], 48, "to the end of the last event");
        assert_eq!(j["stretches"], json!([[14, 2.5]]));
        assert_eq!(j["events"][0]["end"], "contact");
        assert_eq!(j["events"][1]["failing"], true);
        assert_eq!(j["events"][1]["outcome"], "failed");
        assert_eq!(j["events"][2]["outcome"], "skipped");
        assert!(j["error"].as_str().unwrap().contains("`grasp` failed"));
        // The next run replaces it.
        v.see(
            &sample(
                9000,
                0,
                RunState::Running,
                &[event("x", 1, 2, EventOutcome::Pending)],
            ),
            9000 * MS,
        );
        let j = v.json(9001 * MS);
        assert_eq!(j["run"], 9000);
        assert_eq!(j["state"], "running");
        assert_eq!(j["tick_pos"], 0.0);
        assert_eq!(j["events"].as_array().unwrap().len(), 1);
    }

    #[test]
    fn a_running_run_whose_publisher_is_gone_is_lost() {
        let mut v = TimelineView::default();
        v.see(&sample(1000, 2, RunState::Running, &[]), 2000 * MS);
        assert!(v.running());
        v.publisher_alive(false);
        let j = v.json(2100 * MS);
        assert_eq!(j["state"], "lost");
        assert_eq!(j["ended"], true);
        assert!(j["error"].as_str().unwrap().contains("without reporting"));
        // An ended run is never lost.
        v.see(&sample(1000, 2, RunState::Ok, &[]), 2200 * MS);
        v.publisher_alive(false);
        assert_eq!(v.json(2300 * MS)["state"], "ok");
    }
}

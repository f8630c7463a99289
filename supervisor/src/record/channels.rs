//! What `dexctl record` can record: every publish-subscribe service of
//! `shm_layout::services` with its payload type, the JSON Schema of that
//! type (schemars, from the shm_layout types themselves), where each sample
//! carries its own time stamp, and — where the type has one — the sequence
//! number by which a sample the recorder missed shows as a gap.
//!
//! A [`Source`] is one subscriber; the recorder's drain thread polls them
//! all every few milliseconds and hands the samples on, still as the
//! fixed-size shm types, to the writing thread, which encodes them as JSON.

use std::collections::HashMap;
use std::fmt::Debug;

use dex_runtime::ipc::{Ipc, IpcService};
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::ZeroCopySend;
use serde::Serialize;
use shm_layout::services::{self, PubSub};
use shm_layout::{arm, dial, emu, hand, health, tactile, teleop};

/// A sample on its way to the writer: its channel, its time stamp (ns,
/// `CLOCK_MONOTONIC`) and the sample itself, encoded by the writer.
pub struct Msg {
    /// Index of its channel in the recording.
    pub channel: usize,
    /// log_time and publish_time of the MCAP message.
    pub time_ns: u64,
    /// The sample.
    pub payload: Box<dyn Payload>,
}

impl Debug for Msg {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Msg")
            .field("channel", &self.channel)
            .field("time_ns", &self.time_ns)
            .finish_non_exhaustive()
    }
}

/// A sample the writer can encode.
pub trait Payload: Send {
    /// The sample as JSON.
    fn to_json(&self) -> serde_json::Result<Vec<u8>>;
}

impl<T: Serialize + Send> Payload for T {
    fn to_json(&self) -> serde_json::Result<Vec<u8>> {
        serde_json::to_vec(self)
    }
}

/// A shm type the recorder knows how to time-stamp and check for gaps.
pub trait Recordable:
    Copy + Debug + Serialize + schemars::JsonSchema + ZeroCopySend + Send + 'static
{
    /// The sample's own time stamp (monotonic ns), if it carries one; the
    /// recorder's receive time is used otherwise.
    fn stamp_ns(&self) -> Option<u64>;
    /// Whether [`Recordable::sequence`] gives a sequence number.
    const SEQUENCED: bool = false;
    /// `(stream, sequence, excused)`: consecutive samples of one stream
    /// (one publisher instance) count up by one, except for `excused`
    /// (a running total the publisher itself reports as lost). None: the
    /// type has no sequence number, so gaps cannot be seen.
    fn sequence(&self) -> Option<(u64, u64, u64)> {
        None
    }
}

impl Recordable for hand::HandState {
    const SEQUENCED: bool = true;
    fn stamp_ns(&self) -> Option<u64> {
        Some(self.time_ns)
    }
    fn sequence(&self) -> Option<(u64, u64, u64)> {
        Some((self.epoch, self.cycle, 0))
    }
}
impl Recordable for hand::HandCommand {
    fn stamp_ns(&self) -> Option<u64> {
        Some(self.sent_ns)
    }
}
impl Recordable for tactile::TactileScan {
    const SEQUENCED: bool = true;
    fn stamp_ns(&self) -> Option<u64> {
        Some(self.publish_ns)
    }
    fn sequence(&self) -> Option<(u64, u64, u64)> {
        // Scans the board or the link lost are in the sequence too, and
        // counted by tactile_ctl in `frames_dropped`.
        Some((0, u64::from(self.seq), u64::from(self.frames_dropped)))
    }
}
impl Recordable for arm::ArmState {
    fn stamp_ns(&self) -> Option<u64> {
        Some(self.time_ns)
    }
}
impl Recordable for arm::ArmCommand {
    fn stamp_ns(&self) -> Option<u64> {
        Some(self.sent_ns)
    }
}
impl Recordable for arm::ArmReply {
    fn stamp_ns(&self) -> Option<u64> {
        Some(self.time_ns)
    }
}
impl Recordable for health::Health {
    const SEQUENCED: bool = true;
    fn stamp_ns(&self) -> Option<u64> {
        Some(self.time_ns)
    }
    fn sequence(&self) -> Option<(u64, u64, u64)> {
        Some((self.epoch ^ u64::from(self.pid), self.seq, 0))
    }
}
impl Recordable for health::EStop {
    fn stamp_ns(&self) -> Option<u64> {
        Some(self.time_ns)
    }
}
impl Recordable for emu::WorldState {
    fn stamp_ns(&self) -> Option<u64> {
        None
    }
}
impl Recordable for emu::EmuControl {
    fn stamp_ns(&self) -> Option<u64> {
        None
    }
}
impl Recordable for emu::EmuProbe {
    fn stamp_ns(&self) -> Option<u64> {
        Some(self.t_ns)
    }
}
impl Recordable for teleop::TeleopState {
    const SEQUENCED: bool = true;
    fn stamp_ns(&self) -> Option<u64> {
        Some(self.time_ns)
    }
    fn sequence(&self) -> Option<(u64, u64, u64)> {
        Some((self.epoch, self.cycle, 0))
    }
}
impl Recordable for dial::DialTimeline {
    const SEQUENCED: bool = true;
    fn stamp_ns(&self) -> Option<u64> {
        Some(self.time_ns)
    }
    fn sequence(&self) -> Option<(u64, u64, u64)> {
        Some((self.run_start_ns, self.seq, 0))
    }
}

/// Counts of one channel, kept by the drain thread.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SourceCounts {
    /// Samples received.
    pub received: u64,
    /// Samples missing from a sequence (the recorder did not drain in time).
    pub gaps: u64,
}

/// One subscriber of the recording.
pub trait Source {
    /// Takes every sample waiting, at `now_ns`, into `out`; returns an
    /// error only when the subscriber itself fails.
    fn drain(&mut self, now_ns: u64, out: &mut Vec<Msg>) -> Result<(), String>;
    /// Its counts so far.
    fn counts(&self) -> SourceCounts;
}

/// Gap detection per stream: the last sequence number and excused total.
#[derive(Debug, Default)]
pub struct Gaps {
    last: HashMap<u64, (u64, u64)>,
}

impl Gaps {
    /// Sees sample `seq` of `stream`; returns how many samples went
    /// missing before it (0 for the first of a stream, or one that counts
    /// backwards: a restarted publisher).
    pub fn see(&mut self, stream: u64, seq: u64, excused: u64) -> u64 {
        let missing = match self.last.get(&stream) {
            Some(&(prev, prev_excused)) if seq > prev => {
                let gap = seq - prev - 1;
                gap.saturating_sub(excused.saturating_sub(prev_excused))
            }
            _ => 0,
        };
        self.last.insert(stream, (seq, excused));
        missing
    }
}

struct Sub<T: Recordable> {
    sub: Subscriber<IpcService, T, ()>,
    channel: usize,
    gaps: Gaps,
    counts: SourceCounts,
    name: &'static str,
}

impl<T: Recordable> Source for Sub<T> {
    fn drain(&mut self, now_ns: u64, out: &mut Vec<Msg>) -> Result<(), String> {
        loop {
            match self.sub.receive() {
                Ok(Some(sample)) => {
                    let s: T = *sample;
                    drop(sample);
                    self.counts.received += 1;
                    if let Some((stream, seq, excused)) = s.sequence() {
                        self.counts.gaps += self.gaps.see(stream, seq, excused);
                    }
                    out.push(Msg {
                        channel: self.channel,
                        time_ns: s.stamp_ns().unwrap_or(now_ns),
                        payload: Box::new(s),
                    });
                }
                Ok(None) => return Ok(()),
                Err(e) => return Err(format!("receive on {}: {e:?}", self.name)),
            }
        }
    }
    fn counts(&self) -> SourceCounts {
        self.counts
    }
}

/// One recordable service.
#[derive(Clone, Copy)]
pub struct ChannelSpec {
    /// The service (its name is the MCAP topic).
    pub service: PubSub,
    /// Whether its type has a sequence number the recorder checks for gaps.
    pub checks_gaps: bool,
    schema_name: fn() -> &'static str,
    schema: fn() -> serde_json::Value,
    open: OpenFn,
}

/// Opens a service's subscriber as channel number `usize`.
type OpenFn = fn(&Ipc, &PubSub, usize) -> Result<Box<dyn Source>, String>;

impl Debug for ChannelSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ChannelSpec")
            .field("service", &self.service.name)
            .finish_non_exhaustive()
    }
}

impl ChannelSpec {
    fn of<T: Recordable>(service: PubSub) -> Self {
        Self {
            service,
            checks_gaps: T::SEQUENCED,
            schema_name: schema_name::<T>,
            schema: schema_of::<T>,
            open: open::<T>,
        }
    }

    /// The schema's name: the shm type's versioned name (`dex.HandState.v2`).
    pub fn schema_name(&self) -> &'static str {
        (self.schema_name)()
    }

    /// The JSON Schema of a sample, as written to the recording.
    pub fn schema(&self) -> serde_json::Value {
        (self.schema)()
    }

    /// Subscribes on `ipc` as channel `channel` of a recording.
    pub fn open(&self, ipc: &Ipc, channel: usize) -> Result<Box<dyn Source>, String> {
        (self.open)(ipc, &self.service, channel)
    }
}

fn schema_name<T: Recordable>() -> &'static str {
    // SAFETY: `type_name` has no precondition; it is `unsafe` in iceoryx2
    // because implementing it wrongly breaks type checks, not calling it.
    unsafe { <T as ZeroCopySend>::type_name() }
}

fn schema_of<T: Recordable>() -> serde_json::Value {
    // Every subschema inline (no `$ref`s), so any viewer reads it whole.
    let mut s = schemars::generate::SchemaSettings::draft2020_12()
        .with(|s| s.inline_subschemas = true)
        .into_generator()
        .into_root_schema_for::<T>();
    s.insert("title".into(), schema_name::<T>().into());
    s.to_value()
}

fn open<T: Recordable>(
    ipc: &Ipc,
    spec: &PubSub,
    channel: usize,
) -> Result<Box<dyn Source>, String> {
    let sub = ipc
        .subscriber::<T>(spec)
        .map_err(|e| format!("subscribe to {}: {e}", spec.name))?;
    Ok(Box::new(Sub {
        sub,
        channel,
        gaps: Gaps::default(),
        counts: SourceCounts::default(),
        name: spec.name,
    }))
}

/// Every recordable service, in the order of `shm_layout::services`.
pub fn all() -> Vec<ChannelSpec> {
    vec![
        ChannelSpec::of::<hand::HandState>(services::HAND_STATE),
        ChannelSpec::of::<hand::HandCommand>(services::HAND_COMMAND),
        ChannelSpec::of::<tactile::TactileScan>(services::TACTILE_SCAN),
        ChannelSpec::of::<arm::ArmState>(services::ARM_STATE),
        ChannelSpec::of::<arm::ArmCommand>(services::ARM_COMMAND),
        ChannelSpec::of::<arm::ArmReply>(services::ARM_REPLY),
        ChannelSpec::of::<health::Health>(services::SYSTEM_HEALTH),
        ChannelSpec::of::<health::EStop>(services::SYSTEM_ESTOP),
        ChannelSpec::of::<emu::WorldState>(services::EMU_WORLD),
        ChannelSpec::of::<emu::EmuControl>(services::EMU_CONTROL),
        ChannelSpec::of::<emu::EmuProbe>(services::EMU_PROBE),
        ChannelSpec::of::<teleop::TeleopState>(services::TELEOP_STATE),
        ChannelSpec::of::<dial::DialTimeline>(services::DIAL_TIMELINE),
    ]
}

/// The services `--services a,b,…` names (every one of [`all`] when
/// `None`), in the order given; an unknown or repeated name is refused,
/// naming the services there are.
pub fn choose(list: Option<&str>) -> anyhow::Result<Vec<ChannelSpec>> {
    let all = all();
    let Some(list) = list else { return Ok(all) };
    let names = || {
        all.iter()
            .map(|c| c.service.name)
            .collect::<Vec<_>>()
            .join(", ")
    };
    let mut chosen: Vec<ChannelSpec> = Vec::new();
    for (i, name) in list.split(',').map(str::trim).enumerate() {
        if name.is_empty() {
            anyhow::bail!(
                "--services {list:?}: name {} is empty; the services are: {}",
                i + 1,
                names()
            );
        }
        let Some(c) = all.iter().find(|c| c.service.name == name) else {
            anyhow::bail!(
                "--services: unknown service {name:?}; the services are: {}",
                names()
            );
        };
        if chosen.iter().any(|x| x.service.name == name) {
            anyhow::bail!("--services: {name:?} is named twice");
        }
        chosen.push(*c);
    }
    Ok(chosen)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_pubsub_service_but_latency_is_recordable_with_a_real_schema() {
        let all = all();
        for s in services::ALL_PUBSUB {
            assert!(
                all.iter().any(|c| c.service.name == s.name),
                "{} is not recordable",
                s.name
            );
        }
        for c in &all {
            assert!(!c.service.name.starts_with("latency/"));
            let schema = c.schema();
            assert_eq!(schema["type"], "object", "{}: {schema}", c.service.name);
            assert!(
                schema["properties"]
                    .as_object()
                    .is_some_and(|p| !p.is_empty()),
                "{}: {schema}",
                c.service.name
            );
            assert!(c.schema_name().starts_with("dex."));
        }
        let hand = all[0].schema();
        assert_eq!(hand["properties"]["cycle"]["type"], "integer", "{hand}");
        assert!(
            hand["properties"].get("_pad").is_none(),
            "padding is not in the schema"
        );
    }

    #[test]
    fn a_sample_serializes_to_what_its_schema_names() {
        let s = teleop::TeleopState::default();
        let v = serde_json::to_value(s).expect("json");
        let schema = ChannelSpec::of::<teleop::TeleopState>(services::TELEOP_STATE).schema();
        let props = schema["properties"].as_object().expect("properties");
        let keys = v.as_object().expect("object");
        for k in keys.keys() {
            assert!(props.contains_key(k), "{k} is not in the schema");
        }
        for k in props.keys() {
            assert!(keys.contains_key(k), "{k} is not in the sample");
        }
    }

    #[test]
    fn gaps_count_missing_samples_but_not_excused_ones_or_restarts() {
        let mut g = Gaps::default();
        assert_eq!(g.see(1, 10, 0), 0);
        assert_eq!(g.see(1, 11, 0), 0);
        assert_eq!(g.see(1, 14, 0), 2);
        assert_eq!(g.see(1, 17, 2), 0, "two of the missing were lost upstream");
        assert_eq!(g.see(1, 3, 2), 0, "a restart counts backwards");
        assert_eq!(g.see(2, 100, 0), 0, "another stream");
    }

    #[test]
    fn unknown_empty_or_repeated_service_names_are_refused_naming_the_services() {
        let e = choose(Some("hand/state,hand/stat"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("unknown service \"hand/stat\""), "{e}");
        assert!(e.contains("tactile/scan"), "{e}");
        let e = choose(Some("hand/state,,arm/state"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("name 2 is empty"), "{e}");
        let e = choose(Some("arm/state,arm/state")).unwrap_err().to_string();
        assert!(e.contains("named twice"), "{e}");
        let c = choose(Some("tactile/scan, hand/state")).expect("two");
        assert_eq!(c[0].service.name, "tactile/scan");
        assert_eq!(c[1].service.name, "hand/state");
        assert!(c[1].checks_gaps && !choose(Some("arm/state")).expect("one")[0].checks_gaps);
    }
}

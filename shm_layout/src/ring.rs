//! A small fixed ring of recent request outcomes, carried in a state sample
//! (`hand/state`, `arm/state`) so that no reader can miss an outcome: when
//! several requests end close together (an `ABORT` ends the program it
//! stops and itself in the same loop), each stays visible in the ring until
//! [`OutcomeRing::CAPACITY`] newer ones have ended, and a reader looks its
//! request id up with [`OutcomeRing::find`] instead of watching a single
//! "last request" slot that the next outcome overwrites.

use iceoryx2::prelude::ZeroCopySend;

/// An entry of an [`OutcomeRing`]: anything that names its request.
pub trait RingEntry: Copy {
    /// The request the entry is the outcome of (0: an empty slot).
    fn request_id(&self) -> u64;
}

/// The last `N` outcomes, oldest overwritten first. `count` is the number
/// of outcomes ever pushed; the newest is in slot `(count - 1) % N`.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct OutcomeRing<T, const N: usize> {
    /// Outcomes pushed since the publisher started.
    pub count: u64,
    /// The slots, written in turn.
    pub entries: [T; N],
}

// SAFETY: `repr(C)`, a counter and an array of entries that are themselves
// `ZeroCopySend` (plain data, no pointers): valid in any address space.
unsafe impl<T: ZeroCopySend, const N: usize> ZeroCopySend for OutcomeRing<T, N> {}

impl<T: RingEntry, const N: usize> OutcomeRing<T, N> {
    /// How many outcomes the ring keeps.
    pub const CAPACITY: usize = N;

    /// An empty ring whose slots hold `empty` (an entry with request id 0).
    pub const fn new(empty: T) -> Self {
        Self {
            count: 0,
            entries: [empty; N],
        }
    }

    /// Adds `entry` as the newest outcome, overwriting the oldest when full.
    pub fn push(&mut self, entry: T) {
        if N == 0 {
            return;
        }
        self.entries[(self.count % N as u64) as usize] = entry;
        self.count += 1;
    }

    /// The outcomes held, newest first (slots never written are skipped).
    pub fn iter(&self) -> impl Iterator<Item = &T> + '_ {
        let held = self.count.min(N as u64) as usize;
        (0..held).map(move |back| {
            let i = (self.count - 1 - back as u64) % N as u64;
            &self.entries[i as usize]
        })
    }

    /// The newest outcome, if any.
    pub fn newest(&self) -> Option<&T> {
        self.iter().next()
    }

    /// The newest outcome of request `id` (never matches id 0).
    pub fn find(&self, id: u64) -> Option<&T> {
        if id == 0 {
            return None;
        }
        self.iter().find(|e| e.request_id() == id)
    }
}

#[cfg(feature = "serde")]
impl<T: RingEntry + serde::Serialize, const N: usize> serde::Serialize for OutcomeRing<T, N> {
    /// The outcomes held, newest first.
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq(self.iter())
    }
}

#[cfg(feature = "schema")]
impl<T: RingEntry + schemars::JsonSchema, const N: usize> schemars::JsonSchema
    for OutcomeRing<T, N>
{
    fn inline_schema() -> bool {
        true
    }
    fn schema_name() -> std::borrow::Cow<'static, str> {
        format!("OutcomeRing{N}_{}", T::schema_name()).into()
    }
    fn json_schema(g: &mut schemars::SchemaGenerator) -> schemars::Schema {
        schemars::json_schema!({
            "type": "array",
            "items": g.subschema_for::<T>(),
            "maxItems": N,
            "description": "the outcomes held, newest first",
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, Clone, Copy, PartialEq)]
    struct E(u64);
    impl RingEntry for E {
        fn request_id(&self) -> u64 {
            self.0
        }
    }

    #[test]
    fn every_outcome_stays_findable_until_capacity_newer_ones_ended() {
        let mut r = OutcomeRing::<E, 4>::new(E(0));
        assert_eq!(r.newest(), None);
        assert_eq!(r.find(0), None);
        r.push(E(7));
        r.push(E(8));
        assert_eq!(r.iter().copied().collect::<Vec<_>>(), [E(8), E(7)]);
        assert_eq!(r.find(7), Some(&E(7)));
        for id in 9..=11 {
            r.push(E(id));
        }
        // 7 was overwritten by the fifth push; 8 is the oldest held.
        assert_eq!(r.find(7), None);
        assert_eq!(r.find(8), Some(&E(8)));
        assert_eq!(r.newest(), Some(&E(11)));
        assert_eq!(r.iter().count(), 4);
        assert_eq!(r.count, 5);
    }
}

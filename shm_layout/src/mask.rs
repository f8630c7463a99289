//! Sets of fingers and of finger joints, as the hand's requests and state
//! carry them: [`FingerMask`] (bit f = finger f) and [`JointMask`]
//! (bit `JOINTS_PER_FINGER * f + j` = finger f joint j). The shared-memory
//! and wire fields stay plain integers (`u8`, `u16`); these newtypes wrap
//! them where masks are computed, so no caller spells `0xF`, `1 << f` or
//! `(m >> 4 * f) & 0xF` again.

use crate::{FINGERS, JOINTS_PER_FINGER};

/// Bits of one finger's joints in a per-finger joint byte (bit j = joint j).
pub const FINGER_JOINT_BITS: u8 = (1 << JOINTS_PER_FINGER) - 1;

const _: () = assert!(FINGERS <= 8 && FINGERS * JOINTS_PER_FINGER <= 16);

/// A set of fingers: bit f = finger f (0 thumb … 3 ring). Bits above the
/// hand's fingers are never set.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct FingerMask(u8);

impl FingerMask {
    /// No finger.
    pub const NONE: Self = Self(0);
    /// Every finger of the hand.
    pub const ALL: Self = Self((1 << FINGERS) - 1);

    /// The fingers of a wire field; bits beyond the hand's fingers are dropped.
    pub const fn from_bits(bits: u8) -> Self {
        Self(bits & Self::ALL.0)
    }
    /// The fingers of a request's `finger_mask`, where no finger means
    /// every finger (the convention of `hand/command`).
    pub const fn or_all(bits: u8) -> Self {
        let m = Self::from_bits(bits);
        if m.0 == 0 { Self::ALL } else { m }
    }
    /// Just finger `f`.
    pub const fn one(f: usize) -> Self {
        Self::from_bits(1 << f)
    }
    /// The fingers for which `pick` is true.
    pub fn from_fn(mut pick: impl FnMut(usize) -> bool) -> Self {
        Self((0..FINGERS).fold(0, |m, f| m | (u8::from(pick(f)) << f)))
    }
    /// The wire value.
    pub const fn bits(self) -> u8 {
        self.0
    }
    /// Whether finger `f` is in the set.
    pub const fn has(self, f: usize) -> bool {
        f < FINGERS && self.0 & (1 << f) != 0
    }
    /// Whether no finger is in the set.
    pub const fn is_empty(self) -> bool {
        self.0 == 0
    }
    /// Whether the two sets share a finger.
    pub const fn meets(self, other: Self) -> bool {
        self.0 & other.0 != 0
    }
    /// Fingers in either set.
    #[must_use]
    pub const fn union(self, other: Self) -> Self {
        Self(self.0 | other.0)
    }
    /// Fingers in both sets.
    #[must_use]
    pub const fn and(self, other: Self) -> Self {
        Self(self.0 & other.0)
    }
    /// Fingers of `self` not in `other`.
    #[must_use]
    pub const fn minus(self, other: Self) -> Self {
        Self(self.0 & !other.0)
    }
    /// Adds finger `f`.
    pub fn insert(&mut self, f: usize) {
        *self = self.union(Self::one(f));
    }
    /// Removes finger `f`.
    pub fn remove(&mut self, f: usize) {
        *self = self.minus(Self::one(f));
    }
    /// How many fingers are in the set.
    pub const fn count(self) -> u32 {
        self.0.count_ones()
    }
    /// The lowest finger in the set.
    pub const fn first(self) -> Option<usize> {
        if self.0 == 0 {
            None
        } else {
            Some(self.0.trailing_zeros() as usize)
        }
    }
    /// The fingers in the set, lowest first.
    pub fn iter(self) -> impl Iterator<Item = usize> {
        (0..FINGERS).filter(move |f| self.has(*f))
    }
}

/// A set of finger joints: bit `JOINTS_PER_FINGER * f + j` = finger f
/// joint j (the joint and tendon masks of `hand/command`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct JointMask(u16);

impl JointMask {
    /// No joint.
    pub const NONE: Self = Self(0);
    /// Every joint of every finger.
    pub const ALL: Self = Self(u16::MAX >> (16 - FINGERS * JOINTS_PER_FINGER));

    /// The joints of a wire field.
    pub const fn from_bits(bits: u16) -> Self {
        Self(bits & Self::ALL.0)
    }
    /// Just finger `f` joint `j`.
    pub const fn one(f: usize, j: usize) -> Self {
        Self::from_bits(1 << (JOINTS_PER_FINGER * f + j))
    }
    /// The wire value.
    pub const fn bits(self) -> u16 {
        self.0
    }
    /// Whether no joint is in the set.
    pub const fn is_empty(self) -> bool {
        self.0 == 0
    }
    /// Whether finger `f` joint `j` is in the set.
    pub const fn has(self, f: usize, j: usize) -> bool {
        f < FINGERS && j < JOINTS_PER_FINGER && self.0 & (1 << (JOINTS_PER_FINGER * f + j)) != 0
    }
    /// Every joint of finger `f` (none for a finger the hand does not have).
    pub const fn whole_finger(f: usize) -> Self {
        if f >= FINGERS {
            return Self::NONE;
        }
        Self((FINGER_JOINT_BITS as u16) << (JOINTS_PER_FINGER * f))
    }
    /// Finger `f`'s joints in the set, bit j = joint j.
    pub const fn of_finger(self, f: usize) -> u8 {
        if f >= FINGERS {
            return 0;
        }
        ((self.0 >> (JOINTS_PER_FINGER * f)) as u8) & FINGER_JOINT_BITS
    }
    /// Adds finger `f`'s joints `joints` (bit j = joint j).
    pub fn insert_finger(&mut self, f: usize, joints: u8) {
        if f < FINGERS {
            self.0 |= u16::from(joints & FINGER_JOINT_BITS) << (JOINTS_PER_FINGER * f);
        }
    }
    /// Joints in either set.
    #[must_use]
    pub const fn union(self, other: Self) -> Self {
        Self(self.0 | other.0)
    }
    /// The fingers with at least one joint in the set.
    pub fn fingers(self) -> FingerMask {
        FingerMask::from_fn(|f| self.of_finger(f) != 0)
    }
    /// The lowest joint in the set, as (finger, joint).
    pub const fn first(self) -> Option<(usize, usize)> {
        if self.0 == 0 {
            return None;
        }
        let b = self.0.trailing_zeros() as usize;
        Some((b / JOINTS_PER_FINGER, b % JOINTS_PER_FINGER))
    }
    /// The joints in the set as (finger, joint), finger by finger.
    pub fn iter(self) -> impl Iterator<Item = (usize, usize)> {
        (0..FINGERS)
            .flat_map(|f| (0..JOINTS_PER_FINGER).map(move |j| (f, j)))
            .filter(move |&(f, j)| self.has(f, j))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_empty_request_mask_means_every_finger() {
        assert_eq!(FingerMask::or_all(0), FingerMask::ALL);
        assert_eq!(FingerMask::or_all(0xF0), FingerMask::ALL);
        assert_eq!(FingerMask::or_all(0b0101).bits(), 0b0101);
        assert_eq!(FingerMask::ALL.bits(), 0xF);
    }

    #[test]
    fn finger_sets_combine_and_list_their_fingers() {
        let a = FingerMask::from_fn(|f| f % 2 == 0);
        assert_eq!(a.iter().collect::<Vec<_>>(), [0, 2]);
        assert_eq!(a.count(), 2);
        assert_eq!(a.first(), Some(0));
        assert!(a.meets(FingerMask::one(2)));
        assert!(!a.meets(FingerMask::one(1)));
        assert_eq!(a.minus(FingerMask::one(0)), FingerMask::one(2));
        let mut b = FingerMask::NONE;
        b.insert(3);
        b.insert(1);
        b.remove(3);
        assert_eq!(b, FingerMask::one(1));
        assert!(!FingerMask::ALL.has(FINGERS));
    }

    #[test]
    fn joint_masks_address_finger_nibbles() {
        let m = JointMask::from_bits(0x0230);
        assert_eq!(m.of_finger(0), 0);
        assert_eq!(m.of_finger(1), 0x3);
        assert_eq!(m.of_finger(2), 0x2);
        assert_eq!(m.fingers().bits(), 0b0110);
        assert_eq!(m.first(), Some((1, 0)));
        assert!(m.has(2, 1) && !m.has(2, 0));
        assert_eq!(m.iter().collect::<Vec<_>>(), [(1, 0), (1, 1), (2, 1)]);
        let mut n = JointMask::NONE;
        n.insert_finger(3, 0xFF);
        assert_eq!(n.bits(), 0xF000);
        assert_eq!(JointMask::one(3, 3), JointMask::from_bits(0x8000));
        assert_eq!(JointMask::ALL.bits(), 0xFFFF);
    }
}

//! `dexctl teleop`: driving the hand and the arm live from a touch surface
//! through the whole-body IK. [`drive`] streams the IK's joint targets to
//! the devices and reads back what they reached.

pub mod drive;

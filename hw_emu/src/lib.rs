//! hw_emu: emulators of the finger controllers (CAN hand bus), the tactile
//! board and the PUMA 560's VAL-II controller (serial PTYs), over a world of
//! objects. Each emulator speaks its device's real protocol on the real
//! transport, with the codec of the controller that owns the device, so a
//! controller cannot tell it from the hardware except by what it reports.

pub mod finger_nodes;
pub mod probe;
pub mod process;
pub mod pty;
pub mod puma;
pub mod tactile_board;
pub mod world;

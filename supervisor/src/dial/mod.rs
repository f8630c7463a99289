//! The DIAL engine: task scripts for the hand and the arm, drawn as diagrams
//! in plain text, loaded and checked before anything moves, then run tick by
//! tick on a logical clock. The language is described in docs/dial.md; the
//! § numbers in this engine's comments are that document's sections.
//!
//! The pipeline follows the data: [`lexer`] (lines, comments, tokens) →
//! [`parse`] (definitions, execution lines, blocks, directive lines) →
//! [`check`] (instruction table [`instr`], names from the [`library`],
//! [`directives`] and [`predicate`]s, resource conflicts, sub-scripts) →
//! a [`program::Program`] → [`schedule`] (the nominal timetable) and
//! [`engine`] (the scheduler that drives a [`backend::Backend`] with an
//! injected [`clock::Clock`]; [`sim`] is the simulated pair, [`progress`]
//! what it reports as it goes, [`timeline`] that as `dial/timeline` on
//! shared memory) → [`cli`].
//!
//! Choices the language leaves open, as made here (docs/dial.md lists them too):
//! - Definitions may appear anywhere in a script; an execution line may name
//!   an event defined further down.
//! - An execution line needs at least one blank between the event name and
//!   its time field; a line that starts with a blank and holds anything but
//!   comments is an error (DIAL lines start in column 1).
//! - `@tick` and `@stretch_limit` take effect from where they stand, for the
//!   rest of the script and the scripts it runs; a sub-script's settings end
//!   with it. `--tick-ms` overrides every `@tick`.
//! - `@repeat` applies to the next block; comment lines and definitions may
//!   stand between, another directive may not.
//! - `hand_pose` accepts a pose of the library or one that a `save_pose`
//!   definition of the same script stores; whether it has been stored before
//!   the pose is used is known only at run time.
//! - `puma_command` accepts the monitor commands of the controller (ABORT, EX,
//!   EXECUTE, DO, HERE, WHERE, SPEED, STATUS, LISTL, ALTER); `EX prog` needs
//!   the program, `DO MOVE loc`/`DO MOVES loc` the location, in models/val2.
//! - `puma_mut_force` with no arguments watches every tendon pair at 200 cN;
//!   `puma_mut_tact` with none stops at the first taxel in contact.
//! - Recursion through `@run`/`@if` is bounded statically: both branches of
//!   every `@if` are loaded, at most 16 deep.
//! - A predicate's `contact(E)`/`reached(E)` is false while E has not ended
//!   an occurrence yet.

pub mod backend;
pub mod check;
pub mod cli;
pub mod clock;
pub mod devices;
pub mod diag;
pub mod directives;
pub mod engine;
pub mod instr;
pub mod lexer;
pub mod library;
pub mod parse;
pub mod predicate;
pub mod program;
pub mod progress;
pub mod resolve;
pub mod schedule;
pub mod sim;
pub mod timeline;
pub mod wire;

pub use check::{load_file, load_str};
pub use diag::{Diag, Diagnostics, ErrorKind};
pub use library::{Library, LibraryPaths};
pub use program::Program;

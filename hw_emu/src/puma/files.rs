//! The controller's store: programs and locations loaded from VAL-II text
//! files (`models/val2/`) at start-up. The files are read by
//! [`arm_bridge::val2_files`] (shared with the DIAL checker, so both accept
//! the same files); here each program line becomes an instruction of the
//! controller's interpreter. Every error names the file and line and says
//! what was expected.

use std::collections::HashMap;
use std::path::Path;

use arm_bridge::protocol::Location;
use arm_bridge::val2_files::{self, Val2File};

use super::instr::{self, Instr};

/// Why a VAL-II file could not be loaded (the reader's error: file, line, what).
pub use arm_bridge::val2_files::Val2FileError as LoadError;

/// One instruction of a stored program with the line it came from.
#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    /// 1-based line in the file.
    pub line: usize,
    /// The instruction.
    pub instr: Instr,
}

/// The programs and locations stored in the controller.
#[derive(Debug, Clone, Default)]
pub struct Library {
    /// Programs by (lower-case) name.
    pub programs: HashMap<String, Vec<Step>>,
    /// Locations by (lower-case) name.
    pub locations: HashMap<String, Location>,
}

impl Library {
    /// Parses the text of one file into this library (`file` names it in errors).
    pub fn load_str(&mut self, text: &str, file: &str) -> Result<(), LoadError> {
        self.add(Val2File::parse(text, file)?, file)
    }

    /// Adds what a file holds, interpreting each program line.
    fn add(&mut self, parsed: Val2File, file: &str) -> Result<(), LoadError> {
        for p in parsed.programs {
            let steps = p
                .body
                .into_iter()
                .map(|(line, text)| {
                    instr::parse(&text)
                        .map(|instr| Step { line, instr })
                        .map_err(|e| LoadError::Syntax {
                            file: file.to_string(),
                            line,
                            message: format!("not a program instruction ({e}): {text:?}"),
                        })
                })
                .collect::<Result<_, _>>()?;
            self.programs.insert(p.name, steps);
        }
        self.locations.extend(parsed.locations);
        Ok(())
    }

    /// Loads every `.v2` file of a directory (sorted by name), or one file.
    pub fn load_path(&mut self, path: &Path) -> Result<(), LoadError> {
        for f in val2_files::files_at(path)? {
            self.add(Val2File::load(&f)?, &f.display().to_string())?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn loads_programs_and_locations() {
        let mut lib = Library::default();
        lib.load_str(
            ".PROGRAM pick()\n  SPEED 50 ; slow\n  APPRO obj, 100\n  MOVES obj\n  TYPE \"a;b\"\n.END\n\
             .LOCATIONS\nobj 500 0 400 0 180 0\n.END\nhome, 400, 100, 900, 0, 180, 0\n",
            "t.v2",
        )
        .unwrap();
        let p = &lib.programs["pick"];
        assert_eq!(p.len(), 4);
        assert_eq!(p[1].line, 3);
        assert_eq!(p[3].instr, Instr::Type("a;b".into()));
        assert_eq!(lib.locations["obj"].pos_mm, [500.0, 0.0, 400.0]);
        assert_eq!(lib.locations["home"].oat_deg, [0.0, 180.0, 0.0]);
    }

    #[test]
    fn errors_name_file_and_line() {
        let mut lib = Library::default();
        let e = lib
            .load_str(".PROGRAM p()\nMOVE a\nFLY b\n.END\n", "x.v2")
            .unwrap_err();
        assert!(
            e.to_string()
                .starts_with("x.v2:3: not a program instruction"),
            "{e}"
        );
        let e = lib.load_str("a 1 2 3\n", "l.v2").unwrap_err();
        assert!(e.to_string().contains("l.v2:1: expected six values"), "{e}");
        let e = lib.load_str(".PROGRAM p()\nMOVE a\n", "y.v2").unwrap_err();
        assert!(e.to_string().contains("missing `.END`"), "{e}");
    }
}

//! The VAL-II text files the controller stores (`models/val2/*.v2`), read
//! once for everyone: programs (`.PROGRAM name()` … `.END`) and locations
//! (`name X Y Z O A T`, bare or in a `.LOCATIONS` … `.END` block). The
//! emulated controller interprets the program lines; the DIAL checker only
//! needs the names. Both read the files through [`Val2File::parse`], so a
//! file one accepts the other accepts too.
//!
//! `;` starts a comment (outside a quoted string); names are
//! case-insensitive (held lower case). Every error names the file and line
//! and says what was expected.

use std::path::{Path, PathBuf};

use crate::protocol::Location;

/// A program stored in a file: its name and its instruction lines, not yet
/// interpreted.
#[derive(Debug, Clone, PartialEq)]
pub struct StoredProgram {
    /// The name, lower case.
    pub name: String,
    /// 1-based line of `.PROGRAM`.
    pub line: usize,
    /// The instruction lines: (1-based line, text without comment, trimmed).
    pub body: Vec<(usize, String)>,
}

/// What one VAL-II file holds, in file order.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Val2File {
    /// The programs.
    pub programs: Vec<StoredProgram>,
    /// The locations: (name lower case, value).
    pub locations: Vec<(String, Location)>,
}

/// Why a VAL-II file could not be read.
#[derive(Debug, thiserror::Error)]
pub enum Val2FileError {
    /// The file or directory could not be read.
    #[error("{path}: cannot read: {source}")]
    Io {
        /// The path.
        path: String,
        /// What the OS said.
        source: std::io::Error,
    },
    /// A line is not valid.
    #[error("{file}:{line}: {message}")]
    Syntax {
        /// The file.
        file: String,
        /// 1-based line.
        line: usize,
        /// What was expected and what was found.
        message: String,
    },
}

/// A program or location name: a letter, then letters, digits, `_` or `.`;
/// lower-cased. `None` when `s` is not a name.
pub fn stored_name(s: &str) -> Option<String> {
    let s = s.trim();
    let mut chars = s.chars();
    let ok = chars.next().is_some_and(|c| c.is_ascii_alphabetic())
        && chars.all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '.');
    ok.then(|| s.to_ascii_lowercase())
}

/// The line without its `;` comment (a `;` inside a quoted string stays).
pub fn strip_comment(line: &str) -> &str {
    let mut quoted = false;
    for (i, c) in line.char_indices() {
        match c {
            '"' => quoted = !quoted,
            ';' if !quoted => return &line[..i],
            _ => {}
        }
    }
    line
}

fn location_line(s: &str) -> Result<(String, Location), String> {
    let cleaned = s.replace(',', " ");
    let mut words = cleaned.split_whitespace();
    let name = words.next().unwrap_or("");
    let name =
        stored_name(name).ok_or_else(|| format!("expected a location name, found {name:?}"))?;
    let values: Vec<f64> = words
        .map(|w| {
            w.parse::<f64>()
                .map_err(|_| format!("expected a number, found {w:?}"))
        })
        .collect::<Result<_, _>>()?;
    let v: [f64; 6] = values
        .try_into()
        .map_err(|v: Vec<f64>| format!("expected six values X Y Z O A T, found {}", v.len()))?;
    Ok((name, Location::from_values(v)))
}

/// The block a line is in.
enum Block {
    None,
    Program(StoredProgram),
    Locations,
}

impl Val2File {
    /// Parses the text of one file (`file` names it in errors).
    pub fn parse(text: &str, file: &str) -> Result<Self, Val2FileError> {
        let err = |line: usize, message: String| Val2FileError::Syntax {
            file: file.to_string(),
            line,
            message,
        };
        let mut out = Self::default();
        let mut block = Block::None;
        for (i, raw) in text.lines().enumerate() {
            let n = i + 1;
            let line = strip_comment(raw).trim();
            if !line.is_empty() {
                block = out.line(block, n, line).map_err(|m| err(n, m))?;
            }
        }
        match block {
            Block::None => Ok(out),
            _ => Err(err(
                text.lines().count(),
                "the file ends inside a block: missing `.END`".into(),
            )),
        }
    }

    /// Takes one non-empty line in `block`; returns the block the next line is in.
    fn line(&mut self, block: Block, n: usize, line: &str) -> Result<Block, String> {
        let upper = line.to_ascii_uppercase();
        let outside = |what: &str| match block {
            Block::None => Ok(()),
            _ => Err(format!("`{what}` inside another block: missing `.END`")),
        };
        if let Some(rest) = upper.strip_prefix(".PROGRAM") {
            outside(".PROGRAM")?;
            let rest = line[line.len() - rest.len()..].trim();
            let base = rest.split('(').next().unwrap_or("");
            let name = stored_name(base)
                .ok_or_else(|| format!("expected a program name, found {rest:?}"))?;
            return Ok(Block::Program(StoredProgram {
                name,
                line: n,
                body: Vec::new(),
            }));
        }
        if upper == ".LOCATIONS" {
            outside(".LOCATIONS")?;
            return Ok(Block::Locations);
        }
        if upper == ".END" {
            return match block {
                Block::Program(p) => {
                    self.programs.push(p);
                    Ok(Block::None)
                }
                Block::Locations => Ok(Block::None),
                Block::None => Err("`.END` without a block".into()),
            };
        }
        match block {
            Block::Program(mut p) => {
                p.body.push((n, line.to_string()));
                Ok(Block::Program(p))
            }
            other => {
                self.locations.push(location_line(line)?);
                Ok(other)
            }
        }
    }

    /// Reads one file.
    pub fn load(path: &Path) -> Result<Self, Val2FileError> {
        let text = std::fs::read_to_string(path).map_err(|source| Val2FileError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::parse(&text, &path.display().to_string())
    }
}

/// The VAL-II files at `path`: every `.v2` file of a directory, sorted by
/// name, or `path` itself when it is a file.
pub fn files_at(path: &Path) -> Result<Vec<PathBuf>, Val2FileError> {
    if !path.is_dir() {
        return Ok(vec![path.to_path_buf()]);
    }
    let io = |source| Val2FileError::Io {
        path: path.display().to_string(),
        source,
    };
    let mut files = Vec::new();
    for entry in std::fs::read_dir(path).map_err(io)? {
        let p = entry.map_err(io)?.path();
        if p.extension().is_some_and(|x| x == "v2") {
            files.push(p);
        }
    }
    files.sort();
    Ok(files)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn programs_keep_their_lines_and_locations_their_values() {
        let f = Val2File::parse(
            "; header\n.PROGRAM Pick()\n  SPEED 50 ; slow\n  TYPE \"a;b\"\n.END\n\
             .LOCATIONS\nobj 500 0 400 0 180 0\n.END\nhome, 400, 100, 900, 0, 180, 0\n",
            "t.v2",
        )
        .unwrap();
        assert_eq!(f.programs.len(), 1);
        let p = &f.programs[0];
        assert_eq!((p.name.as_str(), p.line), ("pick", 2));
        assert_eq!(
            p.body,
            vec![(3, "SPEED 50".to_string()), (4, "TYPE \"a;b\"".to_string())]
        );
        assert_eq!(f.locations[0].0, "obj");
        assert_eq!(f.locations[1].1.oat_deg, [0.0, 180.0, 0.0]);
    }

    #[test]
    fn errors_name_file_line_and_what_was_expected() {
        let e = Val2File::parse("a 1 2 3\n", "l.v2").unwrap_err();
        assert!(e.to_string().contains("l.v2:1: expected six values"), "{e}");
        let e = Val2File::parse(".PROGRAM p()\nMOVE a\n", "y.v2").unwrap_err();
        assert!(e.to_string().contains("missing `.END`"), "{e}");
        let e = Val2File::parse(".END\n", "z.v2").unwrap_err();
        assert!(e.to_string().starts_with("z.v2:1: `.END` without"), "{e}");
        let e = Val2File::parse(".PROGRAM p()\n.LOCATIONS\n", "w.v2").unwrap_err();
        assert!(
            e.to_string().starts_with("w.v2:2: `.LOCATIONS` inside"),
            "{e}"
        );
    }

    #[test]
    fn names_start_with_a_letter() {
        assert_eq!(stored_name(" Pick_1.a "), Some("pick_1.a".into()));
        assert_eq!(stored_name("1abc"), None);
        assert_eq!(stored_name("a-b"), None);
    }
}

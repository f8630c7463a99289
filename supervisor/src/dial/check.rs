//! The load-time checker: turns a parsed script into a [`Program`] or the
//! full list of its errors. Definitions are resolved against the
//! instruction table and the library (poses, VAL-II programs and
//! locations), execution lines against the definitions, blocks are checked
//! for resource conflicts, and scripts named by `@run`/`@if` (both
//! branches) are loaded and checked too — nothing moves before all of it
//! passes.
//!
//! Bounded for any input: a resource conflict is reported once per
//! occurrence (against the occurrence it overlaps that ends last), found by
//! a sweep that keeps, per resource, only that occurrence (time
//! O(occurrences × resources)); at most [`MAX_DIAGNOSTICS`] diagnostics are
//! kept and the rest only counted.
//!
//! Recursion is bounded statically: the tree of scripts reachable through
//! `@run` and `@if` may be at most [`MAX_DEPTH`] deep. Loads are memoized
//! per (file, depth), so a script that branches into itself costs one load
//! per level, not one per path.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use super::diag::{Diag, Diagnostics, ErrorKind, MAX_DIAGNOSTICS, Source};
use super::directives::{self, Directive, ScriptRef};
use super::instr::{self, Resources, describe};
use super::lexer::Tok;
use super::library::Library;
use super::parse::{self, ExecLine, Item};
use super::program::{Block, Event, Occ, Program, Step};
use super::resolve;

/// How deep `@run`/`@if` may nest (§6).
pub const MAX_DEPTH: usize = 16;

/// Loads and checks the script at `path`.
pub fn load_file(path: &Path, lib: &Library) -> Result<Arc<Program>, Diagnostics> {
    let text = std::fs::read_to_string(path).map_err(|e| {
        let s = Source::new(path.display().to_string(), "");
        Diagnostics(
            vec![Diag::new(
                ErrorKind::MissingScript,
                &s,
                0..0,
                format!("expected a readable script, found: {e}"),
                "cannot read",
            )],
            0,
        )
    })?;
    let dir = path.parent().unwrap_or(Path::new(".")).to_path_buf();
    load_str(&path.display().to_string(), &text, &dir, lib)
}

/// Loads and checks `text` (named `name`); `@run` paths are relative to `dir`.
pub fn load_str(
    name: &str,
    text: &str,
    dir: &Path,
    lib: &Library,
) -> Result<Arc<Program>, Diagnostics> {
    let mut loader = Loader {
        lib,
        next_id: 0,
        memo: HashMap::new(),
        errors: Errors::default(),
    };
    let program = loader.load(Source::new(name, text), dir, 0);
    if loader.errors.is_empty() {
        return Ok(program);
    }
    let Errors {
        list: mut errors,
        dropped,
    } = loader.errors;
    // Source order within each file; files in the order their first error was found.
    let mut files: Vec<String> = Vec::new();
    for e in &errors {
        if !files.contains(&e.source.name) {
            files.push(e.source.name.clone());
        }
    }
    errors.sort_by_key(|e| {
        let file = files.iter().position(|f| *f == e.source.name).unwrap_or(0);
        (file, e.span.start)
    });
    let omitted = errors.len().saturating_sub(MAX_DIAGNOSTICS) + dropped;
    errors.truncate(MAX_DIAGNOSTICS);
    Err(Diagnostics(errors, omitted))
}

/// The errors of a load: kept up to a multiple of [`MAX_DIAGNOSTICS`] (so
/// that sorting still finds the first ones in source order), then counted.
#[derive(Default)]
struct Errors {
    list: Vec<Diag>,
    dropped: usize,
}

impl Errors {
    const KEEP: usize = 8 * MAX_DIAGNOSTICS;

    fn push(&mut self, d: Diag) {
        if self.list.len() < Self::KEEP {
            self.list.push(d);
        } else {
            self.dropped += 1;
        }
    }

    fn extend(&mut self, ds: impl IntoIterator<Item = Diag>) {
        for d in ds {
            self.push(d);
        }
    }

    fn len(&self) -> usize {
        self.list.len() + self.dropped
    }

    fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

struct Loader<'a> {
    lib: &'a Library,
    next_id: usize,
    memo: HashMap<(PathBuf, usize), Option<Arc<Program>>>,
    errors: Errors,
}

impl Loader<'_> {
    fn load(&mut self, source: Arc<Source>, dir: &Path, depth: usize) -> Arc<Program> {
        let (parsed, errors) = parse::parse(&source);
        self.errors.extend(errors);
        let (events, index) = self.definitions(&source, &parsed.defs);
        let lookup = |n: &str| index.get(n).copied().flatten();
        let mut steps = Vec::new();
        let mut pending: Option<(Directive, usize, std::ops::Range<usize>)> = None;
        for item in &parsed.items {
            match item {
                Item::Block(lines) => {
                    let block = self.block(&source, lines, &events, &index);
                    steps.push(match pending.take() {
                        Some((Directive::Repeat(times), ..)) => Step::Block { times, block },
                        Some((Directive::RepeatUntil(pred, max), line, _)) => Step::RepeatUntil {
                            line,
                            pred,
                            max,
                            block,
                        },
                        _ => Step::Block { times: 1, block },
                    });
                }
                Item::Directive(d) => {
                    if let Some((_, _, span)) = pending.take() {
                        self.errors.push(repeat_without_block(&source, span));
                    }
                    let directive = match directives::parse(&source, d, &lookup) {
                        Ok(x) => x,
                        Err(e) => {
                            self.errors.push(e);
                            continue;
                        }
                    };
                    match directive {
                        Directive::Tick(t) => steps.push(Step::Tick(t)),
                        Directive::StretchLimit(t) => steps.push(Step::StretchLimit(t)),
                        Directive::Repeat(_) | Directive::RepeatUntil(..) => {
                            pending = Some((directive, d.line, d.span.clone()));
                        }
                        Directive::Run(r) => {
                            if let Some(program) = self.sub(&source, dir, &r, depth) {
                                steps.push(Step::Run {
                                    line: d.line,
                                    program,
                                });
                            }
                        }
                        Directive::If(pred, a, b) => {
                            let then = self.sub(&source, dir, &a, depth);
                            let otherwise = match b {
                                None => Some(None),
                                Some(b) => self.sub(&source, dir, &b, depth).map(Some),
                            };
                            if let (Some(then), Some(otherwise)) = (then, otherwise) {
                                steps.push(Step::If {
                                    line: d.line,
                                    pred,
                                    then,
                                    otherwise,
                                });
                            }
                        }
                    }
                }
            }
        }
        if let Some((_, _, span)) = pending {
            self.errors.push(repeat_without_block(&source, span));
        }
        self.next_id += 1;
        Arc::new(Program {
            id: self.next_id,
            source,
            events,
            steps,
        })
    }

    /// Resolves the definitions; the index maps every defined name to its
    /// event, or to None when the definition itself was in error (so that
    /// its uses don't raise a second, misleading error).
    fn definitions(
        &mut self,
        source: &Arc<Source>,
        defs: &[parse::Def],
    ) -> (Vec<Event>, HashMap<String, Option<usize>>) {
        let saved: Vec<String> = defs
            .iter()
            .filter(|d| d.instr == "save_pose")
            .filter_map(|d| match d.args.first().map(|a| &a.tok) {
                Some(Tok::Str(s)) => Some(s.clone()),
                _ => None,
            })
            .collect();
        let mut events: Vec<Event> = Vec::new();
        let mut index: HashMap<String, Option<usize>> = HashMap::new();
        let mut first_def: HashMap<&str, &parse::Def> = HashMap::new();
        for d in defs {
            if let Some(first) = first_def.get(d.name.as_str()) {
                self.errors.push(
                    Diag::new(
                        ErrorKind::DuplicateEvent,
                        source,
                        d.name_span.clone(),
                        format!(
                            "expected a new event name, found `{}` already defined on line {}",
                            d.name, first.line
                        ),
                        format!("defined again here, on line {}", d.line),
                    )
                    .with_other(
                        first.name_span.clone(),
                        format!("first defined here, on line {}", first.line),
                    ),
                );
                continue;
            }
            first_def.insert(&d.name, d);
            let Some(spec) = instr::lookup(&d.instr) else {
                let names: Vec<&str> = instr::TABLE.iter().map(|s| s.name).collect();
                self.errors.push(
                    Diag::new(
                        ErrorKind::UnknownInstruction,
                        source,
                        d.instr_span.clone(),
                        format!("expected an instruction, found `{}`", d.instr),
                        "not in the instruction table",
                    )
                    .with_help(format!("instructions: {}", names.join(", "))),
                );
                index.insert(d.name.clone(), None);
                continue;
            };
            match resolve::resolve(
                source,
                spec,
                d.instr_span.clone(),
                &d.args,
                self.lib,
                &saved,
            ) {
                Ok(r) => {
                    index.insert(d.name.clone(), Some(events.len()));
                    events.push(Event {
                        name: d.name.clone(),
                        instr_name: r.spec.name,
                        instr: r.instr,
                        length: r.spec.length,
                        drives: r.drives,
                        line: d.line,
                    });
                }
                Err(e) => {
                    self.errors.push(e);
                    index.insert(d.name.clone(), None);
                }
            }
        }
        (events, index)
    }

    fn block(
        &mut self,
        source: &Arc<Source>,
        lines: &[ExecLine],
        events: &[Event],
        index: &HashMap<String, Option<usize>>,
    ) -> Block {
        let origin = lines
            .iter()
            .flat_map(|l| l.marks.iter().map(|m| m.col))
            .min()
            .unwrap_or(1);
        // (occurrence, byte offset of its `#`, byte length of its marks)
        let mut occs: Vec<(Occ, usize, usize)> = Vec::new();
        for l in lines {
            let event = match index.get(&l.event) {
                Some(Some(e)) => *e,
                Some(None) => continue,
                None => {
                    self.errors.push(
                        Diag::new(
                            ErrorKind::UndefinedEvent,
                            source,
                            l.event_span.clone(),
                            format!("expected a defined event in column 1, found `{}`", l.event),
                            "no `%` definition of this event",
                        )
                        .with_help(format!("define it: `% {} INSTRUCTION ARG...`", l.event)),
                    );
                    continue;
                }
            };
            for m in &l.marks {
                let occ = Occ {
                    event,
                    start: (m.col - origin + 1) as u32,
                    ticks: m.ticks,
                    line: l.line,
                };
                occs.push((occ, m.at, m.ticks as usize));
            }
        }
        occs.sort_by_key(|(o, ..)| (o.start, o.line));
        self.conflicts(source, &occs, events);
        Block {
            line: lines.first().map_or(0, |l| l.line),
            ticks: occs.iter().map(|(o, ..)| o.end()).max().unwrap_or(0),
            occs: occs.into_iter().map(|(o, ..)| o).collect(),
        }
    }

    /// Sweeps the occurrences (sorted by start) for overlaps on a common
    /// resource. Per resource bit, the occurrence seen so far that ends
    /// last is kept; an occurrence that starts before it ends conflicts, and
    /// is reported once (against the first such occurrence found).
    fn conflicts(&mut self, source: &Arc<Source>, occs: &[(Occ, usize, usize)], events: &[Event]) {
        let bits = Resources::BITS as usize;
        let mut last: Vec<Option<usize>> = vec![None; bits];
        for (i, (o, at, len)) in occs.iter().enumerate() {
            let b = &events[o.event];
            let mut reported = false;
            for (bit, slot) in last.iter_mut().enumerate() {
                if b.drives & (1 << bit) == 0 {
                    continue;
                }
                if let Some(j) = *slot
                    && !reported
                    && occs[j].0.end() >= o.start
                {
                    let (p, pat, plen) = &occs[j];
                    let a = &events[p.event];
                    let common = a.drives & b.drives;
                    let both = o.start.max(p.start)..=o.end().min(p.end());
                    self.errors.push(
                        Diag::new(
                            ErrorKind::ResourceConflict,
                            source,
                            *at..at + len,
                            format!(
                                "expected one event at a time on the {}, found `{}` (ticks {}-{}) \
                                 overlapping `{}` (ticks {}-{}) in ticks {}-{}",
                                describe(common),
                                b.name,
                                o.start,
                                o.end(),
                                a.name,
                                p.start,
                                p.end(),
                                both.start(),
                                both.end()
                            ),
                            format!("`{}` drives the {}", b.name, describe(b.drives)),
                        )
                        .with_other(
                            *pat..pat + plen,
                            format!("`{}` drives the {}", a.name, describe(a.drives)),
                        ),
                    );
                    reported = true;
                }
                if slot.is_none_or(|j| occs[j].0.end() < o.end()) {
                    *slot = Some(i);
                }
            }
        }
    }

    fn sub(
        &mut self,
        source: &Arc<Source>,
        dir: &Path,
        r: &ScriptRef,
        depth: usize,
    ) -> Option<Arc<Program>> {
        if depth + 1 > MAX_DEPTH {
            self.errors.push(Diag::new(
                ErrorKind::RecursionTooDeep,
                source,
                r.span.clone(),
                format!(
                    "expected @run/@if to nest at most {MAX_DEPTH} deep, found `{}` at depth {}",
                    r.path,
                    depth + 1
                ),
                "too deep",
            ));
            return None;
        }
        let path = dir.join(&r.path);
        let key = (
            std::fs::canonicalize(&path).unwrap_or_else(|_| path.clone()),
            depth + 1,
        );
        if let Some(done) = self.memo.get(&key) {
            return done.clone();
        }
        let text = match std::fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) => {
                self.errors.push(Diag::new(
                    ErrorKind::MissingScript,
                    source,
                    r.span.clone(),
                    format!(
                        "expected a readable script at {}, found: {e}",
                        path.display()
                    ),
                    "cannot read this script",
                ));
                self.memo.insert(key, None);
                return None;
            }
        };
        let sub_dir = path.parent().unwrap_or(dir).to_path_buf();
        let before = self.errors.len();
        let program = self.load(
            Source::new(path.display().to_string(), text),
            &sub_dir,
            depth + 1,
        );
        let result = (self.errors.len() == before).then_some(program);
        self.memo.insert(key, result.clone());
        result
    }
}

fn repeat_without_block(source: &Arc<Source>, span: std::ops::Range<usize>) -> Diag {
    Diag::new(
        ErrorKind::RepeatWithoutBlock,
        source,
        span,
        "expected a block of execution lines after `@repeat`, found another directive or the end of the script",
        "repeats nothing",
    )
}

//! Directive lines of the extension (§6): `@tick`, `@stretch_limit`,
//! `@repeat N`, `@repeat until PRED [max N]`, `@run "file"` and
//! `@if PRED run "a" [else run "b"]`, read from the tokens after the `@`.

use std::ops::Range;
use std::sync::Arc;
use std::time::Duration;

use super::diag::{Diag, ErrorKind, Source};
use super::lexer::{Spanned, Tok};
use super::parse::DirectiveLine;
use super::predicate::{self, Pred};

/// The most iterations of `@repeat until` when no `max` is given.
pub const DEFAULT_REPEAT_MAX: u32 = 100;

/// A script path named by `@run` or `@if`.
#[derive(Debug, Clone)]
pub struct ScriptRef {
    /// As written, relative to the naming script's directory.
    pub path: String,
    /// Where it is written.
    pub span: Range<usize>,
}

/// A parsed directive.
#[derive(Debug, Clone)]
pub enum Directive {
    /// `@tick 100ms`
    Tick(Duration),
    /// `@stretch_limit 30s`
    StretchLimit(Duration),
    /// `@repeat N`
    Repeat(u32),
    /// `@repeat until PRED [max N]`
    RepeatUntil(Pred, u32),
    /// `@run "file.dial"`
    Run(ScriptRef),
    /// `@if PRED run "a.dial" [else run "b.dial"]`
    If(Pred, ScriptRef, Option<ScriptRef>),
}

impl Directive {
    /// Whether it applies to the block that follows it.
    pub fn needs_block(&self) -> bool {
        matches!(self, Directive::Repeat(_) | Directive::RepeatUntil(..))
    }
}

struct Reader<'a> {
    source: &'a Arc<Source>,
    d: &'a DirectiveLine,
    pos: usize,
}

impl Reader<'_> {
    fn err(&self, expected: &str) -> Diag {
        let end = self.d.span.end;
        let (span, found) = match self.d.toks.get(self.pos) {
            Some(t) => (t.span.clone(), t.tok.describe()),
            None => (end..end + 1, "the end of the line".to_string()),
        };
        Diag::new(
            ErrorKind::BadDirective,
            self.source,
            span,
            format!("expected {expected}, found {found}"),
            format!("expected {expected}"),
        )
    }

    fn peek(&self) -> Option<&Tok> {
        self.d.toks.get(self.pos).map(|t| &t.tok)
    }

    fn word(&self, w: &str) -> bool {
        matches!(self.peek(), Some(Tok::Ident(x)) if x == w)
    }

    fn count(&mut self, what: &str) -> Result<u32, Diag> {
        match self.peek() {
            Some(&Tok::Int(n)) if (1..=i64::from(u32::MAX)).contains(&n) => {
                self.pos += 1;
                Ok(n as u32)
            }
            _ => Err(self.err(what)),
        }
    }

    fn duration(&mut self) -> Result<Duration, Diag> {
        let toks = &self.d.toks;
        let value = match self.peek() {
            Some(Tok::Int(v)) => *v as f64,
            Some(Tok::Num(v)) => *v,
            _ => return Err(self.err("a duration such as `100ms` or `2.5s`")),
        };
        let unit = match toks.get(self.pos + 1) {
            Some(Spanned {
                tok: Tok::Ident(u),
                span,
            }) if span.start == toks[self.pos].span.end => u.as_str(),
            _ => {
                self.pos += 1;
                return Err(self.err("the unit `ms` or `s` right after the number"));
            }
        };
        let secs = match unit {
            "ms" => value / 1000.0,
            "s" => value,
            _ => {
                self.pos += 1;
                return Err(self.err("the unit `ms` or `s`"));
            }
        };
        if !(secs > 0.0 && secs < 1.0e6) {
            return Err(self.err("a duration greater than zero"));
        }
        self.pos += 2;
        Ok(Duration::from_secs_f64(secs))
    }

    fn script(&mut self) -> Result<ScriptRef, Diag> {
        match self.d.toks.get(self.pos) {
            Some(Spanned {
                tok: Tok::Str(path),
                span,
            }) => {
                self.pos += 1;
                Ok(ScriptRef {
                    path: path.clone(),
                    span: span.clone(),
                })
            }
            _ => Err(self.err("a script path in quotes")),
        }
    }

    fn keyword(&mut self, w: &str) -> Result<(), Diag> {
        if self.word(w) {
            self.pos += 1;
            Ok(())
        } else {
            Err(self.err(&format!("`{w}`")))
        }
    }

    fn pred(&mut self, events: &dyn Fn(&str) -> Option<usize>) -> Result<Pred, Diag> {
        let mut p =
            predicate::Parser::new(self.source, &self.d.toks, self.pos, self.d.span.end, events);
        let pred = p.parse()?;
        self.pos = p.pos;
        Ok(pred)
    }

    fn done(&self) -> Result<(), Diag> {
        if self.pos == self.d.toks.len() {
            Ok(())
        } else {
            Err(self.err("the end of the directive"))
        }
    }
}

/// Parses one directive line; `events` resolves the script's event names.
pub fn parse(
    source: &Arc<Source>,
    d: &DirectiveLine,
    events: &dyn Fn(&str) -> Option<usize>,
) -> Result<Directive, Diag> {
    let mut r = Reader { source, d, pos: 0 };
    let name = match d.toks.first() {
        Some(Spanned {
            tok: Tok::Ident(n),
            span,
        }) if span.start == d.span.start + 1 => n.clone(),
        _ => return Err(r.err("a directive name right after `@`")),
    };
    r.pos = 1;
    let directive = match name.as_str() {
        "tick" => Directive::Tick(r.duration()?),
        "stretch_limit" => Directive::StretchLimit(r.duration()?),
        "repeat" if r.word("until") => {
            r.pos += 1;
            let pred = r.pred(events)?;
            let max = if r.word("max") {
                r.pos += 1;
                r.count("a count of iterations >= 1")?
            } else {
                DEFAULT_REPEAT_MAX
            };
            Directive::RepeatUntil(pred, max)
        }
        "repeat" => Directive::Repeat(r.count("a count >= 1 or `until`")?),
        "run" => Directive::Run(r.script()?),
        "if" => {
            let pred = r.pred(events)?;
            r.keyword("run")?;
            let then = r.script()?;
            let otherwise = if r.word("else") {
                r.pos += 1;
                r.keyword("run")?;
                Some(r.script()?)
            } else {
                None
            };
            Directive::If(pred, then, otherwise)
        }
        _ => {
            r.pos = 0;
            return Err(r
                .err("a directive: tick, stretch_limit, repeat, run or if")
                .with_help("directives: @tick, @stretch_limit, @repeat, @run, @if"));
        }
    };
    r.done()?;
    Ok(directive)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dial::parse::{Item, parse as parse_lines};

    fn one(text: &str) -> Result<Directive, Diag> {
        let s = Source::new("t.dial", text);
        let (p, e) = parse_lines(&s);
        assert!(e.is_empty(), "{e:?}");
        let Some(Item::Directive(d)) = p.items.first() else {
            panic!("no directive in {text:?}")
        };
        let ev = |n: &str| (n == "grab").then_some(0);
        parse(&s, d, &ev)
    }

    #[test]
    fn reads_every_directive() {
        assert!(
            matches!(one("@tick 50ms"), Ok(Directive::Tick(d)) if d == Duration::from_millis(50))
        );
        assert!(
            matches!(one("@stretch_limit 2.5s"), Ok(Directive::StretchLimit(d)) if d == Duration::from_millis(2500))
        );
        assert!(matches!(
            one("@repeat 3 /* times */"),
            Ok(Directive::Repeat(3))
        ));
        assert!(matches!(
            one("@repeat until contact(grab) max 7"),
            Ok(Directive::RepeatUntil(Pred::Contact(0), 7))
        ));
        assert!(matches!(
            one("@repeat until object_held == 1"),
            Ok(Directive::RepeatUntil(_, DEFAULT_REPEAT_MAX))
        ));
        assert!(matches!(one("@run \"sub.dial\""), Ok(Directive::Run(r)) if r.path == "sub.dial"));
        let Ok(Directive::If(_, a, Some(b))) =
            one("@if not reached(grab) run \"a.dial\" else run \"b.dial\"")
        else {
            panic!()
        };
        assert_eq!((a.path.as_str(), b.path.as_str()), ("a.dial", "b.dial"));
        assert!(matches!(
            one("@if object_held > 0 run \"a.dial\""),
            Ok(Directive::If(_, _, None))
        ));
    }

    #[test]
    fn errors_say_what_was_expected() {
        for (text, expected) in [
            (
                "@tick 100",
                "expected the unit `ms` or `s` right after the number, found the end",
            ),
            ("@tick 100 ms", "right after the number, found `ms`"),
            ("@tick 5min", "expected the unit `ms` or `s`, found `min`"),
            ("@tick 0ms", "greater than zero"),
            (
                "@repeat 0",
                "expected a count >= 1 or `until`, found the integer 0",
            ),
            (
                "@repeat until object_held == 1 max",
                "iterations >= 1, found the end of the line",
            ),
            ("@run sub", "expected a script path in quotes, found `sub`"),
            (
                "@if object_held == 1 \"a.dial\"",
                "expected `run`, found the string",
            ),
            ("@loop 3", "expected a directive: tick"),
            ("@ tick 3ms", "expected a directive name right after `@`"),
            (
                "@repeat 2 3",
                "expected the end of the directive, found the integer 3",
            ),
        ] {
            let e = one(text).unwrap_err();
            assert_eq!(e.kind, ErrorKind::BadDirective, "{text}");
            assert!(e.message.contains(expected), "{text}: {}", e.message);
        }
        let e = one("@repeat until contact(nope)").unwrap_err();
        assert_eq!(e.kind, ErrorKind::UndefinedEvent);
    }
}

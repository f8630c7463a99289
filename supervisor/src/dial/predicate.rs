//! Predicates of the extension (§6): boolean expressions over the outcomes
//! of events (`contact(E)`, `reached(E)`) and sensor readings
//! (`joint(F,J) > 2000`), joined with `not`, `and`, `or` and parentheses.
//! Parsed and resolved at load time (undefined events and unknown sensors
//! are load errors); evaluated by the scheduler against the backend.

use std::sync::Arc;

use super::diag::{Diag, ErrorKind, Source};
use super::lexer::{Spanned, Tok};

/// A sensor reading (§6 table).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Sensor {
    /// Joint angle, centidegrees.
    Joint(u8, u8),
    /// Flexor minus extensor tendon force, centinewtons.
    TendonDiff(u8, u8),
    /// Taxels over threshold on finger F's pad.
    TactileArea(u8),
    /// Summed normalized pressure on finger F's pad.
    TactileForce(u8),
    /// Wrist x, mm, arm base frame.
    WristX,
    /// Wrist y, mm.
    WristY,
    /// Wrist z, mm.
    WristZ,
    /// 1 when the fingers in contact oppose each other with force, else 0.
    ObjectHeld,
}

/// A comparison operator.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum Op {
    /// `<`
    Lt,
    /// `<=`
    Le,
    /// `>`
    Gt,
    /// `>=`
    Ge,
    /// `==`
    Eq,
    /// `!=`
    Ne,
}

/// The outcome of an event's occurrence, as predicates see it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    /// Ended normally (target reached, program done, grasp complete).
    Reached,
    /// Ended early on contact (guarded moves, move-until-touch).
    Contact,
}

impl Outcome {
    /// `reached` or `contact`, as tables and progress lines print it.
    pub fn as_str(self) -> &'static str {
        match self {
            Outcome::Reached => "reached",
            Outcome::Contact => "contact",
        }
    }
}

/// A resolved predicate; events are indices into the script's definitions.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Pred {
    /// The event's last occurrence ended on contact.
    Contact(usize),
    /// The event's last occurrence ended having reached its target.
    Reached(usize),
    /// `SENSOR OP NUMBER`.
    Cmp(Sensor, Op, f64),
    /// `not P`
    Not(Box<Pred>),
    /// `P and Q`
    And(Box<Pred>, Box<Pred>),
    /// `P or Q`
    Or(Box<Pred>, Box<Pred>),
}

/// What a predicate reads while it is evaluated.
pub trait Inputs {
    /// The outcome of event `event`'s last occurrence (None: it never ended).
    fn outcome(&mut self, event: usize) -> Option<Outcome>;
    /// The current reading of `sensor`; Err says why it can't be read.
    fn sensor(&mut self, sensor: Sensor) -> Result<f64, String>;
}

impl Pred {
    /// Evaluates against `inputs`.
    pub fn eval(&self, inputs: &mut dyn Inputs) -> Result<bool, String> {
        Ok(match self {
            Pred::Contact(e) => inputs.outcome(*e) == Some(Outcome::Contact),
            Pred::Reached(e) => inputs.outcome(*e) == Some(Outcome::Reached),
            Pred::Cmp(s, op, v) => {
                let x = inputs.sensor(*s)?;
                match op {
                    Op::Lt => x < *v,
                    Op::Le => x <= *v,
                    Op::Gt => x > *v,
                    Op::Ge => x >= *v,
                    Op::Eq => x == *v,
                    Op::Ne => x != *v,
                }
            }
            Pred::Not(p) => !p.eval(inputs)?,
            Pred::And(a, b) => a.eval(inputs)? && b.eval(inputs)?,
            Pred::Or(a, b) => a.eval(inputs)? || b.eval(inputs)?,
        })
    }
}

/// Words that end a predicate inside a directive.
const STOP_WORDS: [&str; 3] = ["max", "run", "else"];

/// A predicate parser over a directive's tokens.
#[allow(missing_debug_implementations)] // holds a resolver closure
pub struct Parser<'a> {
    source: &'a Arc<Source>,
    toks: &'a [Spanned],
    /// Index of the next token.
    pub pos: usize,
    end: usize,
    events: &'a dyn Fn(&str) -> Option<usize>,
}

impl<'a> Parser<'a> {
    /// Parses from `toks[pos]`; `end` is the byte offset of the line's end
    /// (for "found the end of the line"); `events` resolves event names.
    pub fn new(
        source: &'a Arc<Source>,
        toks: &'a [Spanned],
        pos: usize,
        end: usize,
        events: &'a dyn Fn(&str) -> Option<usize>,
    ) -> Self {
        Self {
            source,
            toks,
            pos,
            end,
            events,
        }
    }

    fn err(&self, expected: &str) -> Diag {
        let (span, found) = match self.toks.get(self.pos) {
            Some(t) => (t.span.clone(), t.tok.describe()),
            None => (self.end..self.end + 1, "the end of the line".to_string()),
        };
        Diag::new(
            ErrorKind::BadPredicate,
            self.source,
            span,
            format!("expected {expected}, found {found}"),
            "here",
        )
        .with_help(
            "a predicate is `contact(EVENT)`, `reached(EVENT)` or `SENSOR OP NUMBER`, \
             joined with not/and/or and parentheses",
        )
    }

    fn peek_word(&self) -> Option<&str> {
        match self.toks.get(self.pos).map(|t| &t.tok) {
            Some(Tok::Ident(w)) => Some(w),
            _ => None,
        }
    }

    fn eat(&mut self, p: &str) -> Result<(), Diag> {
        match self.toks.get(self.pos).map(|t| &t.tok) {
            Some(Tok::Punct(q)) if *q == p => {
                self.pos += 1;
                Ok(())
            }
            _ => Err(self.err(&format!("`{p}`"))),
        }
    }

    fn int(&mut self, what: &str, range: std::ops::Range<i64>) -> Result<u8, Diag> {
        match self.toks.get(self.pos).map(|t| &t.tok) {
            Some(Tok::Int(v)) if range.contains(v) => {
                self.pos += 1;
                Ok(*v as u8)
            }
            _ => Err(self.err(&format!("{what} {}..{}", range.start, range.end - 1))),
        }
    }

    /// `or` expression: the whole predicate.
    pub fn parse(&mut self) -> Result<Pred, Diag> {
        let mut left = self.and()?;
        while self.peek_word() == Some("or") {
            self.pos += 1;
            left = Pred::Or(Box::new(left), Box::new(self.and()?));
        }
        Ok(left)
    }

    fn and(&mut self) -> Result<Pred, Diag> {
        let mut left = self.not()?;
        while self.peek_word() == Some("and") {
            self.pos += 1;
            left = Pred::And(Box::new(left), Box::new(self.not()?));
        }
        Ok(left)
    }

    fn not(&mut self) -> Result<Pred, Diag> {
        if self.peek_word() == Some("not") {
            self.pos += 1;
            return Ok(Pred::Not(Box::new(self.not()?)));
        }
        self.atom()
    }

    fn atom(&mut self) -> Result<Pred, Diag> {
        let Some(t) = self.toks.get(self.pos) else {
            return Err(self.err("a predicate"));
        };
        let word = match &t.tok {
            Tok::Punct("(") => {
                self.pos += 1;
                let p = self.parse()?;
                self.eat(")")?;
                return Ok(p);
            }
            Tok::Ident(w) if !STOP_WORDS.contains(&w.as_str()) => w.clone(),
            _ => return Err(self.err("a predicate")),
        };
        let span = t.span.clone();
        self.pos += 1;
        let sensor = match word.as_str() {
            "contact" | "reached" => {
                self.eat("(")?;
                let Some(Spanned {
                    tok: Tok::Ident(name),
                    span,
                }) = self.toks.get(self.pos)
                else {
                    return Err(self.err("an event name"));
                };
                let Some(e) = (self.events)(name) else {
                    return Err(Diag::new(
                        ErrorKind::UndefinedEvent,
                        self.source,
                        span.clone(),
                        format!("expected a defined event, found `{name}`"),
                        "no definition of this event in this script",
                    ));
                };
                self.pos += 1;
                self.eat(")")?;
                return Ok(if word == "contact" {
                    Pred::Contact(e)
                } else {
                    Pred::Reached(e)
                });
            }
            "joint" | "tendon_diff" => {
                self.eat("(")?;
                let f = self.int("a finger", 0..4)?;
                self.eat(",")?;
                let j = self.int("a joint", 0..4)?;
                self.eat(")")?;
                if word == "joint" {
                    Sensor::Joint(f, j)
                } else {
                    Sensor::TendonDiff(f, j)
                }
            }
            "tactile_area" | "tactile_force" => {
                self.eat("(")?;
                let f = self.int("a finger", 0..4)?;
                self.eat(")")?;
                if word == "tactile_area" {
                    Sensor::TactileArea(f)
                } else {
                    Sensor::TactileForce(f)
                }
            }
            "wrist_x" => Sensor::WristX,
            "wrist_y" => Sensor::WristY,
            "wrist_z" => Sensor::WristZ,
            "object_held" => Sensor::ObjectHeld,
            _ => {
                return Err(Diag::new(
                    ErrorKind::UnknownSensor,
                    self.source,
                    span,
                    format!("expected contact, reached or a sensor, found `{word}`"),
                    "unknown",
                )
                .with_help(
                    "sensors: joint(F,J), tendon_diff(F,J), tactile_area(F), tactile_force(F), \
                     wrist_x, wrist_y, wrist_z, object_held",
                ));
            }
        };
        let op = match self.toks.get(self.pos).map(|t| &t.tok) {
            Some(Tok::Punct("<")) => Op::Lt,
            Some(Tok::Punct("<=")) => Op::Le,
            Some(Tok::Punct(">")) => Op::Gt,
            Some(Tok::Punct(">=")) => Op::Ge,
            Some(Tok::Punct("==")) => Op::Eq,
            Some(Tok::Punct("!=")) => Op::Ne,
            _ => return Err(self.err("a comparison `< <= > >= == !=`")),
        };
        self.pos += 1;
        let v = match self.toks.get(self.pos).map(|t| &t.tok) {
            Some(Tok::Int(v)) => *v as f64,
            Some(Tok::Num(v)) => *v,
            _ => return Err(self.err("a number")),
        };
        self.pos += 1;
        Ok(Pred::Cmp(sensor, op, v))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dial::lexer::tokens;

    struct Fixed;
    impl Inputs for Fixed {
        fn outcome(&mut self, event: usize) -> Option<Outcome> {
            [Some(Outcome::Contact), Some(Outcome::Reached), None][event]
        }
        fn sensor(&mut self, s: Sensor) -> Result<f64, String> {
            match s {
                Sensor::Joint(1, 2) => Ok(2500.0),
                Sensor::ObjectHeld => Ok(1.0),
                _ => Err(format!("{s:?} unavailable")),
            }
        }
    }

    fn parse(text: &str) -> Result<Pred, Diag> {
        let s = Source::new("p", text);
        let toks = tokens(&s, text, 0)?;
        let ev = |n: &str| ["a", "b", "c"].iter().position(|e| *e == n);
        let mut p = Parser::new(&s, &toks, 0, text.len(), &ev);
        let pred = p.parse()?;
        if p.pos != toks.len() {
            return Err(p.err("the end of the predicate"));
        }
        Ok(pred)
    }

    #[test]
    fn precedence_and_evaluation() {
        let p = parse("contact(a) and not reached(a) or joint(1,2) < 100").unwrap();
        assert!(p.eval(&mut Fixed).unwrap());
        let p = parse("contact(a) and (reached(c) or object_held == 0)").unwrap();
        assert!(!p.eval(&mut Fixed).unwrap());
        let p = parse("joint(1,2) >= 2500 and reached(b)").unwrap();
        assert!(p.eval(&mut Fixed).unwrap());
        let p = parse("wrist_z > 0").unwrap();
        assert!(p.eval(&mut Fixed).unwrap_err().contains("unavailable"));
    }

    #[test]
    fn errors_name_what_was_expected() {
        let e = parse("contact(zz)").unwrap_err();
        assert_eq!(e.kind, ErrorKind::UndefinedEvent);
        assert_eq!(e.col(), 9);
        let e = parse("pressure(1) > 3").unwrap_err();
        assert_eq!(e.kind, ErrorKind::UnknownSensor);
        let e = parse("joint(4,0) > 3").unwrap_err();
        assert_eq!(e.kind, ErrorKind::BadPredicate);
        assert!(e.message.contains("a finger 0..3"), "{}", e.message);
        let e = parse("object_held").unwrap_err();
        assert!(
            e.message.contains("found the end of the line"),
            "{}",
            e.message
        );
        let e = parse("(reached(a)").unwrap_err();
        assert!(e.message.starts_with("expected `)`"), "{}", e.message);
    }
}

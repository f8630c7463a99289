//! Load-time diagnostics of DIAL scripts: every error points at the input
//! (file, line, column), shows the source line with a caret under the
//! offending text and says what was expected and what was found.
//!
//! Rendering is miette's: it is maintained, already speaks
//! `std::error::Error`, renders several labelled spans of one source (a
//! duplicate definition names both lines, a resource conflict both events)
//! and has a narrated/plain mode for logs. We implement `miette::Diagnostic`
//! by hand rather than deriving it, because the error code and the labels of
//! a DIAL error are data, not per-type constants.

use std::fmt;
use std::ops::Range;
use std::sync::Arc;

use miette::{
    GraphicalReportHandler, GraphicalTheme, LabeledSpan, NamedSource, SourceSpan, ThemeCharacters,
    ThemeStyles,
};

/// One script's text, shared by every diagnostic that points into it.
#[derive(Debug)]
pub struct Source {
    /// The file's name as the user gave it (shown in diagnostics).
    pub name: String,
    /// The text.
    pub text: Arc<str>,
    named: NamedSource<Arc<str>>,
}

impl Source {
    /// Wraps a script's text under `name`.
    pub fn new(name: impl Into<String>, text: impl Into<Arc<str>>) -> Arc<Self> {
        let name = name.into();
        let text: Arc<str> = text.into();
        let named = NamedSource::new(name.clone(), text.clone());
        Arc::new(Self { name, text, named })
    }

    /// 1-based line and column (in characters) of byte `offset`.
    pub fn line_col(&self, offset: usize) -> (usize, usize) {
        let offset = offset.min(self.text.len());
        let before = &self.text[..floor_char(&self.text, offset)];
        let line = before.matches('\n').count() + 1;
        let line_start = before.rfind('\n').map_or(0, |i| i + 1);
        (line, before[line_start..].chars().count() + 1)
    }
}

fn floor_char(s: &str, mut i: usize) -> usize {
    while i > 0 && !s.is_char_boundary(i) {
        i -= 1;
    }
    i
}

/// What kind of mistake a diagnostic reports (its code, `dial::<name>`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ErrorKind {
    /// A `/*` with no `*/` after it (§1).
    UnterminatedComment,
    /// A tab inside an execution line (§1).
    TabInExecutionLine,
    /// A line that starts with neither `%`, `@`, an event name, nor a blank/comment.
    BadLine,
    /// A literal argument that is not an integer, a decimal or a string (§2).
    BadLiteral,
    /// An event defined twice (§2).
    DuplicateEvent,
    /// An instruction missing from the instruction table (§2, §7).
    UnknownInstruction,
    /// The wrong number of arguments for the instruction (§2).
    WrongArity,
    /// An argument of the wrong type (§2).
    WrongArgType,
    /// An argument outside its range (finger 0..3, mask 16 bits, …).
    ArgOutOfRange,
    /// A pose that is neither in the pose library nor saved by the script.
    UnknownPose,
    /// A VAL-II location missing from models/val2.
    UnknownLocation,
    /// A VAL-II program missing from models/val2.
    UnknownProgram,
    /// A VAL-II monitor command the controller does not know.
    UnknownMonitorCommand,
    /// An execution line or predicate naming an event with no definition (§3, §6).
    UndefinedEvent,
    /// A character of the time field that is not `#`, `=` or blank, or a `=` with nothing to continue (§3).
    BadTimeField,
    /// Two overlapping occurrences that drive the same resource (§3).
    ResourceConflict,
    /// A directive that does not parse (§6).
    BadDirective,
    /// `@repeat` with no block after it (§6).
    RepeatWithoutBlock,
    /// A predicate that does not parse (§6).
    BadPredicate,
    /// A sensor name that §6 does not list, or wrong sensor arguments.
    UnknownSensor,
    /// A file named by `@run`/`@if` that cannot be read.
    MissingScript,
    /// `@run`/`@if` nested deeper than 16 (§6).
    RecursionTooDeep,
}

impl ErrorKind {
    /// The diagnostic code, e.g. `dial::undefined_event`.
    pub fn code(self) -> &'static str {
        use ErrorKind::*;
        match self {
            UnterminatedComment => "dial::unterminated_comment",
            TabInExecutionLine => "dial::tab_in_execution_line",
            BadLine => "dial::bad_line",
            BadLiteral => "dial::bad_literal",
            DuplicateEvent => "dial::duplicate_event",
            UnknownInstruction => "dial::unknown_instruction",
            WrongArity => "dial::wrong_arity",
            WrongArgType => "dial::wrong_arg_type",
            ArgOutOfRange => "dial::arg_out_of_range",
            UnknownPose => "dial::unknown_pose",
            UnknownLocation => "dial::unknown_location",
            UnknownProgram => "dial::unknown_program",
            UnknownMonitorCommand => "dial::unknown_monitor_command",
            UndefinedEvent => "dial::undefined_event",
            BadTimeField => "dial::bad_time_field",
            ResourceConflict => "dial::resource_conflict",
            BadDirective => "dial::bad_directive",
            RepeatWithoutBlock => "dial::repeat_without_block",
            BadPredicate => "dial::bad_predicate",
            UnknownSensor => "dial::unknown_sensor",
            MissingScript => "dial::missing_script",
            RecursionTooDeep => "dial::recursion_too_deep",
        }
    }
}

/// A further place of a diagnostic more than this many lines from its
/// primary place is listed by file:line:col under the snippet, not shown in
/// it (a snippet spans every line between its places).
pub const NEAR_LINES: usize = 6;

/// One load-time error of a script (boxed: errors travel through many
/// `Result`s and the happy path should stay small).
#[derive(Debug, Clone)]
pub struct Diag(Box<DiagInfo>);

impl std::ops::Deref for Diag {
    type Target = DiagInfo;
    fn deref(&self) -> &DiagInfo {
        &self.0
    }
}

impl std::ops::DerefMut for Diag {
    fn deref_mut(&mut self) -> &mut DiagInfo {
        &mut self.0
    }
}

/// What a [`Diag`] says.
#[derive(Debug, Clone)]
pub struct DiagInfo {
    /// What kind of mistake.
    pub kind: ErrorKind,
    /// One sentence: what was expected, what was found.
    pub message: String,
    /// The script it points into.
    pub source: Arc<Source>,
    /// Byte range of the offending text.
    pub span: Range<usize>,
    /// Text under the caret.
    pub label: String,
    /// Further places (the other definition, the other event of a conflict).
    pub others: Vec<(Range<usize>, String)>,
    /// How to fix it, when there is something useful to say.
    pub help: Option<String>,
}

/// `span` clamped to the text of `source`: a place "at the end of the
/// line" is the character after it, which on a last line without a newline
/// is past the end of the file; it becomes the empty place at the end.
fn within(source: &Source, span: Range<usize>) -> Range<usize> {
    let len = source.text.len();
    let end = span.end.min(len);
    span.start.min(end)..end
}

impl Diag {
    /// A diagnostic at `span` of `source`.
    pub fn new(
        kind: ErrorKind,
        source: &Arc<Source>,
        span: Range<usize>,
        message: impl Into<String>,
        label: impl Into<String>,
    ) -> Self {
        Self(Box::new(DiagInfo {
            kind,
            message: message.into(),
            source: source.clone(),
            span: within(source, span),
            label: label.into(),
            others: Vec::new(),
            help: None,
        }))
    }

    /// Adds a further labelled place.
    pub fn with_other(mut self, span: Range<usize>, label: impl Into<String>) -> Self {
        let span = within(&self.source, span);
        self.others.push((span, label.into()));
        self
    }

    /// Adds a help line.
    pub fn with_help(mut self, help: impl Into<String>) -> Self {
        self.help = Some(help.into());
        self
    }

    /// 1-based line of the primary span.
    pub fn line(&self) -> usize {
        self.source.line_col(self.span.start).0
    }

    /// 1-based column (characters) of the primary span.
    pub fn col(&self) -> usize {
        self.source.line_col(self.span.start).1
    }

    /// The full report: header, source line, caret, labels, help.
    pub fn render(&self) -> String {
        let mut out = String::new();
        let handler = GraphicalReportHandler::new_themed(GraphicalTheme {
            characters: ThemeCharacters::ascii(),
            styles: ThemeStyles::none(),
        })
        .with_context_lines(1)
        .with_width(100);
        if handler.render_report(&mut out, self).is_err() {
            out = format!("{self}\n");
        }
        // Places too far from the primary one to show in its snippet (the
        // snippet would show every line between) are listed by position.
        for (span, label) in self.others.iter().filter(|(s, _)| !self.near(s)) {
            let (l, c) = self.source.line_col(span.start);
            out.push_str(&format!("  = {}:{l}:{c}: {label}\n", self.source.name));
        }
        out
    }

    /// Whether `span` is within [`NEAR_LINES`] lines of the primary span.
    fn near(&self, span: &Range<usize>) -> bool {
        let a = self.source.line_col(self.span.start).0;
        let b = self.source.line_col(span.start).0;
        a.abs_diff(b) <= NEAR_LINES
    }
}

impl fmt::Display for Diag {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let (line, col) = self.source.line_col(self.span.start);
        write!(f, "{}:{line}:{col}: {}", self.source.name, self.message)
    }
}

impl std::error::Error for Diag {}

impl miette::Diagnostic for Diag {
    fn code<'a>(&'a self) -> Option<Box<dyn fmt::Display + 'a>> {
        Some(Box::new(self.kind.code()))
    }

    fn help<'a>(&'a self) -> Option<Box<dyn fmt::Display + 'a>> {
        self.help
            .as_ref()
            .map(|h| Box::new(h) as Box<dyn fmt::Display>)
    }

    fn source_code(&self) -> Option<&dyn miette::SourceCode> {
        Some(&self.source.named)
    }

    fn labels(&self) -> Option<Box<dyn Iterator<Item = LabeledSpan> + '_>> {
        let primary = LabeledSpan::new_primary_with_span(
            Some(self.label.clone()),
            SourceSpan::from(self.span.clone()),
        );
        let others = self
            .others
            .iter()
            .filter(|(span, _)| self.near(span))
            .map(|(span, label)| {
                LabeledSpan::new_with_span(Some(label.clone()), SourceSpan::from(span.clone()))
            });
        Some(Box::new(std::iter::once(primary).chain(others)))
    }
}

/// At most this many diagnostics are reported for one load; the rest are
/// counted ("… and N more"), so the output (and the checker's memory) stays
/// bounded whatever the input.
pub const MAX_DIAGNOSTICS: usize = 50;

/// The errors found in a script (and the scripts it runs), in source order:
/// the first [`MAX_DIAGNOSTICS`] (`.0`) and how many more there were (`.1`).
#[derive(Debug, Clone)]
pub struct Diagnostics(pub Vec<Diag>, pub usize);

impl Diagnostics {
    /// Every error found, reported or not.
    pub fn total(&self) -> usize {
        self.0.len() + self.1
    }

    /// The "… and N more" line, when errors were left out.
    pub fn omitted_line(&self) -> Option<String> {
        (self.1 > 0).then(|| {
            format!(
                "... and {} more error{} (only the first {} are shown)",
                self.1,
                if self.1 == 1 { "" } else { "s" },
                self.0.len()
            )
        })
    }

    /// All reports, one after the other.
    pub fn render(&self) -> String {
        let mut out = self
            .0
            .iter()
            .map(Diag::render)
            .collect::<Vec<_>>()
            .join("\n");
        if let Some(more) = self.omitted_line() {
            out.push_str(&more);
            out.push('\n');
        }
        out
    }

    /// The first error of `kind`, if any.
    pub fn find(&self, kind: ErrorKind) -> Option<&Diag> {
        self.0.iter().find(|d| d.kind == kind)
    }
}

impl fmt::Display for Diagnostics {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, d) in self.0.iter().enumerate() {
            if i > 0 {
                writeln!(f)?;
            }
            write!(f, "{d}")?;
        }
        if let Some(more) = self.omitted_line() {
            write!(f, "\n{more}")?;
        }
        if self.total() > 1 {
            write!(f, "\n({} errors)", self.total())?;
        }
        Ok(())
    }
}

impl std::error::Error for Diagnostics {}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_place_at_the_end_of_a_last_line_without_newline_stays_inside_the_file() {
        let text = "% a";
        let err = crate::dial::load_str(
            "t.dial",
            text,
            std::path::Path::new("/nonexistent"),
            &crate::dial::Library::default(),
        )
        .expect_err("an event without an instruction");
        for d in &err.0 {
            assert!(
                d.span.end <= text.len(),
                "{:?} past {} bytes",
                d.span,
                text.len()
            );
        }
        assert!(err.render().contains("t.dial:1:"), "{}", err.render());
        let s = Source::new("t.dial", "ab");
        let d = Diag::new(ErrorKind::BadLine, &s, 2..3, "m", "l").with_other(5..9, "o");
        assert_eq!((d.span.clone(), d.others[0].0.clone()), (2..2, 2..2));
    }

    #[test]
    fn line_and_column_count_characters() {
        let s = Source::new("t.dial", "ab\n/* é */ x\n");
        assert_eq!(s.line_col(0), (1, 1));
        assert_eq!(s.line_col(3), (2, 1));
        let x = s.text.find('x').unwrap();
        assert_eq!(s.line_col(x), (2, 9));
    }

    #[test]
    fn render_shows_file_line_col_source_and_caret() {
        let s = Source::new("t.dial", "% a wait\nbogus #==\n");
        let d = Diag::new(
            ErrorKind::UndefinedEvent,
            &s,
            9..14,
            "expected a defined event, found `bogus`",
            "not defined",
        );
        let r = d.render();
        assert!(r.contains("t.dial:2:1"), "{r}");
        assert!(r.contains("bogus #=="), "{r}");
        assert!(r.contains("^^|^^"), "{r}");
        assert!(r.contains("dial::undefined_event"), "{r}");
        assert_eq!(
            d.to_string(),
            "t.dial:2:1: expected a defined event, found `bogus`"
        );
    }
}

//! The one parser of durations a person gives the set: every command-line
//! flag (clap's `value_parser`) and every manifest key (serde's
//! `deserialize_with`, or a check of a value already read) goes through a
//! [`Spec`], so `NaN`, `inf`, `-1` and `1e300` are refused the same way
//! everywhere, before anything is sent or started.
//!
//! A duration is a finite number of seconds (or milliseconds) above 0 — or
//! 0 where the flag says what 0 means ([`Spec::or_zero`]) — and at most its
//! bound, never more than [`MAX_S`]: far beyond any timeout of the set and
//! far inside what `Duration` and `Instant` arithmetic hold, so `now +
//! duration` cannot overflow and `Duration::from_secs_f64` cannot panic.
//!
//! The error names the value found and what is expected; clap puts the
//! flag in front of it (`invalid value '1e300' for '--timeout-s
//! <TIMEOUT_S>': …`), a manifest the key and its line.
//!
//! ```
//! use dex_runtime::duration::{Spec, seconds};
//! use std::time::Duration;
//! assert_eq!(seconds("2.5"), Ok(Duration::from_millis(2500)));
//! assert!(seconds("NaN").is_err() && seconds("-1").is_err() && seconds("1e300").is_err());
//! assert_eq!(Spec::SECONDS.or_zero().parse("0"), Ok(Duration::ZERO));
//! assert!(Spec::MILLIS.at_most_s(1.0).parse("1500").is_err());
//! ```

use std::time::Duration;

/// The largest duration any flag or key may give (s), about 11.6 days.
pub const MAX_S: f64 = 1.0e6;

/// The unit a duration is written in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Unit {
    /// Seconds (`--timeout-s 2.5`).
    Seconds,
    /// Milliseconds (`--where-ms 200`).
    Millis,
}

impl Unit {
    fn name(self) -> &'static str {
        match self {
            Unit::Seconds => "seconds",
            Unit::Millis => "milliseconds",
        }
    }

    fn per_second(self) -> f64 {
        match self {
            Unit::Seconds => 1.0,
            Unit::Millis => 1000.0,
        }
    }
}

/// A duration that is not one: what was found and what is expected.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("expected {expected}, found {found}")]
pub struct DurationError {
    /// The text or number as given (`1e300`, `NaN`, `"soon"`).
    pub found: String,
    /// The accepted range, with its unit.
    pub expected: String,
}

/// What a flag or key accepts: its unit, whether 0 is allowed, its bound.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Spec {
    unit: Unit,
    zero: bool,
    max_s: f64,
}

impl Spec {
    /// Seconds above 0, at most [`MAX_S`].
    pub const SECONDS: Spec = Spec {
        unit: Unit::Seconds,
        zero: false,
        max_s: MAX_S,
    };
    /// Milliseconds above 0, at most [`MAX_S`] seconds.
    pub const MILLIS: Spec = Spec {
        unit: Unit::Millis,
        zero: false,
        max_s: MAX_S,
    };

    /// The same, with 0 allowed (the flag documents what 0 means).
    pub const fn or_zero(mut self) -> Spec {
        self.zero = true;
        self
    }

    /// The same, at most `max_s` seconds (and never more than [`MAX_S`]).
    pub const fn at_most_s(mut self, max_s: f64) -> Spec {
        self.max_s = if max_s < MAX_S { max_s } else { MAX_S };
        self
    }

    /// The largest value accepted, in the spec's unit.
    pub fn max(&self) -> f64 {
        self.max_s * self.unit.per_second()
    }

    fn expected(&self) -> String {
        format!(
            "a number of {} {} 0 up to {}",
            self.unit.name(),
            if self.zero { "from" } else { "above" },
            self.max()
        )
    }

    fn error(&self, found: String) -> DurationError {
        DurationError {
            found,
            expected: self.expected(),
        }
    }

    /// `value` (in the spec's unit) as a duration, or why it is not one.
    pub fn check(&self, value: f64) -> Result<Duration, DurationError> {
        let ok = value.is_finite()
            && if self.zero { value >= 0.0 } else { value > 0.0 }
            && value <= self.max();
        if !ok {
            return Err(self.error(shown(value)));
        }
        // In range, so finite and far below Duration's limit: no panic.
        Ok(Duration::from_secs_f64(value / self.unit.per_second()))
    }

    /// The text of a flag as a duration, or why it is not one.
    pub fn parse(&self, text: &str) -> Result<Duration, DurationError> {
        let value: f64 = text
            .trim()
            .parse()
            .map_err(|_| self.error(format!("{text:?}")))?;
        self.check(value)
    }

    /// Reads a number (integer or float) with serde and checks it: for a
    /// `deserialize_with` function of a manifest key, whose error the
    /// format places at the key.
    pub fn deserialize<'de, D: serde::Deserializer<'de>>(
        &self,
        d: D,
    ) -> Result<Duration, D::Error> {
        let value = <f64 as serde::Deserialize>::deserialize(d)?;
        self.check(value).map_err(serde::de::Error::custom)
    }
}

/// A number as a person typed it: short for huge ones (`1e300`).
fn shown(x: f64) -> String {
    if x.is_finite() && x.abs() >= 1e7 {
        format!("{x:e}")
    } else {
        format!("{x}")
    }
}

/// [`Spec::SECONDS`] as a clap `value_parser`: seconds above 0.
pub fn seconds(text: &str) -> Result<Duration, DurationError> {
    Spec::SECONDS.parse(text)
}

/// Seconds from 0 (the flag says what 0 means), as a clap `value_parser`.
pub fn seconds_or_zero(text: &str) -> Result<Duration, DurationError> {
    Spec::SECONDS.or_zero().parse(text)
}

/// [`Spec::MILLIS`] as a clap `value_parser`: milliseconds above 0.
pub fn millis(text: &str) -> Result<Duration, DurationError> {
    Spec::MILLIS.parse(text)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nan_infinities_negatives_and_absurd_numbers_are_refused_naming_the_value() {
        for (text, found) in [
            ("NaN", "NaN"),
            ("nan", "NaN"),
            ("inf", "inf"),
            ("-inf", "-inf"),
            ("-1", "-1"),
            ("0", "0"),
            ("1e300", "1e300"),
            ("1000001", "1000001"),
            ("2e7", "2e7"),
            ("soon", "\"soon\""),
            ("", "\"\""),
        ] {
            let e = seconds(text).expect_err(text);
            assert_eq!(e.found, found, "{text}");
            assert_eq!(
                e.to_string(),
                format!("expected a number of seconds above 0 up to 1000000, found {found}")
            );
        }
    }

    #[test]
    fn in_range_values_become_durations_and_zero_only_where_allowed() {
        assert_eq!(seconds("0.1"), Ok(Duration::from_millis(100)));
        assert_eq!(seconds(" 30 "), Ok(Duration::from_secs(30)));
        assert_eq!(seconds("1e6"), Ok(Duration::from_secs(1_000_000)));
        assert_eq!(seconds_or_zero("0"), Ok(Duration::ZERO));
        assert!(seconds_or_zero("-0.001").is_err());
        assert_eq!(millis("250"), Ok(Duration::from_millis(250)));
        assert!(millis("0").is_err());
        let e = Spec::MILLIS.at_most_s(1.0).parse("1001").expect_err("over");
        assert_eq!(
            e.to_string(),
            "expected a number of milliseconds above 0 up to 1000, found 1001"
        );
        // A bound above MAX_S is MAX_S.
        assert_eq!(Spec::SECONDS.at_most_s(1e300).max(), MAX_S);
    }

    #[test]
    fn the_largest_duration_can_be_added_to_now() {
        let d = seconds("1e6").expect("max");
        let later = std::time::Instant::now().checked_add(d);
        assert!(later.is_some());
    }

    #[test]
    fn serde_reads_integers_and_floats_and_refuses_with_the_same_words() {
        #[derive(serde::Deserialize, Debug)]
        struct K {
            #[serde(deserialize_with = "k")]
            t: Duration,
        }
        fn k<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Duration, D::Error> {
            Spec::SECONDS.at_most_s(10.0).deserialize(d)
        }
        let ok: K = serde_json::from_str(r#"{"t": 2}"#).expect("int");
        assert_eq!(ok.t, Duration::from_secs(2));
        let ok: K = serde_json::from_str(r#"{"t": 0.5}"#).expect("float");
        assert_eq!(ok.t, Duration::from_millis(500));
        let e = serde_json::from_str::<K>(r#"{"t": -1}"#).expect_err("negative");
        assert!(
            e.to_string()
                .starts_with("expected a number of seconds above 0 up to 10, found -1"),
            "{e}"
        );
    }
}

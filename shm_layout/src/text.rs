//! A fixed-capacity UTF-8 string for shared memory: names, error messages
//! and VAL-II lines travel in samples as bytes with a length, never as heap
//! strings.

use core::fmt;

use iceoryx2::prelude::ZeroCopySend;

/// UTF-8 text of at most `N` bytes, stored inline. Writing longer text
/// truncates at a character boundary and sets [`FixedText::truncated`].
#[repr(C)]
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct FixedText<const N: usize> {
    len: u16,
    truncated: u8,
    _pad: u8,
    bytes: [u8; N],
}

// SAFETY: plain bytes and integers, no pointers, `repr(C)`: valid in any
// address space.
unsafe impl<const N: usize> ZeroCopySend for FixedText<N> {}

impl<const N: usize> FixedText<N> {
    /// Capacity in bytes.
    pub const CAPACITY: usize = N;

    /// The empty text.
    pub const fn empty() -> Self {
        Self {
            len: 0,
            truncated: 0,
            _pad: 0,
            bytes: [0; N],
        }
    }

    /// `s`, truncated at a character boundary if it is longer than `N` bytes.
    pub fn new(s: &str) -> Self {
        let mut t = Self::empty();
        t.set(s);
        t
    }

    /// Replaces the text with `s` (truncated at a character boundary).
    pub fn set(&mut self, s: &str) {
        let mut end = s.len().min(N);
        while !s.is_char_boundary(end) {
            end -= 1;
        }
        self.bytes[..end].copy_from_slice(&s.as_bytes()[..end]);
        self.bytes[end..].fill(0);
        self.len = end as u16;
        self.truncated = u8::from(end < s.len());
    }

    /// The text. Bytes written by a faulty peer that are not UTF-8 are cut at
    /// the first invalid byte rather than trusted.
    pub fn as_str(&self) -> &str {
        let len = (self.len as usize).min(N);
        let b = &self.bytes[..len];
        match core::str::from_utf8(b) {
            Ok(s) => s,
            Err(e) => core::str::from_utf8(&b[..e.valid_up_to()]).unwrap_or(""),
        }
    }

    /// Whether the last [`FixedText::set`] had to cut the text.
    pub fn truncated(&self) -> bool {
        self.truncated != 0
    }

    /// Whether the text is empty.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
}

impl<const N: usize> Default for FixedText<N> {
    fn default() -> Self {
        Self::empty()
    }
}

impl<const N: usize> fmt::Debug for FixedText<N> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        fmt::Debug::fmt(self.as_str(), f)
    }
}

impl<const N: usize> fmt::Display for FixedText<N> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

#[cfg(feature = "serde")]
impl<const N: usize> serde::Serialize for FixedText<N> {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.as_str())
    }
}

#[cfg(feature = "schema")]
impl<const N: usize> schemars::JsonSchema for FixedText<N> {
    fn inline_schema() -> bool {
        true
    }
    fn schema_name() -> std::borrow::Cow<'static, str> {
        format!("FixedText{N}").into()
    }
    fn json_schema(_: &mut schemars::SchemaGenerator) -> schemars::Schema {
        schemars::json_schema!({
            "type": "string",
            "maxLength": N,
            "description": format!("UTF-8 text of at most {N} bytes"),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trips_and_truncates_at_char_boundary() {
        let t = FixedText::<8>::new("grasp");
        assert_eq!(t.as_str(), "grasp");
        assert!(!t.truncated());
        // "é" is two bytes: 7 ASCII + é does not fit in 8, so it is cut before é.
        let t = FixedText::<8>::new("abcdefgé");
        assert_eq!(t.as_str(), "abcdefg");
        assert!(t.truncated());
    }

    #[test]
    fn invalid_utf8_from_a_peer_is_cut_not_trusted() {
        let mut t = FixedText::<8>::new("abcd");
        t.bytes[2] = 0xFF;
        assert_eq!(t.as_str(), "ab");
    }
}

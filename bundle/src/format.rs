use serde::{Deserialize, Deserializer, Serialize, Serializer};
use std::fmt;

/// What every manifest's `format` starts with; the version follows after a space.
pub const FORMAT_NAME: &str = "dyad synthetic-therapist bundle";

/// The bundle format's version, `format` = "dyad synthetic-therapist bundle MAJOR[.MINOR]".
/// A minor version only adds fields, so a reader takes any minor of its major; a new major
/// may change or drop fields, so a reader refuses it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct FormatVersion {
    pub major: u32,
    pub minor: u32,
}

impl FormatVersion {
    /// What this crate writes and reads.
    pub const CURRENT: FormatVersion = FormatVersion { major: 1, minor: 0 };

    /// `"dyad synthetic-therapist bundle 1"` or `"... 1.2"`; `None` for anything else.
    pub fn parse(text: &str) -> Option<FormatVersion> {
        let number = text.strip_prefix(FORMAT_NAME)?.strip_prefix(' ')?;
        let (major, minor) = match number.split_once('.') {
            Some((major, minor)) => (major, Some(minor)),
            None => (number, None),
        };
        let digits = |s: &str| -> Option<u32> {
            if s.is_empty() || !s.bytes().all(|b| b.is_ascii_digit()) {
                return None;
            }
            s.parse().ok()
        };
        Some(FormatVersion {
            major: digits(major)?,
            minor: match minor {
                Some(m) => digits(m)?,
                None => 0,
            },
        })
    }

    /// Whether a reader of [`FormatVersion::CURRENT`] understands this version.
    pub fn is_readable(self) -> bool {
        self.major == Self::CURRENT.major
    }

    /// Why a manifest of this version is refused, as the fix to print.
    pub(crate) fn refusal(self) -> String {
        format!(
            "this build reads major version {major} (\"{FORMAT_NAME} {major}\" and its minor versions {major}.x); \
             open the bundle with a dyad that reads major version {}, or package the model again with this one",
            self.major,
            major = Self::CURRENT.major,
        )
    }
}

impl Default for FormatVersion {
    fn default() -> Self {
        Self::CURRENT
    }
}

/// Minor 0 is written without it, as every bundle before minor versions existed says
/// "dyad synthetic-therapist bundle 1".
impl fmt::Display for FormatVersion {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.minor {
            0 => write!(f, "{FORMAT_NAME} {}", self.major),
            minor => write!(f, "{FORMAT_NAME} {}.{minor}", self.major),
        }
    }
}

impl Serialize for FormatVersion {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

/// Any well-formed version parses; whether it is readable is the reader's call
/// ([`crate::Manifest::read`] refuses another major before it parses the rest).
impl<'de> Deserialize<'de> for FormatVersion {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let text = String::deserialize(d)?;
        FormatVersion::parse(&text).ok_or_else(|| {
            serde::de::Error::custom(format!("field `format` is {text:?}: {}", not_a_version()))
        })
    }
}

pub(crate) fn not_a_version() -> String {
    format!("expected \"{FORMAT_NAME} MAJOR[.MINOR]\"; this is not a dyad bundle manifest")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_current_version_is_written_as_every_bundle_so_far_says_it() {
        assert_eq!(
            FormatVersion::CURRENT.to_string(),
            "dyad synthetic-therapist bundle 1"
        );
        assert_eq!(
            serde_json::to_string(&FormatVersion::CURRENT).unwrap(),
            r#""dyad synthetic-therapist bundle 1""#
        );
        let minor = FormatVersion { major: 1, minor: 2 };
        assert_eq!(minor.to_string(), "dyad synthetic-therapist bundle 1.2");
        assert_eq!(FormatVersion::parse(&minor.to_string()), Some(minor));
    }

    #[test]
    fn versions_parse_major_and_optional_minor_and_nothing_else() {
        let v = |major, minor| Some(FormatVersion { major, minor });
        assert_eq!(FormatVersion::parse("dyad synthetic-therapist bundle 1"), v(1, 0));
        assert_eq!(
            FormatVersion::parse("dyad synthetic-therapist bundle 1.0"),
            v(1, 0)
        );
        assert_eq!(
            FormatVersion::parse("dyad synthetic-therapist bundle 1.7"),
            v(1, 7)
        );
        assert_eq!(FormatVersion::parse("dyad synthetic-therapist bundle 2"), v(2, 0));
        for bad in [
            "dyad synthetic-therapist bundle",
            "dyad synthetic-therapist bundle ",
            "dyad synthetic-therapist bundle1",
            "dyad synthetic-therapist bundle 1.",
            "dyad synthetic-therapist bundle +1",
            "dyad synthetic-therapist bundle 1.2.3",
            "dyad synthetic-therapist bundle one",
            "something else 2",
        ] {
            assert_eq!(FormatVersion::parse(bad), None, "{bad:?}");
        }
        assert!(v(1, 9).unwrap().is_readable());
        assert!(!v(2, 0).unwrap().is_readable() && !v(0, 3).unwrap().is_readable());
    }
}

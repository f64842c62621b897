//! Joint modes of a PBT unit and mode strings such as `"PB"`.

use std::fmt;
use std::str::FromStr;

/// Most units one arm may have; fixed so that messages and buffers can be sized statically.
pub const MAX_UNITS: usize = 8;

/// The mode of one PBT joint.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Mode {
    /// Clutch released: the scissor extends and contracts, θ ∈ [0, fold_max].
    Prismatic,
    /// Clutch engaged at full stretch: a revolute joint at the unit's middle, θ ∈ [−θmax, θmax].
    Bending,
}

impl Mode {
    /// The other mode (the one a clutch switch leads to).
    pub fn other(self) -> Mode {
        match self {
            Mode::Prismatic => Mode::Bending,
            Mode::Bending => Mode::Prismatic,
        }
    }

    /// The letter used in mode strings: `P` or `B`.
    pub fn letter(self) -> char {
        match self {
            Mode::Prismatic => 'P',
            Mode::Bending => 'B',
        }
    }
}

/// Ordered modes of an arm's units, unit 1 first; written as a string like `"BP"`.
/// Fixed capacity ([`MAX_UNITS`]), so it is `Copy` and never allocates.
#[derive(Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct ModeString {
    modes: [Mode; MAX_UNITS],
    len: u8,
}

impl fmt::Debug for ModeString {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "ModeString({self})")
    }
}

/// Why a mode string did not parse.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum ModeStringError {
    /// The string was empty.
    #[error("a mode string needs at least one letter (P or B)")]
    Empty,
    /// A character other than `P`/`B` (either case).
    #[error("mode string {text:?}: {found:?} at position {position} is not P (prismatic) or B (bending)")]
    BadLetter {
        /// The whole input.
        text: String,
        /// The offending character.
        found: char,
        /// 1-based position.
        position: usize,
    },
    /// More letters than [`MAX_UNITS`].
    #[error("mode string {text:?} has {len} letters; at most {MAX_UNITS} units are supported")]
    TooLong {
        /// The whole input.
        text: String,
        /// Its length.
        len: usize,
    },
}

impl ModeString {
    /// Builds a mode string from modes; fails when empty or longer than [`MAX_UNITS`].
    pub fn new(modes: Vec<Mode>) -> Result<Self, ModeStringError> {
        Self::from_slice(&modes)
    }

    /// [`ModeString::new`] from a slice, without allocating (a control loop's use).
    pub fn from_slice(modes: &[Mode]) -> Result<Self, ModeStringError> {
        if modes.is_empty() {
            return Err(ModeStringError::Empty);
        }
        if modes.len() > MAX_UNITS {
            return Err(ModeStringError::TooLong {
                text: modes.iter().map(|m| m.letter()).collect(),
                len: modes.len(),
            });
        }
        let mut fixed = [Mode::Prismatic; MAX_UNITS];
        fixed[..modes.len()].copy_from_slice(modes);
        Ok(Self {
            modes: fixed,
            len: modes.len() as u8,
        })
    }

    /// All prismatic, `n` units.
    pub fn all(mode: Mode, n: usize) -> Result<Self, ModeStringError> {
        Self::new(vec![mode; n])
    }

    /// Every mode string of `n` units, in binary order (`PP`, `PB`, `BP`, `BB` for n = 2).
    pub fn enumerate(n: usize) -> Vec<ModeString> {
        if n == 0 || n > MAX_UNITS {
            return Vec::new();
        }
        (0..1u32 << n)
            .filter_map(|bits| {
                ModeString::new(
                    (0..n)
                        .map(|i| {
                            if bits >> (n - 1 - i) & 1 == 1 {
                                Mode::Bending
                            } else {
                                Mode::Prismatic
                            }
                        })
                        .collect(),
                )
                .ok()
            })
            .collect()
    }

    /// Number of units covered.
    pub fn len(&self) -> usize {
        usize::from(self.len)
    }

    /// Never true for a constructed value; present for API symmetry.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The modes, unit 1 first.
    pub fn modes(&self) -> &[Mode] {
        &self.modes[..self.len()]
    }

    /// The mode of unit `i` (0-based).
    pub fn get(&self, i: usize) -> Option<Mode> {
        self.modes().get(i).copied()
    }

    /// Bit `i` set when unit `i` bends; the wire form used in messages.
    pub fn to_bits(&self) -> u8 {
        self.modes().iter().enumerate().fold(0u8, |acc, (i, m)| {
            acc | (u8::from(*m == Mode::Bending) << i)
        })
    }

    /// Inverse of [`ModeString::to_bits`] for `n` units.
    pub fn from_bits(bits: u8, n: usize) -> Result<Self, ModeStringError> {
        if n > MAX_UNITS {
            // The error names the length.
            return Self::new(vec![Mode::Prismatic; n]);
        }
        let mut modes = [Mode::Prismatic; MAX_UNITS];
        for (i, m) in modes.iter_mut().enumerate().take(n) {
            if bits >> i & 1 == 1 {
                *m = Mode::Bending;
            }
        }
        Self::from_slice(&modes[..n])
    }
}

impl FromStr for ModeString {
    type Err = ModeStringError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let text = s.trim();
        let mut modes = Vec::with_capacity(text.len());
        for (i, c) in text.chars().enumerate() {
            modes.push(match c {
                'P' | 'p' => Mode::Prismatic,
                'B' | 'b' => Mode::Bending,
                other => {
                    return Err(ModeStringError::BadLetter {
                        text: text.to_string(),
                        found: other,
                        position: i + 1,
                    })
                }
            });
        }
        Self::new(modes).map_err(|e| match e {
            ModeStringError::TooLong { len, .. } => ModeStringError::TooLong {
                text: text.to_string(),
                len,
            },
            other => other,
        })
    }
}

impl fmt::Display for ModeString {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for m in self.modes() {
            write!(f, "{}", m.letter())?;
        }
        Ok(())
    }
}

impl<'de> serde::Deserialize<'de> for ModeString {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        s.parse().map_err(serde::de::Error::custom)
    }
}

impl serde::Serialize for ModeString {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_and_prints() {
        let m: ModeString = "bP".parse().unwrap();
        assert_eq!(m.modes(), &[Mode::Bending, Mode::Prismatic]);
        assert_eq!(m.to_string(), "BP");
        assert_eq!(ModeString::from_bits(m.to_bits(), 2).unwrap(), m);
    }

    #[test]
    fn rejects_bad_letters_with_position() {
        let e = "PXB".parse::<ModeString>().unwrap_err();
        assert_eq!(
            e,
            ModeStringError::BadLetter {
                text: "PXB".into(),
                found: 'X',
                position: 2
            }
        );
        assert_eq!(
            "".parse::<ModeString>().unwrap_err(),
            ModeStringError::Empty
        );
        assert!(matches!(
            "PPPPPPPPP".parse::<ModeString>(),
            Err(ModeStringError::TooLong { len: 9, .. })
        ));
    }

    #[test]
    fn enumerates_all_strings() {
        let all: Vec<String> = ModeString::enumerate(2)
            .iter()
            .map(|m| m.to_string())
            .collect();
        assert_eq!(all, ["PP", "PB", "BP", "BB"]);
        assert_eq!(ModeString::enumerate(3).len(), 8);
    }
}

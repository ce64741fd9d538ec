//! Variable keys.

/// Identifies a variable. Plain integers (as in g2o files) or GTSAM-style symbols (`x12`,
/// made with [`Key::symbol`]: a letter in the top byte, an index below).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Key(pub u64);

const INDEX_BITS: u32 = 56;

impl Key {
    /// A symbol key such as `o5` (object pose at step 5).
    pub fn symbol(letter: char, index: u64) -> Key {
        debug_assert!(letter.is_ascii_alphabetic() && index < (1 << INDEX_BITS));
        Key(((letter as u64) << INDEX_BITS) | (index & ((1 << INDEX_BITS) - 1)))
    }

    /// The letter of a symbol key, if it is one.
    pub fn letter(&self) -> Option<char> {
        let c = (self.0 >> INDEX_BITS) as u8;
        c.is_ascii_alphabetic().then_some(c as char)
    }

    /// The index part of a symbol key (the whole value for a plain key).
    pub fn index(&self) -> u64 {
        if self.letter().is_some() {
            self.0 & ((1 << INDEX_BITS) - 1)
        } else {
            self.0
        }
    }
}

impl std::fmt::Display for Key {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.letter() {
            Some(c) => write!(f, "{c}{}", self.index()),
            None => write!(f, "{}", self.0),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn symbols_round_trip() {
        let k = Key::symbol('o', 42);
        assert_eq!(k.letter(), Some('o'));
        assert_eq!(k.index(), 42);
        assert_eq!(k.to_string(), "o42");
        assert_eq!(Key(7).to_string(), "7");
        assert!(Key::symbol('e', 3) != Key::symbol('o', 3));
    }
}

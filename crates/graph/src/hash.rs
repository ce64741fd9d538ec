//! A fast, deterministic hasher for the solver's own integer keys (variable slots and
//! [`Key`](crate::Key)s). SipHash's resistance to chosen keys buys nothing on keys the solver
//! makes itself and costs ~20 ns a lookup, of which a contact step makes ~150; this is FxHash's
//! multiply-rotate (rustc's), written out rather than taken as a dependency for six lines.

use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};

/// FxHash over 64-bit words.
#[derive(Default, Clone, Copy)]
pub(crate) struct IntHasher(u64);

impl IntHasher {
    fn add(&mut self, word: u64) {
        self.0 = (self.0.rotate_left(5) ^ word).wrapping_mul(0x517c_c1b7_2722_0a95);
    }
}

impl Hasher for IntHasher {
    fn finish(&self) -> u64 {
        self.0
    }
    fn write(&mut self, bytes: &[u8]) {
        for chunk in bytes.chunks(8) {
            let mut word = [0u8; 8];
            word[..chunk.len()].copy_from_slice(chunk);
            self.add(u64::from_le_bytes(word));
        }
    }
    fn write_u64(&mut self, n: u64) {
        self.add(n);
    }
    fn write_usize(&mut self, n: usize) {
        self.add(n as u64);
    }
}

/// A `HashMap` on [`IntHasher`].
pub(crate) type IntMap<K, V> = HashMap<K, V, BuildHasherDefault<IntHasher>>;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn maps_find_what_they_hold() {
        let mut m: IntMap<crate::Key, usize> = IntMap::default();
        for i in 0..10_000u64 {
            m.insert(crate::Key(i | (7 << 56)), i as usize);
        }
        assert_eq!(m.len(), 10_000);
        assert!((0..10_000u64).all(|i| m[&crate::Key(i | (7 << 56))] == i as usize));
        assert!(!m.contains_key(&crate::Key(10_000 | (7 << 56))));
    }
}

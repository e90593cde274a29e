//! Fingerprints: 128-bit XXH3 digests of the inputs and parameters an archive was made
//! from (not of its bytes, which the payload checksum covers).
//!
//! A stage records the fingerprints of the archives it read in its provenance; the next
//! stage compares them with the archives it is given, which is how a tree built from other
//! surfels than the ones at hand is caught (DESIGN.md §3, "stale input").

use std::fmt;
use xxhash_rust::xxh3::Xxh3;

#[derive(Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct Fingerprint(pub [u8; 16]);

impl Fingerprint {
    /// Lower-case hex, 32 characters.
    pub fn hex(&self) -> String {
        self.0.iter().map(|b| format!("{b:02x}")).collect()
    }

    /// First 12 hex characters, enough to tell fingerprints apart in messages.
    pub fn short(&self) -> String {
        self.hex()[..12].to_owned()
    }
}

impl fmt::Display for Fingerprint {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.hex())
    }
}

impl fmt::Debug for Fingerprint {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "Fingerprint({})", self.short())
    }
}

/// Incremental fingerprint builder. Every field is length-prefixed, so the sequence
/// ("ab", "c") and ("a", "bc") give different digests.
pub struct Fingerprinter(Xxh3);

impl Default for Fingerprinter {
    fn default() -> Self {
        Self::new()
    }
}

impl Fingerprinter {
    pub fn new() -> Self {
        Fingerprinter(Xxh3::new())
    }

    pub fn bytes(&mut self, data: &[u8]) -> &mut Self {
        self.0.update(&(data.len() as u64).to_le_bytes());
        self.0.update(data);
        self
    }

    pub fn str(&mut self, s: &str) -> &mut Self {
        self.bytes(s.as_bytes())
    }

    pub fn fingerprint(&mut self, f: Fingerprint) -> &mut Self {
        self.bytes(&f.0)
    }

    pub fn finish(&self) -> Fingerprint {
        Fingerprint(self.0.digest128().to_le_bytes())
    }
}

/// Fingerprint of one input file's contents.
pub fn of_bytes(data: &[u8]) -> Fingerprint {
    Fingerprinter::new().bytes(data).finish()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fields_are_length_prefixed() {
        let a = Fingerprinter::new().str("ab").str("c").finish();
        let b = Fingerprinter::new().str("a").str("bc").finish();
        assert_ne!(a, b);
        assert_eq!(a, Fingerprinter::new().str("ab").str("c").finish());
        assert_eq!(a.hex().len(), 32);
    }
}

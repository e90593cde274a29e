//! Progress reporting from long computations, without tying the library to a terminal.
//!
//! Algorithms take `&dyn Progress` and call [`Progress::phase`] when a phase of known
//! length begins and [`Progress::advance`] as work completes (from any thread); the
//! stages implement it with a progress bar, tests pass [`Silent`].

pub trait Progress: Sync {
    /// A new phase named `name` with `total` units of work begins.
    fn phase(&self, name: &str, total: u64);
    /// `units` more units of the current phase are done.
    fn advance(&self, units: u64);
}

/// Reports nothing.
pub struct Silent;

impl Progress for Silent {
    fn phase(&self, _name: &str, _total: u64) {}
    fn advance(&self, _units: u64) {}
}

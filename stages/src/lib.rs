//! pbgi-stages — the stage binaries and tools. Each `main` is thin: arguments (clap) →
//! open archives (pbgi-formats) → call the algorithm (pbgi) → write → one-line summary.
//! This library holds only the plumbing they share.

// `!(x > 0.0)` is how this code rejects NaN together with out-of-range values.
#![allow(clippy::neg_cmp_op_on_partial_ord)]
// Index loops over fixed-size coefficient arrays read like the equations they implement.
#![allow(clippy::needless_range_loop)]

pub mod cli;
pub mod report;

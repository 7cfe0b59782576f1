//! Progress reporting from long computations, without knowing how (or
//! whether) it is shown.

/// Receives progress of a computation: `done` of `total` units of the
/// named step. Must be cheap; callers report at most a few hundred times.
pub trait Progress: Sync {
    fn step(&self, what: &str, done: u64, total: u64);
}

/// Discards progress.
pub struct NoProgress;

impl Progress for NoProgress {
    fn step(&self, _what: &str, _done: u64, _total: u64) {}
}

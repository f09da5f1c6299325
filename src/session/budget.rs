//! The factorization memory budget (`sessions.max_factor_bytes`): what every
//! session's live factorization holds, summed, and the gate that keeps
//! concurrent first solves from spending the same free bytes twice.

use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::Mutex;

/// The budget as one update sees it.
///
/// A request that may factorize holds `gate` from reading what is left until
/// its new factor is accounted, so concurrent first solves of different
/// sessions cannot each spend the same free budget.
pub struct FactorBudget<'a> {
    /// The whole budget (`sessions.max_factor_bytes`).
    pub total: u64,
    /// Sum of every session's accounted factor bytes.
    pub used: &'a AtomicU64,
    /// This session's share of `used`.
    pub mine: &'a AtomicUsize,
    pub gate: &'a Mutex<()>,
}

impl FactorBudget<'_> {
    /// What the other sessions leave (this session's own bytes count as free:
    /// a new factorization replaces them).
    pub fn available(&self) -> u64 {
        let mine = self.mine.load(Ordering::SeqCst) as u64;
        let others = self.used.load(Ordering::SeqCst).saturating_sub(mine);
        self.total.saturating_sub(others)
    }

    /// Account this session at `bytes`.
    pub fn account(&self, bytes: usize) {
        account(self.used, self.mine, bytes);
    }
}

/// Set a session's accounted factor bytes (`mine`), keeping the total (`used`) in step.
pub fn account(used: &AtomicU64, mine: &AtomicUsize, bytes: usize) {
    let old = mine.swap(bytes, Ordering::SeqCst) as u64;
    let new = bytes as u64;
    if new >= old {
        used.fetch_add(new - old, Ordering::SeqCst);
    } else {
        used.fetch_sub(old - new, Ordering::SeqCst);
    }
}

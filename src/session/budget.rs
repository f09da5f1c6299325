//! The engine memory budget (`sessions.memory_budget`): what every session's
//! engine state holds — its factorizations plus its operators, positions and
//! buffers — summed, the gate that keeps concurrent first solves from
//! spending the same free bytes twice, and eviction: when a new
//! factorization does not fit, the engine state of the least recently used
//! idle session is dropped (its record stays; its next request rebuilds it
//! and reports `refactorized`).

use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::Mutex;

/// The budget as one update sees it.
///
/// A request that may factorize holds `gate` from reading what is left until
/// its new factor is accounted, so concurrent first solves of different
/// sessions cannot each spend the same free budget.
pub struct MemoryBudget<'a> {
    /// The whole budget (`sessions.memory_budget`).
    pub total: u64,
    /// Sum of every session's accounted bytes.
    pub used: &'a AtomicU64,
    /// This session's share of `used`.
    pub mine: &'a AtomicUsize,
    pub gate: &'a Mutex<()>,
    /// Drop the engine state of the least recently used idle session other
    /// than this one; `false` when there is none left to drop.
    pub evict: &'a (dyn Fn() -> bool + Sync),
}

impl MemoryBudget<'_> {
    /// What the other sessions leave (this session's own bytes count as free:
    /// a new factorization replaces them).
    pub fn available(&self) -> u64 {
        let mine = self.mine.load(Ordering::SeqCst) as u64;
        let others = self.used.load(Ordering::SeqCst).saturating_sub(mine);
        self.total.saturating_sub(others)
    }

    /// Evict idle sessions, least recently used first, until `bytes` are
    /// available; `false` (with whatever was evicted gone) when they cannot
    /// be, because `bytes` exceed the whole budget or every other session
    /// holding memory is busy.
    pub fn make_room(&self, bytes: u64) -> bool {
        if bytes > self.total {
            return false;
        }
        while self.available() < bytes {
            if !(self.evict)() {
                return false;
            }
        }
        true
    }

    /// Account this session at `bytes`.
    pub fn account(&self, bytes: usize) {
        account(self.used, self.mine, bytes);
    }
}

/// Set a session's accounted bytes (`mine`), keeping the total (`used`) in step.
pub fn account(used: &AtomicU64, mine: &AtomicUsize, bytes: usize) {
    let old = mine.swap(bytes, Ordering::SeqCst) as u64;
    let new = bytes as u64;
    if new >= old {
        used.fetch_add(new - old, Ordering::SeqCst);
    } else {
        used.fetch_sub(old - new, Ordering::SeqCst);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn room_is_made_by_evicting_until_it_fits() {
        // Two other sessions of 40 bytes each in a budget of 100.
        let used = AtomicU64::new(80);
        let mine = AtomicUsize::new(0);
        let gate = Mutex::new(());
        let others = std::sync::Mutex::new(vec![40u64, 40]);
        let evictions = AtomicUsize::new(0);
        let evict = || {
            let mut o = others.lock().unwrap();
            match o.pop() {
                Some(b) => {
                    used.fetch_sub(b, Ordering::SeqCst);
                    evictions.fetch_add(1, Ordering::SeqCst);
                    true
                }
                None => false,
            }
        };
        let b = MemoryBudget {
            total: 100,
            used: &used,
            mine: &mine,
            gate: &gate,
            evict: &evict,
        };
        assert_eq!(b.available(), 20);
        assert!(b.make_room(20));
        assert_eq!(
            evictions.load(Ordering::SeqCst),
            0,
            "nothing evicted when it fits"
        );
        assert!(b.make_room(50));
        assert_eq!(
            evictions.load(Ordering::SeqCst),
            1,
            "one eviction is enough"
        );
        assert!(!b.make_room(101), "more than the whole budget");
        assert_eq!(
            evictions.load(Ordering::SeqCst),
            1,
            "nothing evicted for the impossible"
        );
        assert!(b.make_room(100));
        assert_eq!(used.load(Ordering::SeqCst), 0);
        b.account(70);
        assert_eq!(
            b.available(),
            100,
            "a session's own bytes count as free to it"
        );
    }

    #[test]
    fn eviction_that_cannot_free_enough_says_so() {
        let used = AtomicU64::new(90);
        let mine = AtomicUsize::new(0);
        let gate = Mutex::new(());
        let never = || false;
        let b = MemoryBudget {
            total: 100,
            used: &used,
            mine: &mine,
            gate: &gate,
            evict: &never,
        };
        assert!(!b.make_room(50));
        assert!(b.make_room(10));
    }
}

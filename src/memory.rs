//! Process memory policy: make freed engine memory go back to the system.
//!
//! glibc's malloc serves large blocks with `mmap` and unmaps them when freed,
//! but by default it raises that threshold to the size of each such block
//! freed (up to 32 MiB), after which blocks of that size come from the heap
//! and stay resident after `free`. A service that evicts factorizations to
//! keep within its memory budget needs the opposite: a fixed threshold keeps
//! every large block (factor values, sparse matrices, buffers) mapped on its
//! own, so an eviction shrinks the resident set. Measured with the load bench
//! (32 sessions, budget 128 MiB): peak RSS 509 MB with the dynamic threshold,
//! 216 MB with a fixed one.

/// Fix malloc's mmap threshold at 128 KiB (glibc's initial value); a no-op on
/// other C libraries.
pub fn return_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only sets an allocator parameter; called once at start,
    // before any thread is spawned.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 128 * 1024);
    }
}

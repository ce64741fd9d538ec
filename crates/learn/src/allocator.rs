//! Keeps training's freed tensor buffers in the process heap. candle allocates a fresh buffer
//! for every op's output and frees it soon after; glibc serves buffers above its mmap
//! threshold (128 KiB at first) with `mmap` and returns them with `munmap`, so each op pays
//! page faults, page zeroing and TLB shoot-downs across threads. On the paper preset that was a
//! third of an auto-encoder epoch. Raising the mmap and trim thresholds makes glibc reuse the
//! memory instead. Process-wide and idempotent; a no-op on other C libraries.

/// Raises glibc's mmap threshold to its maximum (32 MiB) and its trim threshold to 1 GiB,
/// once per process.
pub fn keep_freed_buffers() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        #[cfg(all(target_os = "linux", target_env = "gnu"))]
        // SAFETY: mallopt only changes allocator parameters; it is thread-safe in glibc and
        // takes no pointers.
        unsafe {
            libc::mallopt(libc::M_MMAP_THRESHOLD, 32 << 20);
            libc::mallopt(libc::M_TRIM_THRESHOLD, 1 << 30);
        }
    });
}

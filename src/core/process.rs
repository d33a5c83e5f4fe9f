//! What Linux says about this process's memory (None where it cannot be
//! read): the service's RSS gauge and the CLI's and benchmarks' peaks.

/// Resident set size in bytes: the second field of /proc/self/statm, in pages.
pub fn resident_bytes() -> Option<u64> {
    let statm = std::fs::read_to_string("/proc/self/statm").ok()?;
    let pages: u64 = statm.split_whitespace().nth(1)?.parse().ok()?;
    // SAFETY: sysconf has no preconditions; it returns -1 for an unknown name.
    let page = unsafe { libc::sysconf(libc::_SC_PAGESIZE) };
    (page > 0).then(|| pages * page as u64)
}

/// Peak resident set size in bytes (VmHWM of /proc/self/status).
pub fn peak_resident_bytes() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let kb: u64 =
        status.lines().find_map(|l| l.strip_prefix("VmHWM:"))?.trim().trim_end_matches("kB").trim().parse().ok()?;
    Some(kb * 1024)
}

/// Hands the heap's freed memory back to the OS (a finished search's, or
/// the high-water mark of a load that has passed). glibc keeps freed
/// blocks in its arenas (measured on dcc-40x40 agents-064/027: RSS stayed at
/// 348 MB after a LaCAM search with a 256 MiB budget had been dropped, and
/// fell to 124 MB after `malloc_trim`), so without this one large search
/// would set the process's footprint for good.
pub fn release_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: malloc_trim only returns free memory to the OS; it has no preconditions.
    unsafe {
        libc::malloc_trim(0);
    }
}

/// Caps glibc's malloc arenas at one per core (glibc's own cap is eight per
/// core) for a long-running server whose threads come and go with its load:
/// every arena keeps what a burst freed in it, so a passed burst of 400
/// plans left the server tens of MiB above its start for good (BENCHMARKS.md,
/// "The soak with gRPC"). The `MALLOC_ARENA_MAX` environment variable, if
/// set, is left to decide. Call before the threads start.
pub fn cap_malloc_arenas() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        if std::env::var_os("MALLOC_ARENA_MAX").is_some() {
            return;
        }
        let cores = std::thread::available_parallelism().map_or(2, |n| n.get()).max(2);
        // SAFETY: mallopt only sets an allocator parameter; it has no preconditions.
        unsafe {
            libc::mallopt(libc::M_ARENA_MAX, cores as libc::c_int);
        }
    }
}

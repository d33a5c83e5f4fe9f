//! What the session benches read of a server's store: its size on disk
//! (the sqlite files under the data directory, or the PostgreSQL
//! database), and a series of its `/metrics` text.

use std::path::Path;

/// Bytes the store `store` (as `sessions.store` names it) holds: the files
/// in `dir`, or the PostgreSQL database's size.
pub fn store_bytes(store: &str, dir: &Path) -> u64 {
    if !store.starts_with("postgres") {
        return std::fs::read_dir(dir)
            .map(|d| d.flatten().filter_map(|e| e.metadata().ok()).map(|m| m.len()).sum())
            .unwrap_or(0);
    }
    let url = store.to_owned();
    // The blocking client runs a runtime of its own: off the bench's.
    std::thread::spawn(move || {
        let mut db = postgres::Client::connect(&url, postgres::NoTls).expect("the database");
        let row = db.query_one("SELECT pg_database_size(current_database())", &[]).expect("its size");
        row.get::<_, i64>(0) as u64
    })
    .join()
    .expect("the size query")
}

/// The value of `series` in a `/metrics` text (NaN when absent).
pub fn metric(text: &str, series: &str) -> f64 {
    text.lines().find_map(|l| l.strip_prefix(series).and_then(|v| v.trim().parse().ok())).unwrap_or(f64::NAN)
}

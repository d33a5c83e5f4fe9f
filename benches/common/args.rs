//! The benches' command lines: `--flag value` pairs after cargo's own
//! arguments. `cargo bench` passes `--bench`, so a flag a bench does not
//! know is skipped, not refused.

/// Calls `take(flag, value)` for each argument, `value` being the one after
/// it ("" at the end); `take` says how many arguments it used: 2 for a flag
/// and its value, 1 for a switch or a flag it does not know.
pub fn each(mut take: impl FnMut(&str, &str) -> usize) {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut i = 0;
    while i < args.len() {
        let value = args.get(i + 1).map_or("", String::as_str);
        i += take(&args[i], value).max(1);
    }
}

/// `value` as a number, or a panic naming `flag`.
pub fn number<T: std::str::FromStr>(flag: &str, value: &str) -> T {
    value.parse().unwrap_or_else(|_| panic!("{flag} needs a number, got {value:?}"))
}

/// The shared LoRR 2024 problem `name` (a default for `--problem`).
#[allow(dead_code)] // Not every bench runs a LoRR problem.
pub fn lorr_problem(name: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/lifelong/lorr-2024").join(format!("{name}.json"))
}

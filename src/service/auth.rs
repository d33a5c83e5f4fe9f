//! The bearer-token check, one rule for both transports: with a token
//! configured, a request must carry `Bearer <token>` (in the `Authorization`
//! header, or gRPC's `authorization` metadata), compared in constant time.

/// Whether `given` (the header's value, if any) passes when `expected` is
/// the configured token; an empty token lets everything through.
pub fn bearer_accepted(expected: &str, given: Option<&str>) -> bool {
    if expected.is_empty() {
        return true;
    }
    let token = given.and_then(|v| v.strip_prefix("Bearer ")).map(str::trim);
    token.is_some_and(|t| constant_time_eq(t.as_bytes(), expected.as_bytes()))
}

/// Compares without an early exit on the first differing byte.
fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    if a.len() != b.len() {
        return false;
    }
    a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_the_configured_token_passes_once_one_is_set() {
        assert!(bearer_accepted("", None));
        assert!(bearer_accepted("s3cret", Some("Bearer s3cret")));
        for wrong in [None, Some("s3cret"), Some("Bearer s3cre"), Some("Bearer s3cret!"), Some("Basic s3cret")] {
            assert!(!bearer_accepted("s3cret", wrong), "{wrong:?}");
        }
    }
}

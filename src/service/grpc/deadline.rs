//! A client's deadline (`grpc-timeout`) over a streaming call. tonic applies
//! it to the call until the response starts; a plan or session stream runs
//! long after that, so the stream itself ends with `DEADLINE_EXCEEDED` when
//! the deadline passes, dropping what it followed (a plan is then cancelled,
//! a session only loses this follower, as when the client goes away).

use futures_util::stream::{self, BoxStream, Stream, StreamExt};
use std::time::Duration;
use tokio::time::Instant;
use tonic::metadata::MetadataMap;
use tonic::Status;

/// The `grpc-timeout` header: at most 8 digits and a unit (H, M, S, m, u, n).
pub fn of(metadata: &MetadataMap) -> Option<Duration> {
    parse(metadata.get("grpc-timeout")?.to_str().ok()?)
}

fn parse(text: &str) -> Option<Duration> {
    if !text.is_ascii() {
        return None;
    }
    let (digits, unit) = text.split_at(text.len().checked_sub(1)?);
    if digits.is_empty() || digits.len() > 8 || !digits.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    let n: u64 = digits.parse().ok()?;
    Some(match unit {
        "H" => Duration::from_secs(n * 3600),
        "M" => Duration::from_secs(n * 60),
        "S" => Duration::from_secs(n),
        "m" => Duration::from_millis(n),
        "u" => Duration::from_micros(n),
        "n" => Duration::from_nanos(n),
        _ => return None,
    })
}

/// `inner` until it ends or `timeout` has passed since now; then one
/// `DEADLINE_EXCEEDED` and the end.
pub fn bounded<T: Send + 'static>(
    inner: impl Stream<Item = Result<T, Status>> + Send + 'static,
    timeout: Option<Duration>,
) -> BoxStream<'static, Result<T, Status>> {
    let Some(timeout) = timeout else {
        return inner.boxed();
    };
    let deadline = Instant::now() + timeout;
    let inner = inner.boxed();
    stream::unfold(Some(inner), move |inner| async move {
        let mut inner = inner?;
        tokio::select! {
            item = inner.next() => item.map(|item| (item, Some(inner))),
            _ = tokio::time::sleep_until(deadline) => {
                Some((Err(Status::deadline_exceeded("the call's deadline passed")), None))
            }
        }
    })
    .boxed()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grpc_timeout_values_parse_by_their_unit() {
        assert_eq!(parse("5S"), Some(Duration::from_secs(5)));
        assert_eq!(parse("250m"), Some(Duration::from_millis(250)));
        assert_eq!(parse("2H"), Some(Duration::from_secs(7200)));
        for bad in ["", "S", "5", "123456789S", "5s", "-1S", "1.5S", "5é"] {
            assert_eq!(parse(bad), None, "{bad}");
        }
    }

    #[tokio::test(start_paused = true)]
    async fn a_stream_past_its_deadline_ends_with_deadline_exceeded() {
        let forever = stream::pending::<Result<u32, Status>>();
        let mut bounded = bounded(stream::iter([Ok(1)]).chain(forever), Some(Duration::from_secs(1)));
        assert_eq!(bounded.next().await.unwrap().unwrap(), 1);
        let status = bounded.next().await.unwrap().unwrap_err();
        assert_eq!(status.code(), tonic::Code::DeadlineExceeded);
        assert!(bounded.next().await.is_none());
    }
}

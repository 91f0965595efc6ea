//! The site's event log and score book as the hub holds them: the newest [`BOOK_MAX`]
//! entries of each of the site's JetStream streams, followed by an ordered consumer (from
//! the newest [`BOOK_MAX`] at the hub's start, then every new one), so that a query is
//! answered from memory — also while the bus is away — and never scans the stream. A
//! consumer that falls silent while the stream holds more (its node lost) is made again
//! from the last entry taken.

use serde_json::{Value, json};
use std::collections::VecDeque;
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// Entries of one stream the hub holds.
pub const BOOK_MAX: usize = 20_000;
/// Wait before following a stream again (not there yet, or its consumer lost).
const RETRY: Duration = Duration::from_secs(1);
/// How long a consumer may be silent before the stream is asked whether it missed anything.
const CHECK_EVERY: Duration = Duration::from_secs(2);

/// One stream's newest entries, each with its stream sequence `seq`.
#[derive(Default)]
pub struct Book {
    entries: Mutex<VecDeque<Value>>,
}

impl Book {
    /// The newest `limit` entries that `keep` keeps, oldest first.
    pub fn newest(&self, keep: impl Fn(&Value) -> bool, limit: usize) -> Vec<Value> {
        let entries = self
            .entries
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        let mut found: Vec<Value> = entries
            .iter()
            .rev()
            .filter(|e| keep(e))
            .take(limit)
            .cloned()
            .collect();
        found.reverse();
        found
    }

    fn push(&self, entry: Value) {
        let mut entries = self
            .entries
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        entries.push_back(entry);
        while entries.len() > BOOK_MAX {
            entries.pop_front();
        }
    }
}

/// Follows the site's stream `name` into `book` for as long as the hub runs: waits for the
/// stream to exist, starts from its newest [`BOOK_MAX`] entries and goes on from the last
/// one taken whenever the consumer has to be made again (a node lost, the bus back).
pub async fn follow(client: async_nats::Client, name: String, book: Arc<Book>) {
    use async_nats::jetstream::{self, consumer};
    use futures_util::StreamExt as _;
    let js = jetstream::new(client);
    // The next stream sequence to take (0: not known yet).
    let mut next = 0u64;
    loop {
        let Ok(stream) = js.get_stream(&name).await else {
            tokio::time::sleep(RETRY).await;
            continue;
        };
        if next == 0 {
            let Ok(info) = stream.get_info().await else {
                tokio::time::sleep(RETRY).await;
                continue;
            };
            next = info
                .state
                .last_sequence
                .saturating_sub(BOOK_MAX as u64 - 1)
                .max(info.state.first_sequence)
                .max(1);
        }
        let made = stream
            .create_consumer(consumer::pull::OrderedConfig {
                deliver_policy: consumer::DeliverPolicy::ByStartSequence {
                    start_sequence: next,
                },
                ..Default::default()
            })
            .await;
        let messages = match made {
            Ok(c) => c.messages().await,
            Err(e) => {
                tracing::debug!(stream = name, error = %e, "hub: the stream's consumer not made yet");
                tokio::time::sleep(RETRY).await;
                continue;
            }
        };
        let Ok(mut messages) = messages else {
            tokio::time::sleep(RETRY).await;
            continue;
        };
        // A consumer whose node went can stay silent: each CHECK_EVERY without a message,
        // the stream is asked whether it holds more than was taken, and if so the consumer
        // is made again from there.
        let mut check = tokio::time::interval(CHECK_EVERY);
        check.reset();
        loop {
            tokio::select! {
                message = messages.next() => {
                    let Some(Ok(message)) = message else { break };
                    check.reset();
                    let Ok(seq) = message.info().map(|i| i.stream_sequence) else {
                        continue;
                    };
                    next = seq + 1;
                    if let Ok(mut entry) = serde_json::from_slice::<Value>(&message.payload) {
                        if let Some(o) = entry.as_object_mut() {
                            o.insert("seq".into(), json!(seq));
                        }
                        book.push(entry);
                    }
                }
                _ = check.tick() => {
                    if stream.get_info().await.is_ok_and(|i| i.state.last_sequence >= next) {
                        tracing::info!(stream = name, next, "hub: the stream's consumer fell silent; made again");
                        break;
                    }
                }
            }
        }
        tokio::time::sleep(RETRY).await;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_newest_kept_entries_come_oldest_first_and_the_oldest_go_past_the_limit() {
        let book = Book::default();
        for i in 0..BOOK_MAX + 10 {
            book.push(json!({"n": i, "even": i % 2 == 0}));
        }
        let even = book.newest(|e| e["even"] == true, 3);
        let n: Vec<u64> = even.iter().map(|e| e["n"].as_u64().unwrap_or(0)).collect();
        let last = (BOOK_MAX + 8) as u64;
        assert_eq!(n, [last - 4, last - 2, last]);
        assert_eq!(book.newest(|_| true, usize::MAX).len(), BOOK_MAX);
        assert_eq!(book.newest(|_| true, 1)[0]["n"], json!(BOOK_MAX + 9));
        assert_eq!(book.newest(|e| e["n"] == 0, 10).len(), 0, "the oldest went");
    }
}

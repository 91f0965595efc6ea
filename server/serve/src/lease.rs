//! A session's operator lease: one connection drives it at a time. The lease expires when its
//! holder has sent neither input nor a heartbeat (a `lease_acquire` again) for the lease
//! timeout, so a frozen client cannot keep it; supervisors and trainers may revoke it; and a
//! new holder finds the session disabled (the caller disables it), so it never drives on
//! from where another operator left it.

use std::sync::Mutex;
use std::time::{Duration, Instant};

/// Default lease timeout: 2 s without the holder's input or heartbeat.
pub const DEFAULT_LEASE_TIMEOUT: Duration = Duration::from_secs(2);

/// Who holds a session's operator lease.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Lease {
    /// The connection.
    pub connection: u64,
    /// The operator's token name.
    pub name: String,
    /// The holder's last input or heartbeat.
    pub active_at: Instant,
}

/// What [`LeaseSlot::acquire`] did.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Acquired {
    /// The holder asked again: a heartbeat.
    Renewed,
    /// A new holder (the session must be disabled for it); `expired`: the operator whose
    /// lease had run out.
    New {
        /// The previous holder, whose lease had expired.
        expired: Option<String>,
    },
}

/// A session's lease and its timeout.
#[derive(Debug)]
pub struct LeaseSlot {
    holder: Mutex<Option<Lease>>,
    timeout: Duration,
}

impl LeaseSlot {
    /// Free, expiring after `timeout` without the holder's activity.
    pub fn new(timeout: Duration) -> Self {
        Self {
            holder: Mutex::new(None),
            timeout,
        }
    }

    /// The lease under its lock with an expired one taken out (and returned beside it).
    fn live(&self) -> Option<(std::sync::MutexGuard<'_, Option<Lease>>, Option<Lease>)> {
        let mut holder = self.holder.lock().ok()?;
        let expired = holder
            .as_ref()
            .is_some_and(|l| l.active_at.elapsed() > self.timeout)
            .then(|| holder.take())
            .flatten();
        Some((holder, expired))
    }

    /// Who holds it now.
    pub fn holder(&self) -> Option<Lease> {
        self.live().and_then(|(h, _)| h.clone())
    }

    /// Whether `connection` holds it; if so, this is its activity (input or a command).
    pub fn held_by(&self, connection: u64) -> bool {
        match self.live() {
            Some((mut h, _)) => match h.as_mut() {
                Some(l) if l.connection == connection => {
                    l.active_at = Instant::now();
                    true
                }
                _ => false,
            },
            None => false,
        }
    }

    /// Takes it for `connection` (`name`), or renews it; refused, naming the holder, while
    /// another holds it.
    pub fn acquire(&self, connection: u64, name: &str) -> Result<Acquired, String> {
        let (mut holder, expired) = self
            .live()
            .ok_or_else(|| "the lease is unavailable".to_owned())?;
        match holder.as_mut() {
            Some(l) if l.connection == connection => {
                l.active_at = Instant::now();
                Ok(Acquired::Renewed)
            }
            Some(l) => Err(format!("operator {} holds this session's lease", l.name)),
            None => {
                *holder = Some(Lease {
                    connection,
                    name: name.to_owned(),
                    active_at: Instant::now(),
                });
                Ok(Acquired::New {
                    expired: expired.map(|l| l.name),
                })
            }
        }
    }

    /// Gives it back if `connection` holds it; whether it did.
    pub fn release(&self, connection: u64) -> bool {
        self.live().is_some_and(|(mut h, _)| {
            let held = h.as_ref().is_some_and(|l| l.connection == connection);
            if held {
                *h = None;
            }
            held
        })
    }

    /// Takes it from whoever holds it; who that was.
    pub fn revoke(&self) -> Option<Lease> {
        self.live().and_then(|(mut h, _)| h.take())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_lease_expires_without_activity_and_is_renewed_by_it() {
        let slot = LeaseSlot::new(Duration::from_millis(50));
        assert_eq!(
            slot.acquire(1, "olivia"),
            Ok(Acquired::New { expired: None })
        );
        assert!(slot.acquire(2, "oscar").unwrap_err().contains("olivia"));
        for _ in 0..4 {
            std::thread::sleep(Duration::from_millis(20));
            assert!(slot.held_by(1), "input keeps it");
        }
        assert_eq!(slot.acquire(1, "olivia"), Ok(Acquired::Renewed));
        std::thread::sleep(Duration::from_millis(70));
        assert!(!slot.held_by(1));
        assert_eq!(slot.holder(), None);
        assert_eq!(
            slot.acquire(2, "oscar"),
            Ok(Acquired::New { expired: None })
        );
        std::thread::sleep(Duration::from_millis(70));
        assert_eq!(
            slot.acquire(1, "olivia"),
            Ok(Acquired::New {
                expired: Some("oscar".into())
            })
        );
        assert_eq!(slot.revoke().map(|l| l.name), Some("olivia".into()));
        assert!(!slot.release(1));
    }
}

//! Who may do what. Tokens name a role; a request carries one as `Authorization: Bearer`,
//! as a `token` query parameter (browsers cannot set WebSocket headers) or in the
//! `hydrotwin_token` cookie. Without one, a client may only watch, and only when the server
//! allows anonymous watching (by default only on loopback). A browser's `Origin` must be the
//! server's own host.

use axum::http::HeaderMap;
use serde::Deserialize;
use std::collections::HashMap;

/// What a client is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Role {
    /// No token: watch only.
    Anonymous,
    /// Watches every session; may e-stop.
    Supervisor,
    /// Drives one session while holding its lease; may e-stop.
    Operator,
    /// Manages sessions, scenarios and faults; may e-stop.
    Trainer,
}

/// Something a client asks to do.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Action {
    /// See a session's data.
    Watch,
    /// Latch the e-stop.
    EStop,
    /// Take or give back a session's operator lease.
    Lease,
    /// Take the lease from whoever holds it.
    Revoke,
    /// Drive: joystick input, enable, disable, reset, mode and reflection (with the lease).
    Drive,
    /// Create and delete sessions, run scenarios, inject faults.
    Manage,
    /// Read the event log.
    Audit,
    /// Acknowledge an alarm (supervisors and trainers).
    Acknowledge,
}

/// Whether `role` may do `action` (the lease is checked separately).
pub fn allows(role: Role, action: Action) -> bool {
    match action {
        Action::Watch => true,
        Action::EStop | Action::Audit => role != Role::Anonymous,
        Action::Lease | Action::Drive => role == Role::Operator,
        Action::Manage => role == Role::Trainer,
        Action::Revoke | Action::Acknowledge => matches!(role, Role::Supervisor | Role::Trainer),
    }
}

/// One configured token.
#[derive(Clone, Debug, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct TokenEntry {
    /// The secret.
    pub token: String,
    /// Its role (not `anonymous`).
    pub role: Role,
    /// Who holds it (for the event log).
    pub name: String,
}

/// Who a request is.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Principal {
    /// The role.
    pub role: Role,
    /// The token's name (`anonymous` without one).
    pub name: String,
}

/// Why a request is refused.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum AuthRefusal {
    /// A token that is not configured.
    #[error("unknown token")]
    UnknownToken,
    /// No token, and anonymous watching is off.
    #[error("a token is required (Authorization: Bearer, ?token= or the sign-in cookie)")]
    TokenRequired,
    /// A browser page from another origin.
    #[error("origin {0:?} is not this server (nor in allowed_origins)")]
    Origin(String),
    /// A request to a name that is not this server's (DNS rebinding).
    #[error("host {0:?} is not a name of this server (an IP address, localhost, or allowed_hosts)")]
    Host(String),
}

/// The configured tokens.
#[derive(Clone, Debug, Default)]
pub struct Tokens {
    by_secret: HashMap<String, TokenEntry>,
}

impl Tokens {
    /// From entries (a later duplicate secret wins).
    pub fn new(entries: impl IntoIterator<Item = TokenEntry>) -> Self {
        Self {
            by_secret: entries
                .into_iter()
                .filter(|e| e.role != Role::Anonymous && !e.token.is_empty())
                .map(|e| (e.token.clone(), e))
                .collect(),
        }
    }

    /// Fresh random tokens, one per role, named after it.
    pub fn generate() -> Vec<TokenEntry> {
        [Role::Supervisor, Role::Operator, Role::Trainer]
            .into_iter()
            .map(|role| TokenEntry {
                token: random_token(),
                role,
                name: format!("{role:?}").to_lowercase(),
            })
            .collect()
    }

    /// Who carries `token` (`None`: no token).
    pub fn principal(
        &self,
        token: Option<&str>,
        anonymous_watch: bool,
    ) -> Result<Principal, AuthRefusal> {
        match token {
            Some(t) => self
                .by_secret
                .get(t)
                .map(|e| Principal {
                    role: e.role,
                    name: e.name.clone(),
                })
                .ok_or(AuthRefusal::UnknownToken),
            None if anonymous_watch => Ok(Principal {
                role: Role::Anonymous,
                name: "anonymous".into(),
            }),
            None => Err(AuthRefusal::TokenRequired),
        }
    }
}

/// 32 hex digits from the operating system's randomness (the standard library's seeded
/// hasher; good enough for tokens on a trusted network, not a cryptographic key).
fn random_token() -> String {
    use std::hash::{BuildHasher, Hasher};
    let mut out = String::with_capacity(32);
    for _ in 0..2 {
        let mut h = std::collections::hash_map::RandomState::new().build_hasher();
        h.write_u128(
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_nanos()),
        );
        out.push_str(&format!("{:016x}", h.finish()));
    }
    out
}

/// The token a request carries: the bearer header, then the `token` query parameter, then
/// the cookie.
pub fn token_of<'a>(headers: &'a HeaderMap, query_token: Option<&'a str>) -> Option<&'a str> {
    let bearer = headers
        .get(axum::http::header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.strip_prefix("Bearer "))
        .map(str::trim);
    let cookie = || {
        headers
            .get_all(axum::http::header::COOKIE)
            .iter()
            .filter_map(|v| v.to_str().ok())
            .flat_map(|v| v.split(';'))
            .find_map(|pair| pair.trim().strip_prefix("hydrotwin_token="))
    };
    bearer.or(query_token).or_else(cookie)
}

/// A browser's `Origin` must name this server's `Host` or be one of `allowed_origins` (a
/// browser-hosted Foxglove, allowed knowingly); non-browser clients send none.
pub fn check_origin(headers: &HeaderMap, allowed_origins: &[String]) -> Result<(), AuthRefusal> {
    let Some(origin) = headers
        .get(axum::http::header::ORIGIN)
        .and_then(|v| v.to_str().ok())
    else {
        return Ok(());
    };
    let host = headers
        .get(axum::http::header::HOST)
        .and_then(|v| v.to_str().ok())
        .unwrap_or_default();
    let origin_host = origin
        .strip_prefix("http://")
        .or_else(|| origin.strip_prefix("https://"))
        .unwrap_or(origin);
    if (!host.is_empty() && origin_host == host) || allowed_origins.iter().any(|o| o == origin) {
        Ok(())
    } else {
        Err(AuthRefusal::Origin(origin.to_owned()))
    }
}

/// The `Host` a request names must be this server: an IP address (v4 or v6, any port),
/// `localhost`, or one of `allowed_hosts` (names, with or without a port). A page on another
/// name that resolves to this server (DNS rebinding) is refused; a request without a `Host`
/// (HTTP/1.0) is let through.
pub fn check_host(headers: &HeaderMap, allowed_hosts: &[String]) -> Result<(), AuthRefusal> {
    let Some(host) = headers.get(axum::http::header::HOST) else {
        return Ok(());
    };
    let host = host
        .to_str()
        .map_err(|_| AuthRefusal::Host(String::from_utf8_lossy(host.as_bytes()).into_owned()))?;
    let name = if host.starts_with('[') {
        return Ok(()); // an IPv6 literal
    } else {
        host.rsplit_once(':').map_or(host, |(name, _)| name)
    };
    let allowed = name.parse::<std::net::Ipv4Addr>().is_ok()
        || name.eq_ignore_ascii_case("localhost")
        || allowed_hosts
            .iter()
            .any(|a| a.eq_ignore_ascii_case(name) || a.eq_ignore_ascii_case(host));
    if allowed {
        Ok(())
    } else {
        Err(AuthRefusal::Host(host.to_owned()))
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, reason = "test code")]
    use super::*;

    #[test]
    fn roles_and_tokens() {
        let tokens = Tokens::new(Tokens::generate());
        assert_eq!(tokens.by_secret.len(), 3);
        let operator = tokens
            .by_secret
            .values()
            .find(|e| e.role == Role::Operator)
            .unwrap()
            .token
            .clone();
        assert_eq!(
            tokens.principal(Some(&operator), false).unwrap().role,
            Role::Operator
        );
        assert_eq!(
            tokens.principal(Some("nope"), true),
            Err(AuthRefusal::UnknownToken)
        );
        assert_eq!(
            tokens.principal(None, false),
            Err(AuthRefusal::TokenRequired)
        );
        assert_eq!(tokens.principal(None, true).unwrap().role, Role::Anonymous);
        assert!(allows(Role::Anonymous, Action::Watch) && !allows(Role::Anonymous, Action::EStop));
        assert!(
            allows(Role::Supervisor, Action::EStop) && !allows(Role::Supervisor, Action::Drive)
        );
        assert!(allows(Role::Operator, Action::Drive) && !allows(Role::Operator, Action::Manage));
        assert!(allows(Role::Trainer, Action::Manage) && !allows(Role::Trainer, Action::Drive));
        assert!(allows(Role::Supervisor, Action::Revoke) && allows(Role::Trainer, Action::Revoke));
        assert!(
            !allows(Role::Operator, Action::Revoke) && !allows(Role::Anonymous, Action::Revoke)
        );
    }

    #[test]
    fn tokens_come_from_header_query_or_cookie_and_origins_are_checked() {
        let mut h = HeaderMap::new();
        h.insert("cookie", "a=b; hydrotwin_token=c00k".parse().unwrap());
        assert_eq!(token_of(&h, None), Some("c00k"));
        assert_eq!(token_of(&h, Some("q")), Some("q"));
        h.insert("authorization", "Bearer b3ar".parse().unwrap());
        assert_eq!(token_of(&h, Some("q")), Some("b3ar"));
        h.insert("host", "127.0.0.1:8080".parse().unwrap());
        assert!(check_origin(&h, &[]).is_ok());
        h.insert("origin", "http://127.0.0.1:8080".parse().unwrap());
        assert!(check_origin(&h, &[]).is_ok());
        h.insert("origin", "https://app.foxglove.dev".parse().unwrap());
        assert!(check_origin(&h, &[]).is_err());
        assert!(check_origin(&h, &["https://app.foxglove.dev".into()]).is_ok());
        h.insert("origin", "http://evil.example".parse().unwrap());
        assert!(check_origin(&h, &["https://app.foxglove.dev".into()]).is_err());
    }

    #[test]
    fn the_host_must_be_this_server() {
        let host = |value: &str, allowed: &[&str]| {
            let mut h = HeaderMap::new();
            h.insert("host", value.parse().unwrap());
            let allowed: Vec<String> = allowed.iter().map(|a| (*a).to_owned()).collect();
            check_host(&h, &allowed).is_ok()
        };
        for ok in [
            "127.0.0.1:8080",
            "10.1.2.3",
            "[::1]:8080",
            "localhost:8080",
            "LOCALHOST",
        ] {
            assert!(host(ok, &[]), "{ok}");
        }
        assert!(!host("evil.example:8080", &[]));
        assert!(!host("localhost.evil.example:8080", &[]));
        assert!(host("twin.quarry.local:8080", &["twin.quarry.local"]));
        assert!(host("twin.quarry.local:443", &["twin.quarry.local:443"]));
        assert!(!host("twin.quarry.local:8080", &["twin.quarry.local:443"]));
        assert!(
            check_host(&HeaderMap::new(), &[]).is_ok(),
            "HTTP/1.0: no Host"
        );
    }
}

//! Which HTTP requests the console answers at all: the page can stop the chair and send it
//! somewhere, so any other web page open in the tablet's browser must not be able to do either,
//! and the live view must not be readable from another site.
//!
//! * **Host** (every request): the console's own name: `localhost`, an IP literal (a DNS
//!   rebinding attack needs a domain name of the attacker's), or one of `allowed_hosts`; with
//!   the port it listens on. Anything else is 403.
//! * **POST** (`/goal`, `/stop`): `Content-Type: application/json` (415 otherwise; an HTML form
//!   from another site cannot send it without a CORS preflight, which the console never
//!   grants), and an `Origin`, when the browser sends one, equal to `http://<Host>` (403
//!   otherwise). Clients that are not browsers send no `Origin` and are judged by the rest.
//! * **Token** (a console listening beyond localhost): every request from another machine
//!   must carry the console's token (`Authorization: Bearer <token>`, or `token=<token>` in
//!   the query, which the page takes from the address it was opened with): else 401. Requests
//!   from this machine need none.
//! * **Connections**: at most `max_connections` requests in flight, the page's open event
//!   streams included (503 beyond), so idle clients cannot pile up threads.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

/// Why a request was refused before it was looked at.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum Refusal {
    #[error("host {0:?} is not this console's")]
    Host(String),
    #[error("origin {0:?} is not this console's")]
    Origin(String),
    #[error("content type {0:?}: a POST must be application/json")]
    ContentType(String),
    #[error("{0} requests already open")]
    Busy(usize),
    #[error("a request from another machine needs the console's token")]
    Token,
}

impl Refusal {
    /// The HTTP status answered.
    pub fn code(&self) -> u16 {
        match self {
            Self::Host(_) | Self::Origin(_) => 403,
            Self::ContentType(_) => 415,
            Self::Busy(_) => 503,
            Self::Token => 401,
        }
    }

    /// The short status name in the JSON answer.
    pub fn status(&self) -> &'static str {
        match self {
            Self::Host(_) => "forbidden_host",
            Self::Origin(_) => "forbidden_origin",
            Self::ContentType(_) => "unsupported_media_type",
            Self::Busy(_) => "busy",
            Self::Token => "token_required",
        }
    }
}

/// The headers the guard reads (absent ones are `None`).
#[derive(Debug, Clone, Copy, Default)]
pub struct RequestHeaders<'a> {
    pub host: Option<&'a str>,
    pub origin: Option<&'a str>,
    pub content_type: Option<&'a str>,
    /// The `Authorization` header.
    pub authorization: Option<&'a str>,
    /// The request's query string (after `?`).
    pub query: Option<&'a str>,
    /// The peer is on this machine (a loopback address).
    pub local: bool,
}

/// The request guard of a console listening on `port` (see the module documentation).
#[derive(Debug, Clone)]
pub struct Guard {
    port: u16,
    allowed_hosts: Vec<String>,
    token: Option<String>,
}

impl Guard {
    /// A guard for a console on `port` that also answers to the names in `allowed_hosts`
    /// (e.g. the chair's name on the care home's network; compared case-insensitively).
    pub fn new(port: u16, allowed_hosts: &[String]) -> Self {
        Self {
            port,
            allowed_hosts: allowed_hosts
                .iter()
                .map(|h| h.to_ascii_lowercase())
                .collect(),
            token: None,
        }
    }

    /// The same guard, asking requests from other machines for `token`.
    pub fn with_token(mut self, token: &str) -> Self {
        self.token = Some(token.to_string());
        self
    }

    /// Checks a request's headers; `post` for the methods that change something.
    pub fn check(&self, post: bool, h: RequestHeaders) -> Result<(), Refusal> {
        let host = h.host.unwrap_or("").trim();
        if !self.host_ok(host) {
            return Err(Refusal::Host(host.into()));
        }
        if let (Some(token), false) = (&self.token, h.local) {
            let bearer = h
                .authorization
                .and_then(|a| a.trim().strip_prefix("Bearer "))
                .map(str::trim);
            let query = h
                .query
                .and_then(|q| q.split('&').find_map(|kv| kv.strip_prefix("token=")));
            let given = bearer.or(query).unwrap_or("");
            if !same_secret(given.as_bytes(), token.as_bytes()) {
                return Err(Refusal::Token);
            }
        }
        if !post {
            return Ok(());
        }
        let ct = h.content_type.unwrap_or("");
        let media = ct.split(';').next().unwrap_or("").trim();
        if !media.eq_ignore_ascii_case("application/json") {
            return Err(Refusal::ContentType(ct.into()));
        }
        if let Some(origin) = h.origin {
            let own = format!("http://{host}");
            if !origin.trim().eq_ignore_ascii_case(&own) {
                return Err(Refusal::Origin(origin.into()));
            }
        }
        Ok(())
    }

    /// Whether `host` (a `Host` header: name or address, optional port) names this console.
    fn host_ok(&self, host: &str) -> bool {
        let (name, port) = split_host(host);
        let port_ok = match port {
            None => self.port == 80,
            Some(p) => p.parse::<u16>().is_ok_and(|p| p == self.port),
        };
        let name = name.to_ascii_lowercase();
        let name_ok = name == "localhost"
            || name.parse::<std::net::Ipv4Addr>().is_ok()
            || name
                .strip_prefix('[')
                .and_then(|n| n.strip_suffix(']'))
                .is_some_and(|n| n.parse::<std::net::Ipv6Addr>().is_ok())
            || self.allowed_hosts.contains(&name);
        !name.is_empty() && port_ok && name_ok
    }
}

/// Compares two secrets in time independent of where they differ.
fn same_secret(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |d, (x, y)| d | (x ^ y)) == 0
}

/// A fresh console token: 16 random bytes from the kernel as 32 hex digits.
pub fn new_token() -> std::io::Result<String> {
    use std::io::Read;
    let mut b = [0u8; 16];
    std::fs::File::open("/dev/urandom")?.read_exact(&mut b)?;
    Ok(b.iter().map(|x| format!("{x:02x}")).collect())
}

/// `name[:port]` or `[v6][:port]` -> (name, port).
fn split_host(host: &str) -> (&str, Option<&str>) {
    if host.starts_with('[') {
        return match host.find(']') {
            Some(end) => {
                let (name, rest) = host.split_at(end + 1);
                (name, rest.strip_prefix(':'))
            }
            None => (host, None),
        };
    }
    match host.rsplit_once(':') {
        Some((name, port)) => (name, Some(port)),
        None => (host, None),
    }
}

/// Counts the requests in flight; [`ConnectionLimit::enter`] refuses beyond the cap.
#[derive(Debug, Clone)]
pub struct ConnectionLimit {
    open: Arc<AtomicUsize>,
    max: usize,
}

/// One request in flight; dropping it frees its place.
#[derive(Debug)]
pub struct Slot(Arc<AtomicUsize>);

impl Drop for Slot {
    fn drop(&mut self) {
        self.0.fetch_sub(1, Ordering::AcqRel);
    }
}

impl ConnectionLimit {
    /// At most `max` requests at once.
    pub fn new(max: usize) -> Self {
        Self {
            open: Arc::new(AtomicUsize::new(0)),
            max,
        }
    }

    /// A place for one more request, or [`Refusal::Busy`].
    pub fn enter(&self) -> Result<Slot, Refusal> {
        let n = self.open.fetch_add(1, Ordering::AcqRel);
        let slot = Slot(self.open.clone());
        if n >= self.max {
            return Err(Refusal::Busy(n));
        }
        Ok(slot)
    }

    /// Requests in flight now.
    pub fn open(&self) -> usize {
        self.open.load(Ordering::Acquire)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn req<'a>(host: &'a str, origin: Option<&'a str>, ct: Option<&'a str>) -> RequestHeaders<'a> {
        RequestHeaders {
            host: Some(host),
            origin,
            content_type: ct,
            local: true,
            ..Default::default()
        }
    }

    #[test]
    fn beyond_localhost_every_request_needs_the_token() {
        let g = Guard::new(8080, &[]).with_token("s3cret");
        let remote = |authorization, query| RequestHeaders {
            host: Some("192.168.1.20:8080"),
            authorization,
            query,
            local: false,
            ..Default::default()
        };
        let refused = |a, q| g.check(false, remote(a, q)) == Err(Refusal::Token);
        assert!(refused(None, None));
        assert!(refused(Some("Bearer wrong"), None));
        assert!(refused(None, Some("token=s3cre")));
        assert!(!refused(Some("Bearer s3cret"), None));
        assert!(!refused(None, Some("v=3&token=s3cret")));
        assert_eq!(Refusal::Token.code(), 401);
        // The chair's own screen needs none.
        assert_eq!(g.check(false, req("127.0.0.1:8080", None, None)), Ok(()));
        let t = new_token().unwrap();
        assert_eq!(t.len(), 32);
        assert_ne!(t, new_token().unwrap());
    }

    const JSON: Option<&str> = Some("application/json");

    #[test]
    fn the_page_itself_and_clients_that_are_not_browsers_pass() {
        let g = Guard::new(8080, &["chair-3.local".into()]);
        for host in [
            "127.0.0.1:8080",
            "localhost:8080",
            "[::1]:8080",
            "192.168.1.20:8080",
        ] {
            let own = format!("http://{host}");
            assert_eq!(g.check(false, req(host, None, None)), Ok(()), "{host}");
            assert_eq!(g.check(true, req(host, Some(&own), JSON)), Ok(()), "{host}");
            assert_eq!(g.check(true, req(host, None, JSON)), Ok(()), "{host}: curl");
        }
        let ct = Some("application/json; charset=utf-8");
        let r = req("Chair-3.local:8080", Some("http://chair-3.local:8080"), ct);
        assert_eq!(g.check(true, r), Ok(()));
    }

    #[test]
    fn another_site_cannot_post_nor_read_the_events() {
        let g = Guard::new(8080, &[]);
        let own = "127.0.0.1:8080";
        // A page on another site posting to the console (CSRF).
        let evil = req(own, Some("http://evil.example"), JSON);
        assert_eq!(g.check(true, evil).unwrap_err().code(), 403);
        let null = req(own, Some("null"), JSON);
        assert_eq!(g.check(true, null).unwrap_err().code(), 403);
        // A form post (no preflight) with a text body.
        for ct in [
            Some("text/plain"),
            Some("application/x-www-form-urlencoded"),
            None,
        ] {
            let e = g.check(true, req(own, Some("http://127.0.0.1:8080"), ct));
            assert_eq!(e.unwrap_err().code(), 415, "{ct:?}");
        }
        // DNS rebinding: the attacker's name now resolves to the chair.
        for host in [
            "evil.example:8080",
            "localhost.evil.example:8080",
            "",
            "127.0.0.1:9999",
        ] {
            let e = g.check(false, req(host, None, None));
            assert_eq!(e.unwrap_err().code(), 403, "{host:?}");
        }
        let no_host = RequestHeaders::default();
        assert_eq!(g.check(false, no_host).unwrap_err().code(), 403);
        // Port 80 may be left out of the Host header, no other port may.
        assert_eq!(
            Guard::new(80, &[]).check(false, req("localhost", None, None)),
            Ok(())
        );
        assert!(g.check(false, req("localhost", None, None)).is_err());
    }

    #[test]
    fn the_connection_cap_refuses_beyond_it_and_frees_places_when_requests_end() {
        let limit = ConnectionLimit::new(2);
        let a = limit.enter().unwrap();
        let _b = limit.enter().unwrap();
        assert_eq!(limit.enter().unwrap_err().code(), 503);
        assert_eq!(limit.open(), 2, "a refused request holds no place");
        drop(a);
        assert!(limit.enter().is_ok());
        assert_eq!(limit.open(), 1);
    }
}

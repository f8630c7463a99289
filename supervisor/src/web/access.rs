//! Who may use the web front end: the bind address policy and the access
//! token, checked on every request and every WebSocket.
//!
//! - On a loopback address (127.0.0.0/8, ::1) the server needs no token
//!   (the set's other tools are open to the local user the same way); one
//!   given with `--token` is checked all the same.
//! - On any other address a token is required: `--token T` (or
//!   `DEX_WEB_TOKEN`), or one is generated and printed at start.
//! - A request carries it as the query parameter `token=T`, the header
//!   `Authorization: Bearer T`, or the cookie `dex_token=T` (the server sets
//!   that cookie when a page is opened with a valid `?token=`).
//! - A request with an `Origin` header (a browser) must come from the
//!   server's own origin: another site open in the same browser can neither
//!   open the WebSocket nor post an e-stop clear, token or not.

use std::net::{IpAddr, SocketAddr};

/// The cookie that carries the token after a page was opened with it.
pub const TOKEN_COOKIE: &str = "dex_token";
/// Length of a generated token, in hex characters (128 bits).
pub const GENERATED_TOKEN_HEX: usize = 32;

/// Why a bind address or token was refused.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum AccessError {
    /// The `--bind` text is not `IP:PORT`.
    #[error(
        "--bind {given:?}: expected IP:PORT, e.g. 127.0.0.1:8080 (loopback) or 0.0.0.0:8080 (every interface, with a token)"
    )]
    BadBind { given: String },
    /// A token that a browser could not carry in a URL or cookie unchanged.
    #[error(
        "--token: a token must be 8 to 128 characters of A-Z, a-z, 0-9, '-', '_' or '.'; found {len} characters{bad}"
    )]
    BadToken { len: usize, bad: String },
}

/// Parses `--bind IP:PORT` (a host name is not taken: the address decides
/// whether a token is required).
pub fn parse_bind(text: &str) -> Result<SocketAddr, AccessError> {
    text.trim().parse().map_err(|_| AccessError::BadBind {
        given: text.to_string(),
    })
}

/// Checks a token given on the command line.
pub fn check_token(token: &str) -> Result<(), AccessError> {
    let bad: String = token
        .chars()
        .filter(|c| !(c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.')))
        .collect();
    if (8..=128).contains(&token.len()) && bad.is_empty() {
        Ok(())
    } else {
        Err(AccessError::BadToken {
            len: token.chars().count(),
            bad: if bad.is_empty() {
                String::new()
            } else {
                format!(", among them {bad:?}")
            },
        })
    }
}

/// A fresh random token (from the kernel's generator).
pub fn generate_token() -> std::io::Result<String> {
    use std::io::Read;
    let mut bytes = [0u8; GENERATED_TOKEN_HEX / 2];
    std::fs::File::open("/dev/urandom")?.read_exact(&mut bytes)?;
    Ok(bytes.iter().map(|b| format!("{b:02x}")).collect())
}

/// Whether `ip` is reachable only from this machine.
pub fn is_loopback(ip: IpAddr) -> bool {
    match ip {
        IpAddr::V4(v4) => v4.is_loopback(),
        IpAddr::V6(v6) => v6.is_loopback() || v6.to_ipv4_mapped().is_some_and(|v| v.is_loopback()),
    }
}

/// The token in force for a server bound to `bind`: the given one, else a
/// generated one when the address is not loopback, else none. The bool says
/// whether it was generated (and must be printed).
pub fn token_for(bind: SocketAddr, given: Option<&str>) -> anyhow::Result<(Option<String>, bool)> {
    match given {
        Some(t) => {
            check_token(t)?;
            Ok((Some(t.to_string()), false))
        }
        None if is_loopback(bind.ip()) => Ok((None, false)),
        None => Ok((Some(generate_token()?), true)),
    }
}

/// What a request offers as its token.
#[derive(Debug, Default, Clone, Copy)]
pub struct Offered<'a> {
    /// The `token` query parameter.
    pub query: Option<&'a str>,
    /// The `Authorization` header.
    pub authorization: Option<&'a str>,
    /// The `Cookie` header.
    pub cookie: Option<&'a str>,
}

/// Compares without stopping at the first difference (the time taken does
/// not tell how much of a guess was right).
fn same(a: &str, b: &str) -> bool {
    a.len() == b.len()
        && a.bytes()
            .zip(b.bytes())
            .fold(0u8, |acc, (x, y)| acc | (x ^ y))
            == 0
}

/// The value of the `name` parameter of a query string.
pub fn query_param<'a>(query: &'a str, name: &str) -> Option<&'a str> {
    query
        .split('&')
        .filter_map(|kv| kv.split_once('='))
        .find(|(k, _)| *k == name)
        .map(|(_, v)| v)
}

/// The value of cookie `name` in a `Cookie` header.
fn cookie_value<'a>(header: &'a str, name: &str) -> Option<&'a str> {
    header
        .split(';')
        .filter_map(|kv| kv.trim().split_once('='))
        .find(|(k, _)| *k == name)
        .map(|(_, v)| v)
}

/// Whether a request offering `offered` may pass when `token` is in force.
pub fn allowed(token: Option<&str>, offered: Offered<'_>) -> bool {
    let Some(token) = token else { return true };
    let bearer = offered
        .authorization
        .and_then(|h| h.strip_prefix("Bearer "))
        .map(str::trim);
    let cookie = offered.cookie.and_then(|c| cookie_value(c, TOKEN_COOKIE));
    [offered.query, bearer, cookie]
        .into_iter()
        .flatten()
        .any(|t| same(t, token))
}

/// Whether a browser's `Origin` header names the server it is talking to
/// (`host` is the request's `Host` header). No `Origin` (a non-browser
/// client) passes: such a client is held by the token alone.
pub fn same_origin(origin: Option<&str>, host: Option<&str>) -> bool {
    let Some(origin) = origin else { return true };
    let Some(host) = host else { return false };
    origin
        .strip_prefix("http://")
        .or_else(|| origin.strip_prefix("https://"))
        .is_some_and(|o| o.eq_ignore_ascii_case(host))
}

/// Whether a `Host` header names this machine by a loopback address or
/// `localhost` (with or without a port).
pub fn loopback_host(host: &str) -> bool {
    let name = match host.strip_prefix('[') {
        Some(v6) => v6.split(']').next().unwrap_or(""),
        None => host.rsplit_once(':').map_or(host, |(h, _)| h),
    };
    name.eq_ignore_ascii_case("localhost") || name.parse::<IpAddr>().is_ok_and(is_loopback)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bind_addresses_are_ip_and_port_and_bad_ones_say_the_form() {
        assert_eq!(
            parse_bind("127.0.0.1:8080").unwrap(),
            "127.0.0.1:8080".parse().unwrap()
        );
        assert!(parse_bind("[::1]:80").is_ok());
        for bad in ["localhost:8080", "8080", "127.0.0.1", "1.2.3.4:99999", ""] {
            let e = parse_bind(bad).unwrap_err().to_string();
            assert!(e.contains("expected IP:PORT"), "{bad}: {e}");
            assert!(e.contains(&format!("{bad:?}")), "{bad}: {e}");
        }
    }

    #[test]
    fn a_token_is_required_off_loopback_and_generated_when_not_given() {
        let lo: SocketAddr = "127.0.0.1:1".parse().unwrap();
        let any: SocketAddr = "0.0.0.0:1".parse().unwrap();
        assert_eq!(token_for(lo, None).unwrap(), (None, false));
        let (t, generated) = token_for(any, None).unwrap();
        assert!(generated);
        let t = t.unwrap();
        assert_eq!(t.len(), GENERATED_TOKEN_HEX);
        check_token(&t).unwrap();
        assert_ne!(token_for(any, None).unwrap().0.unwrap(), t);
        assert_eq!(
            token_for(any, Some("lab-tablet-1")).unwrap(),
            (Some("lab-tablet-1".into()), false)
        );
        assert!(token_for(lo, Some("short")).is_err());
        let e = check_token("with space and ünï").unwrap_err().to_string();
        assert!(e.contains("\" ü\"") || e.contains("among them"), "{e}");
        assert!(is_loopback("::ffff:127.0.0.1".parse().unwrap()));
        assert!(!is_loopback("::".parse().unwrap()));
    }

    #[test]
    fn the_token_is_taken_from_query_bearer_header_or_cookie_and_nothing_else() {
        let t = Some("s3cret-token");
        let none = Offered::default();
        assert!(allowed(None, none));
        assert!(!allowed(t, none));
        let q = Offered {
            query: Some("s3cret-token"),
            ..none
        };
        assert!(allowed(t, q));
        let wrong = Offered {
            query: Some("s3cret-tokem"),
            ..none
        };
        assert!(!allowed(t, wrong));
        let h = Offered {
            authorization: Some("Bearer s3cret-token"),
            ..none
        };
        assert!(allowed(t, h));
        let c = Offered {
            cookie: Some("a=b; dex_token=s3cret-token"),
            ..none
        };
        assert!(allowed(t, c));
        let other_cookie = Offered {
            cookie: Some("token=s3cret-token"),
            ..none
        };
        assert!(!allowed(t, other_cookie));
        assert_eq!(query_param("a=1&token=x", "token"), Some("x"));
        assert_eq!(query_param("tokens=x", "token"), None);
    }

    #[test]
    fn only_the_servers_own_origin_passes() {
        assert!(same_origin(None, Some("127.0.0.1:8080")));
        assert!(same_origin(
            Some("http://127.0.0.1:8080"),
            Some("127.0.0.1:8080")
        ));
        assert!(!same_origin(
            Some("http://evil.example"),
            Some("127.0.0.1:8080")
        ));
        assert!(!same_origin(Some("http://127.0.0.1:8080"), None));
        assert!(!same_origin(Some("null"), Some("127.0.0.1:8080")));
    }

    #[test]
    fn loopback_hosts_are_loopback_addresses_and_localhost() {
        for ok in ["127.0.0.1:8080", "127.0.0.2", "localhost:80", "[::1]:8080"] {
            assert!(loopback_host(ok), "{ok}");
        }
        for no in ["evil.example:8080", "10.0.0.1:80", "[::]:80", ""] {
            assert!(!loopback_host(no), "{no}");
        }
    }
}

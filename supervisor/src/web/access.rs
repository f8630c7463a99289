//! Who may use the web front end: the access token, required on every
//! bind (loopback included, as Jupyter does: any local user could
//! otherwise drive the hand or clear an operator's stop), checked on every
//! request and every WebSocket, and the Origin check.
//!
//! - The token is `--token T` (or `DEX_WEB_TOKEN`), the first line of
//!   `--token-file F` (refused when group or others may read or write F),
//!   or one is generated and printed at start.
//! - A request carries it as the query parameter `token=T`, the header
//!   `Authorization: Bearer T`, or the cookie `dex_token_PORT=T` (the server sets
//!   that cookie, HttpOnly and SameSite=Strict, when a page is opened with a
//!   valid `?token=`, so the page's links, API calls and WebSocket carry it).
//! - A request with an `Origin` header (a browser) must come from the
//!   server's own origin: another site open in the same browser can neither
//!   open the WebSocket nor post an e-stop clear, token or not.

use std::net::{IpAddr, SocketAddr};
use std::path::Path;

/// The cookie that carries the token of the server on `port` after a page
/// was opened with it: `dex_token_PORT` (a browser's cookies are kept per
/// host, not per port, so two servers on one machine need two names).
pub fn cookie_name(port: u16) -> String {
    format!("dex_token_{port}")
}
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
    /// A token file that other users of the machine may read (or change).
    #[error(
        "--token-file {path}: mode {mode:04o} lets group or others read or write it; the token is a password: `chmod 600 {path}`"
    )]
    TokenFileOpen { path: String, mode: u32 },
    /// A token file that cannot be read.
    #[error("--token-file {path}: {why}")]
    TokenFileUnreadable { path: String, why: String },
    /// A token file whose first line is not a token.
    #[error("--token-file {path}: its first line is not a token: {why}")]
    TokenFileBad { path: String, why: String },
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

/// The token in force: the given one (checked), else a generated one. The
/// bool says whether it was generated (and must be printed).
pub fn token_for(given: Option<&str>) -> anyhow::Result<(String, bool)> {
    match given {
        Some(t) => {
            check_token(t)?;
            Ok((t.to_string(), false))
        }
        None => Ok((generate_token()?, true)),
    }
}

/// Reads the token from the first line of `path`: a regular file that
/// neither group nor others may read or write (the token is a password),
/// holding a valid token.
pub fn read_token_file(path: &Path) -> Result<String, AccessError> {
    use std::os::unix::fs::PermissionsExt;
    let shown = path.display().to_string();
    let unreadable = |why: String| AccessError::TokenFileUnreadable {
        path: shown.clone(),
        why,
    };
    let meta = std::fs::metadata(path).map_err(|e| unreadable(e.to_string()))?;
    if !meta.is_file() {
        return Err(unreadable("not a regular file".into()));
    }
    let mode = meta.permissions().mode() & 0o7777;
    if mode & 0o077 != 0 {
        return Err(AccessError::TokenFileOpen { path: shown, mode });
    }
    let text = std::fs::read_to_string(path).map_err(|e| unreadable(e.to_string()))?;
    let token = text.lines().next().unwrap_or("").trim().to_string();
    check_token(&token).map_err(|e| AccessError::TokenFileBad {
        path: shown.clone(),
        why: e.to_string().trim_start_matches("--token: ").to_string(),
    })?;
    Ok(token)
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
    /// The name of the cookie that carries this server's token.
    pub cookie_name: &'a str,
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
pub fn allowed(token: &str, offered: Offered<'_>) -> bool {
    let bearer = offered
        .authorization
        .and_then(|h| h.strip_prefix("Bearer "))
        .map(str::trim);
    let cookie = offered
        .cookie
        .and_then(|c| cookie_value(c, offered.cookie_name));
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
    fn a_token_is_always_in_force_given_or_generated() {
        let (t, generated) = token_for(None).unwrap();
        assert!(generated);
        assert_eq!(t.len(), GENERATED_TOKEN_HEX);
        check_token(&t).unwrap();
        assert_ne!(token_for(None).unwrap().0, t);
        assert_eq!(
            token_for(Some("lab-tablet-1")).unwrap(),
            ("lab-tablet-1".into(), false)
        );
        assert!(token_for(Some("short")).is_err());
        let e = check_token("with space and ünï").unwrap_err().to_string();
        assert!(e.contains("\" ü\"") || e.contains("among them"), "{e}");
        assert!(is_loopback("::ffff:127.0.0.1".parse().unwrap()));
        assert!(!is_loopback("::".parse().unwrap()));
    }

    #[test]
    fn a_token_file_others_may_read_is_refused_naming_it_and_its_mode() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("web-token");
        std::fs::write(&f, "lab-tablet-0123\nignored\n").unwrap();
        for (mode, open) in [
            (0o644, true),
            (0o640, true),
            (0o604, true),
            (0o602, true),
            (0o600, false),
            (0o400, false),
        ] {
            std::fs::set_permissions(&f, std::fs::Permissions::from_mode(mode)).unwrap();
            match read_token_file(&f) {
                Ok(t) => {
                    assert!(!open, "mode {mode:o} was taken");
                    assert_eq!(t, "lab-tablet-0123");
                }
                Err(e) => {
                    assert!(open, "mode {mode:o}: {e}");
                    let e = e.to_string();
                    assert!(
                        e.starts_with(&format!("--token-file {}: mode {mode:04o} ", f.display())),
                        "{e}"
                    );
                    assert!(e.contains("chmod 600"), "{e}");
                }
            }
        }
        std::fs::write(&f, "short\n").unwrap();
        let e = read_token_file(&f).unwrap_err().to_string();
        assert!(e.contains("its first line is not a token"), "{e}");
        let e = read_token_file(&dir.path().join("none"))
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("--token-file ") && e.contains("none"), "{e}");
        let e = read_token_file(dir.path()).unwrap_err().to_string();
        assert!(e.contains("not a regular file"), "{e}");
    }

    #[test]
    fn the_token_is_taken_from_query_bearer_header_or_cookie_and_nothing_else() {
        let t = "s3cret-token";
        let none = Offered {
            cookie_name: "dex_token_8080",
            ..Offered::default()
        };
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
            cookie: Some("a=b; dex_token_8080=s3cret-token"),
            ..none
        };
        assert!(allowed(t, c));
        for other in ["token=s3cret-token", "dex_token_8081=s3cret-token"] {
            let other_cookie = Offered {
                cookie: Some(other),
                ..none
            };
            assert!(!allowed(t, other_cookie), "{other}");
        }
        assert_eq!(cookie_name(8080), "dex_token_8080");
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
}

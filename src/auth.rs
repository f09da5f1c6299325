//! Bearer tokens and the tenants they stand for. Each `auth_tokens` entry is
//! a plain token or `sha256:<64 hex digits>`, the SHA-256 digest of one; both
//! are kept as digests only. A request's token is hashed and compared with
//! every configured digest in constant time (`subtle`); the tenant it
//! authenticates is the digest's lower-case hex, so a plain token and its
//! `sha256:` form are the same tenant and the token itself is never stored.

use sha2::{Digest, Sha256};
use subtle::{Choice, ConstantTimeEq};

use crate::session::Tenant;

/// Prefix of an entry given as a digest.
pub const SHA256_PREFIX: &str = "sha256:";

/// A SHA-256 digest.
type Digest32 = [u8; 32];

/// The configured tokens, as digests.
#[derive(Debug, Clone, Default)]
pub struct Keyring {
    digests: Vec<Digest32>,
    /// Entries were configured (even unreadable ones): authentication is on.
    enabled: bool,
}

impl Keyring {
    /// Check every entry; the first malformed one is refused with a reason
    /// that names its position, never its text (it may be a secret).
    pub fn parse(entries: &[String]) -> Result<Keyring, String> {
        let digests = entries
            .iter()
            .enumerate()
            .map(|(i, e)| entry(e).map_err(|why| format!("auth_tokens entry {}: {why}", i + 1)))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Keyring {
            enabled: !digests.is_empty(),
            digests,
        })
    }

    /// Like [`Keyring::parse`], but a malformed entry (only possible when
    /// the configuration was built without [`crate::config::Config`]'s
    /// checks) matches no token instead of failing; authentication stays on
    /// whenever any entry was configured.
    pub fn lenient(entries: &[String]) -> Keyring {
        Keyring {
            digests: entries.iter().filter_map(|e| entry(e).ok()).collect(),
            enabled: !entries.is_empty(),
        }
    }

    /// Whether requests need a token.
    pub fn enabled(&self) -> bool {
        self.enabled
    }

    /// The tenant `token` authenticates, if it is one of the configured
    /// tokens. Every digest is compared, in constant time.
    pub fn identify(&self, token: &str) -> Option<Tenant> {
        let given = digest(token.as_bytes());
        let hit = self
            .digests
            .iter()
            .fold(Choice::from(0), |acc, d| acc | d.ct_eq(&given));
        bool::from(hit).then(|| Tenant(Some(hex(&given))))
    }
}

/// One entry: `sha256:<64 hex>` (either case) or a plain token.
fn entry(e: &str) -> Result<Digest32, String> {
    let Some(h) = e.strip_prefix(SHA256_PREFIX) else {
        return Ok(digest(e.as_bytes()));
    };
    let bytes = h.as_bytes();
    if bytes.len() != 64 {
        return Err(format!(
            "a {SHA256_PREFIX} entry needs 64 hexadecimal digits, not {}",
            h.chars().count()
        ));
    }
    let mut d = [0u8; 32];
    for (i, pair) in bytes.chunks_exact(2).enumerate() {
        match (nibble(pair[0]), nibble(pair[1])) {
            (Some(hi), Some(lo)) => d[i] = (hi << 4) | lo,
            _ => {
                return Err(format!(
                    "a {SHA256_PREFIX} entry must be hexadecimal digits only (0-9, a-f)"
                ))
            }
        }
    }
    Ok(d)
}

fn nibble(c: u8) -> Option<u8> {
    match c {
        b'0'..=b'9' => Some(c - b'0'),
        b'a'..=b'f' => Some(c - b'a' + 10),
        b'A'..=b'F' => Some(c - b'A' + 10),
        _ => None,
    }
}

/// SHA-256 of `b`.
pub fn digest(b: &[u8]) -> Digest32 {
    Sha256::digest(b).into()
}

/// Lower-case hex of a digest.
pub fn hex(d: &Digest32) -> String {
    d.iter().map(|b| format!("{b:02x}")).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn list(e: &[&str]) -> Vec<String> {
        e.iter().map(|s| s.to_string()).collect()
    }

    /// `printf %s abc | sha256sum` (FIPS 180-2 test vector).
    const ABC: &str = "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad";

    #[test]
    fn digest_is_sha256() {
        assert_eq!(hex(&digest(b"abc")), ABC);
    }

    #[test]
    fn a_plain_token_and_its_digest_are_the_same_tenant() {
        let plain = Keyring::parse(&list(&["abc"])).unwrap();
        let hashed = Keyring::parse(&list(&[&format!("sha256:{ABC}")])).unwrap();
        let upper = Keyring::parse(&list(&[&format!("sha256:{}", ABC.to_uppercase())])).unwrap();
        let want = Some(Tenant(Some(ABC.to_string())));
        assert_eq!(plain.identify("abc"), want);
        assert_eq!(hashed.identify("abc"), want);
        assert_eq!(upper.identify("abc"), want);
        for k in [&plain, &hashed, &upper] {
            assert!(k.enabled());
            assert_eq!(k.identify("abd"), None);
            assert_eq!(k.identify(""), None);
            // The digest itself is not a token.
            assert_eq!(k.identify(ABC), None);
            assert_eq!(k.identify(&format!("sha256:{ABC}")), None);
        }
    }

    #[test]
    fn each_token_is_its_own_tenant() {
        let k = Keyring::parse(&list(&["one", "two"])).unwrap();
        let a = k.identify("one").unwrap();
        let b = k.identify("two").unwrap();
        assert_ne!(a, b);
        assert_eq!(a.0.as_deref(), Some(hex(&digest(b"one")).as_str()));
    }

    #[test]
    fn malformed_digests_are_refused_without_echoing_them() {
        for bad in [
            "sha256:",
            "sha256:abc",
            &format!("sha256:{ABC}0"),
            &format!("sha256:{}g", &ABC[..63]),
            &format!("sha256: {}", &ABC[..63]),
            &format!("sha256:{}é", &ABC[..62]),
        ] {
            let e = Keyring::parse(&list(&["fine", bad])).unwrap_err();
            assert!(e.starts_with("auth_tokens entry 2: "), "{e}");
            assert!(!e.contains(&bad[7..]) || bad.len() == 7, "{e}");
            // Lenient: the bad entry matches nothing, authentication stays on.
            let k = Keyring::lenient(&list(&[bad]));
            assert!(k.enabled());
            assert_eq!(k.identify(bad), None);
            assert_eq!(k.identify(""), None);
        }
    }

    #[test]
    fn no_entries_is_no_authentication() {
        let k = Keyring::parse(&[]).unwrap();
        assert!(!k.enabled());
        assert_eq!(k.identify("anything"), None);
    }
}

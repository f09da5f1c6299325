//! Typed configuration: the embedded `config/default.toml`, then an optional
//! TOML file (`--config FILE`), then `DEFORMD_*` environment variables
//! (`DEFORMD_` + key in upper case, `__` between table and key).
//!
//! Every key is documented in `config/default.toml`; this module only parses
//! and checks them. A bad value is a [`ConfigError`] with a one-line reason.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

use serde::{Deserialize, Deserializer};
use thiserror::Error;

/// The defaults, embedded so the binary runs from any directory.
pub const DEFAULT_TOML: &str = include_str!("../config/default.toml");

/// Why the configuration was refused.
#[derive(Debug, Error)]
pub enum ConfigError {
    #[error("cannot read config file {path}: {reason}")]
    Read { path: PathBuf, reason: String },
    #[error("invalid configuration: {0}")]
    Invalid(String),
}

/// The whole configuration.
#[derive(Debug, Clone, Deserialize)]
pub struct Config {
    pub bind: String,
    pub data_dir: PathBuf,
    pub log: String,
    pub log_format: LogFormat,
    /// Plain tokens and `sha256:<hex>` digests (see [`crate::auth`]).
    #[serde(deserialize_with = "tokens")]
    pub auth_tokens: Vec<String>,
    /// `/metrics` needs a bearer token too.
    pub metrics_auth: bool,
    /// gzip answers for clients that send `Accept-Encoding: gzip`.
    pub compression: bool,
    pub limits: Limits,
    pub sessions: Sessions,
    pub cpu: Cpu,
    pub debug: Debug,
}

/// Log output format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LogFormat {
    Text,
    Json,
}

/// Request and mesh limits.
#[derive(Debug, Clone, Deserialize)]
pub struct Limits {
    pub max_body_bytes: usize,
    pub max_vertices: usize,
    pub max_iterations: usize,
    /// Largest template (welded vertices) an `lse` session may use.
    pub max_lse_vertices: usize,
    #[serde(deserialize_with = "duration")]
    pub request_timeout: Duration,
}

/// Session store limits.
#[derive(Debug, Clone, Deserialize)]
pub struct Sessions {
    pub max: usize,
    #[serde(deserialize_with = "duration")]
    pub ttl: Duration,
    /// Bytes of engine state (factorizations, operators, buffers) all
    /// sessions may hold together.
    pub memory_budget: u64,
    /// Changes (other than handle moves, which supersede each other) that
    /// may wait for one session.
    pub max_waiting: usize,
}

/// CPU pool sizing.
#[derive(Debug, Clone, Deserialize)]
pub struct Cpu {
    /// 0 means the number of cores; see [`Cpu::inflight`].
    pub max_inflight: usize,
    pub max_queue: usize,
    /// Longest expected wait for a CPU slot a request is admitted to.
    #[serde(deserialize_with = "duration")]
    pub max_wait: Duration,
    pub retry_after_s: u64,
}

/// Test-only switches.
#[derive(Debug, Clone, Deserialize)]
pub struct Debug {
    pub routes: bool,
}

impl Cpu {
    /// Effective number of concurrent CPU jobs.
    pub fn inflight(&self) -> usize {
        if self.max_inflight == 0 {
            std::thread::available_parallelism()
                .map(|n| n.get())
                .unwrap_or(1)
        } else {
            self.max_inflight
        }
    }
}

impl Default for Config {
    fn default() -> Self {
        Config::from_sources(None, HashMap::new()).expect("embedded default config is valid")
    }
}

impl Config {
    /// Load the defaults, then `file` (when given), then the process environment.
    pub fn load(file: Option<&Path>) -> Result<Config, ConfigError> {
        let text = match file {
            Some(p) => Some(std::fs::read_to_string(p).map_err(|e| ConfigError::Read {
                path: p.to_path_buf(),
                reason: e.to_string(),
            })?),
            None => None,
        };
        let env: HashMap<String, String> = std::env::vars()
            .filter(|(k, _)| k.starts_with("DEFORMD_"))
            .collect();
        Config::from_sources(text.as_deref(), env)
    }

    /// Build from the embedded defaults, an optional TOML text and an explicit
    /// environment map (keys like `DEFORMD_LIMITS__MAX_BODY_BYTES`).
    pub fn from_sources(
        file_toml: Option<&str>,
        env: HashMap<String, String>,
    ) -> Result<Config, ConfigError> {
        use config::{Environment, File, FileFormat};
        let mut b =
            config::Config::builder().add_source(File::from_str(DEFAULT_TOML, FileFormat::Toml));
        if let Some(t) = file_toml {
            b = b.add_source(File::from_str(t, FileFormat::Toml));
        }
        // `.separator("__")` also sets the prefix separator; set it back to "_".
        b = b.add_source(
            Environment::with_prefix("DEFORMD")
                .prefix_separator("_")
                .separator("__")
                .source(Some(env.into_iter().collect())),
        );
        let cfg: Config = b
            .build()
            .and_then(|c| c.try_deserialize())
            .map_err(|e| ConfigError::Invalid(one_line(&e.to_string())))?;
        cfg.check()?;
        Ok(cfg)
    }

    fn check(&self) -> Result<(), ConfigError> {
        let bad = |m: &str| Err(ConfigError::Invalid(m.to_string()));
        if self.bind.trim().is_empty() {
            return bad("bind must not be empty");
        }
        if self.limits.max_body_bytes == 0 {
            return bad("limits.max_body_bytes must be > 0");
        }
        if self.limits.max_vertices < 3 {
            return bad("limits.max_vertices must be >= 3");
        }
        if self.limits.max_iterations == 0 {
            return bad("limits.max_iterations must be >= 1");
        }
        if self.limits.request_timeout.is_zero() {
            return bad("limits.request_timeout must be > 0");
        }
        if self.sessions.ttl.is_zero() {
            return bad("sessions.ttl must be > 0");
        }
        if self.log.trim().is_empty() {
            return bad("log must not be empty");
        }
        crate::auth::Keyring::parse(&self.auth_tokens).map_err(ConfigError::Invalid)?;
        if self.metrics_auth && self.auth_tokens.is_empty() {
            return bad("metrics_auth needs auth_tokens: no token could open /metrics");
        }
        Ok(())
    }
}

fn one_line(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}

fn duration<'de, D: Deserializer<'de>>(d: D) -> Result<Duration, D::Error> {
    let s = String::deserialize(d)?;
    humantime::parse_duration(s.trim())
        .map_err(|e| serde::de::Error::custom(format!("bad duration {s:?}: {e}")))
}

/// A list of tokens, or one comma-separated string (from the environment).
fn tokens<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<String>, D::Error> {
    #[derive(Deserialize)]
    #[serde(untagged)]
    enum Raw {
        List(Vec<String>),
        One(String),
    }
    let list = match Raw::deserialize(d)? {
        Raw::List(l) => l,
        Raw::One(s) => s.split(',').map(str::to_string).collect(),
    };
    Ok(list
        .into_iter()
        .map(|t| t.trim().to_string())
        .filter(|t| !t.is_empty())
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn env(pairs: &[(&str, &str)]) -> HashMap<String, String> {
        pairs
            .iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect()
    }

    #[test]
    fn defaults_match_the_documented_values() {
        let c = Config::default();
        assert_eq!(c.bind, "127.0.0.1:8080");
        assert_eq!(c.data_dir, PathBuf::from("./data"));
        assert_eq!(c.log_format, LogFormat::Text);
        assert!(c.auth_tokens.is_empty());
        assert!(!c.metrics_auth);
        assert_eq!(c.sessions.ttl, Duration::from_secs(1800));
        assert!(c.cpu.inflight() >= 1);
        assert!(!c.debug.routes);
    }

    #[test]
    fn file_then_environment_override() {
        let file = "bind = \"0.0.0.0:9000\"\n[limits]\nmax_vertices = 5000\n";
        let c = Config::from_sources(
            Some(file),
            env(&[
                ("DEFORMD_LIMITS__MAX_BODY_BYTES", "1234"),
                ("DEFORMD_SESSIONS__TTL", "5s"),
                ("DEFORMD_AUTH_TOKENS", "a, b,,c"),
                ("DEFORMD_LOG_FORMAT", "json"),
            ]),
        )
        .unwrap();
        assert_eq!(c.bind, "0.0.0.0:9000");
        assert_eq!(c.limits.max_vertices, 5000);
        assert_eq!(c.limits.max_body_bytes, 1234);
        assert_eq!(c.sessions.ttl, Duration::from_secs(5));
        assert_eq!(c.auth_tokens, vec!["a", "b", "c"]);
        assert_eq!(c.log_format, LogFormat::Json);
        let c = Config::from_sources(None, env(&[("DEFORMD_BIND", "127.0.0.1:0")])).unwrap();
        assert_eq!(c.bind, "127.0.0.1:0");
    }

    #[test]
    fn bad_values_are_refused_with_one_line() {
        for (k, v) in [
            ("DEFORMD_LIMITS__MAX_BODY_BYTES", "lots"),
            ("DEFORMD_LOG_FORMAT", "xml"),
            ("DEFORMD_SESSIONS__TTL", "soon"),
            ("DEFORMD_LIMITS__MAX_ITERATIONS", "0"),
        ] {
            let e = Config::from_sources(None, env(&[(k, v)])).unwrap_err();
            assert!(!e.to_string().contains('\n'), "{e}");
        }
        assert!(Config::from_sources(Some("bind = ["), HashMap::new()).is_err());
    }

    /// `printf %s abc | sha256sum`.
    const ABC: &str = "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad";

    #[test]
    fn tokens_may_be_sha256_digests() {
        let hashed = format!("sha256:{ABC}");
        let c = Config::from_sources(
            None,
            env(&[("DEFORMD_AUTH_TOKENS", &format!("plain, {hashed}"))]),
        )
        .unwrap();
        assert_eq!(c.auth_tokens, vec!["plain".to_string(), hashed.clone()]);
        let file = format!(
            "auth_tokens = [\"plain\", \"sha256:{}\"]\n",
            ABC.to_uppercase()
        );
        let c = Config::from_sources(Some(&file), HashMap::new()).unwrap();
        let keys = crate::auth::Keyring::parse(&c.auth_tokens).unwrap();
        assert!(keys.identify("abc").is_some());
        assert!(keys.identify("plain").is_some());
        assert!(keys.identify("other").is_none());
    }

    #[test]
    fn malformed_sha256_entries_are_refused_at_load() {
        for bad in [
            "sha256:".to_string(),
            "sha256:abc".to_string(),
            format!("sha256:{ABC}00"),
            format!("sha256:{}x", &ABC[..63]),
        ] {
            let e = Config::from_sources(
                None,
                env(&[("DEFORMD_AUTH_TOKENS", &format!("fine,{bad}"))]),
            )
            .unwrap_err();
            let msg = e.to_string();
            assert!(matches!(e, ConfigError::Invalid(_)), "{msg}");
            assert!(msg.contains("auth_tokens entry 2"), "{msg}");
            assert!(msg.contains("sha256:"), "{msg}");
            assert!(!msg.contains('\n'), "{msg}");
        }
    }

    #[test]
    fn metrics_auth_needs_tokens() {
        let e = Config::from_sources(None, env(&[("DEFORMD_METRICS_AUTH", "true")])).unwrap_err();
        assert!(e.to_string().contains("metrics_auth"), "{e}");
        let c = Config::from_sources(
            None,
            env(&[
                ("DEFORMD_METRICS_AUTH", "true"),
                ("DEFORMD_AUTH_TOKENS", "t"),
            ]),
        )
        .unwrap();
        assert!(c.metrics_auth);
    }
}

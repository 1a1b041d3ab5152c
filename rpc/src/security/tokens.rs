//! Bearer tokens: the server's store of accepted tokens and the client's own token.
//!
//! The server never holds a token, only its SHA-256: a token file (TOML) lists
//!
//! ```toml
//! [[token]]
//! name = "cluster-workers"          # recorded as the actor in the event log
//! roles = ["worker"]                # worker, submitter, operator, reader, admin
//! sha256 = "9f86d081884c7d659a2feaa0c55ad015a3bf4f1b2b0b822cd15d6c15b0f00a08"
//! not_after = 2027-06-30T00:00:00Z  # optional expiry (a TOML date-time with offset)
//! ```
//!
//! Make one with `openssl rand -hex 32 > worker.token` and
//! `printf %s "$(cat worker.token)" | sha256sum` (surrounding whitespace of a token
//! file is ignored on both sides). A presented token is hashed and compared with every
//! entry in constant time ([`subtle`]). Clients read their token from a file
//! (`--token-file`, `FLAPFARM_TOKEN_FILE`) or the `FLAPFARM_TOKEN` variable — never from
//! a command-line argument, which `ps` would show to every user of the machine.

use std::collections::HashSet;
use std::path::Path;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use serde::Deserialize;
use sha2::{Digest, Sha256};
use subtle::ConstantTimeEq;

use super::roles::Role;
use crate::Error;

/// The environment variable a client reads its token from when no token file is given.
pub const TOKEN_ENV: &str = "FLAPFARM_TOKEN";

/// One accepted token.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TokenEntry {
    /// Its name (the actor in the event log).
    pub name: String,
    /// What it may do.
    pub roles: Vec<Role>,
    /// SHA-256 of the token.
    sha256: [u8; 32],
    /// It is refused from this instant on.
    pub not_after: Option<SystemTime>,
}

impl TokenEntry {
    /// Whether this token holds `role` (`admin` holds every role).
    pub fn has_role(&self, role: Role) -> bool {
        self.roles.iter().any(|r| *r == role || *r == Role::Admin)
    }

    /// The roles, comma separated, for messages.
    pub fn roles_text(&self) -> String {
        let names: Vec<&str> = self.roles.iter().map(|r| r.as_str()).collect();
        names.join(",")
    }
}

/// Why a presented token is refused (both UNAUTHENTICATED).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum TokenRejection {
    /// Not in the store (garbage, mistyped, or revoked).
    Unknown,
    /// In the store, but past its `not_after`.
    Expired {
        /// The token's name.
        name: String,
        /// When it expired, as written in the file.
        at: String,
    },
}

/// The tokens a server accepts.
#[derive(Debug, Clone, Default)]
pub struct TokenStore {
    entries: Vec<TokenEntry>,
    expiry_text: Vec<Option<String>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct TokenFile {
    #[serde(default)]
    token: Vec<TokenFileEntry>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct TokenFileEntry {
    name: String,
    roles: Vec<Role>,
    sha256: String,
    not_after: Option<toml::value::Datetime>,
}

/// The hex SHA-256 of a token, as written in a token file.
pub fn token_sha256_hex(token: &str) -> String {
    hex::encode(Sha256::digest(token.trim().as_bytes()))
}

impl TokenStore {
    /// An empty store (every token refused).
    pub fn new() -> TokenStore {
        TokenStore::default()
    }

    /// Add a token by its plain text (tests, embedding); `not_after` optional.
    pub fn insert(
        &mut self,
        name: &str,
        roles: &[Role],
        token: &str,
        not_after: Option<SystemTime>,
    ) {
        let mut sha256 = [0u8; 32];
        sha256.copy_from_slice(&Sha256::digest(token.trim().as_bytes()));
        self.entries.push(TokenEntry {
            name: name.to_string(),
            roles: roles.to_vec(),
            sha256,
            not_after,
        });
        self.expiry_text
            .push(not_after.map(|t| format!("{} s after 1970-01-01T00:00:00Z", unix_s(t))));
    }

    /// Read a token file (see the module docs).
    pub fn load(path: &Path) -> Result<TokenStore, Error> {
        let text = std::fs::read_to_string(path).map_err(|source| Error::Read {
            what: "the token file",
            path: path.to_path_buf(),
            source,
        })?;
        TokenStore::parse(&text).map_err(|e| match e {
            Error::Invalid { field, reason } => Error::Invalid {
                field: format!("{} ({field})", path.display()),
                reason,
            },
            other => other,
        })
    }

    /// Parse the text of a token file.
    pub fn parse(text: &str) -> Result<TokenStore, Error> {
        let file: TokenFile = toml::from_str(text)
            .map_err(|e| Error::invalid("token file", e.message().to_string()))?;
        let mut store = TokenStore::new();
        let mut names = HashSet::new();
        let mut hashes = HashSet::new();
        for (i, t) in file.token.into_iter().enumerate() {
            let field = |f: &str| format!("token[{i}].{f}");
            if t.name.trim().is_empty() {
                return Err(Error::invalid(field("name"), "must not be empty"));
            }
            if !names.insert(t.name.clone()) {
                return Err(Error::invalid(
                    field("name"),
                    format!("{:?} is listed twice", t.name),
                ));
            }
            if t.roles.is_empty() {
                return Err(Error::invalid(
                    field("roles"),
                    "lists no role (worker, submitter, operator, reader, admin)",
                ));
            }
            let raw = hex::decode(t.sha256.trim()).ok().filter(|b| b.len() == 32);
            let Some(raw) = raw else {
                return Err(Error::invalid(
                    field("sha256"),
                    "must be 64 hex digits (printf %s \"$TOKEN\" | sha256sum)",
                ));
            };
            if !hashes.insert(raw.clone()) {
                return Err(Error::invalid(
                    field("sha256"),
                    "the same token is listed twice",
                ));
            }
            let not_after = match &t.not_after {
                Some(dt) => Some(
                    datetime_to_system_time(dt)
                        .map_err(|reason| Error::invalid(field("not_after"), reason))?,
                ),
                None => None,
            };
            let mut sha256 = [0u8; 32];
            sha256.copy_from_slice(&raw);
            store.entries.push(TokenEntry {
                name: t.name,
                roles: t.roles,
                sha256,
                not_after,
            });
            store.expiry_text.push(t.not_after.map(|d| d.to_string()));
        }
        Ok(store)
    }

    /// Number of tokens.
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    /// Whether the store has no token.
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// The entry `token` belongs to, if it is known and not expired at `now`. Every
    /// entry is compared (in constant time each), whether or not one matched early.
    pub fn verify(&self, token: &str, now: SystemTime) -> Result<&TokenEntry, TokenRejection> {
        let digest = Sha256::digest(token.trim().as_bytes());
        let mut found = None;
        for (i, e) in self.entries.iter().enumerate() {
            let equal: bool = e.sha256.as_slice().ct_eq(digest.as_slice()).into();
            if equal && found.is_none() {
                found = Some(i);
            }
        }
        let i = found.ok_or(TokenRejection::Unknown)?;
        let e = &self.entries[i];
        match e.not_after {
            Some(t) if now >= t => Err(TokenRejection::Expired {
                name: e.name.clone(),
                at: self.expiry_text[i].clone().unwrap_or_default(),
            }),
            _ => Ok(e),
        }
    }
}

fn unix_s(t: SystemTime) -> u64 {
    t.duration_since(UNIX_EPOCH).map_or(0, |d| d.as_secs())
}

/// A TOML date-time with offset → an instant. Local date-times (no offset) are refused:
/// an expiry must not depend on the server's time zone.
fn datetime_to_system_time(dt: &toml::value::Datetime) -> Result<SystemTime, String> {
    use toml::value::Offset;
    let (Some(date), Some(time), Some(offset)) = (dt.date, dt.time, dt.offset) else {
        return Err(format!(
            "{dt} needs a date, a time and an offset, e.g. 2027-06-30T00:00:00Z"
        ));
    };
    let offset_min: i64 = match offset {
        Offset::Z => 0,
        Offset::Custom { minutes } => i64::from(minutes),
    };
    let bad = |e: &dyn std::fmt::Display| format!("{dt} is not a valid date-time: {e}");
    let month = time::Month::try_from(date.month).map_err(|e| bad(&e))?;
    let date = time::Date::from_calendar_date(i32::from(date.year), month, date.day)
        .map_err(|e| bad(&e))?;
    let time = time::Time::from_hms_nano(
        time.hour,
        time.minute,
        time.second.unwrap_or(0),
        time.nanosecond.unwrap_or(0),
    )
    .map_err(|e| bad(&e))?;
    let offset =
        time::UtcOffset::from_whole_seconds(i32::try_from(offset_min * 60).map_err(|e| bad(&e))?)
            .map_err(|e| bad(&e))?;
    let at = time::PrimitiveDateTime::new(date, time).assume_offset(offset);
    let nanos =
        u64::try_from(at.unix_timestamp_nanos()).map_err(|_| format!("{dt} is before 1970"))?;
    Ok(UNIX_EPOCH + Duration::from_nanos(nanos))
}

/// The client's token: the trimmed contents of `file` if given, else `$FLAPFARM_TOKEN`
/// if set and not empty, else none.
pub fn client_token(file: Option<&Path>) -> Result<Option<String>, Error> {
    let token = match file {
        Some(path) => {
            let text = std::fs::read_to_string(path).map_err(|source| Error::Read {
                what: "the token file",
                path: path.to_path_buf(),
                source,
            })?;
            let t = text.trim().to_string();
            if t.is_empty() {
                return Err(Error::invalid(
                    format!("token file {}", path.display()),
                    "is empty",
                ));
            }
            Some(t)
        }
        None => std::env::var(TOKEN_ENV)
            .ok()
            .map(|t| t.trim().to_string())
            .filter(|t| !t.is_empty()),
    };
    if let Some(t) = &token
        && !t.bytes().all(|b| b.is_ascii_graphic())
    {
        return Err(Error::invalid(
            "token",
            "must be printable ASCII without spaces",
        ));
    }
    Ok(token)
}

#[cfg(test)]
mod tests {
    use super::*;

    const ABC_SHA: &str = "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad";

    #[test]
    fn hash_is_sha256_of_the_trimmed_token() {
        // SHA-256("abc") from FIPS 180-2, appendix B.1.
        assert_eq!(token_sha256_hex("abc\n"), ABC_SHA);
    }

    #[test]
    fn parse_verify_and_expire() {
        let text = format!(
            "[[token]]\nname = \"w\"\nroles = [\"worker\"]\nsha256 = \"{ABC_SHA}\"\n\
             not_after = 2001-09-09T01:46:40Z\n"
        );
        let store = TokenStore::parse(&text).expect("parses");
        let before = UNIX_EPOCH + Duration::from_secs(999_999_999);
        let after = UNIX_EPOCH + Duration::from_secs(1_000_000_000);
        let e = store.verify("abc", before).expect("valid before expiry");
        assert_eq!(e.name, "w");
        assert!(e.has_role(Role::Worker));
        assert!(!e.has_role(Role::Reader));
        assert!(matches!(
            store.verify("abc", after),
            Err(TokenRejection::Expired { .. })
        ));
        assert_eq!(store.verify("abd", before), Err(TokenRejection::Unknown));
    }

    #[test]
    fn offsets_shift_the_expiry() {
        let dt: toml::value::Datetime = "2001-09-09T03:46:40+02:00".parse().unwrap();
        assert_eq!(unix_s(datetime_to_system_time(&dt).unwrap()), 1_000_000_000);
        let local: toml::value::Datetime = "2001-09-09T03:46:40".parse().unwrap();
        assert!(datetime_to_system_time(&local).is_err());
    }

    #[test]
    fn bad_files_name_the_field() {
        for (text, needle) in [
            (
                "[[token]]\nname = \"a\"\nroles = []\nsha256 = \"00\"\n",
                "roles",
            ),
            (
                "[[token]]\nname = \"a\"\nroles = [\"worker\"]\nsha256 = \"zz\"\n",
                "sha256",
            ),
            (
                "[[token]]\nname = \"a\"\nroles = [\"boss\"]\nsha256 = \"00\"\n",
                "boss",
            ),
            ("[[token]]\nname = \"a\"\nrole = \"worker\"\n", "role"),
        ] {
            let e = TokenStore::parse(text).unwrap_err().to_string();
            assert!(e.contains(needle), "{e:?} should name {needle}");
        }
        let dup = format!(
            "[[token]]\nname = \"a\"\nroles = [\"worker\"]\nsha256 = \"{ABC_SHA}\"\n\
             [[token]]\nname = \"b\"\nroles = [\"reader\"]\nsha256 = \"{ABC_SHA}\"\n"
        );
        assert!(
            TokenStore::parse(&dup)
                .unwrap_err()
                .to_string()
                .contains("twice")
        );
    }
}

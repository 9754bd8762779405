//! Bearer tokens of the REST API and live stream (DESIGN.md §4): a token has an id, a user
//! name, a set of sites and scopes (`read`, `export`, `operate`, `admin`); only its
//! SHA-256 is stored. Tokens read `st_{id}_{secret}` with a 256-bit random secret, so a
//! plain hash is enough (nothing to brute-force) and the id finds the row.
//!
//! The running server keeps the tokens in memory and reloads them from the store every
//! `reload_every` (a token made or revoked by `site-server token` takes effect within
//! that), and at once, at most once a second, when an unknown id is presented.

use std::collections::HashMap;
use std::sync::{Arc, RwLock};
use std::time::{Duration, Instant};

use base64::Engine as _;
use serde::{Deserialize, Serialize};
use sitetrack_proto::Id;

use crate::store::{Store, StoreError};

/// What a token may do.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Scope {
    /// Live tracks, robots, history, alerts, the stream, metrics.
    Read,
    /// CSV exports.
    Export,
    /// Acknowledge and mute alerts.
    Operate,
    /// Plan, zones, tokens, demo controls; implies every other scope.
    Admin,
}

impl Scope {
    /// Every scope.
    pub const ALL: [Scope; 4] = [Scope::Read, Scope::Export, Scope::Operate, Scope::Admin];

    /// The scope's name.
    pub fn as_str(self) -> &'static str {
        match self {
            Scope::Read => "read",
            Scope::Export => "export",
            Scope::Operate => "operate",
            Scope::Admin => "admin",
        }
    }

    /// The scope of a name.
    pub fn parse(s: &str) -> Option<Scope> {
        Scope::ALL.into_iter().find(|c| c.as_str() == s)
    }
}

/// A stored token (its secret is not stored, only the hash of the whole token).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TokenRecord {
    /// Public id: 16 hex digits, the part of the token between `st_` and `_`.
    pub id: String,
    /// Who holds it; stored actions record this name.
    pub user: String,
    /// Sites it may see; `*` is every site.
    pub sites: Vec<String>,
    /// What it may do.
    pub scopes: Vec<Scope>,
    /// SHA-256 of the whole token, hex.
    pub sha256: String,
    /// When it was made, ns since the epoch.
    pub created_ns: i64,
    /// Revoked tokens are kept (for the audit) and refused.
    pub revoked: bool,
}

impl TokenRecord {
    /// Whether it may do `need` on `site`.
    pub fn allows(&self, site: &Id, need: Scope) -> bool {
        let site_ok = self.sites.iter().any(|s| s == "*" || s == site.as_str());
        let scope_ok = self.scopes.iter().any(|&s| s == need || s == Scope::Admin);
        !self.revoked && site_ok && scope_ok
    }
}

/// Lower-case hex of `bytes`.
pub(crate) fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

fn sha256_hex(text: &str) -> String {
    hex(ring::digest::digest(&ring::digest::SHA256, text.as_bytes()).as_ref())
}

/// The id of a token string, if it has the shape of one.
fn token_id(token: &str) -> Option<&str> {
    let rest = token.strip_prefix("st_")?;
    let (id, secret) = rest.split_once('_')?;
    (id.len() == 16 && id.bytes().all(|b| b.is_ascii_hexdigit()) && !secret.is_empty()).then_some(id)
}

/// Makes a token for `user` on `sites` with `scopes`, stores its hash, and returns the
/// token (shown once) with its record.
pub fn create_token(
    store: &dyn Store,
    user: &str,
    sites: &[String],
    scopes: &[Scope],
    now_ns: i64,
) -> Result<(String, TokenRecord), TokenError> {
    if user.is_empty() || user.len() > 128 || user.chars().any(char::is_control) {
        return Err(TokenError::Invalid("user must be 1-128 printable characters".into()));
    }
    if scopes.is_empty() {
        return Err(TokenError::Invalid("give at least one --scope (read, export, operate, admin)".into()));
    }
    if sites.is_empty() || sites.iter().any(|s| s != "*" && Id::parse(s).is_none()) {
        return Err(TokenError::Invalid("sites must be site ids or *".into()));
    }
    let rng = ring::rand::SystemRandom::new();
    let mut bytes = [0u8; 40];
    ring::rand::SecureRandom::fill(&rng, &mut bytes).map_err(|_| TokenError::Invalid("no system randomness".into()))?;
    let id = hex(&bytes[..8]);
    let secret = base64::engine::general_purpose::URL_SAFE_NO_PAD.encode(&bytes[8..]);
    let token = format!("st_{id}_{secret}");
    let mut scopes = scopes.to_vec();
    scopes.sort();
    scopes.dedup();
    let record = TokenRecord {
        id,
        user: user.to_string(),
        sites: sites.to_vec(),
        scopes,
        sha256: sha256_hex(&token),
        created_ns: now_ns,
        revoked: false,
    };
    store.put_token(&record)?;
    Ok((token, record))
}

/// A token could not be made.
#[derive(Debug, thiserror::Error)]
pub enum TokenError {
    /// A bad user, site or scope.
    #[error("{0}")]
    Invalid(String),
    /// The store failed.
    #[error(transparent)]
    Store(#[from] StoreError),
}

/// Who a request comes from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Principal {
    /// The token's user; `local` when tokens are off (loopback only).
    pub user: String,
    /// The token's id.
    pub token_id: Option<String>,
    /// The sites it may see (`*`: every site).
    pub sites: Vec<String>,
}

impl Principal {
    /// Whether it may see `site`'s data.
    pub fn may_see(&self, site: &str) -> bool {
        self.sites.iter().any(|s| s == "*" || s == site)
    }
}

/// Why a request is refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Refusal {
    /// 401: no token, or not a valid one.
    Unauthenticated,
    /// 403: a valid token without the scope or the site.
    Forbidden,
}

struct Cache {
    tokens: HashMap<String, TokenRecord>,
    loaded: Option<Instant>,
    last_miss_reload: Option<Instant>,
}

/// The tokens of a running server.
pub struct Auth {
    site: Id,
    required: bool,
    store: Arc<dyn Store>,
    reload_every: Duration,
    cache: RwLock<Cache>,
}

impl std::fmt::Debug for Auth {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Auth").field("site", &self.site).field("required", &self.required).finish_non_exhaustive()
    }
}

impl Auth {
    /// Tokens of `store` for `site`; `required` false lets every request through as
    /// `local` (allowed on a loopback bind only).
    pub fn new(site: Id, required: bool, store: Arc<dyn Store>, reload_every: Duration) -> Self {
        Self {
            site,
            required,
            store,
            reload_every,
            cache: RwLock::new(Cache { tokens: HashMap::new(), loaded: None, last_miss_reload: None }),
        }
    }

    /// Whether tokens are checked.
    pub fn required(&self) -> bool {
        self.required
    }

    fn reload(&self) {
        match self.store.tokens() {
            Ok(list) => {
                let mut c = self.cache.write().unwrap_or_else(|p| p.into_inner());
                c.tokens = list.into_iter().map(|t| (t.id.clone(), t)).collect();
                c.loaded = Some(Instant::now());
            }
            Err(e) => tracing::warn!("tokens: {e}; keeping the ones loaded"),
        }
    }

    /// Checks an `Authorization` header value for `need`. Blocking (it may read the
    /// store): call from a blocking context.
    pub fn check(&self, authorization: Option<&str>, need: Scope) -> Result<Principal, Refusal> {
        if !self.required {
            return Ok(Principal { user: "local".into(), token_id: None, sites: vec!["*".into()] });
        }
        let token = authorization
            .and_then(|h| h.strip_prefix("Bearer ").or_else(|| h.strip_prefix("bearer ")))
            .map(str::trim)
            .ok_or(Refusal::Unauthenticated)?;
        let id = token_id(token).ok_or(Refusal::Unauthenticated)?;
        let (stale, missing, may_retry) = {
            let c = self.cache.read().unwrap_or_else(|p| p.into_inner());
            let stale = c.loaded.is_none_or(|t| t.elapsed() >= self.reload_every);
            let may_retry = c.last_miss_reload.is_none_or(|t| t.elapsed() >= Duration::from_secs(1));
            (stale, !c.tokens.contains_key(id), may_retry)
        };
        if stale || (missing && may_retry) {
            if missing && !stale {
                self.cache.write().unwrap_or_else(|p| p.into_inner()).last_miss_reload = Some(Instant::now());
            }
            self.reload();
        }
        let c = self.cache.read().unwrap_or_else(|p| p.into_inner());
        let record = c.tokens.get(id).ok_or(Refusal::Unauthenticated)?;
        if record.revoked || record.sha256 != sha256_hex(token) {
            return Err(Refusal::Unauthenticated);
        }
        if !record.allows(&self.site, need) {
            return Err(Refusal::Forbidden);
        }
        Ok(Principal { user: record.user.clone(), token_id: Some(record.id.clone()), sites: record.sites.clone() })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::store::SqliteStore;

    #[test]
    fn tokens_are_checked_by_hash_scope_site_and_revocation() {
        let dir = tempfile::tempdir().unwrap();
        let store: Arc<dyn Store> = Arc::new(SqliteStore::open(dir.path()).unwrap());
        let site = Id::parse("site-a").unwrap();
        let (read, rec) = create_token(store.as_ref(), "ana", &["site-a".into()], &[Scope::Read], 1).unwrap();
        let (admin, _) = create_token(store.as_ref(), "root", &["*".into()], &[Scope::Admin], 2).unwrap();
        let (other_site, _) = create_token(store.as_ref(), "bo", &["site-b".into()], &[Scope::Read], 3).unwrap();
        assert!(!store.tokens().unwrap().iter().any(|t| read.contains(&t.sha256)), "only the hash is stored");
        let auth = Auth::new(site, true, store.clone(), Duration::from_secs(60));
        let bearer = |t: &str| format!("Bearer {t}");
        assert_eq!(auth.check(Some(&bearer(&read)), Scope::Read).unwrap().user, "ana");
        assert_eq!(auth.check(Some(&bearer(&read)), Scope::Admin), Err(Refusal::Forbidden));
        assert_eq!(auth.check(Some(&bearer(&admin)), Scope::Export).unwrap().user, "root");
        assert_eq!(auth.check(Some(&bearer(&other_site)), Scope::Read), Err(Refusal::Forbidden));
        assert_eq!(auth.check(None, Scope::Read), Err(Refusal::Unauthenticated));
        let forged = format!("st_{}_AAAA", rec.id);
        assert_eq!(auth.check(Some(&bearer(&forged)), Scope::Read), Err(Refusal::Unauthenticated));
        assert_eq!(auth.check(Some("Basic abc"), Scope::Read), Err(Refusal::Unauthenticated));
        // A token made after the cache was loaded is found at once (an unknown id reloads).
        let (late, _) = create_token(store.as_ref(), "cy", &["site-a".into()], &[Scope::Read], 4).unwrap();
        assert!(auth.check(Some(&bearer(&late)), Scope::Read).is_ok());
        // Revocation shows at the next reload.
        assert!(store.revoke_token(&rec.id).unwrap());
        let fresh = Auth::new(Id::parse("site-a").unwrap(), true, store.clone(), Duration::ZERO);
        assert_eq!(fresh.check(Some(&bearer(&read)), Scope::Read), Err(Refusal::Unauthenticated));
        assert!(create_token(store.as_ref(), "", &["*".into()], &[Scope::Read], 5).is_err());
        assert!(create_token(store.as_ref(), "x", &["Site A".into()], &[Scope::Read], 5).is_err());
        assert!(create_token(store.as_ref(), "x", &["*".into()], &[], 5).is_err());
    }
}

//! Who is asking, and what they may see. With authentication on, every
//! request is a tenant (the SHA-256 hex of its bearer token, see
//! [`crate::auth`]) and sees only what it created, plus the built-in
//! templates; anything else answers as if it did not exist. With
//! authentication off there is no tenant: everything is visible, and what
//! is created is owned by nobody.

/// The tenant of a request: `None` when authentication is off.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Tenant(pub Option<String>);

impl Tenant {
    /// No tenant (authentication off): sees everything.
    pub const NOBODY: Tenant = Tenant(None);

    /// Whether this tenant sees something owned by `owner`. Without a
    /// tenant, everything; with one, only what it owns — not even what is
    /// owned by nobody (created while authentication was off).
    pub fn sees(&self, owner: Option<&str>) -> bool {
        match &self.0 {
            None => true,
            Some(me) => owner == Some(me.as_str()),
        }
    }

    /// The owner of what this tenant creates.
    pub fn owner(&self) -> Option<String> {
        self.0.clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_tenant_sees_only_its_own() {
        let a = Tenant(Some("aa".into()));
        let b = Tenant(Some("bb".into()));
        assert!(a.sees(Some("aa")));
        assert!(!a.sees(Some("bb")));
        assert!(!b.sees(Some("aa")));
        assert!(!a.sees(None));
        assert!(!a.sees(Some("")));
        assert!(Tenant::NOBODY.sees(None));
        assert!(Tenant::NOBODY.sees(Some("aa")));
        assert_eq!(a.owner().as_deref(), Some("aa"));
        assert_eq!(Tenant::NOBODY.owner(), None);
    }
}

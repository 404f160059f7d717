//! User/password credentials (`--auth password`): a `user:password` line per process and the
//! router's dictionary of them. Zenoh checks the password by a challenge, but the traffic
//! after it is not encrypted.

use crate::NetError;
use rand::Rng;
use rand::distr::Alphanumeric;
use std::path::Path;

/// One process's user name and password.
#[derive(Clone, PartialEq, Eq)]
pub struct Credential {
    pub user: String,
    pub password: String,
}

// The password stays out of logs and error messages.
impl std::fmt::Debug for Credential {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Credential({})", self.user)
    }
}

impl Credential {
    pub(super) fn generate(user: String) -> Self {
        let password = rand::rng()
            .sample_iter(&Alphanumeric)
            .take(32)
            .map(char::from)
            .collect();
        Self { user, password }
    }

    pub(super) fn line(&self) -> String {
        format!("{}:{}\n", self.user, self.password)
    }

    /// Reads a `.cred` file: one `user:password` line.
    pub fn read(path: &Path) -> Result<Self, NetError> {
        let bad = |reason: &str| NetError::Credentials {
            path: path.to_path_buf(),
            reason: reason.to_string(),
        };
        let text = std::fs::read_to_string(path).map_err(|e| bad(&e.to_string()))?;
        let (user, password) = text
            .trim()
            .split_once(':')
            .ok_or_else(|| bad("expected one line `user:password`"))?;
        if user.is_empty() || password.is_empty() || password.contains(['\n', ':']) {
            return Err(bad("expected one line `user:password`"));
        }
        Ok(Self {
            user: user.to_string(),
            password: password.to_string(),
        })
    }
}

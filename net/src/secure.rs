//! Authenticated and authorised runs (`--secure`, `--credentials`): Zenoh's user/password
//! authentication on every link to the router, and Zenoh's access control on the router, so
//! that each process can do only its role.
//!
//! A run's credentials are one directory ([`write_credentials`], mode 0700): the router's
//! dictionary `dictionary.txt` and one `<user>.cred` per process, each a single
//! `user:password` line of mode 0600. The users are [`SIM_SERVER`] and [`agent_user`]`(K)` for
//! every slot K. A client without a valid pair cannot open a session with the router
//! (Zenoh's handshake fails), so it cannot publish or query anything.
//!
//! The access control ([`access_control`]) denies by default. Into the router (ingress) it
//! lets:
//! - the sim-server publish observations and control, subscribe to plans and follow the
//!   agents' liveliness;
//! - agent K subscribe to its own observations and to control, serve and reply on its own eval
//!   keys only (`mate/*/agent/K/eval/*`, `mate/*/eval/*/*/K/*`), ask every agent as K only
//!   (`mate/*/agent/*/eval/K`, `mate/*/eval/*/*/*/K`), publish its own plan and hold its own
//!   liveliness token.
//!
//! Out of the router (egress) everything under `mate/**` flows to an authenticated client; what
//! reaches it is already limited by what it was allowed to declare. Because only agent K may
//! ask, reply and plan as K, a receiver takes the asker's identity from a query's key and the
//! peer's from a reply's or a plan's (`mate_wire::keys::asker_of`, `agent_id_of`), and drops a
//! payload that claims another. Zenoh logs each denial at trace level
//! (`RUST_LOG=zenoh::net::routing::interceptor::access_control=trace`).
//!
//! User/password and not TLS: it authenticates every process without a certificate authority
//! or another dependency, and Zenoh's access control keys on user names as well as on
//! certificate names. It does not encrypt: on a network others can read, add TLS through
//! `--cfg` (Zenoh's `transport/link/tls/*`).

use crate::NetError;
use rand::Rng;
use rand::distr::Alphanumeric;
use serde_json::{Value, json};
use std::io::Write;
use std::path::{Path, PathBuf};

/// The sim-server's user name.
pub const SIM_SERVER: &str = "sim-server";

/// The router's dictionary in a credentials directory.
pub const DICTIONARY: &str = "dictionary.txt";

/// Agent K's user name.
pub fn agent_user(slot: u32) -> String {
    format!("agent-{slot}")
}

/// The file holding `user`'s credential in the directory `dir`.
pub fn credential_file(dir: &Path, user: &str) -> PathBuf {
    dir.join(format!("{user}.cred"))
}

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
    fn generate(user: String) -> Self {
        let password = rand::rng()
            .sample_iter(&Alphanumeric)
            .take(32)
            .map(char::from)
            .collect();
        Self { user, password }
    }

    fn line(&self) -> String {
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

/// Writes fresh credentials for the sim-server and agents `0..agents` into `dir` (created,
/// mode 0700; an existing dictionary is replaced), and returns the directory.
pub fn write_credentials(dir: &Path, agents: u32) -> Result<PathBuf, NetError> {
    let io = |path: &Path, e: std::io::Error| NetError::Credentials {
        path: path.to_path_buf(),
        reason: e.to_string(),
    };
    private_dir(dir).map_err(|e| io(dir, e))?;
    let users = std::iter::once(SIM_SERVER.to_string()).chain((0..agents).map(agent_user));
    let creds: Vec<Credential> = users.map(Credential::generate).collect();
    let dictionary: String = creds.iter().map(Credential::line).collect();
    let path = dir.join(DICTIONARY);
    private_file(&path, &dictionary).map_err(|e| io(&path, e))?;
    for c in &creds {
        let path = credential_file(dir, &c.user);
        private_file(&path, &c.line()).map_err(|e| io(&path, e))?;
    }
    Ok(dir.to_path_buf())
}

/// The agent slots with a credential in `dir`'s dictionary, in order.
pub fn agent_slots(dir: &Path) -> Result<Vec<u32>, NetError> {
    let path = dir.join(DICTIONARY);
    let text = std::fs::read_to_string(&path).map_err(|e| NetError::Credentials {
        path: path.clone(),
        reason: e.to_string(),
    })?;
    let mut slots: Vec<u32> = text
        .lines()
        .filter_map(|l| l.split_once(':'))
        .filter_map(|(user, _)| user.strip_prefix("agent-")?.parse().ok())
        .collect();
    slots.sort_unstable();
    Ok(slots)
}

#[cfg(unix)]
fn private_dir(dir: &Path) -> std::io::Result<()> {
    use std::os::unix::fs::{DirBuilderExt, PermissionsExt};
    std::fs::DirBuilder::new()
        .recursive(true)
        .mode(0o700)
        .create(dir)?;
    std::fs::set_permissions(dir, std::fs::Permissions::from_mode(0o700))
}

#[cfg(not(unix))]
fn private_dir(dir: &Path) -> std::io::Result<()> {
    std::fs::create_dir_all(dir)
}

/// Writes `text` to `path`, readable by its owner only from the moment it exists.
fn private_file(path: &Path, text: &str) -> std::io::Result<()> {
    let mut options = std::fs::OpenOptions::new();
    options.write(true).create(true).truncate(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::{OpenOptionsExt, PermissionsExt};
        options.mode(0o600);
        let mut f = options.open(path)?;
        // `mode` applies only to a new file; an old one keeps its bits unless set.
        f.set_permissions(std::fs::Permissions::from_mode(0o600))?;
        f.write_all(text.as_bytes())
    }
    #[cfg(not(unix))]
    {
        options.open(path)?.write_all(text.as_bytes())
    }
}

const ALL_MESSAGES: [&str; 9] = [
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "reply",
    "declare_queryable",
    "liveliness_token",
    "liveliness_query",
    "declare_liveliness_subscriber",
];

fn ingress(id: String, messages: &[&str], key_exprs: &[String]) -> Value {
    json!({
        "id": id,
        "messages": messages,
        "flows": ["ingress"],
        "permission": "allow",
        "key_exprs": key_exprs,
    })
}

/// The router's access control for the sim-server and agents `slots` (module docs).
pub fn access_control(slots: &[u32]) -> Value {
    let s = |k: &str| k.to_string();
    let mut rules = vec![
        json!({
            "id": "egress",
            "messages": ALL_MESSAGES,
            "flows": ["egress"],
            "permission": "allow",
            "key_exprs": ["mate/**"],
        }),
        ingress(
            s("sim-publish"),
            &["put"],
            &[s("mate/*/agent/*/obs"), s("mate/*/control")],
        ),
        ingress(
            s("sim-subscribe"),
            &["declare_subscriber"],
            &[s("mate/*/agent/*/plan")],
        ),
        ingress(
            s("sim-liveliness"),
            &["declare_liveliness_subscriber", "liveliness_query"],
            &[s("mate/*/alive/*")],
        ),
    ];
    let mut subjects = vec![json!({ "id": "all", "usernames": all_users(slots) })];
    subjects.push(json!({ "id": SIM_SERVER, "usernames": [SIM_SERVER] }));
    let mut policies = vec![
        json!({ "rules": ["egress"], "subjects": ["all"] }),
        json!({
            "rules": ["sim-publish", "sim-subscribe", "sim-liveliness"],
            "subjects": [SIM_SERVER],
        }),
    ];
    for &k in slots {
        let user = agent_user(k);
        let own_eval = [
            format!("mate/*/agent/{k}/eval/*"),
            format!("mate/*/eval/*/*/{k}/*"),
        ];
        let own_rules = [
            ingress(
                format!("{user}-subscribe"),
                &["declare_subscriber"],
                &[format!("mate/*/agent/{k}/obs"), s("mate/*/control")],
            ),
            ingress(
                format!("{user}-serve"),
                &["declare_queryable", "reply"],
                &own_eval,
            ),
            ingress(
                format!("{user}-ask"),
                &["query"],
                &[
                    format!("mate/*/agent/*/eval/{k}"),
                    format!("mate/*/eval/*/*/*/{k}"),
                ],
            ),
            ingress(
                format!("{user}-plan"),
                &["put"],
                &[format!("mate/*/agent/{k}/plan")],
            ),
            ingress(
                format!("{user}-alive"),
                &["liveliness_token"],
                &[format!("mate/*/alive/{k}")],
            ),
        ];
        policies.push(json!({
            "rules": own_rules.iter().map(|r| r["id"].clone()).collect::<Vec<_>>(),
            "subjects": [user.clone()],
        }));
        subjects.push(json!({ "id": user.clone(), "usernames": [user] }));
        rules.extend(own_rules);
    }
    json!({
        "enabled": true,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    })
}

fn all_users(slots: &[u32]) -> Vec<String> {
    std::iter::once(SIM_SERVER.to_string())
        .chain(slots.iter().map(|&k| agent_user(k)))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn credentials_are_private_and_read_back() {
        let dir = std::env::temp_dir().join(format!("mate-creds-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        write_credentials(&dir, 3).unwrap();
        assert_eq!(agent_slots(&dir).unwrap(), vec![0, 1, 2]);
        let c = Credential::read(&credential_file(&dir, &agent_user(2))).unwrap();
        assert_eq!(c.user, "agent-2");
        assert_eq!(c.password.len(), 32);
        let dictionary = std::fs::read_to_string(dir.join(DICTIONARY)).unwrap();
        assert!(dictionary.contains(&format!("agent-2:{}\n", c.password)));
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            let mode = |p: &Path| std::fs::metadata(p).unwrap().permissions().mode() & 0o777;
            assert_eq!(mode(&dir), 0o700);
            assert_eq!(mode(&dir.join(DICTIONARY)), 0o600);
            assert_eq!(mode(&credential_file(&dir, SIM_SERVER)), 0o600);
        }
        assert!(!format!("{c:?}").contains(&c.password));
        std::fs::write(dir.join("bad.cred"), "no-colon").unwrap();
        assert!(Credential::read(&dir.join("bad.cred")).is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn the_access_control_is_a_valid_zenoh_config() {
        let mut c = zenoh::Config::default();
        c.insert_json5("access_control", &access_control(&[0, 1]).to_string())
            .unwrap();
    }
}

//! Authenticated, authorised and encrypted runs (`--secure`, `--credentials`): every link to
//! the router is TLS with certificates on both sides (mutual TLS), and the router's access
//! control lets each process do only its role, keyed on the common name of its certificate.
//!
//! A run's credentials are one directory ([`write_credentials`], mode 0700): the run's
//! authority `ca.pem` and, per process, `<user>.pem` and its private key `<user>.key` (mode
//! 0600) ([`tls`]). The users are [`SIM_SERVER`], [`agent_user`]`(K)` for every slot K and
//! the router, whose certificate also names the hosts its clients reach it at. The
//! authority's key signs them and is not kept: a new run, or more agents, get a new directory.
//! A client whose certificate another authority signed, or that has expired, cannot open a
//! link (the TLS handshake fails), so it cannot publish or query anything; nor can a client
//! without one. A client checks that the router's certificate names the host it connected to.
//!
//! [`Auth::Password`] keeps Zenoh's user/password authentication instead (`password`): one
//! `<user>.cred` line `user:password` per process and the router's `dictionary.txt`. It
//! authenticates every process but does not encrypt: anyone on the path reads every pose,
//! query and reply.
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

mod password;
pub mod tls;

pub use password::Credential;

use crate::NetError;
use serde_json::{Value, json};
use std::io::Write;
use std::path::{Path, PathBuf};

/// How the processes of a secure run prove who they are.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Auth {
    /// Mutual TLS: encrypted links, certificates on both sides.
    #[default]
    Tls,
    /// Zenoh's user/password: authenticated, not encrypted.
    Password,
}

impl std::str::FromStr for Auth {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "tls" => Ok(Self::Tls),
            "password" => Ok(Self::Password),
            _ => Err(format!("`{s}`: expected tls or password")),
        }
    }
}

impl std::fmt::Display for Auth {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Tls => "tls",
            Self::Password => "password",
        })
    }
}

/// How long a run's certificates are valid, days.
pub const VALID_DAYS: u32 = 30;

/// The sim-server's user name.
pub const SIM_SERVER: &str = "sim-server";

/// The router's dictionary in a credentials directory.
pub const DICTIONARY: &str = "dictionary.txt";

/// Agent K's user name.
pub fn agent_user(slot: u32) -> String {
    format!("agent-{slot}")
}

/// The kind of credentials in `dir`: TLS where it holds an authority.
pub fn auth_of(dir: &Path) -> Auth {
    if dir.join(tls::CA).exists() {
        Auth::Tls
    } else {
        Auth::Password
    }
}

/// The file holding `user`'s credential in the directory `dir`: its certificate (its key
/// beside it, `.key`) or its password line.
pub fn credential_file(dir: &Path, user: &str) -> PathBuf {
    match auth_of(dir) {
        Auth::Tls => dir.join(format!("{user}.pem")),
        Auth::Password => dir.join(format!("{user}.cred")),
    }
}

/// Writes fresh credentials of kind `auth` for the sim-server and agents `0..agents` into
/// `dir` (created, mode 0700; older ones of either kind are removed), and returns the
/// directory. A TLS router's certificate names `router_hosts` besides this host's loopback
/// names.
pub fn write_credentials(
    dir: &Path,
    agents: u32,
    auth: Auth,
    router_hosts: &[String],
) -> Result<PathBuf, NetError> {
    let io = |path: &Path, e: std::io::Error| NetError::Credentials {
        path: path.to_path_buf(),
        reason: e.to_string(),
    };
    private_dir(dir).map_err(|e| io(dir, e))?;
    remove_credentials(dir).map_err(|e| io(dir, e))?;
    match auth {
        Auth::Password => {
            let users = std::iter::once(SIM_SERVER.to_string()).chain((0..agents).map(agent_user));
            let creds: Vec<Credential> = users.map(Credential::generate).collect();
            let dictionary: String = creds.iter().map(Credential::line).collect();
            let path = dir.join(DICTIONARY);
            private_file(&path, &dictionary).map_err(|e| io(&path, e))?;
            for c in &creds {
                let path = dir.join(format!("{}.cred", c.user));
                private_file(&path, &c.line()).map_err(|e| io(&path, e))?;
            }
        }
        Auth::Tls => {
            let validity = tls::Validity::days_from_now(VALID_DAYS);
            let ca = tls::Authority::new("mate run authority", validity).map_err(|e| {
                NetError::Credentials {
                    path: dir.to_path_buf(),
                    reason: format!("issuing certificates: {e}"),
                }
            })?;
            write_tls_credentials(dir, agents, &ca, router_hosts, validity)?;
        }
    }
    Ok(dir.to_path_buf())
}

/// Writes `ca`'s certificate and one certificate of it, valid over `validity`, for the
/// router (naming this host's loopback and `router_hosts`), the sim-server and agents
/// `0..agents` into `dir` (created, mode 0700).
pub fn write_tls_credentials(
    dir: &Path,
    agents: u32,
    ca: &tls::Authority,
    router_hosts: &[String],
    validity: tls::Validity,
) -> Result<(), NetError> {
    let io = |path: &Path, e: std::io::Error| NetError::Credentials {
        path: path.to_path_buf(),
        reason: e.to_string(),
    };
    private_dir(dir).map_err(|e| io(dir, e))?;
    let path = dir.join(tls::CA);
    private_file(&path, ca.pem()).map_err(|e| io(&path, e))?;
    let router_names: Vec<String> = tls::LOOPBACK_NAMES
        .iter()
        .map(|n| n.to_string())
        .chain(router_hosts.iter().cloned())
        .collect();
    let processes = std::iter::once((SIM_SERVER.to_string(), Vec::new()))
        .chain((0..agents).map(|k| (agent_user(k), Vec::new())))
        .chain([(tls::ROUTER.to_string(), router_names)]);
    for (user, names) in processes {
        let issued = ca
            .issue(&user, &names, validity)
            .map_err(|e| NetError::Credentials {
                path: dir.to_path_buf(),
                reason: format!("issuing a certificate for {user}: {e}"),
            })?;
        write_issued(dir, &user, &issued).map_err(|(p, e)| io(&p, e))?;
    }
    Ok(())
}

/// Writes `user.pem` and `user.key` into `dir`.
pub fn write_issued(
    dir: &Path,
    user: &str,
    issued: &tls::Issued,
) -> Result<(), (PathBuf, std::io::Error)> {
    for (ext, text) in [("pem", &issued.certificate), ("key", &issued.key)] {
        let path = dir.join(format!("{user}.{ext}"));
        private_file(&path, text).map_err(|e| (path, e))?;
    }
    Ok(())
}

/// Removes the credential files of either kind from `dir`, so that a directory never holds
/// two runs' credentials.
fn remove_credentials(dir: &Path) -> std::io::Result<()> {
    for entry in std::fs::read_dir(dir)? {
        let path = entry?.path();
        let ours = path
            .extension()
            .is_some_and(|e| e == "pem" || e == "key" || e == "cred")
            || path.file_name().is_some_and(|n| n == DICTIONARY);
        if ours {
            std::fs::remove_file(&path)?;
        }
    }
    Ok(())
}

/// The agent slots with a credential in `dir`, in order.
pub fn agent_slots(dir: &Path) -> Result<Vec<u32>, NetError> {
    let bad = |path: &Path, e: std::io::Error| NetError::Credentials {
        path: path.to_path_buf(),
        reason: e.to_string(),
    };
    let mut slots: Vec<u32> = match auth_of(dir) {
        Auth::Password => {
            let path = dir.join(DICTIONARY);
            let text = std::fs::read_to_string(&path).map_err(|e| bad(&path, e))?;
            text.lines()
                .filter_map(|l| l.split_once(':'))
                .filter_map(|(user, _)| user.strip_prefix("agent-")?.parse().ok())
                .collect()
        }
        Auth::Tls => std::fs::read_dir(dir)
            .map_err(|e| bad(dir, e))?
            .filter_map(|e| e.ok()?.file_name().into_string().ok())
            .filter_map(|n| n.strip_prefix("agent-")?.strip_suffix(".pem")?.parse().ok())
            .collect(),
    };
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

/// The router's access control for the sim-server and agents `slots` (module docs), its
/// subjects named as `auth` authenticates them.
pub fn access_control(slots: &[u32], auth: Auth) -> Value {
    let names = match auth {
        Auth::Tls => "cert_common_names",
        Auth::Password => "usernames",
    };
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
    let subject = |id: &str, users: Vec<String>| {
        let mut m = serde_json::Map::new();
        m.insert("id".into(), json!(id));
        m.insert(names.into(), json!(users));
        Value::Object(m)
    };
    let mut subjects = vec![subject("all", all_users(slots))];
    subjects.push(subject(SIM_SERVER, vec![SIM_SERVER.to_string()]));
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
        subjects.push(subject(&user, vec![user.clone()]));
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
        write_credentials(&dir, 3, Auth::Password, &[]).unwrap();
        assert_eq!(auth_of(&dir), Auth::Password);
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
        // Certificates replace the passwords in the same directory.
        write_credentials(&dir, 2, Auth::Tls, &["10.0.0.1".into()]).unwrap();
        assert_eq!(auth_of(&dir), Auth::Tls);
        assert_eq!(agent_slots(&dir).unwrap(), vec![0, 1]);
        assert!(!dir.join(DICTIONARY).exists() && !dir.join("agent-2.cred").exists());
        let cert = credential_file(&dir, &agent_user(1));
        assert_eq!(cert, dir.join("agent-1.pem"));
        let text = std::fs::read_to_string(&cert).unwrap();
        assert!(text.starts_with("-----BEGIN CERTIFICATE-----"));
        let key = std::fs::read_to_string(cert.with_extension("key")).unwrap();
        assert!(key.starts_with("-----BEGIN PRIVATE KEY-----"));
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            let mode = |p: &Path| std::fs::metadata(p).unwrap().permissions().mode() & 0o777;
            assert_eq!(mode(&cert.with_extension("key")), 0o600);
            assert_eq!(mode(&dir.join("router.key")), 0o600);
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn the_access_control_is_a_valid_zenoh_config() {
        let mut c = zenoh::Config::default();
        for auth in [Auth::Tls, Auth::Password] {
            c.insert_json5("access_control", &access_control(&[0, 1], auth).to_string())
                .unwrap();
        }
    }
}

//! Hosts for real: the several-hosts recipes of coordinator/README.md ("Agents on several
//! hosts" and its secure variant, "A secure run"), read from the README and run as written
//! (the secure one's credentials in a scratch directory), with the router in one network namespace,
//! the sim-server in a second and the agents in a third, R linked to A and to B by veth pairs
//! on addresses of their own, so that every byte between the sim-server and the agents crosses
//! the router. Its figures and rankings must equal `coordinator run` of the same case on
//! loopback. A capture of every frame on the router's interfaces (an AF_PACKET socket in R)
//! must hold the plain run's key expressions and a payload every observation carries, and the
//! secure run's neither. Needs root and `ip netns`: without them it says so and is skipped,
//! and under CI (`CI` set, run as root) it fails instead.

use mate_agent::node::NodeReport;
use mate_coordinator::ConfigSummary;
use mate_coordinator::clock::{ClockRow, table};
use mate_e2e::{
    bin_dir, model, read_json, run_with_timeout, scratch, skip, wait_with_timeout, workspace,
};
use mate_sim::serve::ServeReport;
use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// A whole run of the small case, either way.
const RUN_TIMEOUT: Duration = Duration::from_secs(600);
/// The router's first line, the agents' exit after the sim-server's, any exit on SIGTERM.
const SHORT: Duration = Duration::from_secs(30);

/// The README's sections and the placeholders of their recipes.
const README: &str = "coordinator/README.md";
const SECTION: &str = "## Agents on several hosts";
const SECURE_SECTION: &str = "### A secure run";
const HOST_R: &str = "HOST_R";
const SLOT: &str = "K";
/// The secure recipe's credentials directory, and the start of agent K's files in it.
const CREDS: &str = "creds";
const AGENT_CRED: &str = "agent-K.";

// R–A on 10.213.1.0/30 and R–B on 10.213.2.0/30, inside the namespaces only.
const R_TO_A: &str = "10.213.1.1";
const A_ADDR: &str = "10.213.1.2";
const R_TO_B: &str = "10.213.2.1";
const B_ADDR: &str = "10.213.2.2";

/// One command line of the recipe: the program under `target/release/` and its arguments.
#[derive(Clone, Debug)]
struct Line {
    program: String,
    args: Vec<String>,
}

impl Line {
    /// The value after `flag`.
    fn value(&self, flag: &str) -> &str {
        let i = self.args.iter().position(|a| a == flag);
        i.and_then(|i| self.args.get(i + 1))
            .unwrap_or_else(|| panic!("{README}: no `{flag} VALUE` in {self:?}"))
    }

    /// The arguments with `from` replaced by `to` inside each, and the values of the flags in
    /// `values` (each required) replaced.
    fn filled(&self, from: &str, to: &str, values: &[(&str, &str)]) -> Vec<String> {
        let mut out: Vec<String> = self.args.iter().map(|a| a.replace(from, to)).collect();
        for (flag, v) in values {
            self.value(flag);
            let i = out.iter().position(|a| a == flag).unwrap_or_default();
            out[i + 1] = v.to_string();
        }
        out
    }
}

/// The three kinds of line of the recipe, by program, and the secure recipe's credentials.
#[derive(Clone)]
struct Recipe {
    router: Line,
    sim: Line,
    agent: Line,
    credentials: Option<Line>,
}

impl Recipe {
    /// The first code block of the section `SECTION`, its `#` lines left out.
    fn from_readme(section_name: &str) -> Self {
        let path = workspace().join(README);
        let text = std::fs::read_to_string(&path)
            .unwrap_or_else(|e| panic!("reading {}: {e}", path.display()));
        let section = text
            .split_once(section_name)
            .map(|(_, rest)| rest)
            .unwrap_or_else(|| panic!("{README}: no section {section_name:?}"));
        let block = section
            .split("```")
            .nth(1)
            .unwrap_or_else(|| panic!("{README}: no code block in {section_name:?}"));
        let lines: Vec<Line> = block
            .lines()
            .map(str::trim)
            .filter(|l| !l.is_empty() && !l.starts_with('#'))
            .map(|l| {
                let mut words = l.split_whitespace().map(str::to_string);
                let first = words.next().unwrap_or_default();
                let program = first
                    .strip_prefix("target/release/")
                    .unwrap_or_else(|| panic!("{README}: {l:?} does not start target/release/"))
                    .to_string();
                Line {
                    program,
                    args: words.collect(),
                }
            })
            .collect();
        let one = |program: &str, command: &str| {
            let found: Vec<&Line> = lines
                .iter()
                .filter(|l| l.program == program && l.args.first().is_some_and(|c| c == command))
                .collect();
            assert_eq!(
                found.len(),
                1,
                "{README}: expected one `{program} {command}` line in {lines:?}"
            );
            found[0].clone()
        };
        let credentials = lines
            .iter()
            .any(|l| l.args.first().is_some_and(|c| c == "credentials"))
            .then(|| one("coordinator", "credentials"));
        let recipe = Self {
            router: one("coordinator", "router"),
            sim: one("sim-server", "serve"),
            agent: one("agent", "run"),
            credentials,
        };
        let expected = 3 + usize::from(recipe.credentials.is_some());
        assert_eq!(
            lines.len(),
            expected,
            "{README}: unexpected lines in {lines:?}"
        );
        assert_eq!(
            recipe.sim.value("--run"),
            recipe.agent.value("--run"),
            "{README}: one run name"
        );
        let scheme = recipe
            .router
            .value("--listen")
            .split('/')
            .next()
            .unwrap_or("tcp");
        let router = format!("{scheme}/{HOST_R}:{}", recipe.port());
        for line in [&recipe.sim, &recipe.agent] {
            assert_eq!(line.value("--connect"), router, "{README}: {line:?}");
        }
        recipe
    }

    fn n_com(&self) -> usize {
        let n = self.sim.value("--n-com");
        n.parse()
            .unwrap_or_else(|e| panic!("{README}: --n-com {n}: {e}"))
    }

    /// The port of the router's `--listen tcp/ADDR:PORT` (or tls/).
    fn port(&self) -> &str {
        let listen = self.router.value("--listen");
        listen
            .rsplit_once(':')
            .map(|(_, p)| p)
            .unwrap_or_else(|| panic!("{README}: --listen {listen}: no port"))
    }
}

/// Three network namespaces, deleted on drop (a panic included): R for the router, linked
/// to A (the sim-server) and to B (the agents) by veth pairs.
struct Hosts {
    router: String,
    sim: String,
    agents: String,
    created: Vec<String>,
}

impl Hosts {
    /// Creates the namespaces and their links, named after `tag` so that tests running at
    /// once do not collide, or says why it cannot.
    fn create(tag: &str) -> Result<Self, String> {
        let pid = std::process::id();
        let name = |h: &str| format!("mate-e2e-{pid}-{tag}-{h}");
        let mut hosts = Self {
            router: name("r"),
            sim: name("a"),
            agents: name("b"),
            created: Vec::new(),
        };
        for ns in [
            hosts.router.clone(),
            hosts.sim.clone(),
            hosts.agents.clone(),
        ] {
            ip(&["netns", "add", &ns])?;
            hosts.created.push(ns.clone());
            ip(&["-n", &ns, "link", "set", "lo", "up"])?;
        }
        // Interface names live in their namespace: the same in every run of this test.
        for (peer, r_addr, peer_addr) in [
            (hosts.sim.clone(), R_TO_A, A_ADDR),
            (hosts.agents.clone(), R_TO_B, B_ADDR),
        ] {
            let (r_dev, peer_dev) = (format!("to-{}", tail(&peer)), "to-r".to_string());
            let r = hosts.router.clone();
            ip(&[
                "-n", &r, "link", "add", &r_dev, "type", "veth", "peer", "name", &peer_dev,
                "netns", &peer,
            ])?;
            for (ns, dev, addr) in [(&r, &r_dev, r_addr), (&peer, &peer_dev, peer_addr)] {
                ip(&["-n", ns, "addr", "add", &format!("{addr}/30"), "dev", dev])?;
                ip(&["-n", ns, "link", "set", dev, "up"])?;
            }
        }
        Ok(hosts)
    }

    /// Bytes through R's end of the link to `peer`, both ways (its kernel counters).
    fn link_bytes(&self, peer: &str) -> u64 {
        let dev = format!("to-{}", tail(peer));
        ["rx_bytes", "tx_bytes"]
            .iter()
            .map(|c| {
                let path = format!("/sys/class/net/{dev}/statistics/{c}");
                let o = run_with_timeout(
                    Path::new("ip"),
                    &["netns", "exec", &self.router, "cat", &path],
                    SHORT,
                );
                let text = String::from_utf8_lossy(&o.stdout);
                text.trim()
                    .parse::<u64>()
                    .unwrap_or_else(|e| panic!("{} {path}: {text:?}: {e}", self.router))
            })
            .sum()
    }
}

impl Drop for Hosts {
    fn drop(&mut self) {
        for ns in &self.created {
            if let Err(e) = ip(&["netns", "del", ns]) {
                eprintln!("hosts: deleting namespace {ns}: {e}");
            }
        }
    }
}

/// The last letter of a namespace's name (`r`, `a`, `b`).
fn tail(ns: &str) -> &str {
    ns.rsplit('-').next().unwrap_or(ns)
}

/// `ip ARGS`, or what went wrong (no `ip`, not root, …).
fn ip(args: &[&str]) -> Result<(), String> {
    let child = Command::new("ip")
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|e| match e.kind() {
            std::io::ErrorKind::NotFound => "no `ip` command (iproute2) on PATH".to_string(),
            _ => format!("`ip {}`: {e}", args.join(" ")),
        })?;
    let o = wait_with_timeout(child, SHORT);
    if o.status.success() {
        Ok(())
    } else {
        Err(format!(
            "`ip {}`: {} ({})",
            args.join(" "),
            String::from_utf8_lossy(&o.stderr).trim(),
            o.status
        ))
    }
}

/// The processes of the run, killed on drop (a panic included) and reaped.
#[derive(Default)]
struct Processes(Vec<(String, Child)>);

impl Processes {
    /// Starts `program args` in namespace `ns` from the workspace root; stdout piped.
    fn start(&mut self, name: String, ns: &str, program: &Path, args: &[String]) -> &mut Child {
        // `ip netns exec` execs the program: the child's pid is the program's.
        let child = Command::new("ip")
            .args(["netns", "exec", ns])
            .arg(program)
            .args(args)
            .current_dir(workspace())
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .unwrap_or_else(|e| panic!("starting {name} in {ns}: {e}"));
        self.0.push((name, child));
        &mut self.0.last_mut().expect("just pushed").1
    }

    /// Waits for the process `i` to exit within `timeout`, panicking after it, or as soon as
    /// another one fails (an agent that cannot start would otherwise keep the sim-server
    /// waiting for its `--startup-timeout-s`).
    fn wait(&mut self, i: usize, timeout: Duration) -> std::process::ExitStatus {
        let until = Instant::now() + timeout;
        loop {
            for (j, (name, child)) in self.0.iter_mut().enumerate() {
                let status = child
                    .try_wait()
                    .unwrap_or_else(|e| panic!("waiting for {name}: {e}"));
                match status {
                    Some(status) if j == i => return status,
                    Some(status) if !status.success() => {
                        panic!("{name} failed ({status}); its messages are above")
                    }
                    _ => {}
                }
            }
            let name = &self.0[i].0;
            assert!(
                Instant::now() < until,
                "{name} did not exit within {timeout:?}"
            );
            std::thread::sleep(Duration::from_millis(50));
        }
    }
}

impl Drop for Processes {
    fn drop(&mut self) {
        for (_, child) in &mut self.0 {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

/// All of `stdout`, echoed to stderr line by line with `name`.
fn collect(name: String, stdout: Option<impl Read + Send + 'static>) -> JoinHandle<String> {
    std::thread::spawn(move || {
        let mut text = String::new();
        let Some(out) = stdout else { return text };
        for line in BufReader::new(out).lines().map_while(Result::ok) {
            eprintln!("{name}: {line}");
            text.push_str(&line);
            text.push('\n');
        }
        text
    })
}

/// Every frame on the interfaces of a namespace while it runs, from an AF_PACKET socket
/// opened inside it by a thread of its own (setns moves only the calling thread).
struct Capture {
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    thread: JoinHandle<Vec<u8>>,
}

/// At most this much is kept: the recipe's run moves a few MB.
const CAPTURE_LIMIT: usize = 256 << 20;

impl Capture {
    fn start(ns: &str) -> Result<Self, String> {
        use std::sync::atomic::{AtomicBool, Ordering};
        let path = format!("/run/netns/{ns}");
        let stop = std::sync::Arc::new(AtomicBool::new(false));
        let stopped = stop.clone();
        let (tx, rx) = mpsc::channel();
        let thread = std::thread::spawn(move || {
            let fd = match packet_socket(&path) {
                Ok(fd) => fd,
                Err(e) => {
                    let _ = tx.send(Err(e));
                    return Vec::new();
                }
            };
            let _ = tx.send(Ok(()));
            let (mut frames, mut buf) = (Vec::new(), vec![0u8; 1 << 16]);
            while !stopped.load(Ordering::Acquire) && frames.len() < CAPTURE_LIMIT {
                // SAFETY: recv(2) into a buffer of the length given, on a socket this thread owns.
                let n = unsafe { libc::recv(fd, buf.as_mut_ptr().cast(), buf.len(), 0) };
                if n > 0 {
                    frames.extend_from_slice(&buf[..n as usize]);
                }
            }
            // SAFETY: closes the socket opened above, once.
            unsafe { libc::close(fd) };
            frames
        });
        rx.recv_timeout(SHORT)
            .map_err(|e| format!("the capture did not start: {e}"))??;
        Ok(Self { stop, thread })
    }

    /// Everything captured, frames end to end.
    fn finish(self) -> Vec<u8> {
        self.stop.store(true, std::sync::atomic::Ordering::Release);
        self.thread.join().unwrap_or_default()
    }
}

/// A raw socket of every protocol on every interface of the namespace at `netns`, with a
/// 100 ms receive timeout (so that its loop sees the stop) and an 8 MiB buffer.
fn packet_socket(netns: &str) -> Result<libc::c_int, String> {
    use std::os::fd::AsRawFd;
    let ns = std::fs::File::open(netns).map_err(|e| format!("{netns}: {e}"))?;
    let last = || std::io::Error::last_os_error().to_string();
    // SAFETY: setns(2) with a namespace file this thread holds open; it moves this thread only.
    if unsafe { libc::setns(ns.as_raw_fd(), libc::CLONE_NEWNET) } != 0 {
        return Err(format!("setns {netns}: {}", last()));
    }
    let all = (libc::ETH_P_ALL as u16).to_be() as libc::c_int;
    // SAFETY: socket(2) with constant arguments.
    let fd = unsafe { libc::socket(libc::AF_PACKET, libc::SOCK_RAW, all) };
    if fd < 0 {
        return Err(format!("AF_PACKET socket: {}", last()));
    }
    let timeout = libc::timeval {
        tv_sec: 0,
        tv_usec: 100_000,
    };
    let buffer: libc::c_int = 8 << 20;
    // SAFETY: setsockopt(2) on the socket above with values of the sizes given.
    let set = unsafe {
        libc::setsockopt(
            fd,
            libc::SOL_SOCKET,
            libc::SO_RCVTIMEO,
            (&timeout as *const libc::timeval).cast(),
            std::mem::size_of::<libc::timeval>() as libc::socklen_t,
        ) | libc::setsockopt(
            fd,
            libc::SOL_SOCKET,
            libc::SO_RCVBUF,
            (&buffer as *const libc::c_int).cast(),
            std::mem::size_of::<libc::c_int>() as libc::socklen_t,
        )
    };
    if set != 0 {
        return Err(format!("setsockopt: {}", last()));
    }
    Ok(fd)
}

/// Whether `needle` occurs in `haystack`.
fn holds(haystack: &[u8], needle: &[u8]) -> bool {
    haystack.windows(needle.len()).any(|w| w == needle)
}

/// What the recipe's run produced.
struct HostsRun {
    serve: ServeReport,
    agents: Vec<NodeReport>,
    /// Bytes through the router's links to the sim-server's host and to the agents' host.
    link_a: u64,
    link_b: u64,
}

/// Runs the README's recipe on `hosts`: router in R, sim-server in A, agents in B.
fn run_recipe(hosts: &Hosts, recipe: &Recipe, model: &Path, dir: &Path) -> HostsRun {
    let bins = bin_dir();
    let serve_out = dir.join("serve.json");
    let (model_s, out_s) = (model.display().to_string(), serve_out.display().to_string());
    let mut procs = Processes::default();
    // The secure recipe's `creds` directory, in the scratch directory.
    let creds = dir.join(CREDS).display().to_string();
    let in_scratch = |args: Vec<String>| -> Vec<String> {
        args.into_iter()
            .map(|a| match a.strip_prefix(CREDS) {
                Some(rest) if rest.is_empty() || rest.starts_with('/') => format!("{creds}{rest}"),
                _ => a,
            })
            .collect()
    };
    if let Some(line) = &recipe.credentials {
        // The router's certificate names both addresses it is reached at.
        let args: Vec<String> = in_scratch(line.args.clone())
            .into_iter()
            .flat_map(|a| match a.as_str() {
                HOST_R => vec![R_TO_A.into(), "--router-host".into(), R_TO_B.into()],
                _ => vec![a],
            })
            .collect();
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let o = run_with_timeout(&bins.join(&line.program), &args, SHORT);
        assert!(o.status.success(), "{line:?}: {:?}", o.status);
    }

    let router = procs.start(
        "router".into(),
        &hosts.router,
        &bins.join(&recipe.router.program),
        &in_scratch(recipe.router.args.clone()),
    );
    let (tx, rx) = mpsc::channel();
    let router_out = router.stdout.take();
    std::thread::spawn(move || {
        let Some(out) = router_out else { return };
        for line in BufReader::new(out).lines().map_while(Result::ok) {
            eprintln!("router: {line}");
            let _ = tx.send(line);
        }
    });
    let first = rx
        .recv_timeout(SHORT)
        .unwrap_or_else(|e| panic!("the router printed nothing within {SHORT:?}: {e}"));
    assert!(
        first.starts_with(mate_coordinator::router::LISTENING),
        "router's first line: {first:?}"
    );

    let sim = procs.start(
        "sim-server".into(),
        &hosts.sim,
        &bins.join(&recipe.sim.program),
        &in_scratch(recipe.sim.filled(HOST_R, R_TO_A, &[("--out", &out_s)])),
    );
    let sim_out = collect("sim-server".into(), sim.stdout.take());

    let mut agent_outs = Vec::new();
    for k in 0..recipe.n_com() {
        let k_s = k.to_string();
        let own_cred = format!("agent-{k}.");
        let args: Vec<String> = in_scratch(
            recipe
                .agent
                .filled(HOST_R, R_TO_B, &[("--model", &model_s)])
                .into_iter()
                .map(|a| if a == SLOT { k_s.clone() } else { a })
                .map(|a| a.replace(AGENT_CRED, &own_cred))
                .collect(),
        );
        assert!(
            args.contains(&k_s),
            "{README}: the agent line has no --id {SLOT}"
        );
        let agent = procs.start(
            format!("agent {k}"),
            &hosts.agents,
            &bins.join(&recipe.agent.program),
            &args,
        );
        agent_outs.push(collect(format!("agent {k}"), agent.stdout.take()));
    }

    let sim_status = procs.wait(1, RUN_TIMEOUT);
    assert!(sim_status.success(), "sim-server: {sim_status}");
    let sim_text = sim_out.join().unwrap_or_default();
    assert!(
        sim_text
            .lines()
            .any(|l| l.trim() == mate_sim::serve::STARTED_LINE),
        "the sim-server never started the run: {sim_text:?}"
    );
    let mut agents = Vec::new();
    for (k, out) in agent_outs.into_iter().enumerate() {
        let status = procs.wait(2 + k, SHORT);
        assert!(status.success(), "agent {k}: {status}");
        let text = out.join().unwrap_or_default();
        let report = text
            .lines()
            .rev()
            .find_map(|l| serde_json::from_str::<NodeReport>(l).ok())
            .unwrap_or_else(|| panic!("agent {k} printed no report: {text:?}"));
        assert!(report.completed, "agent {k}: {report:?}");
        agents.push(report);
    }

    // The router stops on SIGTERM as every command does, with the shell's status for it.
    let pid = procs.0[0].1.id().to_string();
    let killed = Command::new("kill").args(["-TERM", &pid]).status();
    assert!(killed.is_ok_and(|s| s.success()), "kill -TERM {pid}");
    let status = procs.wait(0, SHORT);
    assert_eq!(status.code(), Some(143), "router after SIGTERM: {status}");

    let text = std::fs::read_to_string(&serve_out)
        .unwrap_or_else(|e| panic!("reading {}: {e}", serve_out.display()));
    let serve: ServeReport = serde_json::from_str(&text)
        .unwrap_or_else(|e| panic!("parsing {}: {e}", serve_out.display()));
    HostsRun {
        serve,
        agents,
        link_a: hosts.link_bytes(&hosts.sim),
        link_b: hosts.link_bytes(&hosts.agents),
    }
}

/// `coordinator run` of the recipe's case on loopback (its embedded router), into `dir`.
fn loopback_run(recipe: &Recipe, model: &Path, dir: &Path) -> (ConfigSummary, ServeReport) {
    let (out_s, model_s) = (dir.display().to_string(), model.display().to_string());
    let sim = &recipe.sim;
    let args = [
        "run",
        &sim.args[1],
        "--episodes",
        sim.value("--episodes"),
        "--seed",
        sim.value("--seed"),
        "--n-com",
        sim.value("--n-com"),
        "--out",
        &out_s,
        "--model",
        &model_s,
    ];
    let o = run_with_timeout(&bin_dir().join("coordinator"), &args, RUN_TIMEOUT);
    assert!(o.status.success(), "coordinator {args:?}: {:?}", o.status);
    eprintln!("loopback:\n{}", String::from_utf8_lossy(&o.stdout));
    let summary: mate_coordinator::Summary =
        serde_json::from_value(read_json(&dir.join("summary.json")))
            .unwrap_or_else(|e| panic!("summary.json: {e}"));
    assert_eq!(
        summary.mode,
        mate_coordinator::summary::RunMode::Distributed
    );
    let config = summary.configs.into_iter().next().expect("one n_com");
    let serve: ServeReport = serde_json::from_value(read_json(
        &dir.join(format!("serve-n{}.json", recipe.n_com())),
    ))
    .unwrap_or_else(|e| panic!("serve report: {e}"));
    (config, serve)
}

// One test, the recipes one after the other: run at once, their processes would compete for
// the two cores and miss deadlines, which equality needs met.
#[test]
fn the_readme_recipes_on_three_network_namespaces_give_the_loopback_figures() {
    recipe_gives_the_loopback_figures(SECTION, "hosts");
    recipe_gives_the_loopback_figures(SECURE_SECTION, "hosts-secure");
}

/// Runs the recipe of `section` over three namespaces and `coordinator run` of its case on
/// loopback, in scratch directories named after `name`, and compares them.
fn recipe_gives_the_loopback_figures(section: &str, name: &str) {
    let Some(model) = model() else { return };
    let recipe = Recipe::from_readme(section);
    let hosts = match Hosts::create(name) {
        Ok(h) => h,
        Err(why) => {
            skip(
                &format!(
                    "hosts.rs cannot create network namespaces ({why}); it needs root and `ip netns`"
                ),
                "CI runs as root, and this test must run there",
            );
            return;
        }
    };
    let started = Instant::now();
    let dirs: [PathBuf; 2] = [scratch(name), scratch(&format!("{name}-loopback"))];
    let capture = Capture::start(&hosts.router)
        .unwrap_or_else(|e| panic!("capturing in {}: {e}", hosts.router));
    let run = run_recipe(&hosts, &recipe, &model, &dirs[0]);
    let captured = capture.finish();
    drop(hosts);
    // The run's key expressions, and the scenario digest every observation carries as it
    // travels (postcard).
    let run_keys = format!("mate/{}/", recipe.sim.value("--run"));
    let scenario = mate_scenario::Scenario::load(workspace().join(&recipe.sim.args[1])).unwrap();
    let digest = mate_wire::message::encode(&scenario.digest());
    let in_clear = (
        holds(&captured, run_keys.as_bytes()),
        holds(&captured, &digest),
    );
    eprintln!(
        "captured {} B on R's interfaces; {run_keys:?} and the digest in the clear: {in_clear:?}",
        captured.len()
    );
    assert!(
        captured.len() as u64 > run.link_b / 2,
        "the capture missed the run"
    );
    let secure = recipe.credentials.is_some();
    assert_eq!(
        in_clear,
        (!secure, !secure),
        "secure {secure}: key expressions, payload"
    );
    eprintln!(
        "recipe over namespaces: {:.0} s",
        started.elapsed().as_secs_f64()
    );
    let (reference, reference_serve) = loopback_run(&recipe, &model, &dirs[1]);

    let hosts = ConfigSummary::from_reports(&run.serve, &run.agents, run.serve.wall_s);
    eprintln!("over namespaces: {hosts:?}\non loopback: {reference:?}");
    assert_eq!(
        hosts.missed_deadlines, 0,
        "equality needs every deadline met"
    );
    assert_eq!(
        reference.missed_deadlines, 0,
        "equality needs every deadline met"
    );
    assert!(hosts.instances > 0 && hosts.replies > 0, "{hosts:?}");
    // Every figure of the table but time (the stages' too), wire bytes (keys and ids differ
    // in length) and the per-agent costs (CPU, memory, and deliveries, which depend on when
    // each agent declared).
    let deterministic = |c: &ConfigSummary| ConfigSummary {
        per_agent: Default::default(),
        stages: None,
        wire_tx_bytes: 0,
        wire_rx_bytes: 0,
        wire_tx_bytes_per_reply: 0.0,
        latency_p50_ms: 0.0,
        latency_p99_ms: 0.0,
        wall_s: 0.0,
        ..c.clone()
    };
    assert_eq!(deterministic(&hosts), deterministic(&reference));
    assert_eq!(run.serve.tally, reference_serve.tally);
    assert_eq!(run.serve.eligible, reference_serve.eligible);
    assert!(
        run.serve.instances == reference_serve.instances,
        "rankings or scores differ"
    );
    // Everything the run exchanged went through the router's links.
    assert!(hosts.wire_tx_bytes > hosts.payload_bytes, "{hosts:?}");
    assert!(
        run.link_b > hosts.payload_bytes,
        "R–B carried {} B",
        run.link_b
    );
    assert!(run.link_a > 0, "R–A carried nothing");
    eprintln!(
        "R–A {} B, R–B {} B for {} B of exchange payload; {:.0} s in all",
        run.link_a,
        run.link_b,
        hosts.payload_bytes,
        started.elapsed().as_secs_f64()
    );
    for dir in dirs {
        let _ = std::fs::remove_dir_all(dir);
    }
    clocked_recipe(&recipe, &model, name, &hosts);
}

/// The recipe once more with the sim-server on the clock at real time (`--clock 1`,
/// docs/clock.md); prints its row of the table against the lockstep run `lockstep`.
fn clocked_recipe(recipe: &Recipe, model: &Path, name: &str, lockstep: &ConfigSummary) {
    let mut clocked = recipe.clone();
    clocked
        .sim
        .args
        .extend(["--clock".to_string(), "1".to_string()]);
    let hosts = Hosts::create(&format!("{name}-clk"))
        .unwrap_or_else(|e| panic!("the namespaces once more: {e}"));
    let dir = scratch(&format!("{name}-clock"));
    let run = run_recipe(&hosts, &clocked, model, &dir);
    drop(hosts);
    let c = ConfigSummary::from_reports(&run.serve, &run.agents, run.serve.wall_s);
    let k = c.clock.clone().expect("the sim-server ran on the clock");
    // The rows of docs/clock.md's table, with `coordinator bench-clock`'s own columns.
    eprintln!(
        "{name}:\n{}",
        table(&[ClockRow::of(None, lockstep), ClockRow::of(Some(1.0), &c)])
    );
    assert!(k.on_time > 0 && c.instances == k.on_time, "{k:?}");
    assert_eq!(k.rate, 1.0);
    let _ = std::fs::remove_dir_all(dir);
}

/// `coordinator router --listen endpoint` on loopback, and the first line it printed.
fn loopback_router(endpoint: &str) -> (Child, Result<String, mpsc::RecvTimeoutError>) {
    let mut child = Command::new(bin_dir().join("coordinator"))
        .args(["router", "--listen", endpoint])
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap();
    let out = child.stdout.take().unwrap();
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(out).lines().map_while(Result::ok) {
            let _ = tx.send(line);
        }
    });
    let line = rx.recv_timeout(SHORT);
    (child, line)
}

/// The router without namespaces: its help, its line, its exit on SIGTERM.
#[test]
fn coordinator_router_says_when_it_listens_and_stops_on_sigterm() {
    let coordinator = bin_dir().join("coordinator");
    let help = run_with_timeout(&coordinator, &["router", "--help"], SHORT);
    let help = String::from_utf8_lossy(&help.stdout);
    assert!(
        help.contains("--listen") && help.contains("zenohd"),
        "{help}"
    );
    let endpoint = mate_net::free_loopback_endpoint().unwrap();
    let (child, line) = loopback_router(&endpoint);
    let pid = child.id().to_string();
    let killed = Command::new("kill").args(["-TERM", &pid]).status();
    let o = wait_with_timeout(child, SHORT);
    assert_eq!(
        line.as_deref(),
        Ok(format!("{} {endpoint}", mate_coordinator::router::LISTENING).as_str())
    );
    assert!(killed.is_ok_and(|s| s.success()));
    assert_eq!(o.status.code(), Some(143), "{:?}", o.status);
}

/// The recipe on loopback with a `--set` the agent was not given: the agent refuses at its
/// first observation and says why, rather than drawing other conditions than the sim-server.
#[test]
fn an_agent_without_the_sim_servers_set_flags_refuses_to_run() {
    let Some(model) = model() else { return };
    let recipe = Recipe::from_readme(SECTION);
    let endpoint = mate_net::free_loopback_endpoint().unwrap();
    let (router, line) = loopback_router(&endpoint);
    let mut processes = Processes(vec![("router".into(), router)]);
    assert!(line.is_ok(), "the router did not start: {line:?}");
    let host_port = endpoint.trim_start_matches("tcp/");
    let port_of_recipe = format!("{HOST_R}:{}", recipe.port());
    let dir = scratch("other-scenario");
    let (out, model_s) = (dir.join("serve.json"), model.display().to_string());
    let mut sim = recipe.sim.filled(
        &port_of_recipe,
        host_port,
        &[("--out", &out.display().to_string()), ("--n-com", "1")],
    );
    sim.extend(["--set".into(), "conditions.link.loss=0.3".into()]);
    let bins = bin_dir();
    let start = |program: &str, args: &[String]| {
        Command::new(bins.join(program))
            .args(args)
            .current_dir(workspace())
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    };
    processes
        .0
        .push(("sim-server".into(), start("sim-server", &sim)));
    // Agent 0 only: the first observation decides.
    let agent = recipe.agent.filled(
        &port_of_recipe,
        host_port,
        &[("--id", "0"), ("--model", &model_s)],
    );
    let o = wait_with_timeout(start("agent", &agent), RUN_TIMEOUT);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "the agent ran: {stderr}");
    assert!(
        stderr.contains("the sim-server runs another scenario") && stderr.contains("--set"),
        "{stderr}"
    );
    drop(processes);
    let _ = std::fs::remove_dir_all(dir);
}

/// The recipe on loopback, its router killed (SIGKILL) in the middle of the run and started
/// again on the same endpoint two seconds later: every process reconnects by itself (Zenoh's
/// connect retry, `mate_net`), the sim-server waits for the agents to come back, and the run
/// goes on, losing only the frames around the outage.
#[test]
fn a_restarted_router_is_rejoined_and_the_run_loses_only_the_frames_it_was_down() {
    let Some(model) = model() else { return };
    let recipe = Recipe::from_readme(SECTION);
    let endpoint = mate_net::free_loopback_endpoint().unwrap();
    let (router, line) = loopback_router(&endpoint);
    assert!(line.is_ok(), "the router did not start: {line:?}");
    let mut processes = Processes(vec![("router".into(), router)]);
    let host_port = endpoint.trim_start_matches("tcp/");
    let port_of_recipe = format!("{HOST_R}:{}", recipe.port());
    let dir = scratch("router-restart");
    let (out, model_s) = (dir.join("serve.json"), model.display().to_string());
    let episodes = 20;
    let sim = recipe.sim.filled(
        &port_of_recipe,
        host_port,
        &[
            ("--out", &out.display().to_string()),
            ("--episodes", &episodes.to_string()),
        ],
    );
    let mut sim_child = Command::new(bin_dir().join("sim-server"))
        .args(&sim)
        .current_dir(workspace())
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let stderr = sim_child.stderr.take().unwrap();
    processes.0.push(("sim-server".into(), sim_child));
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            eprintln!("sim-server: {line}");
            if line.contains(&format!("episode 4/{episodes}")) {
                let _ = tx.send(());
            }
        }
    });
    let mut reports = Vec::new();
    for k in 0..recipe.n_com() {
        let args = recipe.agent.filled(
            &port_of_recipe,
            host_port,
            &[("--id", &k.to_string()), ("--model", &model_s)],
        );
        let mut child = Command::new(bin_dir().join("agent"))
            .args(&args)
            .current_dir(workspace())
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .unwrap();
        reports.push(collect(format!("agent {k}"), child.stdout.take()));
        processes.0.push((format!("agent {k}"), child));
    }
    rx.recv_timeout(RUN_TIMEOUT)
        .expect("the fourth episode never ended");
    let router = &mut processes.0[0].1;
    router.kill().unwrap();
    router.wait().unwrap();
    std::thread::sleep(Duration::from_secs(2));
    let (router, line) = loopback_router(&endpoint);
    assert!(line.is_ok(), "the router did not start again: {line:?}");
    processes.0[0].1 = router;
    let status = processes.wait(1, RUN_TIMEOUT);
    assert!(status.success(), "the sim-server: {status:?}");
    let serve: ServeReport = serde_json::from_value(read_json(&out)).unwrap();
    assert!(!serve.interrupted);
    let agents: Vec<NodeReport> = reports
        .into_iter()
        .map(|r| {
            let text = r.join().unwrap();
            serde_json::from_str(text.lines().last().unwrap_or_default())
                .unwrap_or_else(|e| panic!("an agent's report: {e}: {text}"))
        })
        .collect();
    assert!(
        agents.iter().all(|a| a.completed),
        "every agent ran to the end"
    );
    assert_eq!(
        serve.lost_agents.len(),
        recipe.n_com(),
        "all lost the router"
    );
    assert!(
        serve.absences.iter().all(|a| a.back.is_some()),
        "{:?}",
        serve.absences
    );
    // The outage's frames and each agent's T⁻ − 1 frames of history after it, not the rest of
    // the run.
    assert!(
        serve.lost_instances * 10 < serve.eligible,
        "lost {} of {}",
        serve.lost_instances,
        serve.eligible
    );
    eprintln!(
        "router down 2 s: {} of {} instances lost, {} scored; absences {:?}",
        serve.lost_instances, serve.eligible, serve.tally.instances, serve.absences
    );
    drop(processes);
    let _ = std::fs::remove_dir_all(dir);
}

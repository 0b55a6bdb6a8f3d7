//! [`TestEnv`]: a test's own iceoryx2 namespace and temporary directory, the real binaries
//! started in it and killed when the test ends (even on panic), and the bounded wait every test
//! polls with.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// Directory holding the workspace's binaries for this build profile.
pub fn bin_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    // target/<profile>/deps/<test> -> target/<profile>
    let dir = exe.parent().and_then(|p| p.parent()).expect("target dir");
    dir.to_owned()
}

/// Path of binary `name`; panics with the build command when it is missing.
pub fn bin(name: &str) -> PathBuf {
    let p = bin_dir().join(name);
    assert!(
        p.exists(),
        "{} not found: build the binaries first with `cargo build --workspace --bins`",
        p.display()
    );
    p
}

/// A test that cannot check what it is for (a tool or a binary missing): in CI (`CI` set to
/// `true` or `1`, as `.ci/run` does) that is a failure, naming what is missing and how to get
/// it; elsewhere (a fresh machine with only the Rust toolchain) the test says so and returns.
/// Call it and return when it returns.
pub fn cannot_check(test: &str, missing: &str) {
    let ci = std::env::var("CI").is_ok_and(|v| v == "true" || v == "1");
    assert!(!ci, "{test}: {missing}; CI must run this check");
    eprintln!("SKIPPED {test}: {missing}. Nothing was checked.");
}

/// The recorded test data directory (`tests/data`).
pub fn data_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("data")
}

/// The repository's `deploy` directory (launch configs, worlds, the systemd unit, install.sh).
pub fn deploy_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy")
}

/// Holds the tests of one test file to one at a time: a test that starts many processes or
/// measures timing takes the guard first, so its sibling tests (threads of the same test
/// executable) do not share the host's two cores with it. A panicking holder does not poison
/// it for the rest.
pub fn serial() -> std::sync::MutexGuard<'static, ()> {
    static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

/// A test's namespace, temp dir and child processes. The temp dir (the children's stdout and
/// stderr, run directories) is removed at the end, unless the test failed and the environment
/// variable `WHEELCHAIR_TEST_KEEP` is set: then it is kept and its path printed.
pub struct TestEnv {
    pub namespace: String,
    pub dir: tempfile::TempDir,
    children: Vec<(String, Child)>,
}

impl TestEnv {
    /// A fresh namespace named after the test (`tag`) and this process.
    pub fn new(tag: &str) -> Self {
        let clean: String = tag
            .chars()
            .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
            .take(8)
            .collect();
        let namespace = format!("t{}_{}_{}", clean, std::process::id(), unique());
        wheelchair_runtime::namespace::remove_namespace_files(&namespace);
        Self {
            namespace,
            dir: tempfile::tempdir().expect("temp dir"),
            children: Vec::new(),
        }
    }

    /// A command for binary `name` with this environment's namespace set.
    pub fn command(&self, name: &str) -> Command {
        let mut c = Command::new(bin(name));
        c.env("WHEELCHAIR_NS", &self.namespace)
            .env(
                "RUST_LOG",
                std::env::var("RUST_LOG").unwrap_or_else(|_| "warn".into()),
            )
            .current_dir(self.dir.path())
            .stdin(Stdio::null());
        c
    }

    /// Starts binary `name` with `args`; it is killed when the environment is dropped. Its
    /// stdout and stderr go to `<dir>/<label>.out` and `.err` for post-mortems.
    pub fn spawn(&mut self, label: &str, name: &str, args: &[&str]) -> u32 {
        let out = std::fs::File::create(self.dir.path().join(format!("{label}.out"))).unwrap();
        let err = std::fs::File::create(self.dir.path().join(format!("{label}.err"))).unwrap();
        let child = self
            .command(name)
            .args(args)
            .stdout(out)
            .stderr(err)
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {name}: {e}"));
        let pid = child.id();
        self.children.push((label.to_string(), child));
        pid
    }

    /// The child started under `label`.
    pub fn child(&mut self, label: &str) -> &mut Child {
        &mut self
            .children
            .iter_mut()
            .find(|(l, _)| l == label)
            .unwrap_or_else(|| panic!("no child {label}"))
            .1
    }

    /// Sends `signal` to the child `label`.
    pub fn signal(&mut self, label: &str, signal: i32) {
        let pid = self.child(label).id() as i32;
        // SAFETY: kill(2) on a pid we started and have not reaped yet.
        unsafe { libc::kill(pid, signal) };
    }

    /// Waits (bounded) for child `label` to exit and returns its status.
    pub fn wait_exit(&mut self, label: &str, timeout: Duration) -> std::process::ExitStatus {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(s) = self.child(label).try_wait().expect("try_wait") {
                return s;
            }
            assert!(
                Instant::now() < deadline,
                "{label} did not exit within {timeout:?}; stderr: {}",
                self.stderr(label)
            );
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// What child `label` wrote to stderr so far.
    pub fn stderr(&self, label: &str) -> String {
        std::fs::read_to_string(self.dir.path().join(format!("{label}.err"))).unwrap_or_default()
    }

    /// What child `label` wrote to stdout so far.
    pub fn stdout(&self, label: &str) -> String {
        std::fs::read_to_string(self.dir.path().join(format!("{label}.out"))).unwrap_or_default()
    }

    /// Runs `<binary> check-config --config <config>` to its end.
    pub fn check_config(&self, binary: &str, config: &Path) -> std::process::Output {
        self.command(binary)
            .args(["check-config", "--config"])
            .arg(config)
            .output()
            .unwrap_or_else(|e| panic!("cannot run {binary}: {e}"))
    }

    /// Asserts that `<binary> check-config` accepts the config file `config`; the failure
    /// message is the binary's stderr.
    #[track_caller]
    pub fn assert_config_accepted(&self, binary: &str, config: &Path) {
        crate::process::assert_success(&self.check_config(binary, config));
    }

    /// Runs `<binary> check-config` on a config file holding `toml` and asserts the contract
    /// every service shares for bad input: exit code 2 and one line on stderr naming the file
    /// and `key`.
    pub fn assert_config_rejected(&self, binary: &str, toml: &str, key: &str) {
        let cfg = self.dir.path().join("bad.toml");
        std::fs::write(&cfg, toml).unwrap();
        let out = self.check_config(binary, &cfg);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{binary}: {err}");
        assert!(err.contains(key) && err.contains("bad.toml"), "{err}");
        assert_eq!(err.trim().lines().count(), 1, "{err}");
    }

    /// An in-process runtime in this namespace, to publish and subscribe from the test.
    pub fn runtime(&self, name: &str) -> wheelchair_runtime::Runtime {
        wheelchair_runtime::Runtime::with_namespace(name, &self.namespace)
            .unwrap_or_else(|e| panic!("test runtime {name}: {e:#}"))
    }
}

impl Drop for TestEnv {
    fn drop(&mut self) {
        for (_, c) in &mut self.children {
            let _ = c.kill();
            let _ = c.wait();
        }
        let _ = wheelchair_runtime::namespace::cleanup_dead_nodes(&self.namespace);
        wheelchair_runtime::namespace::remove_namespace_files(&self.namespace);
        // A failed test's logs and run directory, kept for the post-mortem on request.
        if std::thread::panicking() && std::env::var_os("WHEELCHAIR_TEST_KEEP").is_some() {
            let dir = std::mem::replace(&mut self.dir, tempfile::tempdir().expect("temp dir"));
            eprintln!("WHEELCHAIR_TEST_KEEP: kept {}", dir.keep().display());
        }
    }
}

fn unique() -> u32 {
    use std::sync::atomic::{AtomicU32, Ordering};
    static N: AtomicU32 = AtomicU32::new(0);
    N.fetch_add(1, Ordering::Relaxed)
}

/// Polls `cond` every 5 ms until it returns `Some`, or panics after `timeout` with `what`.
pub fn wait_for<T>(timeout: Duration, what: &str, mut cond: impl FnMut() -> Option<T>) -> T {
    let deadline = Instant::now() + timeout;
    loop {
        if let Some(v) = cond() {
            return v;
        }
        assert!(
            Instant::now() < deadline,
            "timed out after {timeout:?} waiting for {what}"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
}

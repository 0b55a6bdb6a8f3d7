//! Processes seen from the outside: whether a pid is alive, signals to pids a supervisor
//! reported, a child's environment, bounded waits on children the test started itself, and the
//! checks on a finished command's output that many tests share.

use std::process::{Child, ExitStatus, Output};
use std::time::{Duration, Instant};

/// Whether process `pid` exists (signal 0).
pub fn alive(pid: u32) -> bool {
    // SAFETY: signal 0 only checks for existence.
    unsafe { libc::kill(pid as i32, 0) == 0 }
}

/// Sends `sig` to process `pid` (a service pid read from the supervisor's status, or a child
/// the test started).
pub fn signal(pid: u32, sig: i32) {
    // SAFETY: kill(2) on a pid the test started or the supervisor reported as its child.
    unsafe { libc::kill(pid as i32, sig) };
}

/// The value of `key` in the environment process `pid` was started with (`/proc/PID/environ`).
pub fn environ(pid: u32, key: &str) -> Option<String> {
    let raw = std::fs::read(format!("/proc/{pid}/environ")).ok()?;
    raw.split(|&b| b == 0)
        .filter_map(|kv| std::str::from_utf8(kv).ok())
        .find_map(|kv| kv.strip_prefix(&format!("{key}=")).map(str::to_string))
}

/// Waits (bounded) for `child` to exit and returns its status; past `timeout` it kills the child
/// and panics with `what`.
pub fn wait_bounded(child: &mut Child, timeout: Duration, what: &str) -> ExitStatus {
    let deadline = Instant::now() + timeout;
    loop {
        if let Some(s) = child.try_wait().unwrap() {
            return s;
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            panic!("{what}");
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// Waits (bounded, as [`wait_bounded`]) for `child` to exit and collects what it wrote to its
/// piped stdout and stderr.
pub fn wait_with_output_bounded(child: &mut Child, d: Duration) -> Output {
    use std::io::Read;
    let status = wait_bounded(child, d, &format!("child did not exit within {d:?}"));
    let mut stdout = vec![];
    let mut stderr = vec![];
    if let Some(mut o) = child.stdout.take() {
        o.read_to_end(&mut stdout).unwrap();
    }
    if let Some(mut e) = child.stderr.take() {
        e.read_to_end(&mut stderr).unwrap();
    }
    Output {
        status,
        stdout,
        stderr,
    }
}

/// Asserts that a finished command succeeded; the failure message is its stderr.
#[track_caller]
pub fn assert_success(out: &Output) {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Asserts that a finished command exited with `code`; returns its stderr, which the failure
/// message carries.
#[track_caller]
pub fn assert_exit_code(out: &Output, code: i32) -> String {
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(code), "{err}");
    err
}

/// The last 30 lines of a log, for failure messages.
pub fn tail(s: &str) -> String {
    let lines: Vec<&str> = s.lines().collect();
    lines[lines.len().saturating_sub(30)..].join("\n")
}

//! iceoryx2 set-up per namespace.
//!
//! Each namespace gets its own iceoryx2 root directory (`$WHEELCHAIR_IPC_DIR/<ns>/`, by default
//! `/tmp/iceoryx2/wc/<ns>/`; the robot's unit puts it in its runtime directory) and
//! its own file prefix (`w<ns>.`; namespaces never contain a dot, so no prefix is the start of
//! another), kept short because iceoryx2 builds Unix socket paths (108 bytes at most) from both, so nodes, services and `/dev/shm` files of
//! parallel runs are fully separate, a supervisor only ever cleans up its own namespace, and a
//! test can check that nothing of its namespace is left behind.

use iceoryx2::prelude::*;
use std::path::PathBuf;

/// The environment variable naming the directory under which each namespace's iceoryx2 root
/// lies (the robot's unit sets it to its `RuntimeDirectory`, which only the service user can
/// write, rather than world-writable `/tmp`, where another local user could create it first).
pub const IPC_DIR_ENV: &str = "WHEELCHAIR_IPC_DIR";
/// The directory used when `WHEELCHAIR_IPC_DIR` is unset.
pub const DEFAULT_IPC_DIR: &str = "/tmp/iceoryx2/wc";
/// Longest `WHEELCHAIR_IPC_DIR`, bytes: iceoryx2 builds Unix socket paths (108 bytes at most)
/// from the root, the prefix and its own names.
pub const MAX_IPC_DIR_LEN: usize = 40;

/// Checks a `WHEELCHAIR_IPC_DIR` value: an absolute path of at most [`MAX_IPC_DIR_LEN`] bytes
/// of letters, digits and `/._-`.
pub fn validate_ipc_dir(dir: &str) -> Result<(), String> {
    let ok_chars = dir
        .bytes()
        .all(|b| b.is_ascii_alphanumeric() || b"/._-".contains(&b));
    if !dir.starts_with('/') || dir.len() > MAX_IPC_DIR_LEN || !ok_chars || dir.contains("..") {
        return Err(format!(
            "{IPC_DIR_ENV}={dir:?}: must be an absolute path of at most {MAX_IPC_DIR_LEN} \
             letters, digits and /._- (no ..)"
        ));
    }
    Ok(())
}

/// The directory of every namespace's iceoryx2 root: `WHEELCHAIR_IPC_DIR`, else
/// [`DEFAULT_IPC_DIR`].
pub fn ipc_dir() -> Result<String, String> {
    match std::env::var(IPC_DIR_ENV) {
        Ok(d) if !d.is_empty() => {
            validate_ipc_dir(&d)?;
            Ok(d.trim_end_matches('/').to_string())
        }
        _ => Ok(DEFAULT_IPC_DIR.to_string()),
    }
}

/// iceoryx2 root directory of namespace `ns` (under [`ipc_dir`]; a bad `WHEELCHAIR_IPC_DIR`
/// falls back to the default here, and [`config`] refuses it with the variable named).
pub fn root_dir(ns: &str) -> String {
    let dir = ipc_dir().unwrap_or_else(|_| DEFAULT_IPC_DIR.to_string());
    format!("{dir}/{ns}/")
}

/// Prefix of every iceoryx2 file (shared memory included) of namespace `ns`.
pub fn file_prefix(ns: &str) -> String {
    format!("w{ns}.")
}

/// The iceoryx2 configuration of namespace `ns`.
pub fn config(ns: &str) -> anyhow::Result<Config> {
    shared_types::topics::validate_namespace(ns).map_err(anyhow::Error::msg)?;
    ipc_dir().map_err(anyhow::Error::msg)?;
    let mut cfg = Config::default();
    let root = root_dir(ns);
    cfg.global.set_root_path(
        &iceoryx2::prelude::Path::new(root.as_bytes())
            .map_err(|e| anyhow::anyhow!("iceoryx2 root path {root}: {e:?}"))?,
    );
    let prefix = file_prefix(ns);
    cfg.global.prefix = FileName::new(prefix.as_bytes())
        .map_err(|e| anyhow::anyhow!("iceoryx2 prefix {prefix}: {e:?}"))?;
    Ok(cfg)
}

/// Removes the stale resources of dead nodes of namespace `ns` (processes that died without
/// cleaning up, e.g. after `kill -9`). Returns how many were cleaned. A dead child that is not
/// reaped still counts as alive, so reap children before calling this.
pub fn cleanup_dead_nodes(ns: &str) -> anyhow::Result<u64> {
    let cfg = config(ns)?;
    let mut cleaned = 0;
    Node::<ipc::Service>::list(&cfg, |state| {
        if let NodeState::Dead(view) = state {
            if view.try_remove_stale_resources().is_ok() {
                cleaned += 1;
            }
        }
        CallbackProgression::Continue
    })
    .map_err(|e| anyhow::anyhow!("listing iceoryx2 nodes of namespace {ns}: {e:?}"))?;
    Ok(cleaned)
}

/// Number of live (or not yet cleaned) nodes in namespace `ns`.
pub fn node_count(ns: &str) -> anyhow::Result<usize> {
    let cfg = config(ns)?;
    let mut n = 0;
    Node::<ipc::Service>::list(&cfg, |_| {
        n += 1;
        CallbackProgression::Continue
    })
    .map_err(|e| anyhow::anyhow!("listing iceoryx2 nodes of namespace {ns}: {e:?}"))?;
    Ok(n)
}

/// Shared-memory files of namespace `ns` in `/dev/shm` (empty after a clean shutdown).
pub fn shm_files(ns: &str) -> Vec<PathBuf> {
    let prefix = file_prefix(ns);
    std::fs::read_dir("/dev/shm")
        .map(|rd| {
            rd.filter_map(|e| e.ok())
                .map(|e| e.path())
                .filter(|p| {
                    p.file_name()
                        .and_then(|n| n.to_str())
                        .is_some_and(|n| n.starts_with(&prefix))
                })
                .collect()
        })
        .unwrap_or_default()
}

/// Removes every iceoryx2 file of namespace `ns` (shared memory and the root directory). Only
/// for tests and for a supervisor after all of its children are gone.
pub fn remove_namespace_files(ns: &str) {
    for f in shm_files(ns) {
        let _ = std::fs::remove_file(f);
    }
    let _ = std::fs::remove_dir_all(root_dir(ns));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_ipc_dir_must_be_a_short_absolute_plain_path() {
        assert!(validate_ipc_dir("/run/wheelchair/ipc").is_ok());
        for bad in [
            "run/x",
            "/tmp/a b",
            "/tmp/../etc",
            "/x/$HOME",
            &format!("/{}", "a".repeat(40)),
        ] {
            let e = validate_ipc_dir(bad).unwrap_err();
            assert!(e.contains(IPC_DIR_ENV), "{e}");
        }
    }
}

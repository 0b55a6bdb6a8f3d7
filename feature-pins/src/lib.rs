//! No code: a dependency of `shared-types` (and so of every crate) whose only job is to switch on
//! the features that the dev-dependencies switch on in a few shared crates, so that the normal
//! build (`cargo build --workspace --bins`) and the test build (`cargo test --workspace`)
//! resolve every package with the same features. Cargo's resolver 2 activates dev-dependency
//! features only for test targets; where they differ, the test build compiles the crate again,
//! and every crate above it (here: the runtime, through tracing-subscriber, and so everything).
//!
//! To see whether the pins are still complete, compare the two resolutions:
//!
//! ```text
//! cargo tree --workspace -e normal,build -f '{p}|{f}' --prefix none | sort -u > /tmp/n
//! cargo tree --workspace -e normal,build,dev -f '{p}|{f}' --prefix none | sort -u > /tmp/a
//! ```
//!
//! and list the packages whose features differ between /tmp/n and /tmp/a (the crates listed in
//! `Cargo.toml` here were those).

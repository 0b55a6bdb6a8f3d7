//! The helpers the process-level tests share. [`TestEnv`] gives a test its own iceoryx2
//! namespace and temporary directory, starts the real binaries with that namespace, kills them
//! when the test ends (even on panic), and removes the namespace's shared-memory files;
//! [`feed`] fills the messages a test publishes, [`process`] looks at processes from the
//! outside, [`supervisor`] drives `wheelchair up` with probe stand-ins, [`mission`] runs whole
//! simulated missions, [`stop`] times a STOP from the request and from the rider's action, and
//! [`webdriver`] drives headless Chromium for the console's browser
//! tests.
//!
//! Binaries are found next to the test executable's parent directory (`target/<profile>/`), so
//! build them first: `cargo build --workspace --bins`.

mod env;
pub mod feed;
pub mod mission;
pub mod process;
pub mod stop;
pub mod supervisor;
pub mod webdriver;

pub use env::{bin, bin_dir, cannot_check, data_dir, deploy_dir, serial, wait_for, TestEnv};
pub use mission::mission;

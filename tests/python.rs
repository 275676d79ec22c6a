//! The Python package (python/): builds it as a user installs it (`pip install python/`,
//! maturin, in a venv of its own under target/) and runs its pytest suite: the Gymnasium
//! checker, determinism by seed, the expert stepped from Python against this build's `astra
//! run`, bad actions as Python exceptions. Needs python3 (3.10+) with venv, and PyPI or a pip
//! index holding python/requirements-test.txt.

use std::path::Path;
use std::process::Command;

#[test]
fn the_python_package_passes_its_tests() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let status = Command::new("bash")
        .arg(root.join("python/run-tests.sh"))
        .env("ASTRA_BIN", env!("CARGO_BIN_EXE_astra"))
        .status()
        .expect("bash runs python/run-tests.sh");
    assert!(status.success(), "python/run-tests.sh failed: {status}");
}

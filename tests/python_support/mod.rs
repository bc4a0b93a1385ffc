//! The independent Python readers the recorder tests check our files with (`.ci/run` installs
//! them; the tests that need them are `#[ignore]`d elsewhere).

use std::process::Command;

/// Fails, saying what to install, unless `python3` can `import module` (from PyPI `package`).
pub fn require_python_module(module: &str, package: &str) {
    let out = Command::new("python3")
        .args(["-c", &format!("import {module}")])
        .output()
        .expect("python3 is required");
    assert!(
        out.status.success(),
        "the Python package `{package}` is required (pip install {package}): {}",
        String::from_utf8_lossy(&out.stderr).trim()
    );
}

//! Setup shared by the CLI integration tests: the binary, temporary folders, tree copies.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

/// The `touchtrack` binary under test.
pub fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_touchtrack"))
}

/// A fresh folder for one test (`group` names the test file), removed when the test ends
/// (passing or not: a failed test's folder goes too, so runs leave nothing behind).
pub fn temp_dir(group: &str, name: &str) -> TestDir {
    let dir = tempfile::Builder::new()
        .prefix(&format!("touchtrack-{group}-{name}-"))
        .tempdir()
        .unwrap();
    let path = dir.path().to_path_buf();
    TestDir { _dir: dir, path }
}

/// A test's folder: a [`tempfile::TempDir`] (removed on drop) that reads as its path.
pub struct TestDir {
    _dir: tempfile::TempDir,
    path: PathBuf,
}

impl std::ops::Deref for TestDir {
    type Target = PathBuf;
    fn deref(&self) -> &PathBuf {
        &self.path
    }
}

impl AsRef<Path> for TestDir {
    fn as_ref(&self) -> &Path {
        &self.path
    }
}

/// Every file under `dir` (relative path → bytes).
pub fn read_tree(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.insert(
                    p.strip_prefix(dir).unwrap().to_path_buf(),
                    std::fs::read(&p).unwrap(),
                );
            }
        }
    }
    out
}

/// Copies the folder `from` to `to`, recursively.
pub fn copy_tree(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let target = to.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            copy_tree(&e.path(), &target);
        } else {
            std::fs::copy(e.path(), target).unwrap();
        }
    }
}

/// A path as a command-line argument.
pub fn s(p: &Path) -> String {
    p.to_str().unwrap().to_string()
}

/// Runs the binary, which must succeed; its stdout as JSON (null when it printed none).
pub fn ok(args: &[&str]) -> serde_json::Value {
    let o = bin().args(args).output().unwrap();
    assert!(
        o.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    serde_json::from_slice(&o.stdout).unwrap_or(serde_json::Value::Null)
}

/// Runs the binary, which must exit with code 1, `needle` in its message and no panic; the
/// message.
pub fn fails(args: &[&str], needle: &str) -> String {
    let o = bin().args(args).output().unwrap();
    let e = String::from_utf8_lossy(&o.stderr).into_owned();
    assert_eq!(o.status.code(), Some(1), "{args:?}: {e}");
    assert!(e.contains(needle), "{args:?}: expected {needle:?} in {e}");
    assert!(!e.contains("panicked"), "{e}");
    e
}

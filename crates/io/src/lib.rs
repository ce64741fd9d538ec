//! Safe outputs, the one place where touchtrack decides how a result reaches the disk.
//!
//! Every command's output is either a single file ([`write_file`], [`write_file_with`]) or a
//! folder ([`OutputDir`]). Both are built under a hidden temporary sibling (the `tempfile`
//! crate) and moved into place by a rename at the very end, so a reader never sees half an
//! output and a failed or killed run leaves any previous output as it was. An existing output
//! is replaced only when the caller passes [`Overwrite::Replace`] (the CLI's `--force`);
//! symbolic links, FIFOs, sockets and devices are never replaced; and
//! [`check_outside_inputs`] refuses an output that is, contains or lies inside one of the
//! command's inputs, since replacing it would delete the input.
//!
//! ```
//! use touchtrack_io::{write_file, Overwrite};
//! let path = std::env::temp_dir().join(format!("touchtrack-io-doc-{}.txt", std::process::id()));
//! write_file(&path, b"first", Overwrite::Refuse)?;
//! // A second write needs permission to replace, and then swaps the file whole.
//! assert!(write_file(&path, b"second", Overwrite::Refuse).is_err());
//! write_file(&path, b"second", Overwrite::Replace)?;
//! assert_eq!(std::fs::read(&path)?, b"second");
//! # std::fs::remove_file(&path)?;
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

#![warn(missing_docs)]

use std::io::Write;
use std::path::{Component, Path, PathBuf};

/// An output cannot be written safely.
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    /// The output exists and replacing it was not asked for.
    #[error("{} already exists; pass --force to replace it", path.display())]
    Exists {
        /// The existing output.
        path: PathBuf,
    },
    /// The output path names something that is not a regular file or folder.
    #[error(
        "{} is {kind}; refusing to replace it (an output must be a regular file or folder)",
        path.display()
    )]
    NotRegular {
        /// The path.
        path: PathBuf,
        /// What it is ("a symbolic link", "a FIFO, socket or device", "a folder" …).
        kind: &'static str,
    },
    /// The output would overwrite one of the command's inputs.
    #[error(
        "output {} {relation} input {}; choose an output outside the inputs",
        output.display(),
        input.display()
    )]
    OverlapsInput {
        /// The output.
        output: PathBuf,
        /// The input it overlaps.
        input: PathBuf,
        /// "is the same path as", "is inside" or "contains".
        relation: &'static str,
    },
    /// The operating system refused.
    #[error("{}: {source}", path.display())]
    Io {
        /// The path involved.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
}

fn io_error(path: &Path) -> impl FnOnce(std::io::Error) -> OutputError + '_ {
    move |source| OutputError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// What to do when the output already exists.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Overwrite {
    /// Fail with [`OutputError::Exists`] (the default).
    #[default]
    Refuse,
    /// Replace it, atomically, once the new output is complete (`--force`).
    Replace,
}

impl Overwrite {
    /// `Replace` when `force` is set.
    pub fn from_force(force: bool) -> Overwrite {
        if force {
            Overwrite::Replace
        } else {
            Overwrite::Refuse
        }
    }
}

/// What an existing output path is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ExistingKind {
    /// A regular file.
    File,
    /// A folder.
    Dir,
}

/// Checks that `path` may receive an output: absent, or a regular file or folder that
/// `overwrite` allows replacing. Returns what is there now.
pub fn check_target(
    path: &Path,
    overwrite: Overwrite,
) -> Result<Option<ExistingKind>, OutputError> {
    let meta = match std::fs::symlink_metadata(path) {
        Ok(m) => m,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(io_error(path)(e)),
    };
    let ft = meta.file_type();
    let kind = if ft.is_symlink() {
        return Err(OutputError::NotRegular {
            path: path.to_path_buf(),
            kind: "a symbolic link",
        });
    } else if ft.is_file() {
        ExistingKind::File
    } else if ft.is_dir() {
        ExistingKind::Dir
    } else {
        return Err(OutputError::NotRegular {
            path: path.to_path_buf(),
            kind: "a FIFO, socket or device",
        });
    };
    match overwrite {
        Overwrite::Refuse => Err(OutputError::Exists {
            path: path.to_path_buf(),
        }),
        Overwrite::Replace => Ok(Some(kind)),
    }
}

/// `path` made absolute, with its longest existing prefix resolved (links, `..`), so two
/// spellings of one place compare equal even when the tail does not exist yet.
fn resolved(path: &Path) -> Result<PathBuf, OutputError> {
    let abs = std::path::absolute(path).map_err(io_error(path))?;
    let mut tail: Vec<Component> = Vec::new();
    let mut head = abs.as_path();
    loop {
        if let Ok(c) = head.canonicalize() {
            let mut out = c;
            for part in tail.iter().rev() {
                match part {
                    Component::ParentDir => {
                        out.pop();
                    }
                    Component::CurDir => {}
                    other => out.push(other.as_os_str()),
                }
            }
            return Ok(out);
        }
        match (head.parent(), head.components().next_back()) {
            (Some(parent), Some(last)) => {
                tail.push(last);
                head = parent;
            }
            _ => return Ok(abs),
        }
    }
}

/// Refuses an `output` that is, lies inside, or contains one of `inputs` (replacing it
/// would delete the input).
pub fn check_outside_inputs(output: &Path, inputs: &[&Path]) -> Result<(), OutputError> {
    let out = resolved(output)?;
    for input in inputs {
        let inp = resolved(input)?;
        let relation = if out == inp {
            "is the same path as"
        } else if out.starts_with(&inp) {
            "is inside"
        } else if inp.starts_with(&out) {
            "contains"
        } else {
            continue;
        };
        return Err(OutputError::OverlapsInput {
            output: output.to_path_buf(),
            input: input.to_path_buf(),
            relation,
        });
    }
    Ok(())
}

/// The folder holding `path` (`.` for a bare name) and `path`'s last component.
fn parent_and_name(path: &Path) -> Result<(PathBuf, String), OutputError> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .ok_or_else(|| OutputError::NotRegular {
            path: path.to_path_buf(),
            kind: "not a file or folder name",
        })?;
    let parent = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    std::fs::create_dir_all(&parent).map_err(io_error(&parent))?;
    Ok((parent, name))
}

/// A temporary-name builder with a prefix, and the permissions of an ordinary file or folder
/// (0644 / 0755) rather than tempfile's private 0600 / 0700: the output is the user's file,
/// not a secret.
fn builder(prefix: &str, mode: u32) -> tempfile::Builder<'_, 'static> {
    let mut b = tempfile::Builder::new();
    b.prefix(prefix);
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        b.permissions(std::fs::Permissions::from_mode(mode));
    }
    #[cfg(not(unix))]
    let _ = mode;
    b
}

/// A fresh name beside `target` for moving the old output aside during the swap.
fn aside_name(parent: &Path, name: &str) -> PathBuf {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.subsec_nanos())
        .unwrap_or(0);
    let mut i = 0u32;
    loop {
        let p = parent.join(format!(".{name}.old-{}-{nanos}-{i}", std::process::id()));
        if std::fs::symlink_metadata(&p).is_err() {
            return p;
        }
        i += 1;
    }
}

/// Moves `staged` onto `target`, putting an existing `target` aside first and deleting it
/// only once the new one is in place (restoring it if the second rename fails).
fn swap_in(
    staged: &Path,
    target: &Path,
    existing: Option<ExistingKind>,
) -> Result<(), OutputError> {
    let Some(kind) = existing else {
        return std::fs::rename(staged, target).map_err(io_error(target));
    };
    let (parent, name) = parent_and_name(target)?;
    let aside = aside_name(&parent, &name);
    std::fs::rename(target, &aside).map_err(io_error(target))?;
    if let Err(e) = std::fs::rename(staged, target) {
        let _ = std::fs::rename(&aside, target);
        return Err(io_error(target)(e));
    }
    let removed = match kind {
        ExistingKind::Dir => std::fs::remove_dir_all(&aside),
        ExistingKind::File => std::fs::remove_file(&aside),
    };
    removed.map_err(io_error(&aside))
}

/// Writes a whole file atomically: `fill` writes into a temporary sibling, which replaces
/// `path` only when `fill` succeeded (and `overwrite` allows replacing an existing file).
pub fn write_file_with(
    path: &Path,
    overwrite: Overwrite,
    fill: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
) -> Result<(), OutputError> {
    if check_target(path, overwrite)? == Some(ExistingKind::Dir) {
        return Err(OutputError::NotRegular {
            path: path.to_path_buf(),
            kind: "a folder",
        });
    }
    let (parent, name) = parent_and_name(path)?;
    let prefix = format!(".{name}.tmp-");
    let mut tmp = builder(&prefix, 0o644)
        .tempfile_in(&parent)
        .map_err(io_error(&parent))?;
    {
        let mut w = std::io::BufWriter::new(tmp.as_file_mut());
        fill(&mut w).map_err(io_error(path))?;
        w.flush().map_err(io_error(path))?;
    }
    // Re-check just before the rename: something may have appeared at `path` meanwhile.
    check_target(path, overwrite)?;
    tmp.persist(path).map_err(|e| io_error(path)(e.error))?;
    Ok(())
}

/// Writes `bytes` to `path` atomically (see [`write_file_with`]).
pub fn write_file(path: &Path, bytes: &[u8], overwrite: Overwrite) -> Result<(), OutputError> {
    write_file_with(path, overwrite, |w| w.write_all(bytes))
}

/// An output folder under construction: fill [`OutputDir::path`], then [`OutputDir::commit`]
/// swaps it into place. Dropped without a commit, the temporary folder is deleted and the
/// target is untouched.
#[derive(Debug)]
pub struct OutputDir {
    target: PathBuf,
    overwrite: Overwrite,
    staging: tempfile::TempDir,
}

impl OutputDir {
    /// Starts building `target`, failing now (before any work) if it may not be written.
    pub fn create(target: &Path, overwrite: Overwrite) -> Result<OutputDir, OutputError> {
        check_target(target, overwrite)?;
        let (parent, name) = parent_and_name(target)?;
        let prefix = format!(".{name}.tmp-");
        let staging = builder(&prefix, 0o755)
            .tempdir_in(&parent)
            .map_err(io_error(&parent))?;
        Ok(OutputDir {
            target: target.to_path_buf(),
            overwrite,
            staging,
        })
    }

    /// The staging folder to write into.
    pub fn path(&self) -> &Path {
        self.staging.path()
    }

    /// Where the folder goes on commit.
    pub fn target(&self) -> &Path {
        &self.target
    }

    /// Moves the finished folder into place and returns its path.
    pub fn commit(self) -> Result<PathBuf, OutputError> {
        let existing = check_target(&self.target, self.overwrite)?;
        let staged = self.staging.keep();
        if let Err(e) = swap_in(&staged, &self.target, existing) {
            let _ = std::fs::remove_dir_all(&staged);
            return Err(e);
        }
        Ok(self.target)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hidden_entries(dir: &Path) -> Vec<String> {
        std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n.starts_with('.'))
            .collect()
    }

    #[test]
    fn folder_is_refused_then_replaced_with_force() {
        let root = tempfile::tempdir().unwrap();
        let target = root.path().join("out");
        std::fs::create_dir(&target).unwrap();
        std::fs::write(target.join("keep.txt"), b"old").unwrap();
        let e = OutputDir::create(&target, Overwrite::Refuse).unwrap_err();
        assert!(matches!(e, OutputError::Exists { .. }), "{e}");
        assert!(e.to_string().contains("--force"));
        let out = OutputDir::create(&target, Overwrite::Replace).unwrap();
        std::fs::write(out.path().join("new.txt"), b"new").unwrap();
        assert!(target.join("keep.txt").exists(), "untouched until commit");
        out.commit().unwrap();
        assert!(!target.join("keep.txt").exists());
        assert_eq!(std::fs::read(target.join("new.txt")).unwrap(), b"new");
        assert!(hidden_entries(root.path()).is_empty());
    }

    #[test]
    fn dropped_folder_leaves_nothing() {
        let root = tempfile::tempdir().unwrap();
        let target = root.path().join("out");
        {
            let out = OutputDir::create(&target, Overwrite::Refuse).unwrap();
            std::fs::write(out.path().join("x"), b"x").unwrap();
        }
        assert!(!target.exists());
        assert!(hidden_entries(root.path()).is_empty());
    }

    #[test]
    fn failed_file_write_keeps_the_old_file_and_no_temp() {
        let root = tempfile::tempdir().unwrap();
        let path = root.path().join("f.txt");
        std::fs::write(&path, b"old").unwrap();
        let e = write_file_with(&path, Overwrite::Replace, |w| {
            w.write_all(b"half")?;
            Err(std::io::Error::other("boom"))
        })
        .unwrap_err();
        assert!(e.to_string().contains("boom"));
        assert_eq!(std::fs::read(&path).unwrap(), b"old");
        assert!(hidden_entries(root.path()).is_empty());
        assert!(write_file(&path, b"new", Overwrite::Refuse).is_err());
        write_file(&path, b"new", Overwrite::Replace).unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"new");
    }

    #[cfg(unix)]
    #[test]
    fn links_and_fifos_are_never_replaced() {
        let root = tempfile::tempdir().unwrap();
        let real = root.path().join("real");
        std::fs::write(&real, b"data").unwrap();
        let link = root.path().join("link");
        std::os::unix::fs::symlink(&real, &link).unwrap();
        let e = write_file(&link, b"x", Overwrite::Replace).unwrap_err();
        assert!(e.to_string().contains("symbolic link"), "{e}");
        assert!(std::fs::symlink_metadata(&link)
            .unwrap()
            .file_type()
            .is_symlink());
        let fifo = root.path().join("fifo");
        let ok = std::process::Command::new("mkfifo").arg(&fifo).status();
        if ok.is_ok_and(|s| s.success()) {
            let e = write_file(&fifo, b"x", Overwrite::Replace).unwrap_err();
            assert!(e.to_string().contains("FIFO"), "{e}");
        }
        assert_eq!(std::fs::read(&real).unwrap(), b"data");
    }

    #[test]
    fn outputs_overlapping_inputs_are_refused() {
        let root = tempfile::tempdir().unwrap();
        let data = root.path().join("data");
        std::fs::create_dir_all(data.join("disc")).unwrap();
        let same = data.join("disc").join("..");
        for (out, relation) in [
            (same.clone(), "same path"),
            (data.join("report"), "inside"),
            (data.join("new/deeper"), "inside"),
            (root.path().to_path_buf(), "contains"),
        ] {
            let e = check_outside_inputs(&out, &[&data]).unwrap_err();
            assert!(e.to_string().contains(relation), "{out:?}: {e}");
        }
        check_outside_inputs(&root.path().join("elsewhere"), &[&data]).unwrap();
        check_outside_inputs(&root.path().join("data2"), &[&data]).unwrap();
    }
}

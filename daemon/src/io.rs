//! Atomic output: files and folders are written under a temporary name and renamed when
//! complete, so a half-written result is never taken for a whole one.

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};

/// Errors writing outputs.
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    /// An I/O operation on `path` failed.
    #[error("{what} '{path}'")]
    Io {
        /// What was being done.
        what: &'static str,
        /// The path involved.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
}

fn io_err<'a>(
    what: &'static str,
    path: &'a Path,
) -> impl FnOnce(std::io::Error) -> OutputError + 'a {
    move |source| OutputError::Io {
        what,
        path: path.to_path_buf(),
        source,
    }
}

fn temp_sibling(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    path.with_file_name(format!(".{name}.tmp-{}", std::process::id()))
}

/// Writes `bytes` to `path` atomically (temporary sibling, fsync, rename).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), OutputError> {
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        fs::create_dir_all(parent).map_err(io_err("cannot create folder", parent))?;
    }
    let tmp = temp_sibling(path);
    let result = (|| {
        let mut f = fs::File::create(&tmp).map_err(io_err("cannot create", &tmp))?;
        f.write_all(bytes).map_err(io_err("cannot write", &tmp))?;
        f.sync_all().map_err(io_err("cannot sync", &tmp))?;
        fs::rename(&tmp, path).map_err(io_err("cannot rename into", path))
    })();
    if result.is_err() {
        let _ = fs::remove_file(&tmp);
    }
    result
}

/// A folder that is built under a temporary name and appears under its final name only
/// when [`AtomicDir::commit`] is called. Dropping it uncommitted removes the partial folder.
#[derive(Debug)]
pub struct AtomicDir {
    tmp: PathBuf,
    target: PathBuf,
    committed: bool,
}

impl AtomicDir {
    /// Starts building `target`. Its parent is created; a stale temporary folder from an
    /// earlier crashed run of this process id is removed.
    pub fn new(target: &Path) -> Result<Self, OutputError> {
        if let Some(parent) = target.parent().filter(|p| !p.as_os_str().is_empty()) {
            fs::create_dir_all(parent).map_err(io_err("cannot create folder", parent))?;
        }
        let tmp = temp_sibling(target);
        if tmp.exists() {
            fs::remove_dir_all(&tmp).map_err(io_err("cannot remove stale", &tmp))?;
        }
        fs::create_dir_all(&tmp).map_err(io_err("cannot create folder", &tmp))?;
        Ok(AtomicDir {
            tmp,
            target: target.to_path_buf(),
            committed: false,
        })
    }

    /// The temporary folder to write into.
    pub fn path(&self) -> &Path {
        &self.tmp
    }

    /// Moves the finished folder to its final name, replacing an older one.
    pub fn commit(mut self) -> Result<PathBuf, OutputError> {
        if self.target.exists() {
            let old = self.target.with_file_name(format!(
                ".{}.old-{}",
                self.target
                    .file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or_default(),
                std::process::id()
            ));
            fs::rename(&self.target, &old).map_err(io_err("cannot move aside", &self.target))?;
            fs::rename(&self.tmp, &self.target)
                .map_err(io_err("cannot rename into", &self.target))?;
            fs::remove_dir_all(&old).map_err(io_err("cannot remove", &old))?;
        } else {
            fs::rename(&self.tmp, &self.target)
                .map_err(io_err("cannot rename into", &self.target))?;
        }
        self.committed = true;
        Ok(self.target.clone())
    }
}

impl Drop for AtomicDir {
    fn drop(&mut self) {
        if !self.committed {
            let _ = fs::remove_dir_all(&self.tmp);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn atomic_file_and_dir() {
        let dir = tempfile::tempdir().expect("tempdir");
        let f = dir.path().join("a/b.txt");
        write_atomic(&f, b"hello").expect("write");
        assert_eq!(fs::read(&f).expect("read"), b"hello");
        write_atomic(&f, b"bye").expect("rewrite");
        assert_eq!(fs::read(&f).expect("read"), b"bye");

        let target = dir.path().join("out");
        {
            let d = AtomicDir::new(&target).expect("dir");
            fs::write(d.path().join("x"), b"1").expect("x");
            assert!(!target.exists(), "not visible before commit");
        }
        assert!(!target.exists(), "dropped uncommitted leaves nothing");
        let d = AtomicDir::new(&target).expect("dir");
        fs::write(d.path().join("x"), b"2").expect("x");
        d.commit().expect("commit");
        assert_eq!(fs::read(target.join("x")).expect("read"), b"2");
        let leftovers: Vec<_> = fs::read_dir(dir.path()).expect("ls").flatten().collect();
        assert_eq!(leftovers.len(), 2, "only a/ and out/ remain");
    }

    #[test]
    fn unwritable_output_is_an_error() {
        let r = write_atomic(Path::new("/proc/oneshot-cannot/x"), b"1");
        assert!(r.is_err());
    }
}

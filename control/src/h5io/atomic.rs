//! Whole-file writes: the content goes to a temporary file beside the
//! target (same directory, so the rename stays on one file system), which
//! is then renamed over the target. Readers see the old file or the new
//! one, never a half-written one; on failure the temporary file is removed
//! and the target is left as it was.

use super::error::FileError;
use super::integrity::{USERBLOCK, seal};
use std::error::Error;
use std::path::{Path, PathBuf};

/// The temporary sibling of `path`: `.<name>.tmp-<pid>` (hidden, and
/// distinct per process so two writers never share one).
pub fn tmp_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "out".into());
    path.with_file_name(format!(".{name}.tmp-{}", std::process::id()))
}

/// Runs `write` on the temporary path and renames the result onto `path`.
/// Any error (hdf5, io, anyhow, ...) converts with `?` inside `write`.
pub fn write_atomic<T, F>(path: &Path, write: F) -> Result<T, FileError>
where
    F: FnOnce(&Path) -> Result<T, Box<dyn Error>>,
{
    let tmp = tmp_path(path);
    match write(&tmp) {
        Ok(v) => match std::fs::rename(&tmp, path) {
            Ok(()) => Ok(v),
            Err(e) => {
                let _ = std::fs::remove_file(&tmp);
                Err(FileError::new(
                    path,
                    format!("cannot move the written file into place: {e}"),
                ))
            }
        },
        Err(e) => {
            let _ = std::fs::remove_file(&tmp);
            Err(FileError::new(path, format!("cannot write: {e}")))
        }
    }
}

/// Writes `bytes` to `path` atomically.
pub fn write_bytes_atomic(path: &Path, bytes: &[u8]) -> Result<(), FileError> {
    write_atomic(path, |tmp| Ok(std::fs::write(tmp, bytes)?))
}

/// Writes `text` to `path` atomically.
pub fn write_text_atomic(path: &Path, text: &str) -> Result<(), FileError> {
    write_bytes_atomic(path, text.as_bytes())
}

/// Creates an HDF5 file at the temporary path, lets `write` fill it, closes
/// it (so everything is on disk), writes its checksum into its userblock
/// ([`super::integrity`]) and renames it onto `path`.
pub fn write_h5_atomic<T, F>(path: &Path, write: F) -> Result<T, FileError>
where
    F: FnOnce(&hdf5::File) -> Result<T, Box<dyn Error>>,
{
    write_atomic(path, |tmp| {
        let f = hdf5::File::with_options()
            .with_fcpl(|p| p.userblock(USERBLOCK))
            .create(tmp)?;
        let v = write(&f)?;
        f.close()?;
        seal(tmp)?;
        Ok(v)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::h5io::{read_str_attr, write_str_attr};

    fn names(dir: &Path) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    #[test]
    fn writes_leave_only_the_target() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.txt");
        write_text_atomic(&p, "one").unwrap();
        write_text_atomic(&p, "two").unwrap();
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "two");
        let h = dir.path().join("b.h5");
        let n = write_h5_atomic(&h, |f| {
            write_str_attr(f, "kind", "test")?;
            Ok(3)
        })
        .unwrap();
        assert_eq!(n, 3);
        let f = hdf5::File::open(&h).unwrap();
        assert_eq!(read_str_attr(&f, "kind").unwrap(), "test");
        assert_eq!(names(dir.path()), ["a.txt", "b.h5"]);
    }

    #[test]
    fn a_failing_writer_leaves_neither_target_nor_temporary_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("new.h5");
        let e = write_h5_atomic(&p, |f| {
            write_str_attr(f, "half", "written")?;
            Err::<(), _>("the writer gave up".into())
        })
        .unwrap_err();
        assert_eq!(e.path, p);
        assert!(e.to_string().contains("new.h5"), "{e}");
        assert!(e.msg.contains("the writer gave up"), "{e}");
        assert!(names(dir.path()).is_empty());
        // An hdf5 error from inside the writer does the same.
        let e = write_h5_atomic(&p, |f| {
            write_str_attr(f, "x", "1")?;
            write_str_attr(f, "x", "2")?;
            Ok(())
        })
        .unwrap_err();
        assert!(e.msg.starts_with("cannot write: "), "{e}");
        assert!(names(dir.path()).is_empty());
    }

    #[test]
    fn a_failure_keeps_the_old_target_whole() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("keep.txt");
        write_text_atomic(&p, "old").unwrap();
        let e = write_atomic(&p, |tmp| {
            std::fs::write(tmp, "partial")?;
            Err::<(), _>("failed after writing".into())
        })
        .unwrap_err();
        assert!(e.msg.contains("failed after writing"));
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "old");
        assert_eq!(names(dir.path()), ["keep.txt"]);
    }

    #[test]
    fn a_failed_rename_removes_the_temporary_file() {
        let dir = tempfile::tempdir().unwrap();
        // A non-empty directory cannot be replaced by a file.
        let p = dir.path().join("target");
        std::fs::create_dir(&p).unwrap();
        std::fs::write(p.join("inside"), "x").unwrap();
        let e = write_text_atomic(&p, "text").unwrap_err();
        assert!(
            e.msg.contains("cannot move the written file into place"),
            "{e}"
        );
        assert_eq!(names(dir.path()), ["target"]);
        // A missing directory fails at the write, naming the target.
        let q = dir.path().join("no/such/dir/f.txt");
        let e = write_text_atomic(&q, "text").unwrap_err();
        assert_eq!(e.path, q);
    }
}

//! Atomic file replacement: a reader (or a crash) sees the old file or the whole new one.
//!
//! The bytes go to a uniquely named temporary file in the target's directory
//! (`tempfile::NamedTempFile`), which is synced, renamed over the target
//! (`NamedTempFile::persist`, rename(2)) and then the directory is synced so that the rename
//! itself survives a power cut (as SQLite and PostgreSQL do: fsync(2) on the directory).
//! The new file gets the mode `File::create` would give it (0o666 less the umask), not
//! tempfile's private 0o600.

use std::io::Write as _;
use std::path::Path;

/// Replaces `path` with `bytes` atomically (see the module documentation). On any error the
/// target is untouched and the temporary file removed.
pub fn write(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let mut tmp = like_file_create().tempfile_in(dir)?;
    tmp.write_all(bytes)?;
    tmp.as_file().sync_all()?;
    tmp.persist(path).map_err(|e| e.error)?;
    sync_dir(dir)
}

/// A temporary file's builder whose files are made as `File::create` makes them: on Unix
/// mode 0o666, which open(2) masks with the umask (tempfile's default is 0o600, which would
/// leave a replaced file readable by its owner only).
fn like_file_create() -> tempfile::Builder<'static, 'static> {
    #[allow(unused_mut)]
    let mut builder = tempfile::Builder::new();
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt as _;
        builder.permissions(std::fs::Permissions::from_mode(0o666));
    }
    builder
}

/// Syncs a directory's entries (the rename) to disk; a no-op where directories cannot be
/// opened as files (Windows).
fn sync_dir(dir: &Path) -> std::io::Result<()> {
    #[cfg(unix)]
    std::fs::File::open(dir)?.sync_all()?;
    #[cfg(not(unix))]
    let _ = dir;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn replaces_the_file_and_leaves_no_temporary_behind() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("K_T_R.txt");
        write(&path, b"old").unwrap();
        write(&path, b"new").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"new");
        let names: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, [std::ffi::OsString::from("K_T_R.txt")]);
    }

    #[cfg(unix)]
    #[test]
    fn the_file_gets_the_mode_file_create_gives() {
        use std::os::unix::fs::PermissionsExt as _;
        let dir = tempfile::tempdir().unwrap();
        let (path, plain) = (dir.path().join("a.mrml"), dir.path().join("b.mrml"));
        write(&path, b"x").unwrap();
        std::fs::File::create(&plain).unwrap();
        let mode = |p: &Path| std::fs::metadata(p).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode(&path), mode(&plain));
    }

    #[test]
    fn a_missing_directory_is_an_error_and_writes_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("no/such/dir/x.txt");
        let e = write(&path, b"x").unwrap_err();
        assert_eq!(e.kind(), std::io::ErrorKind::NotFound);
        assert!(!path.exists());
    }
}

//! Disk space held back for what must be written when the disk fills up: the end of a
//! recording (its last chunk, its index and footer) and the run's `summary.json`.
//!
//! The space is allocated to the file itself, past its end (`fallocate` with
//! `FALLOC_FL_KEEP_SIZE`): appends land in blocks the file already owns, so another
//! writer filling the disk (the Rerun recording, a log, another program) cannot take it.
//! A file system without `fallocate` gets no reserve; everything else still works.

use std::fs::File;
use std::io::{self, Write};
use std::path::{Path, PathBuf};

use nix::errno::Errno;
use nix::fcntl::{FallocateFlags, fallocate};

/// Whether an I/O error means the disk (or the user's quota) is full.
pub fn is_disk_full(e: &io::Error) -> bool {
    matches!(e.raw_os_error(), Some(libc::ENOSPC) | Some(libc::EDQUOT))
}

/// Bytes an unprivileged process may still write on the file system holding `path`.
pub fn free_bytes(path: &Path) -> Option<u64> {
    let st = nix::sys::statvfs::statvfs(path).ok()?;
    Some(st.blocks_available() as u64 * st.fragment_size() as u64)
}

/// Allocates `bytes` to `file` from offset `from` without changing its length. `Ok(false)`:
/// the file system cannot preallocate (nothing is held); an error is a full disk.
pub fn hold(file: &File, from: u64, bytes: u64) -> io::Result<bool> {
    let (Ok(from), Ok(len)) = (i64::try_from(from), i64::try_from(bytes)) else {
        return Err(io::Error::from(io::ErrorKind::InvalidInput));
    };
    match fallocate(file, FallocateFlags::FALLOC_FL_KEEP_SIZE, from, len) {
        Ok(()) => Ok(true),
        Err(Errno::EOPNOTSUPP | Errno::ENOSYS) => Ok(false),
        Err(e) => Err(io::Error::from(e)),
    }
}

/// Gives back what [`hold`] allocated past the end of `file`.
pub fn release(file: &File) -> io::Result<()> {
    let len = file.metadata()?.len();
    // Truncating to the current length frees the blocks past the end on Linux's file
    // systems (ext4, xfs, btrfs, tmpfs).
    file.set_len(len)
}

/// A file written once, at the end, into space held from the start: `summary.json`.
///
/// The text goes to a hidden file beside the target, whose space was allocated when the
/// run began, and is renamed over the target once complete: a reader sees the whole file
/// or none, and a disk that filled during the run still has room for it.
#[derive(Debug)]
pub struct ReservedFile {
    target: PathBuf,
    partial: PathBuf,
    file: File,
}

impl ReservedFile {
    /// Creates the hidden file for `target` and holds `bytes` for it.
    pub fn create(target: &Path, bytes: u64) -> io::Result<Self> {
        let name = target
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let partial = target.with_file_name(format!(".{name}.partial"));
        let file = File::create(&partial)?;
        hold(&file, 0, bytes)?;
        Ok(Self {
            target: target.to_path_buf(),
            partial,
            file,
        })
    }

    /// Writes `text`, flushes it to the disk and renames it to the target.
    pub fn commit(mut self, text: &[u8]) -> io::Result<()> {
        self.file.write_all(text)?;
        self.file.set_len(text.len() as u64)?;
        self.file.sync_all()?;
        std::fs::rename(&self.partial, &self.target)
    }

    /// The hidden file, for messages.
    pub fn partial_path(&self) -> &Path {
        &self.partial
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_reserved_file_appears_only_when_committed() {
        let dir = std::env::temp_dir().join(format!("reflex-reserved-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let target = dir.join("summary.json");
        let r = ReservedFile::create(&target, 1 << 16).unwrap();
        assert!(!target.exists());
        assert!(r.partial_path().exists());
        r.commit(b"{}").unwrap();
        assert_eq!(std::fs::read(&target).unwrap(), b"{}");
        assert!(!dir.join(".summary.json.partial").exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn held_space_is_past_the_end_and_released() {
        let path = std::env::temp_dir().join(format!("reflex-hold-{}", std::process::id()));
        let f = File::create(&path).unwrap();
        if hold(&f, 0, 1 << 20).unwrap() {
            use std::os::unix::fs::MetadataExt;
            assert_eq!(f.metadata().unwrap().len(), 0);
            assert!(f.metadata().unwrap().blocks() * 512 >= 1 << 20);
            release(&f).unwrap();
            assert!(f.metadata().unwrap().blocks() * 512 < 1 << 20);
        }
        std::fs::remove_file(&path).unwrap();
    }
}

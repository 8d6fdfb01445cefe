//! Reading the files absd is pointed at (config, DBC, scenario) with a size
//! limit and only if they are regular files.
//!
//! Why: a config or DBC path is an input like any other. `/dev/zero` or
//! `/dev/urandom` would be read until memory runs out, a FIFO would block
//! start-up forever, and a 38 MiB config took 405 MB to parse. The limit is
//! checked while reading (a file growing after the metadata check is cut off
//! at the limit, not trusted), and the type on the opened handle (no race
//! between a check on the path and the open).

use std::io::Read;
use std::path::Path;

/// Largest configuration file (`absd run`, `absd check-config`).
pub const CONFIG_MAX_BYTES: u64 = 1 << 20;
/// Largest DBC file: the largest of the 58 opendbc vehicles is about 1 MiB.
pub const DBC_MAX_BYTES: u64 = 16 << 20;
/// Largest `absd sim` scenario file.
pub const SCENARIO_MAX_BYTES: u64 = 1 << 20;

/// Why a file was not read.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    #[error("{0}")]
    Io(#[from] std::io::Error),
    #[error("not a regular file (a {0}); absd reads only regular files")]
    NotRegular(&'static str),
    #[error("larger than the limit of {limit} bytes")]
    TooLarge { limit: u64 },
    #[error("not UTF-8 text")]
    NotUtf8,
}

impl ReadError {
    /// True when the file could not be opened (missing, no permission), as
    /// opposed to opened and found unusable.
    pub fn is_not_found(&self) -> bool {
        matches!(self, ReadError::Io(e) if e.kind() == std::io::ErrorKind::NotFound)
    }
}

fn kind(ft: std::fs::FileType) -> &'static str {
    use std::os::unix::fs::FileTypeExt;
    if ft.is_dir() {
        "directory"
    } else if ft.is_char_device() {
        "character device"
    } else if ft.is_block_device() {
        "block device"
    } else if ft.is_fifo() {
        "FIFO"
    } else if ft.is_socket() {
        "socket"
    } else {
        "special file"
    }
}

/// Reads a regular file of at most `limit` bytes (symlinks are followed).
pub fn read_regular(path: &Path, limit: u64) -> Result<Vec<u8>, ReadError> {
    use std::os::unix::fs::OpenOptionsExt;
    // O_NONBLOCK: opening a FIFO must not wait for a writer; it is refused below.
    let f = std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NONBLOCK)
        .open(path)?;
    let md = f.metadata()?;
    if !md.file_type().is_file() {
        return Err(ReadError::NotRegular(kind(md.file_type())));
    }
    if md.len() > limit {
        return Err(ReadError::TooLarge { limit });
    }
    let mut buf = Vec::with_capacity(md.len() as usize);
    f.take(limit + 1).read_to_end(&mut buf)?;
    if buf.len() as u64 > limit {
        return Err(ReadError::TooLarge { limit });
    }
    Ok(buf)
}

/// [`read_regular`] for UTF-8 text.
pub fn read_regular_text(path: &Path, limit: u64) -> Result<String, ReadError> {
    String::from_utf8(read_regular(path, limit)?).map_err(|_| ReadError::NotUtf8)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn refuses_devices_directories_and_big_files() {
        assert!(matches!(
            read_regular(Path::new("/dev/zero"), 100),
            Err(ReadError::NotRegular("character device"))
        ));
        assert!(matches!(
            read_regular(Path::new("/"), 100),
            Err(ReadError::NotRegular("directory"))
        ));
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("f");
        std::fs::write(&p, [b'x'; 101]).unwrap();
        assert!(matches!(
            read_regular(&p, 100),
            Err(ReadError::TooLarge { limit: 100 })
        ));
        assert_eq!(read_regular(&p, 101).unwrap().len(), 101);
        std::fs::write(&p, [0xFF, 0xFE]).unwrap();
        assert!(matches!(
            read_regular_text(&p, 100),
            Err(ReadError::NotUtf8)
        ));
        assert!(read_regular(&dir.path().join("missing"), 1)
            .unwrap_err()
            .is_not_found());
    }

    #[test]
    fn refuses_a_fifo_without_blocking() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("fifo");
        let c = std::ffi::CString::new(p.as_os_str().as_encoded_bytes()).unwrap();
        assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
        assert!(matches!(
            read_regular(&p, 100),
            Err(ReadError::NotRegular("FIFO"))
        ));
    }
}

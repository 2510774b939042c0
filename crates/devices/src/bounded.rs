//! Reading a file whole, but never more than a stated number of bytes: a
//! path given by a person may name `/dev/zero`, a FIFO fed forever or a
//! file far larger than anything the program means to hold in memory.

use std::fs::File;
use std::io::{self, Read};
use std::path::Path;

/// Reads all of `path` when it holds at most `max_bytes` bytes.
///
/// A regular file larger than that is refused from its size, before a byte
/// is read; a stream (a FIFO, a character device) is read until it ends or
/// passes the limit, so an endless one is refused after `max_bytes + 1` bytes.
///
/// # Errors
/// The OS's error, or one of kind [`io::ErrorKind::FileTooLarge`] saying the limit.
pub fn read_file(path: &Path, max_bytes: u64) -> io::Result<Vec<u8>> {
    read_head_then_rest(path, max_bytes, 0, |_| Ok(()))
}

/// As [`read_file`], but looks at the first `head` bytes (fewer if the file is
/// shorter) before reading on, so `check` can refuse the wrong kind of file
/// without reading the rest of it.
///
/// # Errors
/// As [`read_file`], and the error `check` returns.
pub fn read_head_then_rest(
    path: &Path,
    max_bytes: u64,
    head: usize,
    check: impl FnOnce(&[u8]) -> io::Result<()>,
) -> io::Result<Vec<u8>> {
    let file = File::open(path)?;
    let meta = file.metadata()?;
    if meta.is_file() && meta.len() > max_bytes {
        return Err(too_large(max_bytes));
    }
    let mut capped = file.take(max_bytes.saturating_add(1));
    let mut bytes = Vec::new();
    (&mut capped).take(head as u64).read_to_end(&mut bytes)?;
    check(&bytes)?;
    capped.read_to_end(&mut bytes)?;
    if bytes.len() as u64 > max_bytes {
        return Err(too_large(max_bytes));
    }
    Ok(bytes)
}

/// The error for a file past its limit.
fn too_large(max_bytes: u64) -> io::Error {
    io::Error::new(
        io::ErrorKind::FileTooLarge,
        format!("larger than the {} allowed", bytes_text(max_bytes)),
    )
}

/// A byte count for a message: `1 MiB`, `256 MiB`, `3000 bytes`.
pub fn bytes_text(n: u64) -> String {
    const MIB: u64 = 1 << 20;
    const KIB: u64 = 1 << 10;
    if n >= MIB && n % MIB == 0 {
        format!("{} MiB", n / MIB)
    } else if n >= KIB && n % KIB == 0 {
        format!("{} KiB", n / KIB)
    } else {
        format!("{n} bytes")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn small_files_come_back_whole_and_large_ones_are_refused_by_size() {
        let dir = tempfile::tempdir().expect("temp dir");
        let p = dir.path().join("f");
        std::fs::write(&p, b"0123456789").expect("write");
        assert_eq!(read_file(&p, 10).expect("fits"), b"0123456789");
        let err = read_file(&p, 9).expect_err("too large");
        assert_eq!(err.kind(), io::ErrorKind::FileTooLarge);
        assert_eq!(err.to_string(), "larger than the 9 bytes allowed");
        assert_eq!(bytes_text(1 << 20), "1 MiB");
        assert_eq!(bytes_text(256 << 20), "256 MiB");
        assert_eq!(bytes_text(8 << 10), "8 KiB");
    }

    #[test]
    fn an_endless_stream_stops_at_the_limit() {
        let err = read_file(Path::new("/dev/zero"), 1 << 16).expect_err("endless");
        assert_eq!(err.kind(), io::ErrorKind::FileTooLarge, "{err}");
        // The head check sees the first bytes and can refuse before the rest is read.
        let err = read_head_then_rest(Path::new("/dev/zero"), u64::MAX, 8, |h| {
            assert_eq!(h, [0; 8]);
            Err(io::Error::new(io::ErrorKind::InvalidData, "zeros"))
        })
        .expect_err("refused by its head");
        assert_eq!(err.to_string(), "zeros");
    }
}

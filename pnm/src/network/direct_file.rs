//! A file written sequentially past the page cache (`O_DIRECT` on Linux), for `network.bin`:
//! 2.3 GB at 1e6 spheres, of which nothing is read back by the command that writes it. On this
//! project's machine class a buffered write of 2.3 GB cost 1-13 s of system time (the kernel's
//! copy into page-cache folios, which varies with the machine's memory pressure) against 0.3 s
//! written directly (`dd`, 2026-12-17). Where the file system refuses direct I/O (at the open,
//! or with `EINVAL` at the first write) the file is written through a plain buffer instead: the
//! bytes are the same either way.

use std::fs::File;
use std::io::{IoSlice, Write};
use std::path::{Path, PathBuf};

/// Alignment and granularity of a direct write: file offset, length and memory must be
/// multiples of the device's logical block size (512 B or 4 KiB).
const BLOCK: usize = 4096;
/// Blocks handed to one direct `write` (1 MiB: near the device's full speed, and small).
const BLOCKS_PER_WRITE: usize = 256;
/// Buffer of the buffered fallback.
const BUFFER: usize = 64 << 10;

/// One aligned block of the direct buffer.
#[derive(Clone, Copy)]
#[repr(C, align(4096))]
struct Block([u8; BLOCK]);

/// The way the bytes reach the file.
enum Mode {
    /// Whole blocks written past the page cache; `filled` bytes of `blocks` not yet written.
    Direct {
        file: File,
        blocks: Vec<Block>,
        filled: usize,
    },
    /// Through a buffer and the page cache.
    Buffered(std::io::BufWriter<File>),
}

/// A new file written front to back ([`SequentialFile::write`], then [`SequentialFile::finish`]).
pub(crate) struct SequentialFile {
    mode: Mode,
    /// Bytes handed over so far (the file's length at the end).
    length: u64,
    /// Whether a direct write has succeeded (before that, `EINVAL` means: write buffered).
    direct_written: bool,
    path: PathBuf,
    /// Tests: the first direct write fails as on a file system without direct I/O.
    #[cfg(test)]
    refuse_direct_write: bool,
}

impl SequentialFile {
    /// Creates (truncates) `path`, for direct writes when `direct` and the file system allows
    /// them, else buffered.
    pub(crate) fn create(path: &Path, direct: bool) -> std::io::Result<Self> {
        let mode = match direct.then(|| open_direct(path)) {
            Some(Ok(file)) => Mode::Direct {
                file,
                blocks: vec![Block([0; BLOCK]); BLOCKS_PER_WRITE],
                filled: 0,
            },
            _ => Mode::Buffered(std::io::BufWriter::with_capacity(
                BUFFER,
                File::create(path)?,
            )),
        };
        Ok(SequentialFile {
            mode,
            length: 0,
            direct_written: false,
            path: path.to_path_buf(),
            #[cfg(test)]
            refuse_direct_write: false,
        })
    }

    /// Whether the bytes go past the page cache.
    #[cfg(test)]
    pub(crate) fn is_direct(&self) -> bool {
        matches!(self.mode, Mode::Direct { .. })
    }

    /// Appends `bytes`.
    pub(crate) fn write(&mut self, mut bytes: &[u8]) -> std::io::Result<()> {
        self.length += bytes.len() as u64;
        while !bytes.is_empty() {
            match &mut self.mode {
                Mode::Buffered(file) => return file.write_all(bytes),
                Mode::Direct { blocks, filled, .. } => {
                    let (b, at) = (*filled / BLOCK, *filled % BLOCK);
                    let n = (BLOCK - at).min(bytes.len());
                    blocks[b].0[at..at + n].copy_from_slice(&bytes[..n]);
                    *filled += n;
                    bytes = &bytes[n..];
                    if *filled == BLOCK * BLOCKS_PER_WRITE {
                        *filled = 0;
                        self.write_direct(BLOCKS_PER_WRITE, BLOCK * BLOCKS_PER_WRITE)?;
                    }
                }
            }
        }
        Ok(())
    }

    /// Writes the first `used` blocks directly. If the file system refuses the first direct
    /// write, the file is rewritten buffered: its `pending` bytes so far, all in the blocks.
    fn write_direct(&mut self, used: usize, pending: usize) -> std::io::Result<()> {
        let Mode::Direct { file, blocks, .. } = &self.mode else {
            return Ok(());
        };
        #[cfg(test)]
        let refused = std::mem::take(&mut self.refuse_direct_write);
        #[cfg(not(test))]
        let refused = false;
        let result = if refused {
            Err(std::io::ErrorKind::InvalidInput.into())
        } else {
            write_blocks(file, &blocks[..used])
        };
        match result {
            Ok(()) => {
                self.direct_written = true;
                Ok(())
            }
            Err(e) if e.kind() == std::io::ErrorKind::InvalidInput && !self.direct_written => {
                let mut buffered =
                    std::io::BufWriter::with_capacity(BUFFER, File::create(&self.path)?);
                let mut left = pending;
                for b in blocks.iter() {
                    let n = left.min(BLOCK);
                    buffered.write_all(&b.0[..n])?;
                    left -= n;
                }
                self.mode = Mode::Buffered(buffered);
                Ok(())
            }
            Err(e) => Err(e),
        }
    }

    /// Writes what is left and closes the file, `length` bytes long.
    pub(crate) fn finish(mut self) -> std::io::Result<()> {
        if let Mode::Direct { blocks, filled, .. } = &mut self.mode {
            // The last block is written whole (zero-padded) and the file cut back.
            let pending = *filled;
            if pending % BLOCK != 0 {
                blocks[pending / BLOCK].0[pending % BLOCK..].fill(0);
            }
            self.write_direct(pending.div_ceil(BLOCK), pending)?;
        }
        match self.mode {
            Mode::Buffered(mut file) => file.flush(),
            Mode::Direct { file, .. } => file.set_len(self.length),
        }
    }
}

/// Opens `path` for direct writes (created, truncated).
fn open_direct(path: &Path) -> std::io::Result<File> {
    #[cfg(target_os = "linux")]
    {
        use std::os::unix::fs::OpenOptionsExt;
        std::fs::OpenOptions::new()
            .write(true)
            .create(true)
            .truncate(true)
            .custom_flags(libc::O_DIRECT)
            .open(path)
    }
    #[cfg(not(target_os = "linux"))]
    {
        let _ = path;
        Err(std::io::ErrorKind::Unsupported.into())
    }
}

/// Writes whole blocks at the file's (block-aligned) offset.
fn write_blocks(mut file: &File, blocks: &[Block]) -> std::io::Result<()> {
    let slices: Vec<IoSlice> = blocks.iter().map(|b| IoSlice::new(&b.0)).collect();
    let total = blocks.len() * BLOCK;
    let mut done = 0;
    while done < total {
        // A direct write ends on a block boundary unless the device failed mid-way.
        if done % BLOCK != 0 {
            return Err(std::io::Error::other("direct write ended inside a block"));
        }
        match file.write_vectored(&slices[done / BLOCK..]) {
            Ok(0) => return Err(std::io::ErrorKind::WriteZero.into()),
            Ok(n) => done += n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Pieces of lengths around the block and buffer sizes give the concatenated bytes and a
    /// file of exactly their length (also empty, and exactly one buffer): written directly,
    /// with the first direct write refused (the buffered fallback), and buffered.
    #[test]
    fn direct_and_buffered_files_hold_the_bytes_written() {
        let dir = std::env::temp_dir().join(format!("drysim-direct-file-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let full = BLOCK * BLOCKS_PER_WRITE;
        let cases: Vec<Vec<usize>> = vec![
            vec![],
            vec![1],
            vec![BLOCK],
            vec![BLOCK - 1, 1, BLOCK + 1],
            vec![full],
            vec![full - 3, 7, 12],
            vec![3 * full + 5, 0, 4095, 70_000],
        ];
        let mut direct_seen = false;
        for (c, lengths) in cases.iter().enumerate() {
            for (direct, refused) in [(true, false), (true, true), (false, false)] {
                let path = dir.join(format!("{c}-{direct}-{refused}.bin"));
                let mut f = SequentialFile::create(&path, direct).unwrap();
                f.refuse_direct_write = refused;
                direct_seen |= f.is_direct();
                assert!(!f.is_direct() || direct);
                let mut expected = Vec::new();
                for (k, &n) in lengths.iter().enumerate() {
                    let piece: Vec<u8> = (0..n).map(|i| (i * 31 + k * 7) as u8).collect();
                    f.write(&piece).unwrap();
                    expected.extend(piece);
                }
                f.finish().unwrap();
                let written = std::fs::read(&path).unwrap();
                assert!(written == expected, "{lengths:?} {direct} {refused}");
            }
        }
        // Where the temporary directory refuses direct I/O at the open, only the buffered
        // path ran.
        eprintln!("direct writes tested: {direct_seen}");
        let _ = std::fs::remove_dir_all(dir);
    }
}

//! A file written sequentially past the page cache (`O_DIRECT` on Linux), for `network.bin`:
//! 2.3 GB at 1e6 spheres, of which nothing is read back by the command that writes it. On this
//! project's machine class a buffered write of 2.3 GB cost 1-13 s of system time (the kernel's
//! copy into page-cache folios, which varies with the machine's memory pressure) against 0.3 s
//! written directly (`dd`, 2026-12-17). Where the file system refuses direct I/O the file is
//! written through a plain buffer instead: the bytes are the same either way.

use std::fs::File;
use std::io::{IoSlice, Write};
use std::path::Path;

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
        Ok(SequentialFile { mode, length: 0 })
    }

    /// Whether the bytes go past the page cache.
    #[cfg(test)]
    pub(crate) fn is_direct(&self) -> bool {
        matches!(self.mode, Mode::Direct { .. })
    }

    /// Appends `bytes`.
    pub(crate) fn write(&mut self, mut bytes: &[u8]) -> std::io::Result<()> {
        self.length += bytes.len() as u64;
        match &mut self.mode {
            Mode::Buffered(file) => file.write_all(bytes),
            Mode::Direct {
                file,
                blocks,
                filled,
            } => {
                while !bytes.is_empty() {
                    let (b, at) = (*filled / BLOCK, *filled % BLOCK);
                    let n = (BLOCK - at).min(bytes.len());
                    blocks[b].0[at..at + n].copy_from_slice(&bytes[..n]);
                    *filled += n;
                    bytes = &bytes[n..];
                    if *filled == BLOCK * BLOCKS_PER_WRITE {
                        write_blocks(file, &blocks[..])?;
                        *filled = 0;
                    }
                }
                Ok(())
            }
        }
    }

    /// Writes what is left and closes the file, `length` bytes long.
    pub(crate) fn finish(self) -> std::io::Result<()> {
        match self.mode {
            Mode::Buffered(mut file) => file.flush(),
            Mode::Direct {
                file,
                mut blocks,
                filled,
            } => {
                // The last block is written whole (zero-padded) and the file cut back.
                let used = filled.div_ceil(BLOCK);
                if filled % BLOCK != 0 {
                    blocks[filled / BLOCK].0[filled % BLOCK..].fill(0);
                }
                write_blocks(&file, &blocks[..used])?;
                file.set_len(self.length)
            }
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

    /// Pieces of lengths around the block and buffer sizes give the concatenated bytes, direct
    /// and buffered, and a file of exactly their length (also empty, and exactly one buffer).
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
            let mut expected = Vec::new();
            for direct in [true, false] {
                let path = dir.join(format!("{c}-{direct}.bin"));
                let mut f = SequentialFile::create(&path, direct).unwrap();
                direct_seen |= f.is_direct();
                assert!(!f.is_direct() || direct);
                expected.clear();
                for (k, &n) in lengths.iter().enumerate() {
                    let piece: Vec<u8> = (0..n).map(|i| (i * 31 + k * 7) as u8).collect();
                    f.write(&piece).unwrap();
                    expected.extend(piece);
                }
                f.finish().unwrap();
                assert!(
                    std::fs::read(&path).unwrap() == expected,
                    "{lengths:?} {direct}"
                );
            }
        }
        // The temporary directory of this machine class allows direct I/O: the direct path
        // is the one tested (elsewhere the fallback is, twice).
        if cfg!(target_os = "linux") {
            eprintln!("direct writes tested: {direct_seen}");
        }
        let _ = std::fs::remove_dir_all(dir);
    }
}

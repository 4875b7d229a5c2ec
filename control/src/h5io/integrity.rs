//! A CRC-32 of every HDF5 file the project writes whole (models,
//! controllers, checkpoints, snapshots, chain spectra), kept in the file's
//! 512-byte userblock: the bytes before the HDF5 superblock, which libhdf5,
//! h5py and MATLAB skip.
//!
//! Why: libhdf5 trusts what it parses. A fuzzer's one flipped byte in a
//! controller file or a checkpoint crashed it (SIGSEGV in `H5HG_read`, the
//! global heap behind variable-length strings) and a corrupted dataspace
//! asked for a petabyte. HDF5's own checksums cover neither attributes'
//! heap data nor every metadata block of the default file format, so the
//! whole file is checked here, before libhdf5 sees it.
//!
//! Layout of the userblock: `cavity-crc32 <8 hex digits> <length>\n`
//! (length of the whole file in bytes), the same line again at byte 256
//! (so one damaged copy still identifies the file), zeros elsewhere. The
//! CRC covers bytes 512 to the end.

use super::error::FileError;
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::Path;

/// Userblock size in bytes (the smallest HDF5 allows).
pub const USERBLOCK: u64 = 512;
const MAGIC: &str = "cavity-crc32 ";
const COPY_AT: usize = 256;
const HDF5_SIGNATURE: &[u8; 8] = b"\x89HDF\r\n\x1a\n";

/// What [`verify`] found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Integrity {
    /// Written by this project; its CRC matches.
    Verified,
    /// No checksum: a file written by other software (a lab record, a
    /// MATLAB file), an incremental record (`probes.h5`) or an older file.
    Unprotected,
}

fn header_line(crc: u32, len: u64) -> String {
    format!("{MAGIC}{crc:08x} {len}\n")
}

/// The (crc, length) of a userblock's header line, from either copy.
fn sealed_header(head: &[u8]) -> Option<(u32, u64)> {
    parse_header(head).or_else(|| head.get(COPY_AT..).and_then(parse_header))
}

fn parse_header(block: &[u8]) -> Option<(u32, u64)> {
    let end = block.iter().position(|&b| b == b'\n')?;
    let line = std::str::from_utf8(&block[..end]).ok()?;
    let rest = line.strip_prefix(MAGIC)?;
    let (crc, len) = rest.split_once(' ')?;
    if crc.len() != 8 {
        return None;
    }
    Some((u32::from_str_radix(crc, 16).ok()?, len.parse().ok()?))
}

/// Writes the checksum into the userblock of a closed HDF5 file created
/// with a [`USERBLOCK`]-byte userblock.
pub fn seal(path: &Path) -> std::io::Result<()> {
    let mut f = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .open(path)?;
    let mut bytes = Vec::new();
    f.read_to_end(&mut bytes)?;
    let ub = USERBLOCK as usize;
    if bytes.len() < ub + 8 || &bytes[ub..ub + 8] != HDF5_SIGNATURE {
        return Err(std::io::Error::other(
            "no HDF5 superblock after a 512-byte userblock",
        ));
    }
    let line = header_line(crc32fast::hash(&bytes[ub..]), bytes.len() as u64);
    let mut block = vec![0u8; ub];
    block[..line.len()].copy_from_slice(line.as_bytes());
    block[COPY_AT..COPY_AT + line.len()].copy_from_slice(line.as_bytes());
    f.seek(SeekFrom::Start(0))?;
    f.write_all(&block)?;
    f.sync_all()
}

/// Removes the checksum of a sealed file that is about to be changed in
/// place (a record appended to), so it is read as unprotected, not as
/// damaged, until it is sealed again. A file without one is left alone.
pub fn unseal(path: &Path) -> std::io::Result<()> {
    let mut f = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .open(path)?;
    let mut head = vec![0u8; USERBLOCK as usize];
    let n = read_up_to(&mut f, &mut head)?;
    head.truncate(n);
    if sealed_header(&head).is_some() {
        f.seek(SeekFrom::Start(0))?;
        f.write_all(&vec![0u8; USERBLOCK as usize])?;
        f.sync_all()?;
    }
    Ok(())
}

/// Checks a file before libhdf5 opens it: a file this project wrote must
/// match its checksum; a file without one is read as it is.
pub fn verify(path: &Path) -> Result<Integrity, FileError> {
    let io = |e: std::io::Error| FileError::new(path, format!("cannot read: {e}"));
    let mut f = std::fs::File::open(path).map_err(io)?;
    let len = f.metadata().map_err(io)?.len();
    let ub = USERBLOCK as usize;
    let mut head = vec![0u8; ub + 8];
    let n = read_up_to(&mut f, &mut head).map_err(io)?;
    head.truncate(n);
    if head.len() >= 8 && &head[..8] == HDF5_SIGNATURE {
        return Ok(Integrity::Unprotected);
    }
    let Some((crc, stored_len)) = sealed_header(&head) else {
        if head.len() == ub + 8 && &head[ub..] == HDF5_SIGNATURE {
            // Another program's userblock (MATLAB's v7.3 header, say).
            return Ok(Integrity::Unprotected);
        }
        return Err(FileError::new(
            path,
            "not an HDF5 file (no HDF5 signature at byte 0 or 512, and no cavity checksum)",
        ));
    };
    if stored_len != len {
        return Err(FileError::new(
            path,
            format!(
                "is {len} bytes but was written with {stored_len}: truncated or extended \
                 after cavity wrote it; refused"
            ),
        ));
    }
    let mut bytes = Vec::with_capacity(len as usize);
    f.seek(SeekFrom::Start(USERBLOCK)).map_err(io)?;
    f.read_to_end(&mut bytes).map_err(io)?;
    let got = crc32fast::hash(&bytes);
    if got != crc {
        return Err(FileError::new(
            path,
            format!(
                "fails its CRC-32 check (stored {crc:08x}, computed {got:08x} over bytes \
                 512-{len}): the file was changed or damaged after cavity wrote it; refused"
            ),
        ));
    }
    Ok(Integrity::Verified)
}

fn read_up_to(f: &mut std::fs::File, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut n = 0;
    while n < buf.len() {
        match f.read(&mut buf[n..])? {
            0 => break,
            k => n += k,
        }
    }
    Ok(n)
}

/// Opens an HDF5 file for reading after [`verify`], without taking
/// libhdf5's file lock: a record that a run is writing holds the lock for
/// writing, and a reader that asked for it would be refused ("unable to
/// lock file"). Reading without it is safe for the project's files: a
/// record is only touched at a flush (rows buffered in memory between
/// them), and every other file is written whole and renamed into place.
pub fn open_verified(path: &Path) -> Result<hdf5::File, FileError> {
    verify(path)?;
    open_unlocked(path)
}

/// Opens an HDF5 file read-only without taking its lock (see
/// [`open_verified`], which also checks the file first).
pub fn open_unlocked(path: &Path) -> Result<hdf5::File, FileError> {
    hdf5::File::with_options()
        .with_fapl(|p| p.file_locking(false))
        .open(path)
        .map_err(|e| FileError::new(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::h5io::{read_str_attr, write_h5_atomic, write_str_attr, write_vector};

    fn sealed_file(dir: &Path) -> std::path::PathBuf {
        let p = dir.join("m.h5");
        write_h5_atomic(&p, |f| {
            write_str_attr(f, "kind", "cavity model")?;
            write_vector(f, "v", &[1.0, 2.0, 3.0][..])?;
            Ok(())
        })
        .unwrap();
        p
    }

    #[test]
    fn written_files_verify_and_stay_readable_by_libhdf5() {
        let dir = tempfile::tempdir().unwrap();
        let p = sealed_file(dir.path());
        assert_eq!(verify(&p).unwrap(), Integrity::Verified);
        let bytes = std::fs::read(&p).unwrap();
        assert!(bytes.starts_with(b"cavity-crc32 "));
        assert_eq!(&bytes[512..520], HDF5_SIGNATURE);
        let f = open_verified(&p).unwrap();
        assert_eq!(read_str_attr(&f, "kind").unwrap(), "cavity model");
    }

    #[test]
    fn every_flipped_byte_is_refused_or_harmless() {
        let dir = tempfile::tempdir().unwrap();
        let p = sealed_file(dir.path());
        let good = std::fs::read(&p).unwrap();
        let q = dir.path().join("bad.h5");
        // Every byte of the HDF5 part: the CRC catches each flip.
        for i in 512..good.len() {
            let mut b = good.clone();
            b[i] ^= 0x10;
            std::fs::write(&q, &b).unwrap();
            let e = verify(&q).unwrap_err().to_string();
            assert!(
                e.contains("fails its CRC-32 check") && e.contains("bad.h5"),
                "{i}: {e}"
            );
        }
        // In the userblock: one damaged header copy leaves the other; a flip
        // outside the header lines changes nothing libhdf5 reads.
        for i in 0..512 {
            let mut b = good.clone();
            b[i] ^= 0x10;
            std::fs::write(&q, &b).unwrap();
            match verify(&q) {
                Ok(Integrity::Verified) => {}
                Ok(Integrity::Unprotected) => panic!("byte {i}: unprotected"),
                Err(e) => assert!(e.to_string().contains("refused"), "{i}: {e}"),
            }
        }
        std::fs::write(&q, &good[..good.len() - 1]).unwrap();
        let e = verify(&q).unwrap_err().to_string();
        assert!(e.contains("truncated or extended"), "{e}");
        std::fs::write(&q, b"time,y\n0,1\n").unwrap();
        let e = verify(&q).unwrap_err().to_string();
        assert!(e.contains("not an HDF5 file"), "{e}");
    }

    #[test]
    fn files_of_other_programs_are_unprotected() {
        let dir = tempfile::tempdir().unwrap();
        let plain = dir.path().join("lab.h5");
        {
            let f = hdf5::File::create(&plain).unwrap();
            write_vector(&f, "y", &[1.0][..]).unwrap();
        }
        assert_eq!(verify(&plain).unwrap(), Integrity::Unprotected);
        // A MATLAB-style userblock of another program.
        let mat = dir.path().join("lab.mat");
        hdf5::File::with_options()
            .with_fcpl(|p| p.userblock(512))
            .create(&mat)
            .unwrap()
            .close()
            .unwrap();
        let mut b = std::fs::read(&mat).unwrap();
        b[..19].copy_from_slice(b"MATLAB 7.3 MAT-file");
        std::fs::write(&mat, &b).unwrap();
        assert_eq!(verify(&mat).unwrap(), Integrity::Unprotected);
    }
}

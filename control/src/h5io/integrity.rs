//! A CRC-32 of every HDF5 file the project writes whole (models,
//! controllers, checkpoints, snapshots, chain spectra, sealed records),
//! kept in the file's userblock: the bytes before the HDF5 superblock,
//! which libhdf5, h5py and MATLAB skip.
//!
//! Why: libhdf5 trusts what it parses. A fuzzer's one flipped byte in a
//! controller file or a checkpoint crashed it (SIGSEGV in `H5HG_read`, the
//! global heap behind variable-length strings) and a corrupted dataspace
//! asked for a petabyte. HDF5's own checksums cover neither attributes'
//! heap data nor every metadata block of the default file format, so the
//! whole file is checked here, before libhdf5 sees it.
//!
//! Layout of the userblock ([`USERBLOCK`] bytes; files before 2026-12-21
//! had 512, and still verify): `cavity-crc32 <8 hex digits> <length>\n`
//! (length of the whole file in bytes), the same line again at byte 256
//! (so one damaged copy still identifies the file); from byte 512 the
//! parts table, `cavity-parts <crc of the lines after this one> <count>\n`
//! and one line `<crc> <start> <end> <dataset>` per contiguous dataset (its
//! raw data's bytes), so a damaged file is refused with the name of the
//! part that failed (issue 15); zeros elsewhere. The whole-file CRC covers
//! the bytes after the userblock to the end.
use super::error::FileError;
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::Path;

/// Userblock size in bytes of the files written now (a power of two, as
/// HDF5 requires; room for the parts table of a snapshot's 18 datasets).
pub const USERBLOCK: u64 = 4096;
/// The userblock sizes a sealed file may have (512: before 2026-12-21).
const USERBLOCKS: [usize; 4] = [512, 1024, 2048, 4096];
const MAGIC: &str = "cavity-crc32 ";
const PARTS_MAGIC: &str = "cavity-parts ";
const COPY_AT: usize = 256;
const PARTS_AT: usize = 512;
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

/// The raw-data byte ranges of every contiguous dataset of a closed HDF5
/// file, by name (chunked and compact datasets have none and are left to
/// the whole-file CRC).
fn dataset_ranges(path: &Path) -> Vec<(String, u64, u64)> {
    fn walk(g: &hdf5::Group, out: &mut Vec<(String, u64, u64)>) {
        for d in g.datasets().unwrap_or_default() {
            if let Some(off) = d.offset() {
                let size = d.storage_size();
                if size > 0 {
                    out.push((
                        d.name().trim_start_matches('/').to_string(),
                        off,
                        off + size,
                    ));
                }
            }
        }
        for sub in g.groups().unwrap_or_default() {
            walk(&sub, out);
        }
    }
    let mut out = Vec::new();
    if let Ok(f) = open_unlocked(path) {
        walk(&f, &mut out);
    }
    out
}

/// The parts table for `ranges` of `bytes` (the whole file), as many lines
/// as fit between byte 512 and the userblock's end.
fn parts_table(bytes: &[u8], ranges: &[(String, u64, u64)], room: usize) -> String {
    let mut lines = String::new();
    let mut count = 0;
    for (name, a, b) in ranges {
        let (a, b) = (*a as usize, *b as usize);
        // A name with a newline or space cannot be parsed back: left out.
        if b > bytes.len() || name.contains(['\n', ' ']) {
            continue;
        }
        let line = format!("{:08x} {a} {b} {name}\n", crc32fast::hash(&bytes[a..b]));
        // 40 bytes kept for the table's own header line.
        if lines.len() + line.len() + 40 > room {
            break;
        }
        lines.push_str(&line);
        count += 1;
    }
    format!(
        "{PARTS_MAGIC}{:08x} {count}\n{lines}",
        crc32fast::hash(lines.as_bytes())
    )
}

/// The (name, start, end, crc) entries of a parts table, if it is whole.
fn parse_parts(block: &[u8]) -> Option<Vec<(String, usize, usize, u32)>> {
    let text = block.get(PARTS_AT..)?;
    let end = text.iter().position(|&b| b == 0).unwrap_or(text.len());
    let text = std::str::from_utf8(&text[..end]).ok()?;
    let (head, rest) = text.split_once('\n')?;
    let (crc, count) = head.strip_prefix(PARTS_MAGIC)?.split_once(' ')?;
    if u32::from_str_radix(crc, 16).ok()? != crc32fast::hash(rest.as_bytes()) {
        return None;
    }
    let parts: Vec<_> = rest
        .lines()
        .map(|l| {
            let mut it = l.splitn(4, ' ');
            let crc = u32::from_str_radix(it.next()?, 16).ok()?;
            let a = it.next()?.parse().ok()?;
            let b = it.next()?.parse().ok()?;
            Some((it.next()?.to_string(), a, b, crc))
        })
        .collect::<Option<_>>()?;
    (parts.len() == count.parse::<usize>().ok()?).then_some(parts)
}

/// Writes the checksum and the parts table into the userblock of a closed
/// HDF5 file created with a [`USERBLOCK`]-byte userblock.
pub fn seal(path: &Path) -> std::io::Result<()> {
    let ranges = dataset_ranges(path);
    let mut f = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .open(path)?;
    let mut bytes = Vec::new();
    f.read_to_end(&mut bytes)?;
    let ub = USERBLOCK as usize;
    if bytes.len() < ub + 8 || &bytes[ub..ub + 8] != HDF5_SIGNATURE {
        return Err(std::io::Error::other(format!(
            "no HDF5 superblock after a {ub}-byte userblock"
        )));
    }
    let line = header_line(crc32fast::hash(&bytes[ub..]), bytes.len() as u64);
    let table = parts_table(&bytes, &ranges, ub - PARTS_AT);
    let mut block = vec![0u8; ub];
    block[..line.len()].copy_from_slice(line.as_bytes());
    block[COPY_AT..COPY_AT + line.len()].copy_from_slice(line.as_bytes());
    block[PARTS_AT..PARTS_AT + table.len()].copy_from_slice(table.as_bytes());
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
    let mut head = vec![0u8; USERBLOCK as usize + 8];
    let n = read_up_to(&mut f, &mut head)?;
    head.truncate(n);
    if sealed_header(&head).is_some() {
        let ub = userblock_of(&head).unwrap_or(USERBLOCK as usize);
        f.seek(SeekFrom::Start(0))?;
        f.write_all(&vec![0u8; ub])?;
        f.sync_all()?;
    }
    Ok(())
}

/// The userblock size of a file: where its HDF5 signature is.
fn userblock_of(head: &[u8]) -> Option<usize> {
    USERBLOCKS
        .into_iter()
        .find(|&ub| head.get(ub..ub + 8) == Some(HDF5_SIGNATURE))
}

/// Checks a file before libhdf5 opens it: a file this project wrote must
/// match its checksum; a file without one is read as it is.
pub fn verify(path: &Path) -> Result<Integrity, FileError> {
    let io = |e: std::io::Error| FileError::new(path, format!("cannot read: {e}"));
    let mut f = std::fs::File::open(path).map_err(io)?;
    let len = f.metadata().map_err(io)?.len();
    let mut head = vec![0u8; USERBLOCK as usize + 8];
    let n = read_up_to(&mut f, &mut head).map_err(io)?;
    head.truncate(n);
    if head.len() >= 8 && &head[..8] == HDF5_SIGNATURE {
        return Ok(Integrity::Unprotected);
    }
    let Some((crc, stored_len)) = sealed_header(&head) else {
        if userblock_of(&head).is_some() {
            // Another program's userblock (MATLAB's v7.3 header, say).
            return Ok(Integrity::Unprotected);
        }
        return Err(FileError::new(
            path,
            "not an HDF5 file (no HDF5 signature at byte 0 or after a userblock, and no cavity \
             checksum)",
        ));
    };
    // A damaged signature still leaves the sealed header: the CRC below
    // then fails (over the bytes after a 512-byte userblock at least).
    let ub = userblock_of(&head).unwrap_or(if parse_parts(&head).is_some() {
        USERBLOCK as usize
    } else {
        512
    });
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
    f.seek(SeekFrom::Start(0)).map_err(io)?;
    f.read_to_end(&mut bytes).map_err(io)?;
    let got = crc32fast::hash(&bytes[ub.min(bytes.len())..]);
    if got != crc {
        return Err(FileError::new(
            path,
            format!(
                "fails its CRC-32 check (stored {crc:08x}, computed {got:08x} over bytes \
                 {ub}-{len}): the file was changed or damaged after cavity wrote it; {}; \
                 refused",
                damaged_parts(&head, &bytes)
            ),
        ));
    }
    Ok(Integrity::Verified)
}

/// Which part of a file that failed its CRC is damaged, by the parts
/// table: the datasets whose bytes changed, or else the HDF5 structure
/// and attributes (the bytes outside every listed dataset).
fn damaged_parts(head: &[u8], bytes: &[u8]) -> String {
    let Some(parts) = parse_parts(head) else {
        return "the file has no whole parts table to say which part".to_string();
    };
    let bad: Vec<String> = parts
        .iter()
        .filter(|(_, a, b, crc)| bytes.get(*a..*b).is_none_or(|r| crc32fast::hash(r) != *crc))
        .map(|(name, a, b, _)| format!("'{name}' (bytes {a}-{b})"))
        .collect();
    if bad.is_empty() {
        let n = parts.len();
        format!(
            "damaged: its HDF5 structure or attributes (the data of its {n} listed dataset(s) \
             is intact)"
        )
    } else {
        format!("damaged: dataset {}", bad.join(", dataset "))
    }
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
        let ub = USERBLOCK as usize;
        assert_eq!(&bytes[ub..ub + 8], HDF5_SIGNATURE);
        let f = open_verified(&p).unwrap();
        assert_eq!(read_str_attr(&f, "kind").unwrap(), "cavity model");
    }

    #[test]
    fn every_flipped_byte_is_refused_or_harmless() {
        let dir = tempfile::tempdir().unwrap();
        let p = sealed_file(dir.path());
        let good = std::fs::read(&p).unwrap();
        let q = dir.path().join("bad.h5");
        // Every byte of the HDF5 part: the CRC catches each flip, and the
        // parts table names the dataset whose data it hit.
        let ub = USERBLOCK as usize;
        let parts = parse_parts(&good).expect("a whole parts table");
        assert_eq!(parts.len(), 1);
        let (name, lo, hi, _) = &parts[0];
        let (lo, hi) = (*lo, *hi);
        assert_eq!(name, "v");
        // The range holds the dataset's values (1, 2, 3 as little-endian f64).
        let raw: Vec<f64> = good[lo..hi]
            .chunks(8)
            .map(|c| f64::from_le_bytes(c.try_into().unwrap()))
            .collect();
        assert_eq!(raw, vec![1.0, 2.0, 3.0]);
        for i in ub..good.len() {
            let mut b = good.clone();
            b[i] ^= 0x10;
            std::fs::write(&q, &b).unwrap();
            let e = verify(&q).unwrap_err().to_string();
            assert!(
                e.contains("fails its CRC-32 check") && e.contains("bad.h5"),
                "{i}: {e}"
            );
            let part = if (lo..hi).contains(&i) {
                format!("damaged: dataset 'v' (bytes {lo}-{hi})")
            } else {
                "damaged: its HDF5 structure or attributes".to_string()
            };
            assert!(e.contains(&part), "{i}: {e}");
        }
        // In the userblock: one damaged header copy leaves the other; a flip
        // in the parts table or elsewhere changes nothing libhdf5 reads.
        for i in 0..ub {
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
    fn files_sealed_before_the_parts_table_still_verify() {
        // The layout of before 2026-12-21: a 512-byte userblock, the header
        // line at 0 and 256, no parts table.
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("old.h5");
        {
            let f = hdf5::File::with_options()
                .with_fcpl(|p| p.userblock(512))
                .create(&p)
                .unwrap();
            write_vector(&f, "v", &[1.0, 2.0][..]).unwrap();
        }
        let mut b = std::fs::read(&p).unwrap();
        let line = header_line(crc32fast::hash(&b[512..]), b.len() as u64);
        b[..line.len()].copy_from_slice(line.as_bytes());
        b[256..256 + line.len()].copy_from_slice(line.as_bytes());
        std::fs::write(&p, &b).unwrap();
        assert_eq!(verify(&p).unwrap(), Integrity::Verified);
        let last = b.len() - 1;
        b[last] ^= 1;
        std::fs::write(&p, &b).unwrap();
        let e = verify(&p).unwrap_err().to_string();
        assert!(
            e.contains("over bytes 512-") && e.contains("no whole parts table"),
            "{e}"
        );
        // Unsealing (a record appended to) clears its whole userblock.
        b[last] ^= 1;
        std::fs::write(&p, &b).unwrap();
        unseal(&p).unwrap();
        assert_eq!(verify(&p).unwrap(), Integrity::Unprotected);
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

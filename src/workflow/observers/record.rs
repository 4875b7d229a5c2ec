//! The probe record as an observer: the loop's samples go to `probes.h5`
//! at every checkpoint, at the end, and at least every `flush_every` of
//! wall clock, so a long checkpoint interval does not leave the file stale.

use crate::workflow::driver::{Ctx, Observer};
use crate::workflow::probe_file::ProbeFile;
use crate::workflow::status::RunStatus;
use anyhow::Result;
use std::time::{Duration, Instant};

/// Probe records are flushed at least this often (wall clock) by default.
pub const FLUSH_EVERY: Duration = Duration::from_secs(60);

pub struct Record {
    file: ProbeFile,
    flush_every: Duration,
    last_flush: Instant,
}

impl Record {
    pub fn new(file: ProbeFile, flush_every: Duration) -> Self {
        Record {
            file,
            flush_every,
            last_flush: Instant::now(),
        }
    }

    pub fn file(&self) -> &ProbeFile {
        &self.file
    }

    pub fn file_mut(&mut self) -> &mut ProbeFile {
        &mut self.file
    }

    fn write<P: ?Sized>(&mut self, cx: &mut Ctx<P>, status: &RunStatus) -> Result<()> {
        self.file.push(cx.lp.take_record().samples);
        self.file.flush(status)?;
        self.last_flush = Instant::now();
        Ok(())
    }
}

impl<P: ?Sized> Observer<P> for Record {
    fn after_step(&mut self, cx: &mut Ctx<P>) -> Result<()> {
        if self.last_flush.elapsed() >= self.flush_every {
            self.write(cx, &RunStatus::Running)?;
        }
        Ok(())
    }

    fn end(&mut self, cx: &mut Ctx<P>) -> Result<()> {
        self.file.push(cx.lp.take_record().samples);
        Ok(())
    }

    fn sync(&mut self, cx: &mut Ctx<P>, status: &RunStatus) -> Result<()> {
        self.write(cx, status)?;
        *cx.record_len = self.file.len() as u64;
        Ok(())
    }

    fn failed(&mut self, cx: &mut Ctx<P>, status: &RunStatus) -> Result<()> {
        self.write(cx, status)
    }
}

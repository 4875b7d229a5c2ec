//! Checkpoints as an observer: the DNS state, the loop state and the record
//! length, every `every` steps (not at the start of an invocation) and at
//! the end of a complete or interrupted run, written atomically.

use crate::workflow::driver::{Ctx, Flow, Observer};
use crate::workflow::status::RunStatus;
use anyhow::Result;
use cavity_solver::checkpoint::CheckpointMeta;
use cavity_solver::solver::Solver;
use std::path::PathBuf;

pub struct Checkpointer {
    pub path: PathBuf,
    /// Steps between two checkpoints.
    pub every: u64,
    /// The effective case text the checkpoint carries.
    pub case: String,
}

impl Observer<Solver> for Checkpointer {
    fn boundary(&mut self, cx: &mut Ctx<Solver>) -> Result<Flow> {
        Ok(
            if cx.step.is_multiple_of(self.every) && cx.step != cx.start {
                Flow::Checkpoint
            } else {
                Flow::Continue
            },
        )
    }

    fn save(&mut self, cx: &mut Ctx<Solver>, _status: &RunStatus) -> Result<()> {
        let meta = CheckpointMeta {
            case: self.case.clone(),
            program: super::program(),
            loop_state: serde_json::to_string(&cx.lp.state())?,
            record_len: *cx.record_len,
        };
        cx.plant.write_checkpoint(&self.path, &meta)?;
        Ok(())
    }
}

//! A run's status, as the record's `status` root attribute says it: one of
//! `running`, `complete`, `interrupted at step S` (with a checkpoint at S),
//! `interrupted at step S without a checkpoint` (ended at once by a later
//! signal; resume from the last checkpoint), `failed: REASON`, or no
//! attribute at all (a record from before the attribute: complete). The
//! strings are the files' format; [`RunStatus`] reads and writes exactly
//! them (serde too).

use serde::{Deserialize, Serialize};
use std::fmt;

#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(into = "String", from = "String")]
pub enum RunStatus {
    Running,
    Complete,
    /// Stopped on request at step boundary `step`; `checkpoint`: a
    /// checkpoint of that step was written (false: a later signal ended the
    /// process at once, and the record goes to its last flush).
    Interrupted {
        step: u64,
        checkpoint: bool,
    },
    /// `failed: REASON` (REASON without the prefix).
    Failed(String),
    /// No status attribute: a record written before it existed (complete
    /// whenever the file is there).
    Unstated,
    /// A string none of the above reads (not complete).
    Unknown(String),
}

const INTERRUPTED: &str = "interrupted at step ";
const NO_CHECKPOINT: &str = " without a checkpoint";

impl RunStatus {
    /// The run finished (also a record with no status, see [`Unstated`](Self::Unstated)).
    pub fn is_complete(&self) -> bool {
        matches!(self, RunStatus::Complete | RunStatus::Unstated)
    }

    /// A failure with `reason`, which may already carry the `failed` prefix.
    pub fn failed(reason: &str) -> RunStatus {
        let r = reason
            .strip_prefix("failed: ")
            .or_else(|| reason.strip_prefix("failed:"))
            .or_else(|| reason.strip_prefix("failed"))
            .unwrap_or(reason);
        RunStatus::Failed(r.trim_start().to_string())
    }

    pub fn parse(s: &str) -> RunStatus {
        match s {
            "" => RunStatus::Unstated,
            "running" => RunStatus::Running,
            "complete" => RunStatus::Complete,
            _ if s.starts_with("failed") => RunStatus::failed(s),
            _ => s
                .strip_prefix(INTERRUPTED)
                .and_then(|rest| {
                    let (num, checkpoint) = match rest.strip_suffix(NO_CHECKPOINT) {
                        Some(n) => (n, false),
                        None => (rest, true),
                    };
                    num.parse()
                        .ok()
                        .map(|step| RunStatus::Interrupted { step, checkpoint })
                })
                .unwrap_or_else(|| RunStatus::Unknown(s.to_string())),
        }
    }
}

impl fmt::Display for RunStatus {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            RunStatus::Running => f.write_str("running"),
            RunStatus::Complete => f.write_str("complete"),
            RunStatus::Interrupted { step, checkpoint } => {
                write!(f, "{INTERRUPTED}{step}")?;
                if !checkpoint {
                    f.write_str(NO_CHECKPOINT)?;
                }
                Ok(())
            }
            RunStatus::Failed(r) => write!(f, "failed: {r}"),
            RunStatus::Unstated => Ok(()),
            RunStatus::Unknown(s) => f.write_str(s),
        }
    }
}

impl From<RunStatus> for String {
    fn from(s: RunStatus) -> String {
        s.to_string()
    }
}

impl From<String> for RunStatus {
    fn from(s: String) -> RunStatus {
        RunStatus::parse(&s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_files_strings_read_and_write_back_unchanged() {
        for s in [
            "running",
            "complete",
            "interrupted at step 120",
            "interrupted at step 7 without a checkpoint",
            "failed: the solver's state is not finite at step 3",
            "",
            "something else",
        ] {
            let st = RunStatus::parse(s);
            assert_eq!(st.to_string(), s, "{st:?}");
            let json = serde_json::to_string(&st).unwrap();
            assert_eq!(json, serde_json::to_string(s).unwrap());
            assert_eq!(serde_json::from_str::<RunStatus>(&json).unwrap(), st);
        }
        assert_eq!(
            RunStatus::parse("interrupted at step 120"),
            RunStatus::Interrupted {
                step: 120,
                checkpoint: true
            }
        );
        assert!(RunStatus::parse("").is_complete());
        assert!(RunStatus::parse("complete").is_complete());
        assert!(!RunStatus::parse("interrupted at step 1").is_complete());
        assert!(!RunStatus::parse("interrupted at step x").is_complete());
        assert_eq!(
            RunStatus::failed("failed: x"),
            RunStatus::Failed("x".into())
        );
        assert_eq!(RunStatus::failed("x"), RunStatus::Failed("x".into()));
    }
}

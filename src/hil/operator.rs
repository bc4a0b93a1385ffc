//! The person at the bench, as the bench sees them: the tasks it needs done and the answers it
//! takes. A person answers on the console (`run::progress::ConsoleOperator`); the simulated
//! operator does the task on the simulated bench (`simbench::operator::SimOperator`).

use futures::future::BoxFuture;

use crate::geocom::Face;
use crate::procedure::bench::{BenchError, InsAlignment, StationId, StepRequest, Target};

/// What the bench needs a person for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Task<'a> {
    /// Set the instrument up at the station (carry, level) and on the target.
    SetUp {
        /// Instrument name.
        instrument: &'a str,
        /// Station.
        station: StationId,
        /// Target.
        target: Target,
    },
    /// Point the instrument, at its station, onto the target.
    Point {
        /// Instrument name.
        instrument: &'a str,
        /// Station.
        station: StationId,
        /// Target.
        target: Target,
    },
    /// Re-level the instrument at its station between the sets of a sighting, and set it on the
    /// target again.
    Relevel {
        /// Instrument name.
        instrument: &'a str,
        /// Station.
        station: StationId,
        /// Target.
        target: Target,
        /// The set about to be taken, 0-based.
        set: u32,
        /// Sets in the sighting.
        sets: u32,
    },
    /// Turn a manual instrument to `face` and set it on the target again.
    TurnFace {
        /// Instrument name.
        instrument: &'a str,
        /// Target.
        target: Target,
        /// The face to turn to.
        face: Face,
    },
    /// Adjust the INS case by the measured misalignment (take it out).
    AdjustIns(InsAlignment),
}

/// The operator's answer to a prompt (aborting is `Err(BenchError::Aborted)`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Answer {
    /// Done as asked: the run goes on.
    Done,
    /// Repeat the step from its start; what it measured so far is set aside.
    Repeat,
    /// Skip the step; what it measured so far is set aside, and the skip is recorded.
    Skip,
}

impl Answer {
    /// The answer as recorded: `done`, `repeat`, `skip`.
    pub fn as_str(self) -> &'static str {
        match self {
            Answer::Done => "done",
            Answer::Repeat => "repeat",
            Answer::Skip => "skip",
        }
    }

    /// What the acquisition is asked to do about the step, if anything.
    pub fn request(self) -> Option<StepRequest> {
        match self {
            Answer::Done => None,
            Answer::Repeat => Some(StepRequest::Repeat),
            Answer::Skip => Some(StepRequest::Skip),
        }
    }
}

impl From<StepRequest> for Answer {
    fn from(r: StepRequest) -> Self {
        match r {
            StepRequest::Repeat => Answer::Repeat,
            StepRequest::Skip => Answer::Skip,
        }
    }
}

/// Who does the bench's tasks.
pub trait Operator: Send {
    /// Task `number` (as the prompts count them, from 1), asked as `prompt`: done, or answered
    /// otherwise. The answer is awaited, so the run can cancel a pending question (a lost drive,
    /// a signal).
    fn perform(
        &mut self,
        number: u32,
        task: Task<'_>,
        prompt: String,
    ) -> BoxFuture<'static, Result<Answer, BenchError>>;
}

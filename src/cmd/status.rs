//! The one place where what a command found becomes the process's exit status.
//!
//! | status | meaning |
//! |---|---|
//! | 0 | done: a run, sweep or analysis PASS (completed), a plan that meets its limits, a healthy or losslessly recovered log, every device identified |
//! | 1 | done, but not as required: FAIL, a plan that misses a limit, a damaged log, `model eval` cases that failed, a `results` question without an answer or with warnings, nothing recovered |
//! | 2 | ERROR: the command could not do its work (bad input, a device that failed, a drive that is not the configured one, estimates that differ from the logged ones) |
//! | 3 | ABORTED (Ctrl-C, SIGTERM, SIGHUP), or a log recovered with losses |
//! | 4 | INDETERMINATE: measured, within a guard band: neither accepted nor rejected |

use std::process::ExitCode;

use shaftcal::procedure::requirements::Verdict;
use shaftcal::record::RecoverReport;

/// The status of a verdict (a run's, a sweep's, an analysis's).
pub fn verdict(v: Verdict) -> ExitCode {
    ExitCode::from(match v {
        Verdict::Pass => 0,
        Verdict::Fail => 1,
        Verdict::Error => 2,
        Verdict::Aborted => 3,
        Verdict::Indeterminate => 4,
    })
}

/// Done, but not as required (1).
pub fn not_met() -> ExitCode {
    ExitCode::from(1)
}

/// The command could not do its work (2): the status of ERROR.
pub fn error() -> ExitCode {
    verdict(Verdict::Error)
}

/// As `mcap recover` does: 0 nothing lost, 3 something lost, 1 nothing recovered.
pub fn recovered(report: &RecoverReport) -> ExitCode {
    if report.messages_recovered == 0 {
        not_met()
    } else if report.is_lossless() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(3)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn verdicts_have_distinct_documented_statuses() {
        let all = [
            Verdict::Pass,
            Verdict::Fail,
            Verdict::Error,
            Verdict::Aborted,
            Verdict::Indeterminate,
        ];
        for (k, v) in all.into_iter().enumerate() {
            assert_eq!(verdict(v), ExitCode::from(k as u8), "{v:?}");
        }
        assert_eq!(error(), ExitCode::from(2));
    }
}

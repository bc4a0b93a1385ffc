//! What the operator sees: progress bars (or plain step lines without a terminal) and the
//! console prompt.

use std::sync::{Mutex, PoisonError};

use futures::FutureExt as _;
use futures::future::BoxFuture;

use crate::hil::{Answer, Operator, Task};
use crate::procedure::acquire::Progress;
use crate::procedure::bench::{BenchError, StepRequest};
use crate::procedure::measure::Step;

/// One line to the operator on standard error. A console that went away (the terminal closed,
/// SIGHUP, a reader that stopped reading) must not end the run before its teardown: the line is
/// dropped, the run goes on, and its log keeps everything.
pub fn say(line: impl std::fmt::Display) {
    use std::io::Write as _;
    let _ = writeln!(std::io::stderr().lock(), "{line}");
}

/// The answers a console prompt offers.
const CHOICES: &str = "[Enter] done, [r] repeat the step, [s] skip the step, [a] abort";

/// An answer typed at the console: `Some(Ok(answer))`, `Some(Err(Aborted))` for abort, `None`
/// for what is not an answer (asked again).
pub fn parse_answer(line: &str) -> Option<Result<Answer, BenchError>> {
    match line.trim().to_ascii_lowercase().as_str() {
        "" | "d" | "done" => Some(Ok(Answer::Done)),
        "r" | "repeat" => Some(Ok(Answer::Repeat)),
        "s" | "skip" => Some(Ok(Answer::Skip)),
        "a" | "abort" => Some(Err(BenchError::Aborted)),
        _ => None,
    }
}

/// Ask the person at the bench on the console: done, repeat the step, skip the step or abort;
/// end of input aborts, anything else is asked again. The answer is read on a blocking thread,
/// so the run can cancel the question (a lost drive) at once.
pub fn console_prompt(msg: String) -> BoxFuture<'static, Result<Answer, BenchError>> {
    async move {
        tokio::task::spawn_blocking(move || {
            use std::io::{BufRead, Write};
            let _ = write!(std::io::stderr().lock(), "\n>>> {msg}\n    {CHOICES}: ");
            loop {
                let _ = std::io::stderr().flush();
                let mut line = String::new();
                match std::io::stdin().lock().read_line(&mut line) {
                    Ok(0) | Err(_) => return Err(BenchError::Aborted),
                    Ok(_) => match parse_answer(&line) {
                        Some(answer) => return answer,
                        None => {
                            let _ = write!(
                                std::io::stderr().lock(),
                                "    `{}` is not an answer: {CHOICES}: ",
                                line.trim()
                            );
                        }
                    },
                }
            }
        })
        .await
        .unwrap_or(Err(BenchError::Aborted))
    }
    .boxed()
}

/// ", attempt 2" after the first attempt of a step.
fn again(attempt: u32) -> String {
    if attempt > 1 {
        format!(", attempt {attempt}")
    } else {
        String::new()
    }
}

/// "step 6 INS azimuth shaft: attempt 1 set aside (12 sightings), repeated as the operator asked".
fn set_aside_line(p: &Progress) -> String {
    let Progress::SetAside {
        step,
        attempt,
        request,
        sightings,
    } = p
    else {
        return String::new();
    };
    let then = match request {
        StepRequest::Repeat => "the step starts again",
        StepRequest::Skip => "the step is skipped",
    };
    format!(
        "step {}: attempt {attempt} set aside ({sightings} sightings) as the operator asked; {then}",
        step.title()
    )
}

/// The person at the bench, asked on the console ([`console_prompt`]).
pub struct ConsoleOperator;

impl Operator for ConsoleOperator {
    fn perform(
        &mut self,
        _number: u32,
        _task: Task<'_>,
        prompt: String,
    ) -> BoxFuture<'static, Result<Answer, BenchError>> {
        console_prompt(prompt)
    }
}

/// The bar of each step under way (more than one in an overlapped run).
type StepBars = Mutex<Vec<(Step, indicatif::ProgressBar)>>;

/// Progress bars per phase and the steps under way.
pub(crate) struct ProgressUi {
    bars: Option<(indicatif::MultiProgress, indicatif::ProgressBar, StepBars)>,
    lines: bool,
}

impl ProgressUi {
    pub(crate) fn new(enabled: bool, lines: bool) -> Self {
        if !enabled {
            return ProgressUi { bars: None, lines };
        }
        let mp = indicatif::MultiProgress::new();
        let total = mp.add(indicatif::ProgressBar::new(9));
        total.set_style(
            indicatif::ProgressStyle::with_template(
                "{prefix:>9} [{bar:30}] {pos}/{len} steps  {msg}",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
            .progress_chars("=> "),
        );
        total.set_prefix("run");
        ProgressUi {
            bars: Some((mp, total, Mutex::new(Vec::new()))),
            lines: false,
        }
    }

    pub(crate) fn update(&self, p: &Progress) {
        let Some((mp, total, step)) = &self.bars else {
            if self.lines {
                match p {
                    Progress::StepStart {
                        step,
                        attempt,
                        positions,
                    } => say(format_args!(
                        "step: {} ({positions} sightings{})",
                        step.title(),
                        again(*attempt)
                    )),
                    Progress::Note(n) => say(format_args!("  {n}")),
                    Progress::SetAside { .. } => say(format_args!("  {}", set_aside_line(p))),
                    _ => {}
                }
            }
            return;
        };
        let mut under_way = step.lock().unwrap_or_else(PoisonError::into_inner);
        match p {
            Progress::StepStart {
                step: s,
                attempt,
                positions,
            } => {
                let b = mp.add(indicatif::ProgressBar::new(*positions));
                b.set_style(
                    indicatif::ProgressStyle::with_template(
                        "{prefix:>9} [{bar:30}] {pos}/{len}  {msg}",
                    )
                    .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
                    .progress_chars("=> "),
                );
                b.set_prefix("step");
                b.set_message(format!("{}{}", s.title(), again(*attempt)));
                total.set_message(s.title());
                under_way.push((*s, b));
            }
            Progress::Sighted { step: s, what } => {
                if let Some((_, b)) = under_way.iter().find(|(u, _)| u == s) {
                    b.inc(1);
                    b.set_message(what.clone());
                }
            }
            Progress::StepEnd { step: s } => {
                if let Some(k) = under_way.iter().position(|(u, _)| u == s) {
                    under_way.remove(k).1.finish_and_clear();
                    total.inc(1);
                }
            }
            Progress::Note(n) => {
                let _ = mp.println(format!("  {n}"));
            }
            Progress::SetAside { .. } => {
                let _ = mp.println(format!("  {}", set_aside_line(p)));
            }
        }
    }

    pub(crate) fn finish(&self) {
        if let Some((_, total, step)) = &self.bars {
            for (_, b) in step
                .lock()
                .unwrap_or_else(PoisonError::into_inner)
                .drain(..)
            {
                b.finish_and_clear();
            }
            total.finish_and_clear();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_console_reads_the_four_answers_and_asks_again_for_anything_else() {
        for (line, want) in [
            ("\n", Some(Answer::Done)),
            ("done\n", Some(Answer::Done)),
            (" R \n", Some(Answer::Repeat)),
            ("repeat", Some(Answer::Repeat)),
            ("s\n", Some(Answer::Skip)),
            ("SKIP\n", Some(Answer::Skip)),
        ] {
            assert_eq!(parse_answer(line).map(Result::unwrap), want, "{line:?}");
        }
        for line in ["a\n", "abort\n"] {
            assert!(matches!(parse_answer(line), Some(Err(BenchError::Aborted))));
        }
        for line in ["x\n", "yes\n", "rs\n"] {
            assert!(parse_answer(line).is_none(), "{line:?}");
        }
    }
}

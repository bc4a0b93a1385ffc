//! What the operator sees: progress bars (or plain step lines without a terminal) and the
//! console prompt.

use std::sync::{Mutex, PoisonError};

use futures::FutureExt as _;
use futures::future::BoxFuture;

use crate::procedure::acquire::Progress;
use crate::procedure::bench::BenchError;

/// One line to the operator on standard error. A console that went away (the terminal closed,
/// SIGHUP, a reader that stopped reading) must not end the run before its teardown: the line is
/// dropped, the run goes on, and its log keeps everything.
pub fn say(line: impl std::fmt::Display) {
    use std::io::Write as _;
    let _ = writeln!(std::io::stderr().lock(), "{line}");
}

/// Ask the person at the bench on the console; Enter continues, `a` or end of input aborts. The
/// answer is read on a blocking thread, so the run can cancel the question (a lost drive) at once.
pub fn console_prompt(msg: String) -> BoxFuture<'static, Result<(), BenchError>> {
    async move {
        tokio::task::spawn_blocking(move || {
            use std::io::{BufRead, Write};
            let _ = write!(
                std::io::stderr().lock(),
                "\n>>> {msg}\n    [Enter] continue, [a] abort: "
            );
            let _ = std::io::stderr().flush();
            let mut line = String::new();
            match std::io::stdin().lock().read_line(&mut line) {
                Ok(0) | Err(_) => Err(BenchError::Aborted),
                Ok(_) if line.trim().eq_ignore_ascii_case("a") => Err(BenchError::Aborted),
                Ok(_) => Ok(()),
            }
        })
        .await
        .unwrap_or(Err(BenchError::Aborted))
    }
    .boxed()
}

/// Progress bars per phase and the current step.
pub(crate) struct ProgressUi {
    bars: Option<(
        indicatif::MultiProgress,
        indicatif::ProgressBar,
        Mutex<Option<indicatif::ProgressBar>>,
    )>,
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
            bars: Some((mp, total, Mutex::new(None))),
            lines: false,
        }
    }

    pub(crate) fn update(&self, p: &Progress) {
        let Some((mp, total, step)) = &self.bars else {
            if self.lines {
                match p {
                    Progress::StepStart { step, positions } => say(format_args!(
                        "step: {} ({positions} sightings)",
                        step.title()
                    )),
                    Progress::Note(n) => say(format_args!("  {n}")),
                    _ => {}
                }
            }
            return;
        };
        let mut step = step.lock().unwrap_or_else(PoisonError::into_inner);
        match p {
            Progress::StepStart { step: s, positions } => {
                let b = mp.add(indicatif::ProgressBar::new(*positions));
                b.set_style(
                    indicatif::ProgressStyle::with_template(
                        "{prefix:>9} [{bar:30}] {pos}/{len}  {msg}",
                    )
                    .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
                    .progress_chars("=> "),
                );
                b.set_prefix("step");
                b.set_message(s.title());
                total.set_message(s.title());
                *step = Some(b);
            }
            Progress::Sighted { what, .. } => {
                if let Some(b) = step.as_ref() {
                    b.inc(1);
                    b.set_message(what.clone());
                }
            }
            Progress::StepEnd { .. } => {
                if let Some(b) = step.take() {
                    b.finish_and_clear();
                }
                total.inc(1);
            }
            Progress::Note(n) => {
                let _ = mp.println(format!("  {n}"));
            }
        }
    }

    pub(crate) fn finish(&self) {
        if let Some((_, total, step)) = &self.bars {
            if let Some(b) = step.lock().unwrap_or_else(PoisonError::into_inner).take() {
                b.finish_and_clear();
            }
            total.finish_and_clear();
        }
    }
}

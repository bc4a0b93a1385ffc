//! `tracing` events into the recording: a [`Layer`] that writes every event at INFO and above
//! to the `/log` channel as `foxglove.Log` ([`LogLine`]), with the module path as `name`.
//!
//! The process installs one subscriber ([`init`]): warnings and errors printed on standard
//! error (`tracing-subscriber`'s `fmt`), and the [`RecorderLayer`] that sends to whichever
//! recorder is capturing ([`Recorder::capture_log`](super::Recorder::capture_log)); a layer can
//! also be bound to one channel ([`RecorderLayer::to_channel`]), e.g. in a test's own
//! subscriber.
//!
//! The message is the event's `message` field followed by its other fields as `key=value`,
//! each in its display form (`%x`) or, where the call site asked for it, `Debug` (`?x`): call
//! sites in this crate log identities and states with `%`.

use std::cell::Cell;
use std::fmt::{self, Write as _};
use std::sync::{Arc, PoisonError, RwLock};

use tracing::field::{Field, Visit};
use tracing::{Event, Level, Subscriber};
use tracing_subscriber::Layer;
use tracing_subscriber::layer::Context;

use super::Channel;
use super::messages::{LogLevel, LogLine};

/// The channel of the recorder capturing the process's log, if any.
static CAPTURE: RwLock<Option<Capture>> = RwLock::new(None);

#[derive(Clone)]
struct Capture {
    channel: Channel<LogLine>,
    token: Arc<()>,
}

thread_local! {
    /// Set while this thread is inside the layer: an event raised by the logging itself (e.g.
    /// by the live view's library) is not logged again.
    static INSIDE: Cell<bool> = const { Cell::new(false) };
}

/// Installs the process's subscriber: warnings and above on standard error, INFO and above
/// into the capturing recording. Does nothing if a subscriber is already set.
pub fn init() {
    use tracing_subscriber::filter::LevelFilter;
    use tracing_subscriber::layer::SubscriberExt as _;
    let stderr = tracing_subscriber::fmt::layer()
        .with_writer(std::io::stderr)
        .with_target(true)
        .with_filter(LevelFilter::WARN);
    let subscriber = tracing_subscriber::registry()
        .with(stderr)
        .with(RecorderLayer::capturing());
    let _ = tracing::subscriber::set_global_default(subscriber);
}

/// While alive, the process's log goes to this recording's `/log` (see
/// [`Recorder::capture_log`](super::Recorder::capture_log)). Dropping it stops the capture
/// (unless another recording has taken it over since).
#[must_use = "the capture ends when the guard is dropped"]
pub struct LogCapture {
    token: Arc<()>,
}

impl fmt::Debug for LogCapture {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("LogCapture")
    }
}

pub(crate) fn capture(channel: Channel<LogLine>) -> LogCapture {
    let token = Arc::new(());
    *CAPTURE.write().unwrap_or_else(PoisonError::into_inner) = Some(Capture {
        channel,
        token: token.clone(),
    });
    LogCapture { token }
}

impl Drop for LogCapture {
    fn drop(&mut self) {
        let mut capture = CAPTURE.write().unwrap_or_else(PoisonError::into_inner);
        if capture
            .as_ref()
            .is_some_and(|c| Arc::ptr_eq(&c.token, &self.token))
        {
            *capture = None;
        }
    }
}

/// A `tracing` layer writing events at INFO and above as `foxglove.Log` lines.
pub struct RecorderLayer {
    channel: Option<Channel<LogLine>>,
}

impl RecorderLayer {
    /// Sends to the recorder capturing the log at the time of each event.
    pub fn capturing() -> Self {
        Self { channel: None }
    }

    /// Sends to `channel`.
    pub fn to_channel(channel: Channel<LogLine>) -> Self {
        Self {
            channel: Some(channel),
        }
    }
}

/// The `foxglove.Log` level of a `tracing` level.
pub fn level_of(level: &Level) -> LogLevel {
    match *level {
        Level::ERROR => LogLevel::Error,
        Level::WARN => LogLevel::Warning,
        Level::INFO => LogLevel::Info,
        Level::DEBUG | Level::TRACE => LogLevel::Debug,
    }
}

/// The line an event makes.
pub fn log_line(event: &Event<'_>) -> LogLine {
    let meta = event.metadata();
    let mut text = Text::default();
    event.record(&mut text);
    let mut message = text.message;
    if !text.fields.is_empty() {
        if !message.is_empty() {
            message.push(' ');
        }
        message.push_str(&text.fields);
    }
    LogLine {
        level: level_of(meta.level()),
        message,
        name: meta.module_path().unwrap_or(meta.target()).to_owned(),
        file: meta.file().unwrap_or_default().to_owned(),
        line: meta.line().unwrap_or(0),
    }
}

impl<S: Subscriber> Layer<S> for RecorderLayer {
    fn on_event(&self, event: &Event<'_>, _ctx: Context<'_, S>) {
        // TRACE > DEBUG > INFO > WARN > ERROR: "greater" is more verbose.
        if *event.metadata().level() > Level::INFO || INSIDE.with(Cell::get) {
            return;
        }
        INSIDE.with(|i| i.set(true));
        let line = log_line(event);
        // A full queue or a failed recording shows in the recorder's health: nothing to add.
        match &self.channel {
            Some(ch) => {
                let _ = ch.log(&line);
            }
            None => {
                let capture = CAPTURE
                    .read()
                    .unwrap_or_else(PoisonError::into_inner)
                    .clone();
                if let Some(c) = capture {
                    let _ = c.channel.log(&line);
                }
            }
        }
        INSIDE.with(|i| i.set(false));
    }
}

#[derive(Default)]
struct Text {
    message: String,
    fields: String,
}

impl Visit for Text {
    fn record_str(&mut self, field: &Field, value: &str) {
        if field.name() == "message" {
            self.message.push_str(value);
        } else {
            self.field(field, format_args!("{value}"));
        }
    }

    // `%x` arrives here as a value whose `Debug` is its `Display`.
    fn record_debug(&mut self, field: &Field, value: &dyn fmt::Debug) {
        if field.name() == "message" {
            let _ = write!(self.message, "{value:?}");
        } else {
            self.field(field, format_args!("{value:?}"));
        }
    }
}

impl Text {
    fn field(&mut self, field: &Field, value: fmt::Arguments<'_>) {
        if !self.fields.is_empty() {
            self.fields.push(' ');
        }
        let _ = write!(self.fields, "{}={value}", field.name());
    }
}

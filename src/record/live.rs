//! The live view: the recording's channels served while the run runs over the Foxglove
//! WebSocket protocol, with Foxglove's own SDK (the `foxglove`
//! crate; subprotocol `foxglove.sdk.v1`, the current name of `foxglove.websocket.v1`), so that
//! Foxglove (or Lichtblick, which offers both names) opened on `ws://ADDR` shows the run as it
//! happens.
//!
//! A [`LiveView`] given in [`RecorderOptions::live`](super::RecorderOptions::live) gets a
//! channel for every channel of the recording, with the same topic, schema and JSON bytes; each
//! [`Channel::log`](super::Channel::log) hands the bytes to the SDK, which queues them per
//! client (a bounded queue that drops the oldest message for a client that does not keep up).
//! With no client subscribed, a log call costs one atomic load more. Metadata and attachments
//! are in the file only.

use std::fmt;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex, PoisonError};

use foxglove::{
    ChannelBuilder, Context, RawChannel, Schema, WebSocketServer, WebSocketServerHandle,
};

/// The default address of the live view: Foxglove's default port, on loopback only.
pub const DEFAULT_ADDR: &str = "127.0.0.1:8765";

/// Messages queued per client before the oldest are dropped for that client.
const BACKLOG: usize = 4096;

/// Errors of the live view.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LiveError {
    /// The server could not start (address in use, no permission).
    #[error(
        "cannot serve the live view on {addr}: {source} (is another run serving there? pick another with --live ADDR)"
    )]
    Start {
        /// The address asked for.
        addr: SocketAddr,
        /// The cause.
        source: foxglove::FoxgloveError,
    },
    /// A channel could not be created on the server.
    #[error("cannot add channel {topic} to the live view: {source}")]
    Channel {
        /// The topic.
        topic: String,
        /// The cause.
        source: foxglove::FoxgloveError,
    },
}

/// A running live-view server. Cheap to clone; the server stops when the last clone is
/// dropped.
#[derive(Clone)]
pub struct LiveView {
    inner: Arc<Inner>,
}

struct Inner {
    context: Arc<Context>,
    addr: SocketAddr,
    handle: Mutex<Option<WebSocketServerHandle>>,
}

impl fmt::Debug for LiveView {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("LiveView")
            .field("addr", &self.inner.addr)
            .finish()
    }
}

impl LiveView {
    /// Starts serving on `addr` (port 0: any free port; see [`local_addr`](Self::local_addr)).
    /// Must be called within a tokio runtime; the server runs on it.
    pub async fn start(addr: SocketAddr, name: &str) -> Result<Self, LiveError> {
        let context = Context::new();
        let handle = WebSocketServer::new()
            .name(name)
            .bind(addr.ip().to_string(), addr.port())
            .context(&context)
            .message_backlog_size(BACKLOG)
            .start()
            .await
            .map_err(|source| LiveError::Start { addr, source })?;
        let bound = SocketAddr::new(addr.ip(), handle.port());
        Ok(Self {
            inner: Arc::new(Inner {
                context,
                addr: bound,
                handle: Mutex::new(Some(handle)),
            }),
        })
    }

    /// The address served.
    pub fn local_addr(&self) -> SocketAddr {
        self.inner.addr
    }

    /// Connected clients now.
    pub fn clients(&self) -> usize {
        self.inner
            .handle
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .as_ref()
            .map_or(0, WebSocketServerHandle::client_count)
    }

    /// A channel carrying JSON messages with a JSON Schema.
    pub(crate) fn channel(
        &self,
        topic: &str,
        schema_name: &str,
        schema: Vec<u8>,
    ) -> Result<Arc<RawChannel>, LiveError> {
        ChannelBuilder::new(topic)
            .message_encoding("json")
            .schema(Schema::new(schema_name, "jsonschema", schema))
            .context(&self.inner.context)
            .build_raw()
            .map_err(|source| LiveError::Channel {
                topic: topic.to_owned(),
                source,
            })
    }
}

/// Starts a live view on `addr` if one is asked for.
pub async fn serve(
    addr: Option<SocketAddr>,
    name: &str,
) -> Result<Option<LiveView>, super::RecordError> {
    match addr {
        Some(addr) => Ok(Some(LiveView::start(addr, name).await?)),
        None => Ok(None),
    }
}

impl Drop for Inner {
    fn drop(&mut self) {
        if let Some(handle) = self
            .handle
            .get_mut()
            .unwrap_or_else(PoisonError::into_inner)
            .take()
        {
            // Clients are disconnected when the shutdown handle is dropped.
            drop(handle.stop());
        }
    }
}

//! Pseudo-terminal pairs for the simulated serial instruments.
//!
//! The simulator holds the master side; a client opens [`Pty::path`] (the slave) as it would a
//! real serial port. The slave is put in raw mode (no echo, no CR/LF translation, docs/protocols/geocom.md §7
//! item 10) and one slave descriptor is kept open for the life of the pair, so that the master
//! does not see a hang-up between clients.

use std::io;
use std::path::PathBuf;
use std::sync::Mutex;

use tokio_serial::{SerialPort, SerialStream};

/// `TTYPort::pair` is not thread-safe on every platform (`ptsname`), so pairs are created one at a
/// time (serialport-rs `tests/test_tty.rs` FIXME).
static PAIR_LOCK: Mutex<()> = Mutex::new(());

/// A pseudo-terminal pair: the master as an async stream, the slave's path.
#[derive(Debug)]
pub struct Pty {
    /// The master side (the simulated device reads and writes here).
    pub master: SerialStream,
    /// The slave's device path (what a client opens).
    pub path: PathBuf,
    /// A slave descriptor held open so that the master never sees a hang-up between clients.
    pub keepalive: SerialStream,
}

impl Pty {
    /// Open a new raw pseudo-terminal pair. Must be called inside a tokio runtime.
    pub fn open() -> io::Result<Pty> {
        let (master, keepalive) = {
            let _guard = PAIR_LOCK.lock().unwrap_or_else(|e| e.into_inner());
            SerialStream::pair().map_err(io::Error::from)?
        };
        let path = keepalive
            .name()
            .map(PathBuf::from)
            .ok_or_else(|| io::Error::other("pseudo-terminal slave has no path"))?;
        Ok(Pty {
            master,
            path,
            keepalive,
        })
    }
}

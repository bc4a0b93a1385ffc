//! One simulated theodolite on a TCP listener, as a serial-device server (a Moxa NPort, `ser2net`)
//! presents a real one: every accepted connection is a byte stream to the same instrument.
//!
//! Each connection is served by [`serve`] in its own task, with `TCP_NODELAY` set so that a
//! reply leaves as soon as it is written. Requests from several connections reach the one
//! instrument state in turn. A connection that ends in [`ServeEnd::Disconnected`] (an injected
//! [`Fault::Disconnect`](super::Fault::Disconnect)) has its socket closed; the listener keeps
//! accepting, so the client can connect again.
//!
//! ```no_run
//! # async fn demo() -> std::io::Result<()> {
//! use shaftcal_sim::bench::ShaftState;
//! use shaftcal_sim::geocom::{SimTheodolite, TheodoliteConfig, bind_tcp};
//!
//! let sim = SimTheodolite::new(TheodoliteConfig::default(), ShaftState::default());
//! let server = bind_tcp("127.0.0.1:0", sim).await?;
//! println!("theodolite on tcp://{}", server.addr);
//! server.task.abort();
//! # Ok(()) }
//! ```

use std::io;
use std::net::SocketAddr;

use tokio::net::{TcpListener, TcpStream, ToSocketAddrs};
use tokio::task::{JoinHandle, JoinSet};

use super::{ServeEnd, SimTheodolite, serve};

/// A simulated theodolite served on a TCP listener.
#[derive(Debug)]
pub struct TcpServer {
    /// The address the listener is bound to (with the port the system chose for port 0).
    pub addr: SocketAddr,
    /// The instrument, for the bench and the simulated operator.
    pub theodolite: SimTheodolite,
    /// The accept loop; it ends only if accepting fails. Abort it to stop: that also ends every
    /// connection it serves.
    pub task: JoinHandle<io::Result<()>>,
}

/// Bind `addr` and serve `theodolite` on every connection accepted there. Must be called inside
/// a tokio runtime.
pub async fn bind_tcp(
    addr: impl ToSocketAddrs,
    theodolite: SimTheodolite,
) -> io::Result<TcpServer> {
    let listener = TcpListener::bind(addr).await?;
    let addr = listener.local_addr()?;
    let task = tokio::spawn(accept_loop(listener, theodolite.clone()));
    Ok(TcpServer {
        addr,
        theodolite,
        task,
    })
}

/// Accept connections until accepting fails. The connections live in a `JoinSet` owned by this
/// future, so aborting the loop aborts them too.
async fn accept_loop(listener: TcpListener, sim: SimTheodolite) -> io::Result<()> {
    let mut connections = JoinSet::new();
    loop {
        tokio::select! {
            accepted = listener.accept() => {
                let (stream, peer) = accepted?;
                connections.spawn(connection(stream, peer, sim.clone()));
            }
            Some(_) = connections.join_next() => {}
        }
    }
}

/// Serve one connection; the socket closes when this returns (it is dropped).
async fn connection(stream: TcpStream, peer: SocketAddr, sim: SimTheodolite) {
    if let Err(e) = stream.set_nodelay(true) {
        tracing::debug!(%peer, error = %e, "GeoCOM over TCP: cannot set TCP_NODELAY");
    }
    match serve(stream, sim).await {
        Ok(ServeEnd::Eof) => tracing::debug!(%peer, "GeoCOM over TCP: client closed"),
        Ok(ServeEnd::Disconnected) => {
            tracing::debug!(%peer, "GeoCOM over TCP: injected disconnect, closing the socket");
        }
        Err(e) => tracing::debug!(%peer, error = %e, "GeoCOM over TCP: connection failed"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bench::ShaftState;
    use crate::geocom::{Fault, ScheduledFault, TheodoliteConfig};
    use tokio::io::{AsyncBufReadExt, AsyncReadExt, AsyncWriteExt, BufReader};

    async fn server() -> TcpServer {
        let sim = SimTheodolite::new(TheodoliteConfig::default(), ShaftState::default());
        bind_tcp("127.0.0.1:0", sim).await.unwrap()
    }

    async fn ask(stream: &mut BufReader<TcpStream>, request: &[u8]) -> String {
        stream.get_mut().write_all(request).await.unwrap();
        let mut line = String::new();
        stream.read_line(&mut line).await.unwrap();
        line
    }

    #[tokio::test]
    async fn a_raw_client_gets_the_instrument_name() {
        let server = server().await;
        assert!(server.addr.port() != 0);
        let mut c = BufReader::new(TcpStream::connect(server.addr).await.unwrap());
        assert_eq!(
            ask(&mut c, b"%R1Q,5004:\r\n").await,
            "%R1P,0,0:0,\"TM30\"\r\n"
        );
        server.task.abort();
    }

    #[tokio::test]
    async fn two_clients_at_once() {
        let server = server().await;
        let mut a = BufReader::new(TcpStream::connect(server.addr).await.unwrap());
        let mut b = BufReader::new(TcpStream::connect(server.addr).await.unwrap());
        assert_eq!(
            ask(&mut a, b"%R1Q,5004,1:\r\n").await,
            "%R1P,0,1:0,\"TM30\"\r\n"
        );
        assert_eq!(
            ask(&mut b, b"%R1Q,5003,2:\r\n").await,
            "%R1P,0,2:0,362514\r\n"
        );
        assert_eq!(
            ask(&mut a, b"%R1Q,5003,3:\r\n").await,
            "%R1P,0,3:0,362514\r\n"
        );
    }

    #[tokio::test]
    async fn a_disconnect_fault_closes_the_socket_and_the_listener_stays() {
        let server = server().await;
        server
            .theodolite
            .inject(ScheduledFault::on_request(2, Fault::Disconnect));
        let mut c = BufReader::new(TcpStream::connect(server.addr).await.unwrap());
        assert_eq!(
            ask(&mut c, b"%R1Q,5004,1:\r\n").await,
            "%R1P,0,1:0,\"TM30\"\r\n"
        );
        c.get_mut().write_all(b"%R1Q,5004,2:\r\n").await.unwrap();
        // The server closed its end: end of stream (or a reset), no reply.
        let mut rest = Vec::new();
        let closed = c.read_to_end(&mut rest).await;
        assert!(rest.is_empty(), "{}", String::from_utf8_lossy(&rest));
        assert!(
            closed.is_ok() || closed.is_err_and(|e| e.kind() == io::ErrorKind::ConnectionReset)
        );
        let mut again = BufReader::new(TcpStream::connect(server.addr).await.unwrap());
        assert_eq!(
            ask(&mut again, b"%R1Q,5004,3:\r\n").await,
            "%R1P,0,3:0,\"TM30\"\r\n"
        );
        assert!(!server.task.is_finished());
    }

    #[tokio::test]
    async fn aborting_the_listener_ends_its_connections() {
        let server = server().await;
        let mut c = BufReader::new(TcpStream::connect(server.addr).await.unwrap());
        assert_eq!(
            ask(&mut c, b"%R1Q,5004,1:\r\n").await,
            "%R1P,0,1:0,\"TM30\"\r\n"
        );
        server.task.abort();
        assert!(server.task.await.unwrap_err().is_cancelled());
        let mut rest = Vec::new();
        let _ = c.read_to_end(&mut rest).await;
        assert!(rest.is_empty());
    }
}

//! The byte stream to a theodolite: a serial port, or a TCP connection to a serial-device server
//! (`tcp://HOST:PORT`, e.g. a Moxa NPort or `ser2net` in front of the instrument's RS-232).
//!
//! [`Address::parse`] is the one reading of a configured port string, used by the client and by
//! the configuration check; [`Port::open`] opens either transport.

use std::io;
use std::net::SocketAddr;
use std::pin::Pin;
use std::task::{Context, Poll};
use std::time::Duration;

use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};
use tokio::net::TcpStream;
use tokio_serial::SerialStream;

use super::error::{AddressError, LinkError};

/// The prefix of a TCP address.
pub const TCP_SCHEME: &str = "tcp://";

/// Where a theodolite is, as read from a configured port string.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Address<'a> {
    /// A serial device (`/dev/ttyUSB0`, `COM3`).
    Serial(&'a str),
    /// A TCP endpoint (`tcp://HOST:PORT`; an IPv6 host is written in brackets).
    Tcp {
        /// Host name or IP address, without brackets.
        host: &'a str,
        /// TCP port.
        port: u16,
    },
}

impl<'a> Address<'a> {
    /// Read `s`: `tcp://HOST:PORT` is a TCP endpoint, any other `SCHEME://…` is refused, anything
    /// else is a serial device.
    pub fn parse(s: &'a str) -> Result<Self, AddressError> {
        let Some(rest) = s.strip_prefix(TCP_SCHEME) else {
            return match s.split_once("://") {
                Some((scheme, _)) => Err(AddressError::UnsupportedScheme {
                    address: s.to_string(),
                    scheme: scheme.to_string(),
                }),
                None => Ok(Address::Serial(s)),
            };
        };
        let address = || s.to_string();
        let (host, port) = rest
            .rsplit_once(':')
            .ok_or_else(|| AddressError::MissingPort { address: address() })?;
        let host = match host.strip_prefix('[') {
            Some(h) => h
                .strip_suffix(']')
                .ok_or_else(|| AddressError::BadHost { address: address() })?,
            None if host.contains(':') => {
                return Err(AddressError::UnbracketedIpv6 { address: address() });
            }
            None => host,
        };
        if host.is_empty() || host.contains(['/', '[', ']']) || host.contains(char::is_whitespace) {
            return Err(AddressError::BadHost { address: address() });
        }
        match port.parse::<u16>() {
            Ok(port) if port > 0 => Ok(Address::Tcp { host, port }),
            _ => Err(AddressError::BadPort {
                address: address(),
                port: port.to_string(),
            }),
        }
    }
}

/// An open link to a theodolite: either transport, as one `AsyncRead + AsyncWrite` stream.
#[derive(Debug)]
pub enum Port {
    /// A serial port (8N1, no flow control).
    Serial(SerialStream),
    /// A TCP connection, with `TCP_NODELAY` set.
    Tcp(TcpStream),
}

impl Port {
    /// Open `address`: a `tcp://HOST:PORT` connects over TCP within `connect_timeout` (`baud`
    /// is then the serial-device server's business and is ignored); anything else opens the
    /// serial port at `baud`, 8N1, no flow control.
    pub async fn open(
        address: &str,
        baud: u32,
        connect_timeout: Duration,
    ) -> Result<Self, LinkError> {
        match Address::parse(address)? {
            Address::Serial(path) => open_serial(path, baud).map(Port::Serial),
            Address::Tcp { host, port } => connect_tcp(address, host, port, connect_timeout)
                .await
                .map(Port::Tcp),
        }
    }
}

fn open_serial(path: &str, baud: u32) -> Result<SerialStream, LinkError> {
    use tokio_serial::SerialPortBuilderExt;
    tokio_serial::new(path, baud)
        .data_bits(tokio_serial::DataBits::Eight)
        .parity(tokio_serial::Parity::None)
        .stop_bits(tokio_serial::StopBits::One)
        .flow_control(tokio_serial::FlowControl::None)
        .open_native_async()
        .map_err(|e| LinkError::Io(e.into()))
}

/// Resolve `host` and try its addresses in turn; the error is that of the last one tried.
async fn connect_tcp(
    address: &str,
    host: &str,
    port: u16,
    timeout: Duration,
) -> Result<TcpStream, LinkError> {
    let resolved: Vec<SocketAddr> = match tokio::net::lookup_host((host, port)).await {
        Ok(addrs) => addrs.collect(),
        Err(source) => {
            return Err(LinkError::Resolve {
                address: address.to_string(),
                host: host.to_string(),
                source,
            });
        }
    };
    let mut last = LinkError::Resolve {
        address: address.to_string(),
        host: host.to_string(),
        source: io::Error::new(io::ErrorKind::NotFound, "no address found"),
    };
    for addr in resolved {
        match tokio::time::timeout(timeout, TcpStream::connect(addr)).await {
            Ok(Ok(stream)) => {
                stream.set_nodelay(true)?;
                return Ok(stream);
            }
            Ok(Err(source)) => last = connect_error(address, port, source),
            Err(_) => {
                last = LinkError::ConnectTimeout {
                    address: address.to_string(),
                    timeout_ms: timeout.as_millis(),
                }
            }
        }
    }
    Err(last)
}

fn connect_error(address: &str, port: u16, source: io::Error) -> LinkError {
    let address = address.to_string();
    match source.kind() {
        io::ErrorKind::ConnectionRefused => LinkError::Refused { address, port },
        io::ErrorKind::HostUnreachable | io::ErrorKind::NetworkUnreachable => {
            LinkError::Unreachable { address, source }
        }
        _ => LinkError::Connect { address, source },
    }
}

impl AsyncRead for Port {
    fn poll_read(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<io::Result<()>> {
        match self.get_mut() {
            Port::Serial(s) => Pin::new(s).poll_read(cx, buf),
            Port::Tcp(s) => Pin::new(s).poll_read(cx, buf),
        }
    }
}

impl AsyncWrite for Port {
    fn poll_write(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<io::Result<usize>> {
        match self.get_mut() {
            Port::Serial(s) => Pin::new(s).poll_write(cx, buf),
            Port::Tcp(s) => Pin::new(s).poll_write(cx, buf),
        }
    }

    fn poll_flush(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        match self.get_mut() {
            Port::Serial(s) => Pin::new(s).poll_flush(cx),
            Port::Tcp(s) => Pin::new(s).poll_flush(cx),
        }
    }

    fn poll_shutdown(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        match self.get_mut() {
            Port::Serial(s) => Pin::new(s).poll_shutdown(cx),
            Port::Tcp(s) => Pin::new(s).poll_shutdown(cx),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn serial_paths_and_tcp_addresses() {
        assert_eq!(
            Address::parse("/dev/ttyUSB0"),
            Ok(Address::Serial("/dev/ttyUSB0"))
        );
        assert_eq!(Address::parse("COM3"), Ok(Address::Serial("COM3")));
        assert_eq!(
            Address::parse("tcp://192.168.1.50:4001"),
            Ok(Address::Tcp {
                host: "192.168.1.50",
                port: 4001
            })
        );
        assert_eq!(
            Address::parse("tcp://nport-3.lab:950"),
            Ok(Address::Tcp {
                host: "nport-3.lab",
                port: 950
            })
        );
        assert_eq!(
            Address::parse("tcp://[fe80::1]:4001"),
            Ok(Address::Tcp {
                host: "fe80::1",
                port: 4001
            })
        );
    }

    #[test]
    fn bad_tcp_addresses_say_what_is_wrong() {
        let err = |s| Address::parse(s).unwrap_err();
        assert!(matches!(
            err("tcp://host"),
            AddressError::MissingPort { .. }
        ));
        assert!(matches!(err("tcp://host:"), AddressError::BadPort { .. }));
        assert!(matches!(err("tcp://host:0"), AddressError::BadPort { .. }));
        assert!(matches!(
            err("tcp://host:65536"),
            AddressError::BadPort { .. }
        ));
        assert!(matches!(
            err("tcp://host:4001/"),
            AddressError::BadPort { .. }
        ));
        assert!(matches!(err("tcp://:4001"), AddressError::BadHost { .. }));
        assert!(matches!(
            err("tcp://[::1:4001"),
            AddressError::BadHost { .. }
        ));
        assert!(matches!(
            err("tcp://fe80::1:4001"),
            AddressError::UnbracketedIpv6 { .. }
        ));
        assert!(matches!(
            err("rfc2217://host:4001"),
            AddressError::UnsupportedScheme { .. }
        ));
        let msg = err("tcp://host:99999").to_string();
        assert!(msg.contains("99999") && msg.contains("1 … 65535"), "{msg}");
    }

    #[tokio::test]
    async fn a_closed_port_is_refused() {
        // Bind then drop: nothing listens on the port now.
        let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        let port = listener.local_addr().unwrap().port();
        drop(listener);
        let address = format!("tcp://127.0.0.1:{port}");
        let err = Port::open(&address, 0, Duration::from_secs(5))
            .await
            .unwrap_err();
        assert!(
            matches!(err, LinkError::Refused { port: p, .. } if p == port),
            "{err}"
        );
        assert!(err.to_string().starts_with(&address), "{err}");
    }

    #[tokio::test]
    async fn an_unknown_host_is_a_resolve_error() {
        let err = Port::open("tcp://no-such-host.invalid:4001", 0, Duration::from_secs(5))
            .await
            .unwrap_err();
        assert!(matches!(err, LinkError::Resolve { .. }), "{err}");
    }
}

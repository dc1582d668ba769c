//! The transport behind the nodes: datagrams to and from peers. Built in: UDP
//! ([`UdpTransport`]), on the loopback or a LAN. Another middleware goes behind the same trait.

use std::net::{SocketAddr, UdpSocket};
use std::time::Duration;

use crate::wire::{Datagram, MAX_DATAGRAM, WireError, decode_datagram, encode_datagram};

/// Why a transport call failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum TransportError {
    /// The socket failed.
    #[error("socket: {0}")]
    Io(#[from] std::io::Error),
    /// A message larger than one datagram (an observation of more than
    /// [`crate::wire::MAX_LEDS`] LEDs).
    #[error("a {bytes}-byte message does not fit one datagram ({max} bytes at most: {leds} LEDs)", max = MAX_DATAGRAM, leds = crate::wire::MAX_LEDS)]
    TooLarge {
        /// The encoded message's size.
        bytes: usize,
    },
}

/// What a receive gave.
#[derive(Debug)]
pub enum Received {
    /// A datagram from `from`.
    Datagram {
        /// The sender.
        from: SocketAddr,
        /// What it sent.
        datagram: Datagram,
    },
    /// Something arrived that is not a valid pbvs datagram: counted, not acted on.
    Refused {
        /// The sender.
        from: SocketAddr,
        /// Why.
        error: WireError,
    },
}

/// Sends datagrams to a peer and receives them from anyone.
pub trait Transport: Send {
    /// Sends `d` to `to`.
    ///
    /// # Errors
    /// The socket's error (a full buffer or an unreachable peer is an error, not a panic).
    fn send(&mut self, d: &Datagram, to: SocketAddr) -> Result<(), TransportError>;
    /// The next datagram, waiting at most `timeout` (`None`: nothing arrived in time).
    ///
    /// # Errors
    /// The socket's error.
    fn recv(&mut self, timeout: Duration) -> Result<Option<Received>, TransportError>;
    /// The local address.
    ///
    /// # Errors
    /// The socket's error.
    fn local_addr(&self) -> Result<SocketAddr, TransportError>;
}

/// UDP: one socket, bound to a local address.
#[derive(Debug)]
pub struct UdpTransport {
    socket: UdpSocket,
    buffer: Vec<u8>,
}

impl UdpTransport {
    /// Binds `addr` (`127.0.0.1:0` for any free loopback port).
    ///
    /// # Errors
    /// The address cannot be bound.
    pub fn bind(addr: SocketAddr) -> Result<Self, TransportError> {
        Ok(Self { socket: UdpSocket::bind(addr)?, buffer: vec![0; MAX_DATAGRAM] })
    }
}

impl Transport for UdpTransport {
    fn send(&mut self, d: &Datagram, to: SocketAddr) -> Result<(), TransportError> {
        let bytes = encode_datagram(d);
        if bytes.len() > MAX_DATAGRAM {
            return Err(TransportError::TooLarge { bytes: bytes.len() });
        }
        self.socket.send_to(&bytes, to)?;
        Ok(())
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<Received>, TransportError> {
        // A zero timeout would block forever: poll instead.
        if timeout.is_zero() {
            self.socket.set_nonblocking(true)?;
        } else {
            self.socket.set_nonblocking(false)?;
            self.socket.set_read_timeout(Some(timeout))?;
        }
        match self.socket.recv_from(&mut self.buffer) {
            Ok((n, from)) => Ok(Some(match decode_datagram(&self.buffer[..n]) {
                Ok(datagram) => Received::Datagram { from, datagram },
                Err(error) => Received::Refused { from, error },
            })),
            Err(e) if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => {
                Ok(None)
            }
            // A previous send to a closed port is reported on Linux as a refused receive.
            Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => Ok(None),
            Err(e) => Err(e.into()),
        }
    }

    fn local_addr(&self) -> Result<SocketAddr, TransportError> {
        Ok(self.socket.local_addr()?)
    }
}
